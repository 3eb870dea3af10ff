"""pm3r-ref's command line on bad input: each refusal is a clear message and a non-zero exit.

`make test-python` passes the CLI's path in PM3R_REF_CLI and the default machine in
PM3R_REF_PARAMS.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from programs import REF_PARAMS, needs_ref_cli
from programs import ref_cli as run

pytestmark = needs_ref_cli


def simulate(trajectory: str | Path, *options: str | Path) -> subprocess.CompletedProcess[str]:
    """pm3r-ref simulate on the default machine."""
    return run("simulate", "--params", REF_PARAMS, "--trajectory", trajectory, *options)


def test_every_command_has_help() -> None:
    for cmd in ([], ["simulate"], ["pose"], ["check-params"]):
        done = run(*cmd, "--help")
        assert done.returncode == 0, done.stderr
        assert "usage: pm3r-ref" in done.stdout


def test_singularity_approach_keeps_the_rows_up_to_the_stop(tmp_path: Path) -> None:
    out, summary = tmp_path / "results.csv", tmp_path / "energy.json"
    done = simulate("singularity_approach", "--out", out, "--summary", summary)
    assert done.returncode == 1
    assert "stopped: direct index" in done.stderr
    assert "below its threshold 0.1" in done.stderr
    # The rows before the stop, each within the guard's threshold (the machine file's), and one
    # final line that says where and why it stopped; no row computed past the limit.
    threshold = json.loads(Path(REF_PARAMS).read_text())["limits"]["direct_index_min"]
    lines = out.read_text().splitlines()
    header, rows, mark = lines[0].split(","), lines[1:-1], lines[-1]
    assert len(rows) > 100 and not any(r.startswith("#") for r in rows)
    direct = [float(r.split(",")[header.index("direct_index")]) for r in rows]
    assert min(direct) >= threshold
    assert direct[-1] < direct[0]  # the approach: the index falls towards the threshold
    m = re.fullmatch(r"# stopped: t = (\S+) s: direct index (\S+) below its threshold (\S+)", mark)
    assert m is not None, mark
    t_stop, index, limit = (float(g) for g in m.groups())
    t_last = float(rows[-1].split(",")[0])
    assert t_stop == pytest.approx(t_last + 1e-3)  # the next sample at the default 1 kHz
    assert index < limit == threshold
    doc = json.loads(summary.read_text())
    assert doc["samples"] == len(rows)
    assert doc["stopped"]["t_s"] == t_stop
    assert "direct index" in doc["stopped"]["reason"]
    # The rows kept are those of a run that ends just before the stop, which completes.
    before = tmp_path / "before.csv"
    done = simulate("singularity_approach", "--out", before, "--duration", f"{t_last:.6f}")
    assert done.returncode == 0, done.stderr
    assert before.read_text().splitlines() == lines[:-1]


def test_malformed_trajectory_file_names_its_line(tmp_path: Path) -> None:
    header = ",".join(["t"] + [f"{d}phi_{k}" for d in ("", "d", "dd", "ddd") for k in "xyz"])
    traj = tmp_path / "move.csv"
    traj.write_text(header + "\n" + ",".join(["0"] * 13) + "\n0.01,0,0,oops,0,0,0,0,0,0,0,0,0\n")
    done = simulate(traj, "--out", tmp_path / "r.csv")
    assert done.returncode == 1
    assert f"{traj}:3: column phi_z is not a finite number" in done.stderr


def test_bad_parameter_file_names_the_key(tmp_path: Path) -> None:
    doc = json.loads(Path(REF_PARAMS).read_text())
    doc["chains"][2]["slider"]["mass"] = -1.0
    bad = tmp_path / "machine.json"
    bad.write_text(json.dumps(doc))
    done = run("check-params", str(bad))
    assert done.returncode == 1
    assert "chains[2].slider.mass: must be positive" in done.stderr


def test_bad_options_are_refused() -> None:
    done = simulate("coning", "--rate", "fast", "--out", "x")
    assert done.returncode == 1
    assert "--rate needs a number" in done.stderr
    done = simulate("coning", "--bogus", "1")
    assert "unknown option '--bogus'" in done.stderr
    done = run("frobnicate")
    assert done.returncode == 2


def test_yaw_sweep_keeps_the_chains_alike(tmp_path: Path) -> None:
    """Pure yaw: the three chains are alike by the machine's threefold symmetry."""
    out = tmp_path / "yaw.csv"
    done = simulate("yaw_sweep", "--rate", "200", "--out", out)
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    head = lines[0].split(",")
    assert len(lines) == 1 + 401  # 2 s at 200 Hz, both ends
    for line in lines[1:]:
        row = dict(zip(head, map(float, line.split(",")), strict=True))
        for name in ("q", "tau"):
            a, b, c = (row[f"{name}_{i}"] for i in (1, 2, 3))
            assert abs(a - b) <= 1e-12 * max(1.0, abs(a)) + 1e-15
            assert abs(a - c) <= 1e-12 * max(1.0, abs(a)) + 1e-15


# Bounds of the numeric options, hand-derived: a sample per microsecond at most, at most 1e6
# samples held in memory; checked before the machine file is read (a missing one here).
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "--rate", "0"], "--rate 0: outside 0 < value <= 1e+06 Hz"),
        (["simulate", "--rate", "2e6"], "--rate 2e6: outside 0 < value <= 1e+06 Hz"),
        (["simulate", "--duration", "-1"], "--duration -1: outside 0 < value <= 1e+06 s"),
        (["simulate", "--duration", "inf"], "--duration needs a number"),
        # 2000 s at 1 kHz: 2,000,001 samples.
        (["simulate", "--duration", "2000"], "more than the 1e+06 samples"),
        (["fk", "--tol", "-1e-9"], "--tol -1e-9: outside 0 <= value <= 1 m"),
        (["fk", "--max-iter", "1e7"], "--max-iter 1e7: outside 0 <= value <= 1e+06, whole"),
        (["excitation", "--evaluations", "1e9"], "--evaluations 1e9: outside 1 <= value"),
        (["excitation", "--duration", "1e9"], "--duration 1e9: outside 0.1 <= value <= 600 s"),
        (["excitation", "--seed", "-3"], "--seed -3: outside 1 <= value <= 1e+12, whole"),
    ],
)
def test_numeric_option_outside_its_bound(tmp_path: Path, argv: list[str], message: str) -> None:
    out = tmp_path / "out.csv"
    where = [] if argv[0] == "fk" else ["--out", str(out)]
    done = run(*argv, "--params", str(tmp_path / "missing.json"), *where)
    assert done.returncode == 1
    assert message in done.stderr
    assert "missing.json" not in done.stderr  # refused before the file was looked at
    assert not out.exists()


def test_bounds_are_in_the_help() -> None:
    for cmd, option in (("simulate", "--rate"), ("fk", "--tol"), ("excitation", "--harmonics")):
        done = run(cmd, "--help")
        assert done.returncode == 0
        bounds = done.stdout.split("bounds (checked before anything is read or written):")[1]
        assert option in bounds and "value <=" in bounds
