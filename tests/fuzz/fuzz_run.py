"""Runs the libFuzzer harnesses of tests/fuzz (make fuzz, make test-fuzz) and writes a report.

For each target: the inputs of tests/fuzz/regress/<target>/ replayed one by one (each once
failed), then the harness fuzzed for --seconds from the committed seeds
(tests/fuzz/corpus/<target>/) and the corpus it grew before (under --work). Crash, leak,
timeout and out-of-memory inputs are written under --work/artifacts/<target>/. The report is a
JSON object per target: execs, seconds, crashes (regressions that fail again count too). Exits
non-zero if any target had a crash.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

TOP = Path(__file__).resolve().parents[2]
FUZZ = TOP / "tests" / "fuzz"
# Per-input limits: a case that runs longer than this or grows past this memory is a finding.
TIMEOUT_S = 10
RSS_LIMIT_MB = 2048
EXECS = re.compile(r"stat::number_of_executed_units:\s*(\d+)")


def replay(binary: Path, target: str, log: Path) -> tuple[int, int]:
    """Runs each regression input once; returns (inputs run, inputs that failed)."""
    cases = sorted(p for p in (FUZZ / "regress" / target).glob("*") if p.is_file())
    failed = 0
    with log.open("a") as out:
        for case in cases:
            out.write(f"== replay {case.relative_to(TOP)}\n")
            out.flush()
            rc = subprocess.run(
                [str(binary), f"-timeout={TIMEOUT_S}", f"-rss_limit_mb={RSS_LIMIT_MB}", str(case)],
                stdout=out,
                stderr=subprocess.STDOUT,
                check=False,
            ).returncode
            if rc != 0:
                failed += 1
                print(
                    f"fuzz: {target}: regression {case.relative_to(TOP)} fails again",
                    file=sys.stderr,
                )
    return len(cases), failed


def fuzz(binary: Path, target: str, work: Path, seconds: int, log: Path) -> tuple[int, float, int]:
    """Fuzzes one harness; returns (executions, seconds, crashes)."""
    corpus = work / "corpus" / target
    artifacts = work / "artifacts" / target
    corpus.mkdir(parents=True, exist_ok=True)
    artifacts.mkdir(parents=True, exist_ok=True)
    before = set(artifacts.iterdir())
    args = [
        str(binary),
        f"-max_total_time={seconds}",
        f"-timeout={TIMEOUT_S}",
        f"-rss_limit_mb={RSS_LIMIT_MB}",
        f"-artifact_prefix={artifacts}/",
        "-print_final_stats=1",
    ]
    dictionary = FUZZ / f"{target}.dict"
    if dictionary.is_file():
        args.append(f"-dict={dictionary}")
    args += [str(corpus), str(FUZZ / "corpus" / target)]
    start = time.monotonic()
    with log.open("a") as out:
        out.write("== " + " ".join(args) + "\n")
        out.flush()
        rc = subprocess.run(args, stdout=out, stderr=subprocess.STDOUT, check=False).returncode
    elapsed = time.monotonic() - start
    found = sorted(set(artifacts.iterdir()) - before)
    execs = sum(int(m) for m in EXECS.findall(log.read_text(errors="replace").rsplit("== ", 1)[-1]))
    crashes = len(found) if found else (1 if rc != 0 else 0)
    for path in found:
        print(f"fuzz: {target}: failing input {path}", file=sys.stderr)
    return execs, elapsed, crashes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--bin", type=Path, required=True, help="directory of the fuzz_<target> programs"
    )
    ap.add_argument("--work", type=Path, required=True, help="corpora, artifacts and logs go here")
    ap.add_argument("--seconds", type=int, required=True, help="fuzzing time per target, s")
    ap.add_argument(
        "--fresh", action="store_true", help="start from the seeds only (forget --work)"
    )
    ap.add_argument("--report", type=Path, required=True)
    ap.add_argument("targets", nargs="+")
    a = ap.parse_args()
    if not 1 <= a.seconds <= 86400:
        ap.error(f"--seconds {a.seconds}: must be 1..86400")
    if a.fresh and a.work.exists():
        shutil.rmtree(a.work)
    a.work.mkdir(parents=True, exist_ok=True)
    report: dict[str, dict[str, float | int]] = {}
    for target in a.targets:
        binary = a.bin / f"fuzz_{target}"
        log = a.work / f"{target}.log"
        log.write_text("")
        replayed, failed = replay(binary, target, log)
        execs, elapsed, crashes = fuzz(binary, target, a.work, a.seconds, log)
        report[target] = {
            "execs": execs,
            "seconds": round(elapsed, 1),
            "crashes": crashes + failed,
            "regressions_replayed": replayed,
        }
        print(
            f"fuzz: {target:<10} {execs:>10} execs in {elapsed:6.1f} s, {crashes + failed} crashes"
            f" ({replayed} regressions replayed; log {log})"
        )
    a.report.parent.mkdir(parents=True, exist_ok=True)
    a.report.write_text(json.dumps(report, indent=2) + "\n")
    total = sum(int(r["crashes"]) for r in report.values())
    print(f"fuzz: report in {a.report}; {total} crashes")
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
