"""The fault scenarios of `make faults` (scenarios) and the fault injector between the bridge
and the drives (injector)."""
