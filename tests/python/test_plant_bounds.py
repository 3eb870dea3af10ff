"""Every numeric option of pm3r-plant is bounded (host/src/plant/options.cpp's one table,
kBounds), checked while the command line is read: a value past either end, or no number, is
exit 2 with the bound in the message, before the machine file is read or the bus or the log is
opened; the bound is in --help; each end is accepted (the run then gets as far as the bus).

The bounds are written out here from docs/plant.md, not read from the program: an option
dropped from the table, or a bound changed in it, fails here. No CAN bus is needed.
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

TOP = Path(__file__).resolve().parents[2]
PLANT = os.environ.get("PM3R_PLANT_CLI", str(TOP / "build" / "host" / "pm3r-plant"))
DEFAULT = TOP / "host" / "params" / "default.json"
NO_BUS = "pm3rnone0"

pytestmark = pytest.mark.skipif(
    not Path(PLANT).is_file(), reason="pm3r-plant not built (run via make test-python)"
)


@dataclass(frozen=True)
class Case:
    option: str
    below: str
    above: str
    ends: tuple[str, ...]  # accepted on the default machine
    bound: str  # as the message and --help give it
    integer: bool
    triple: bool = False  # X,Y,Z: each component bounded


CASES = [
    Case("--cycle-us", "9", "100001", ("10", "100000"), "10..100000 us", True),
    Case("--substeps", "0", "1001", ("1", "1000"), "1..1000", True),
    # 2^30 counts overflow the default machine's 32-bit count (a machine rule, tested in
    # test_plant_cli.py): its top end is taken by the option and refused by the machine.
    Case("--encoder-cpr", "1", "1073741825", ("2", "65536"), "2..1073741824", True),
    Case("--duration", "0", "1000000.001", ("1e-9", "1e6"), "> 0 and <= 1e+06 s", False),
    Case("--lockstep-timeout", "0", "3600.001", ("1e-9", "3600"), "> 0 and <= 3600 s", False),
    Case("--torque-limit", "0", "128.001", ("1e-9", "128"), "> 0 and <= 128 N*m", False),
    Case("--log-max-mb", "0", "1000001", ("1", "1000000"), "1..1000000 MB", True),
    # The wire's phi and dphi ranges (the drives cannot be sent more); the default machine's
    # own stroke takes less, so the accepted values lie inside.
    Case("--phi0", "-1.001", "1.001", ("0,0,0", "0.01,-0.01,0"), ">= -1 and <= 1 rad", False, True),
    Case(
        "--dphi0",
        "-16.001",
        "16.001",
        ("-16,0,16", "0.5,0,0"),
        ">= -16 and <= 16 rad/s",
        False,
        True,
    ),
]
IDS = [c.option for c in CASES]


def plant(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PLANT, *args], capture_output=True, text=True, check=False, timeout=60)


def _values(case: Case) -> list[str]:
    bad = [case.below, case.above, "nan", "-inf", "x"]
    if case.integer:
        bad.append("2.5")
    if case.triple:  # each component alone is checked
        return [f"{v},0,0" for v in bad[:2]] + [f"0,{v},0" for v in bad[:2]] + [f"0,0,{bad[1]}"]
    return bad


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_a_value_outside_its_bound_is_refused_before_anything(case: Case, tmp_path: Path) -> None:
    log = tmp_path / "plant.csv"
    for value in _values(case):
        # The machine file does not exist: a refusal must come before it is read.
        args = ["--params", str(tmp_path / "none.json"), "--channel", NO_BUS, "--log", str(log)]
        done = plant(*args, case.option, value)
        assert done.returncode == 2, (value, done.stderr)
        assert done.stderr.startswith(f"pm3r-plant: {case.option} "), done.stderr
        if value not in ("nan", "-inf", "x", "2.5"):
            assert (
                f": must be {case.bound}" in done.stderr or f": outside {case.bound}" in done.stderr
            )
        assert "none.json" not in done.stderr and NO_BUS not in done.stderr
        assert done.stdout == "" and not log.exists()


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_each_end_is_accepted(case: Case, tmp_path: Path) -> None:
    for value in case.ends:
        done = plant("--params", str(DEFAULT), "--channel", NO_BUS, case.option, value)
        assert done.returncode == 1, (value, done.stderr)
        assert f"{NO_BUS}: no such CAN interface" in done.stderr


def test_every_bound_is_in_the_help() -> None:
    done = plant("--help")
    assert done.returncode == 0
    for case in CASES:
        assert f"  {case.option} " in done.stdout
        assert f"({case.bound})" in done.stdout, case.option
