"""tests/hil/passes.py, the HIL session's main and sanitizer passes: each sanitizer test runs
once, in the sanitizer pass with its environment; a report in the sanitizers' log folder fails
the run and is counted; a clean pass writes 0 findings."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

TOP = Path(__file__).resolve().parents[2]

# Two tests: "plain" passes anywhere; "san" notes which pass ran it and, when FAKE_REPORT is set,
# writes what a sanitizer would (a UBSan report) there.
TESTS = """
import os
from pathlib import Path

def _note(name):
    with open(os.environ["RAN_LOG"], "a") as f:
        f.write(name + ":" + os.environ.get("PASS_NAME", "main") + "\\n")

def test_plain():
    _note("plain")

def test_san():
    _note("san")
    report = os.environ.get("FAKE_REPORT")
    if report:
        Path(report).write_text("x.c:3:5: runtime error: signed integer overflow\\n")
"""


def _passes() -> ModuleType:
    spec = importlib.util.spec_from_file_location("passes", TOP / "tests" / "hil" / "passes.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, report: bool, elsewhere: bool = False
) -> tuple[int, list[str], Path]:
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "test_x.py").write_text(TESTS)
    (suite / "pytest.ini").write_text("[pytest]\n")
    ran = tmp_path / "ran.log"
    out = tmp_path / "san"
    monkeypatch.setenv("RAN_LOG", str(ran))
    monkeypatch.chdir(suite)  # node ids are relative to the rootdir, as make test-hil's
    env = ["PASS_NAME=san"]
    if report:
        env.append(f"FAKE_REPORT={out / 'logs' / 'ubsan.4242'}")
    san = [
        "--san-out",
        str(out),
        "--san-test",
        "test_x.py::test_san",
        *[a for e in env for a in ("--san-env", e)],
        *(["--san-elsewhere"] if elsewhere else []),
    ]
    if report:  # as make test-hil hands them over: in a file, one argument a line
        (tmp_path / "passes.args").write_text("".join(f"{a}\n" for a in san))
        san = [f"@{tmp_path / 'passes.args'}"]
    argv = [
        *san,
        "--",
        "-c",
        str(suite / "pytest.ini"),
        "--rootdir=.",
        "-p",
        "no:cacheprovider",
        "-q",
        "--",
        "test_x.py",
    ]
    status: int = _passes().main(argv)
    return status, ran.read_text().split(), out


def test_a_clean_sanitizer_pass_runs_each_test_once_and_counts_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    status, ran, out = _run(tmp_path, monkeypatch, report=False)
    assert status == 0
    # The sanitizer test is deselected from the main pass: it ran once, with the pass's env.
    assert sorted(ran) == ["plain:main", "san:san"]
    doc = json.loads((out / "sanitizer.json").read_text())
    assert doc["sanitizer_findings"] == 0 and doc["pytest_status"] == 0
    assert doc["tests"] == ["test_x.py::test_san"]
    assert 0.0 <= doc["test_seconds"] <= doc["seconds"]  # from pytest's junit report


def test_a_sanitizer_report_fails_the_run_and_is_counted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    status, ran, out = _run(tmp_path, monkeypatch, report=True)
    assert status == 1  # every test passed: the report alone fails it
    assert sorted(ran) == ["plain:main", "san:san"]
    doc = json.loads((out / "sanitizer.json").read_text())
    assert doc["sanitizer_findings"] == 1
    assert doc["reports"] == [str(out / "logs" / "ubsan.4242")]


def test_with_the_sanitizer_pass_elsewhere_its_tests_are_only_deselected(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # make test-hil's other guest: its main pass leaves the sanitizer test to the guest that
    # runs the sanitizer pass, so that it runs once in all, not twice, and not here.
    status, ran, out = _run(tmp_path, monkeypatch, report=False, elsewhere=True)
    assert status == 0
    assert ran == ["plain:main"]
    assert not (out / "sanitizer.json").exists()
