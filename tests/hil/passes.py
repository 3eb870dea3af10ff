"""The HIL session's two pytest passes, in one guest boot (make test-hil; tests/hil/san.mk).

    python tests/hil/passes.py [--san-test NODE ...] [--san-env K=V ...] --san-out DIR
        -- OPTIONS ... -- MAIN ...        (or @FILE for the first three: one argument a line)

First the main pass: `python -m pytest OPTIONS MAIN` (MAIN: its tests and options of its own;
none: no main pass), with every --san-test deselected (each runs once, in the second pass).
Then the sanitizer pass: `python -m pytest OPTIONS` on the --san-test node ids, in a fresh
process whose environment adds the --san-env settings (PM3R_DRIVE, PM3R_REF_LIB, PM3R_PLANT of
the sanitizer builds, and the sanitizer's options with log_path under DIR/logs: UBSan's in the
User-mode Linux guest, where ASan cannot run; tests/hil/san.mk). After it, every report the
sanitizers wrote under DIR/logs is counted; DIR/sanitizer.json gets the tests, the seconds, the
pytest status and the findings (make bench reports them), and one line says the same on stdout.

With --san-elsewhere the sanitizer pass is another guest's (make test-hil runs the suite in two
guests at once, hil/hil.mk): the --san-test nodes are only deselected from this main pass.

Exit status: 0 when both passes passed and the sanitizers reported nothing; else 1 (or the main
pass's own status when only it failed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

# The first line of every report: ASan's "ERROR: AddressSanitizer: ...", UBSan's "runtime
# error: ..." (one per finding; with halt_on_error the process ends at the first).
MARKS = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:")


def count_findings(logs: Path) -> tuple[int, list[str]]:
    """Reports in the sanitizers' log files (log_path=logs/asan, logs/ubsan: one file per
    process that reported, named with its pid), and those files."""
    files = sorted(p for p in logs.glob("*") if p.is_file()) if logs.is_dir() else []
    found = 0
    for p in files:
        text = p.read_text(errors="replace")
        found += sum(text.count(m) for m in MARKS)
    return found, [str(p) for p in files]


def test_seconds(junit: Path) -> float:
    """The sum of the test cases' times in a pytest junit report (0 without one)."""
    if not junit.is_file():
        return 0.0
    root = ET.parse(junit).getroot()
    return sum(float(case.get("time", "0")) for case in root.iter("testcase"))


def _env_pairs(pairs: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"passes.py: --san-env {pair!r}: expected NAME=VALUE")
        out[key] = value
    return out


def main(argv: Sequence[str] | None = None) -> int:
    # @FILE: arguments from FILE, one a line (make test-hil's: node ids with brackets and the
    # sanitizer settings, written once by make rather than quoted through two shells).
    parser = argparse.ArgumentParser(
        prog="passes.py", description=__doc__.split("\n\n")[0], fromfile_prefix_chars="@"
    )
    parser.add_argument("--san-test", action="append", default=[], metavar="NODE")
    parser.add_argument("--san-env", action="append", default=[], metavar="K=V")
    parser.add_argument("--san-out", type=Path, required=True, metavar="DIR")
    parser.add_argument("--san-elsewhere", action="store_true")
    parser.add_argument("rest", nargs=argparse.REMAINDER, metavar="-- OPTIONS -- MAIN")
    args = parser.parse_args(argv)
    rest: list[str] = list(args.rest)
    if rest[:1] != ["--"] or "--" not in rest[1:]:
        parser.error("expected -- OPTIONS ... -- MAIN ...")
    split = rest.index("--", 1)
    options, main_args = rest[1:split], rest[split + 1 :]
    san_tests: list[str] = args.san_test
    san_env = _env_pairs(args.san_env)
    out: Path = args.san_out
    pytest = [sys.executable, "-m", "pytest", *options]

    deselect = [a for t in san_tests for a in ("--deselect", t)]
    main_status = (
        subprocess.run([*pytest, *main_args, *deselect], check=False).returncode if main_args else 0
    )
    if not san_tests or args.san_elsewhere:
        return main_status

    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for old in logs.glob("*"):
        old.unlink()
    started = time.monotonic()
    junit = out / "junit.xml"
    san_status = subprocess.run(
        [*pytest, "--durations=0", f"--junitxml={junit}", *san_tests],
        check=False,
        env={**os.environ, **san_env},
    ).returncode
    seconds = time.monotonic() - started
    findings, files = count_findings(logs)
    doc = {
        "tests": san_tests,
        "seconds": round(seconds, 1),
        # The tests' own time (pytest's, from its junit report); the rest of "seconds" is the
        # interpreter's start, collection and teardown under the preloaded runtimes.
        "test_seconds": round(test_seconds(junit), 1),
        "pytest_status": san_status,
        "sanitizer_findings": findings,
        "reports": files,
        "programs": {k: v for k, v in san_env.items() if k.startswith("PM3R_")},
    }
    (out / "sanitizer.json").write_text(json.dumps(doc, indent=1) + "\n")
    verdict = "PASS" if san_status == 0 and findings == 0 else "FAIL"
    print(
        f"sanitizer pass: {len(san_tests)} tests in {seconds:.0f} s ({doc['test_seconds']} s in "
        f"the tests), pytest status {san_status}, "
        f"{findings} sanitizer findings (goal 0){': ' + ', '.join(files) if files else ''}: "
        f"{verdict}",
        flush=True,
    )
    if main_status != 0:
        return main_status
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
