"""One `pm3r-hil run`: the record types (records), the plan from the reference (planning), the
real-time timing (realtime), the streaming and the processes it starts (runner), the bus half
run where the bus is (exchange) and the record across the guest boundary as JSON
(record_json)."""
