"""Judging a run and showing it: the checker against the reference, the closed-loop measures,
the tolerances and goals (goals, from data/goals.toml), report.json and its plots, and the check
of a LinuxCNC stream's log (cnc)."""
