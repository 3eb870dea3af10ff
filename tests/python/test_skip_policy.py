"""The no-silent-skip rule of tests/conftest.py, on a suite of its own: in CI a skip fails the
run unless the test is listed in allowed_skips.txt with a reason; outside CI it stays a skip."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

PLUGIN = Path(__file__).resolve().parents[1] / "conftest.py"

SUITE = """
import pytest

def test_passes() -> None:
    assert 1 + 1 == 2

@pytest.mark.skip(reason="listed")
def test_allowed() -> None:
    pass

def test_skips_itself() -> None:
    pytest.skip("no such device here")

@pytest.mark.xfail(reason="known", strict=True)
def test_expected_failure() -> None:
    assert False
"""


def _run(tmp_path: Path, ci: bool, allowed: str) -> subprocess.CompletedProcess[str]:
    top = tmp_path / "tests"
    (top / "suite").mkdir(parents=True)
    shutil.copy(PLUGIN, top / "conftest.py")
    (top / "allowed_skips.txt").write_text(allowed)
    (top / "suite" / "test_x.py").write_text(SUITE)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci:
        env["CI"] = "true"
    argv = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rA"]
    argv += ["--rootdir", str(tmp_path), "-c", os.devnull, str(top / "suite")]
    return subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, check=False)


ALLOWED = "# comment\ntests/suite/test_x.py::test_allowed its reason\n"


def test_outside_ci_a_skip_stays_a_skip(tmp_path: Path) -> None:
    done = _run(tmp_path, ci=False, allowed=ALLOWED)
    assert done.returncode == 0, done.stdout
    assert "1 passed, 2 skipped, 1 xfailed" in done.stdout


def test_in_ci_an_unlisted_skip_fails_and_a_listed_one_does_not(tmp_path: Path) -> None:
    done = _run(tmp_path, ci=True, allowed=ALLOWED)
    assert done.returncode == 1, done.stdout
    assert "FAILED tests/suite/test_x.py::test_skips_itself" in done.stdout
    assert "no such device here" in done.stdout and "not in allowed_skips.txt" in done.stdout
    assert "SKIPPED [1] tests/suite/test_x.py:7: listed" in done.stdout
    assert "1 failed, 1 passed, 1 skipped, 1 xfailed" in done.stdout


def test_an_allowed_skip_needs_a_reason(tmp_path: Path) -> None:
    done = _run(tmp_path, ci=True, allowed="tests/suite/test_x.py::test_allowed\n")
    assert done.returncode != 0
    assert "no reason given" in done.stderr + done.stdout


CMOCKA_FILTER = PLUGIN.parent / "cmocka_skips.py"
CMOCKA_OUTPUT = """[==========] Running 2 test(s).
[ RUN      ] test_one
[       OK ] test_one
[ RUN      ] test_two
[  SKIPPED ] test_two
[==========] 2 test(s) run.
[  PASSED  ] 1 test(s).
[  SKIPPED ] 1 test(s), listed below:
[  SKIPPED ] test_two
"""


def _filter(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, str(CMOCKA_FILTER), "build/tests/san/test_fake"]
    return subprocess.run(
        argv, input=CMOCKA_OUTPUT, env=env, capture_output=True, text=True, check=False
    )


def test_cmocka_skips_fail_in_ci_only() -> None:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    outside = _filter(env)
    assert outside.returncode == 0 and outside.stdout == CMOCKA_OUTPUT
    inside = _filter({**env, "CI": "true"})
    assert inside.returncode == 1 and inside.stdout == CMOCKA_OUTPUT
    assert inside.stderr.splitlines() == [
        "tests/unit/test_fake.c::test_two: skipped in CI and not in allowed_skips.txt"
    ]
