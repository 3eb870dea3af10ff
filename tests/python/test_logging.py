"""The programs' messages go through logging (pm3r_hil.logs): -v/-q set the package logger's
level, progress lines and frames are log records on stderr, and the PASS/FAIL table stays on
stdout whatever the verbosity. Runs are `pm3r-hil run --attach` on python-can's virtual
interface against the test double (drive_double.py), as in test_adapters.py."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from itertools import count
from pathlib import Path

import can
import pytest
from drive_double import DriveDouble

from pm3r_hil.can.candump import frame_text
from pm3r_hil.can.protocol import Protocol
from pm3r_hil.cli.main import main
from pm3r_hil.ident import identify
from pm3r_hil.logs import ROOT
from pm3r_hil.model.reference import ParamsStruct, Reference, default_library_path
from pm3r_hil.run import runner

LIB = default_library_path()
_channels = count()


@pytest.fixture(autouse=True)
def _fresh_logger() -> Iterator[None]:
    """Each test starts, and leaves, the package logger as an import leaves it."""
    logger = logging.getLogger(ROOT)
    saved = (logger.level, list(logger.handlers))
    yield
    logger.setLevel(saved[0])
    logger.handlers[:] = saved[1]


@pytest.mark.parametrize(
    ("flags", "level"),
    [
        ([], logging.WARNING),
        (["-v"], logging.INFO),
        (["-vv"], logging.DEBUG),
        (["-v", "-v", "-v"], logging.DEBUG),
        (["--verbose"], logging.INFO),
        (["-q"], logging.ERROR),
        (["--quiet"], logging.ERROR),
    ],
)
@pytest.mark.parametrize("program", ["run", "compare", "vm", "plot", "ident"])
def test_verbosity_options_set_the_level(
    program: str, flags: list[str], level: int, tmp_path: Path
) -> None:
    missing = str(tmp_path / "missing.json")
    if program == "ident":
        status = identify.main(["--params", missing, "--out", str(tmp_path / "m.json"), *flags])
    elif program == "plot":
        status = main(["plot", "--results", missing, "--out", str(tmp_path / "o"), *flags])
    elif program == "vm":
        status = main(["vm", *flags])  # no COMMAND: refused after the options are read
    else:
        status = main([program, "--params", missing, "--out", str(tmp_path / "o"), *flags])
    assert status != 0  # each refused its input, after configuring logging
    assert logging.getLogger(ROOT).level == level
    assert logging.getLogger(ROOT).getEffectiveLevel() == level


@pytest.mark.parametrize("program", ["run", "compare", "vm", "plot"])
def test_verbose_and_quiet_together_are_a_usage_error(
    program: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main([program, "-v", "-q"])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_an_error_is_logged_with_the_programs_prefix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    missing = tmp_path / "missing.csv"
    assert main(["plot", "-q", "--results", str(missing), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("pm3r-hil plot: error: ") and "missing.csv" in err
    assert [r.levelno for r in caplog.records if r.name.startswith(ROOT)] == [logging.ERROR]


def _run(tmp_path: Path, ref: Reference, params: ParamsStruct, *flags: str) -> int:
    channel = f"logging-{os.getpid()}-{next(_channels)}"
    argv = [
        "run", "--attach", "--interface", "virtual", "--channel", channel, "--no-plots",
        "--rate", "200", "--duration", "0.05", "--step-timeout", "0.5",
        "--out", str(tmp_path / "out"), *flags,
    ]  # fmt: skip
    with DriveDouble(channel, Protocol(), ref, params):
        return main(argv)


needs_lib = pytest.mark.skipif(not LIB.is_file(), reason=f"{LIB} not built (run via make)")


@pytest.fixture
def every_setpoint(monkeypatch: pytest.MonkeyPatch) -> None:
    """A progress line every setpoint (a short run would otherwise show none)."""
    monkeypatch.setattr(runner, "PROGRESS_PERIOD_S", 0.0)


@needs_lib
@pytest.mark.usefixtures("every_setpoint")
@pytest.mark.parametrize("flags", [[], ["-q"], ["-v"], ["-vv"]])
def test_the_table_reaches_stdout_at_every_verbosity(
    flags: list[str],
    tmp_path: Path,
    ref: Reference,
    params: ParamsStruct,
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert _run(tmp_path, ref, params, *flags) == 0
    out, err = capsys.readouterr()
    verdicts = [line for line in out.splitlines() if line.endswith("checks passed")]
    assert len(verdicts) == 1 and verdicts[0].startswith("PASS: ")
    assert "drive " in out and "check" in out  # the table's header
    assert "setpoints (" not in out  # progress never on stdout
    if not flags or flags == ["-q"]:
        assert err == ""  # a clean run has nothing to warn about, and no progress by default
    else:
        assert "pm3r-hil run: coning: 11/11 setpoints (100%)" in err


@needs_lib
@pytest.mark.usefixtures("every_setpoint")
def test_progress_goes_to_the_runners_logger(
    tmp_path: Path, ref: Reference, params: ParamsStruct, caplog: pytest.LogCaptureFixture
) -> None:
    assert _run(tmp_path, ref, params, "-v") == 0
    progress = [r for r in caplog.records if "setpoints (" in r.getMessage()]
    assert progress and all(r.name == "pm3r_hil.run.runner" for r in progress)
    assert all(r.levelno == logging.INFO for r in progress)
    # 0.05 s at 200 Hz: 11 setpoints, one line each, and the closing one forced.
    done = [int(r.getMessage().split(": ")[1].split("/")[0]) for r in progress]
    assert done == [*range(1, 12), 11]
    assert not [r for r in caplog.records if r.name.startswith("pm3r_hil.run.runner.")]  # no -vv


@needs_lib
def test_every_frame_is_a_debug_record_at_vv(
    tmp_path: Path, ref: Reference, params: ParamsStruct, caplog: pytest.LogCaptureFixture
) -> None:
    assert _run(tmp_path, ref, params, "-vv") == 0
    tx = [r for r in caplog.records if r.name == "pm3r_hil.run.runner.tx"]
    rx = [r for r in caplog.records if r.name == "pm3r_hil.run.runner.rx"]
    assert tx and rx and all(r.levelno == logging.DEBUG for r in tx + rx)
    # The frames logged are those of the capture log (bus.log), one record each.
    logged = sorted(r.getMessage().split(" s ", 1)[1] for r in tx + rx)
    lines = (tmp_path / "out" / "bus.log").read_text().splitlines()
    assert logged == sorted(line.split(" ")[2] for line in lines)
    # 11 setpoints went out, each a frame of its own among the host's.
    assert len(tx) >= 11


def test_frame_text_is_candumps() -> None:
    classic = can.Message(arbitration_id=0x123, data=b"\x01\xab", is_extended_id=False)
    fd = can.Message(
        arbitration_id=0x1F, data=b"\xff", is_extended_id=False, is_fd=True, bitrate_switch=True
    )
    assert frame_text(classic) == "123#01AB"  # candump -l's classic frame, by hand
    assert frame_text(fd) == "01F##1FF"  # FD: ## then the flags nibble (1: bit-rate switch)
