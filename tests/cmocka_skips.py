"""No silent skip in CI for the cmocka programs: a filter of one program's output (make
test-unit pipes each through it). Every line is passed on; with CI=true, a test reported as
"[  SKIPPED ] name" fails the program unless `tests/unit/<program>.c::name` is listed in
tests/allowed_skips.txt with its reason (the list tests/conftest.py reads for pytest).

    build/tests/plain/test_x | python3 tests/cmocka_skips.py build/tests/plain/test_x
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

ALLOWED_SKIPS = Path(__file__).resolve().parent / "allowed_skips.txt"
# "[  SKIPPED ] name" (not the summary "[  SKIPPED ] 1 test(s), listed below:")
SKIPPED = re.compile(r"^\[\s*SKIPPED\s*\]\s+(\S+)\s*$")


def allowed_ids(path: Path) -> set[str]:
    ids: set[str] = set()
    for raw in path.read_text().splitlines() if path.is_file() else []:
        line = raw.strip()
        if line and not line.startswith("#"):
            ids.add(line.split(" ", 1)[0])
    return ids


def main() -> int:
    if len(sys.argv) != 2:
        print(f"usage: {sys.argv[0]} PROGRAM < its output", file=sys.stderr)
        return 2
    program = Path(sys.argv[1]).name
    skipped: set[str] = set()
    for line in sys.stdin:
        sys.stdout.write(line)
        m = SKIPPED.match(line)
        if m:
            skipped.add(f"tests/unit/{program}.c::{m.group(1)}")
    sys.stdout.flush()
    if os.environ.get("CI", "").strip().lower() != "true":
        return 0
    refused = sorted(skipped - allowed_ids(ALLOWED_SKIPS))
    for s in refused:
        print(f"{s}: skipped in CI and not in {ALLOWED_SKIPS.name}", file=sys.stderr)
    return 1 if refused else 0


if __name__ == "__main__":
    sys.exit(main())
