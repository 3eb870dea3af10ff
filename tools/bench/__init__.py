"""`make bench`'s parts (tools/bench_run.py is the command that runs them):

common   what every part shares: the paths, the implementations, BenchError and the way a
         program is run (a `pm3r-hil` command among them)
collect  the collectors: each part runs its programs and reads their output into report.json's
         document (host, callgrind, cortex-m, hil, closed-loop, identification,
         commissioning, can, safety; tools/bench_realtime.py collects the real-time part)
goals    every goal the run is judged against, read from their one sources
         (pm3r_hil/data/goals.toml and firmware/targets/*/target.mk), and the judging
render   report.md's Markdown, from the document alone
"""
