"""`pm3r-hil compare` runs are `pm3r-hil run`s: each run's configuration is the one run's own
parser makes of the same options, and the bus options are run's, with run's rules."""

from __future__ import annotations

from pathlib import Path

import pytest

from pm3r_hil.cli.compare import cases, run_namespace
from pm3r_hil.cli.main import _build_parser, main
from pm3r_hil.cli.run import _config

MACHINE = Path(__file__).resolve().parents[2] / "host" / "params" / "asymmetric.json"


def test_each_run_is_the_run_of_the_same_options(tmp_path: Path) -> None:
    parser = _build_parser()
    common = ["--params", str(MACHINE), "--variant", "q31", "--rate", "500", "--step-timeout", "3"]
    common += ["--trajectory", "point_to_point"]
    case_options = ["--duration", "0.5", "--substeps", "2", "--plant-params", str(MACHINE)]
    args = parser.parse_args(["compare", *common, *case_options, "--settle", "0.2"])
    (case,) = cases(args)
    open_loop = parser.parse_args(["run", *common])
    assert _config(run_namespace(args, case.trajectory, None, None)) == _config(open_loop)
    for ff in ("off", "on"):
        loop = ["--closed-loop", "--ff", ff, "--settle", "0.2", "--cycle-rate", "10000"]
        closed = parser.parse_args(["run", *common, *case_options, *loop])
        # compare's closed-loop runs start from rest: the trajectory faded in over 0.2 s.
        closed.trajectory = "from_rest:0.2:point_to_point"
        ns = run_namespace(args, case.trajectory, case, ff)
        assert _config(ns, tmp_path) == _config(closed, tmp_path)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--interface", "virtual"], "--interface virtual: compare starts pm3r-drive and"),
        (["--bitrate", "500000"], "a SocketCAN interface's bit rates are set on it"),
    ],
)
def test_bus_options_follow_runs_rules(
    options: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["compare", "--out", str(tmp_path / "out"), *options]) == 3
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_from_rest_zero_runs_the_trajectory_as_it_is(tmp_path: Path) -> None:
    parser = _build_parser()
    args = parser.parse_args(["compare", "--trajectory", "coning", "--from-rest", "0"])
    (case,) = cases(args)
    ns = run_namespace(args, case.trajectory, case, "on")
    assert _config(ns, tmp_path).trajectory == "coning"
    args = parser.parse_args(["compare", "--trajectory", "coning", "--from-rest", "0.5"])
    ns = run_namespace(args, case.trajectory, case, "on")
    assert _config(ns, tmp_path).trajectory == "from_rest:0.5:coning"
