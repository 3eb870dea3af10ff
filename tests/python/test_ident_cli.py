"""pm3r-ref's identification commands (excitation, base-params): help, bad options, and the
excitation trajectory file accepted by the reference itself.

`make test-python` passes the CLI's path in PM3R_REF_CLI and the default machine in
PM3R_REF_PARAMS.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from programs import REF_PARAMS, needs_ref_cli
from programs import ref_cli as run

pytestmark = needs_ref_cli


def has_friction() -> bool:
    doc = json.loads(Path(REF_PARAMS).read_text())
    return all("friction" in chain for chain in doc["chains"])


def test_help() -> None:
    for cmd in ("excitation", "base-params"):
        done = run(cmd, "--help")
        assert done.returncode == 0, done.stderr
        assert f"usage: pm3r-ref {cmd}" in done.stdout


@pytest.mark.parametrize(
    ("options", "message"),
    [
        # The options (split at spaces), and what pm3r-ref says of them.
        ("--harmonics 0", "--harmonics 0: outside 3 <= value <= 20, whole"),
        ("--harmonics 4.5", "--harmonics 4.5: outside 3 <= value <= 20, whole"),
        ("--seed x", "--seed needs a number"),
        ("--duration -1", "--duration -1: outside 0.1 <= value <= 600 s"),
        ("--evaluations 1e9", "--evaluations 1e9: outside 1 <= value <= 100000, whole"),
        ("--rate 0", "--rate 0: outside 0 < value <= 1e+06 Hz"),
        # 600 s at 1e4 Hz: 6e6 rows, past the 1e6 a run writes.
        ("--duration 600 --rate 1e4", "more than the 1e+06 rows"),
    ],
)
def test_bad_options_are_refused(tmp_path: Path, options: str, message: str) -> None:
    out = tmp_path / "traj.csv"
    done = run("excitation", "--params", REF_PARAMS, "--out", str(out), *options.split())
    assert done.returncode == 1
    assert message in done.stderr
    assert not out.exists()


def test_out_is_required() -> None:
    done = run("excitation", "--params", REF_PARAMS)
    assert done.returncode == 1
    assert "--out is required" in done.stderr


@pytest.mark.skipif(not has_friction(), reason="the machine file has no friction section yet")
def test_excitation_file_is_a_trajectory_the_guard_accepts(tmp_path: Path) -> None:
    out = tmp_path / "traj.csv"
    done = run("excitation", "--params", REF_PARAMS, "--out", str(out), "--evaluations", "200")
    assert done.returncode == 0, done.stderr
    cond = float(done.stdout.split("condition number ")[1].split()[0])
    assert 1.0 < cond < 1000.0
    rows = [line.split(",") for line in out.read_text().splitlines()]
    assert rows[0][:4] == ["t", "phi_x", "phi_y", "phi_z"]
    home = json.loads(Path(REF_PARAMS).read_text())["home"]
    for row in (rows[1], rows[-1]):  # at rest at home at both ends
        values = [float(v) for v in row]
        assert all(abs(values[1 + k] - home[k]) < 1e-12 for k in range(3))
        assert all(abs(v) < 1e-9 for v in values[4:])
    assert abs(float(rows[-1][0]) - 5.0) < 1e-12
    # The reference samples it through its own file reader; the guard refuses nothing on the way.
    sim = run(
        "simulate",
        "--params",
        REF_PARAMS,
        "--trajectory",
        str(out),
        "--out",
        str(tmp_path / "r.csv"),
    )
    assert sim.returncode == 0, sim.stderr
