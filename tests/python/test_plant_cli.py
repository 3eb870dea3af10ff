"""pm3r-plant's command line on bad input, without a CAN bus: every bad option and every bad
machine file is refused with a clear message and exit 2 before anything runs; machine-file
errors carry the reference's own message (the one pm3r-ref check-params gives for that file);
a missing interface is exit 1, and in every refusal an existing log stays as it was and no new
one is left behind.

`make test-python` builds build/host/pm3r-plant (PM3R_PLANT_CLI overrides the path) and passes
pm3r-ref's path in PM3R_REF_CLI.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

TOP = Path(__file__).resolve().parents[2]
PLANT = os.environ.get("PM3R_PLANT_CLI", str(TOP / "build" / "host" / "pm3r-plant"))
REF_CLI = os.environ.get("PM3R_REF_CLI", str(TOP / "build" / "host" / "pm3r-ref"))
DEFAULT = TOP / "host" / "params" / "default.json"
# An interface name no machine has: the run gets as far as opening the bus.
NO_BUS = "pm3rnone0"

pytestmark = pytest.mark.skipif(
    not (Path(PLANT).is_file() and Path(REF_CLI).is_file()),
    reason="pm3r-plant / pm3r-ref not built (run via make test-python)",
)


def plant(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PLANT, *args], capture_output=True, text=True, check=False, timeout=60)


def good(*args: str) -> list[str]:
    return ["--params", str(DEFAULT), "--channel", NO_BUS, *args]


def test_help() -> None:
    done = plant("--help")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: pm3r-plant --params FILE")
    for option in ("--lockstep-timeout", "--fault jam:NODE@T", "--encoder-cpr", "--no-friction"):
        assert option in done.stdout


BAD_OPTIONS = [
    ([], "--params is required"),
    (["--cycle-us", "9"], "--cycle-us 9: outside 10..100000"),
    (["--cycle-us", "100001"], "--cycle-us 100001: outside 10..100000"),
    (["--cycle-us", "1.5"], "--cycle-us needs an integer, got '1.5'"),
    (["--cycle-us", ""], "--cycle-us needs an integer"),
    (["--substeps", "0"], "--substeps 0: outside 1..1000"),
    (["--substeps", "1001"], "--substeps 1001: outside 1..1000"),
    (["--encoder-cpr", "1"], "--encoder-cpr 1: outside 2..1073741824"),
    (["--encoder-cpr", "1073741825"], "--encoder-cpr 1073741825: outside 2..1073741824"),
    (["--encoder-cpr", "99999999999999999999"], "--encoder-cpr needs an integer"),
    (["--duration", "0"], "--duration 0: must be > 0 and <= 1e+06 s"),
    (["--duration", "-1"], "--duration -1: must be > 0"),
    (["--duration", "2e6"], "--duration 2e6: must be > 0 and <= 1e+06 s"),
    (["--duration", "nan"], "--duration needs a number, got 'nan'"),
    (["--duration", "inf"], "--duration needs a number, got 'inf'"),
    (["--lockstep-timeout", "0"], "--lockstep-timeout 0: must be > 0 and <= 3600 s"),
    (["--lockstep-timeout", "4000"], "--lockstep-timeout 4000: must be > 0 and <= 3600 s"),
    (["--torque-limit", "0"], "--torque-limit 0: must be > 0 and <= 128 N*m"),
    (["--torque-limit", "200"], "--torque-limit 200: must be > 0 and <= 128 N*m"),
    (["--phi0", "0.1,0.2"], "--phi0 needs three comma-separated numbers"),
    (["--phi0", "0.1,0.2,0.3,0.4"], "--phi0 needs three comma-separated numbers"),
    (["--phi0", "0.1,0.2,"], "--phi0 needs three comma-separated numbers"),
    (["--dphi0", "a,b,c"], "--dphi0 needs a number, got 'a'"),
    (["--fault", "jam:0@1"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--fault", "jam:4@1"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--fault", "stuck:1@1"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--fault", "jam:1@-1"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--fault", "jam:1"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--fault", "frozen-encoder:2@x"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--fault", "jam:1@2e6"], "(T at most 1e6 s)"),
    (["--fault", "jam:2@1", "--fault", "jam:2@3"], "node 2 already has this fault"),
    (["--substeps", "4", "--substeps", "8"], "--substeps given twice"),
    (["--lockstep", "--realtime"], "--lockstep and --realtime exclude each other"),
    (["--brake"], "--brake: real time only"),
    (["--fault", "jam:2@usr1"], "--fault ...@usr1: real time only"),
    (["--fault", "jam:2@usr2"], "--fault is frozen-encoder:NODE@T or jam:NODE@T"),
    (["--frobnicate"], "unknown option '--frobnicate'"),
    (["--log"], "--log needs a value"),
    (["--channel", "a" * 16], "not an interface name (1..15 characters)"),
]


@pytest.mark.parametrize(("extra", "message"), BAD_OPTIONS, ids=[m for _, m in BAD_OPTIONS])
def test_bad_option_is_exit_2(extra: list[str], message: str, tmp_path: Path) -> None:
    log = tmp_path / "plant.csv"
    args: list[str] = []
    if extra:  # a valid run but for the option under test (given last)
        args = ["--params", str(DEFAULT)]
        args += [] if "--channel" in extra else ["--channel", NO_BUS]
        args += [] if "--log" in extra else ["--log", str(log)]
    done = plant(*args, *extra)
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert message in done.stderr
    assert done.stderr.startswith("pm3r-plant: ")
    assert done.stdout == ""
    assert not log.exists()


def machine() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(DEFAULT.read_text())
    return doc


# (id, the place in the file, the value put there; None: the key removed): one error each.
BREAKS: list[tuple[str, tuple[str | int, ...], float | None]] = [
    ("friction missing", ("chains", 1, "friction"), None),
    ("negative coulomb", ("chains", 2, "friction", "coulomb"), -0.1),
    ("zero smoothing speed", ("chains", 0, "friction", "smoothing_speed"), 0.0),
    ("negative slider mass", ("chains", 0, "slider", "mass"), -1.2),
    ("unknown key", ("chains", 0, "motor", "torque_peek"), 3.8),
]


def broken_machines() -> list[tuple[str, str]]:
    """(id, file text) of machine files with one error each."""
    out: list[tuple[str, str]] = [("not json", '{"gravity": [0, 0, -9.81],')]
    for name, place, value in BREAKS:
        doc = machine()
        parent: Any = doc
        for key in place[:-1]:
            parent = parent[key]
        if value is None:
            del parent[place[-1]]
        else:
            parent[place[-1]] = value
        out.append((name, json.dumps(doc)))
    return out


@pytest.mark.parametrize(
    ("text"), [t for _, t in broken_machines()], ids=[i for i, _ in broken_machines()]
)
def test_bad_machine_file_gets_the_reference_message(text: str, tmp_path: Path) -> None:
    path = tmp_path / "machine.json"
    path.write_text(text)
    ref = subprocess.run(
        [REF_CLI, "check-params", str(path)], capture_output=True, text=True, check=False
    )
    assert ref.returncode != 0
    prefix = "pm3r-ref check-params: "
    assert ref.stderr.startswith(prefix)
    message = ref.stderr[len(prefix) :].strip()
    assert message
    done = plant("--params", str(path), "--channel", NO_BUS)
    assert done.returncode == 2
    assert done.stderr.strip() == f"pm3r-plant: {message}"


def test_missing_machine_file(tmp_path: Path) -> None:
    done = plant("--params", str(tmp_path / "none.json"))
    assert done.returncode == 2
    assert "none.json: cannot be read" in done.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        # pm3r-ref pose at (0.45, 0.45, 0): q_3 = -0.0114 m, below the stroke [0, 0.12].
        (["--phi0", "0.45,0.45,0"], "start state: slider 3 at q = -0.0114"),
        # 0.12 m of stroke at 5 mm/rev is 24 revolutions: 24 * 2^30 counts overflow 32 bits.
        (["--encoder-cpr", "1073741824"], "beyond the 32-bit count at 1073741824 counts/rev"),
    ],
)
def test_settings_the_machine_cannot_take(extra: list[str], message: str) -> None:
    done = plant(*good(*extra))
    assert done.returncode == 2
    assert message in done.stderr


def test_unwritable_log_is_exit_2(tmp_path: Path) -> None:
    done = plant(*good("--log", str(tmp_path / "no" / "such" / "dir" / "plant.csv")))
    assert done.returncode == 2
    assert "plant.csv: cannot be written" in done.stderr


def test_missing_bus_is_exit_1_and_leaves_the_log_alone(tmp_path: Path) -> None:
    new_log = tmp_path / "new.csv"
    done = plant(*good("--log", str(new_log), "--fault", "jam:1@0.5", "--realtime"))
    assert done.returncode == 1
    assert f"{NO_BUS}: no such CAN interface" in done.stderr
    assert not new_log.exists()
    old_log = tmp_path / "old.csv"
    old_log.write_text("an earlier run\n")
    done = plant(*good("--log", str(old_log)))
    assert done.returncode == 1
    assert old_log.read_text() == "an earlier run\n"
