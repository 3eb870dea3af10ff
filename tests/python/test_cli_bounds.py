"""Every numeric option of pm3r-hil run / compare / vm and pm3r-ident is checked against its
bound while the command line is parsed: a value outside (or not a number, or not finite) is a
usage error (exit 2) whose message gives the bound, and nothing is read, started or written."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path

import cantools
import pytest

from pm3r_hil.bounds import (
    COMMISSION_BOUNDS,
    COMPARE_BOUNDS,
    IDENT_BOUNDS,
    RUN_BOUNDS,
    SETPOINTS_MAX,
    STREAM_S_MAX,
    VM_BOUNDS,
    Bound,
    check_setpoints,
)
from pm3r_hil.cli.main import _build_parser, main
from pm3r_hil.ident import identify
from pm3r_hil.run.planning import sample_times_us
from pm3r_hil.run.records import RunError

TOP = Path(__file__).resolve().parents[2]

# The module of every bounded option's type (bounds.add_bounded).
BOUNDED = Bound.__module__


def _subparser(name: str) -> argparse.ArgumentParser:
    commands = next(
        a for a in _build_parser()._actions if isinstance(a, argparse._SubParsersAction)
    )
    parser = commands.choices[name]
    assert isinstance(parser, argparse.ArgumentParser)
    return parser


def numeric_options(*parsers: argparse.ArgumentParser) -> set[str]:
    """The options of the parsers that take a number: argparse's int or float, or a bounded
    type (pm3r_hil.bounds), read from the parsers themselves, so that a numeric option added
    without a bound (or a table entry with no option) fails."""
    return {
        action.option_strings[-1]
        for parser in parsers
        for action in parser._actions
        if action.option_strings
        and (action.type in (int, float) or getattr(action.type, "__module__", "") == BOUNDED)
    }


PARSERS: Mapping[str, Sequence[argparse.ArgumentParser]] = {
    "run": [_subparser("run")],
    "compare": [_subparser("compare")],
    "commission": [_subparser("commission")],
    "vm": [_subparser("vm")],
    "ident": [identify.build_parser(fit_only=False), identify.build_parser(fit_only=True)],
}
TABLES: Mapping[str, Mapping[str, Bound]] = {
    "run": RUN_BOUNDS,
    "compare": COMPARE_BOUNDS,
    "commission": COMMISSION_BOUNDS,
    "vm": VM_BOUNDS,
    "ident": IDENT_BOUNDS,
}


def _outside(b: Bound) -> list[str]:
    """Values just past each end, and values that are no number at all."""
    below = b.lo if b.lo_open else b.lo - (1 if b.integer else max(1e-6, abs(b.lo) * 1e-6))
    above = b.hi + (1 if b.integer else max(1e-6, abs(b.hi) * 1e-6))
    bad = [repr(below) if not b.integer else str(int(below)), repr(above) if not b.integer
           else str(int(above)), "nan", "-inf", "x"]  # fmt: skip
    if b.integer:
        bad.append("2.5")
    return bad


def _call(program: str, argv: list[str]) -> int:
    try:
        if program == "ident":
            return identify.main(argv)
        return main([program, *argv])
    except SystemExit as exc:
        return int(exc.code or 0)


def _base(program: str, tmp_path: Path) -> list[str]:
    if program == "ident":
        return ["--params", str(tmp_path / "m.json"), "--out", str(tmp_path / "out" / "m.json")]
    if program == "vm":
        return []
    return ["--out", str(tmp_path / "out")]


@pytest.mark.parametrize("program", sorted(PARSERS))
def test_every_numeric_option_has_a_bound(program: str) -> None:
    assert set(TABLES[program]) == numeric_options(*PARSERS[program])
    plain = {
        a.option_strings[-1]
        for p in PARSERS[program]
        for a in p._actions
        if a.option_strings and a.type in (int, float)
    }
    assert not plain  # a number without its bound


CASES = [
    (program, option, value)
    for program, table in sorted(TABLES.items())
    for option, bound in sorted(table.items())
    for value in _outside(bound)
]


@pytest.mark.parametrize(("program", "option", "value"), CASES)
def test_value_outside_its_bound_is_a_usage_error(
    program: str, option: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = _call(program, [*_base(program, tmp_path), f"{option}={value}"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert f"argument {option}:" in err
    bound = TABLES[program][option]
    assert bound.text() in err and bound.why in err
    assert not (tmp_path / "out").exists()  # nothing written before the check


@pytest.mark.parametrize(("program", "option"), [(p, o) for p, t in TABLES.items() for o in t])
def test_bound_is_in_the_help(
    program: str, option: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _call(program, ["--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps the help
    assert TABLES[program][option].text() in out


def test_duration_bound_is_the_protocols_time_stamp() -> None:
    # From the DBC, not from the code: the largest Setpoint time_us, in seconds.
    db = cantools.database.load_file(str(TOP / "firmware" / "protocol" / "pm3r.dbc"))
    assert isinstance(db, cantools.database.can.Database)
    signal = db.get_message_by_name("Setpoint").get_signal_by_name("time_us")
    assert signal.length == 32 and not signal.is_signed and signal.maximum is not None
    assert signal.maximum / 1e6 == STREAM_S_MAX
    assert RUN_BOUNDS["--duration"].hi == STREAM_S_MAX


def test_edges_are_accepted() -> None:
    b = RUN_BOUNDS["--rate"]
    assert b.check("100000") == 100000.0 and b.check("1") == 1.0
    assert RUN_BOUNDS["--duration"].check("4294.967295") == 4294.967295
    assert RUN_BOUNDS["--substeps"].check("1000") == 1000.0
    assert RUN_BOUNDS["--hold"].check("0") == 0.0


def test_setpoint_count_is_bounded_before_any_is_made() -> None:
    # 4000 s at 1 kHz: 4,000,001 setpoints, each a bound option within range.
    with pytest.raises(RunError, match=f"more than the {SETPOINTS_MAX} a run holds"):
        sample_times_us(1000.0, 4000.0)
    assert check_setpoints(1000.0, 999.999) == SETPOINTS_MAX
