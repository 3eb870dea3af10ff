"""The command line: `pm3r-hil` and its commands (main dispatches; run, compare, commission,
params)."""
