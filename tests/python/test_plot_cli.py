"""`pm3r-hil plot` / `python -m pm3r_hil plot`: every figure written, bad input refused."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from programs import module, run_ok
from synthetic_run import columns, summary_document, times, write_csv, write_summary

from pm3r_hil.check.plots import FIGURES, PlotInput
from pm3r_hil.cli.main import main
from pm3r_hil.model.energy import cumulative_work
from pm3r_hil.model.results import read_guard_limits, read_results, read_summary

# The figures the command promises (the brief's list, after the paper's Section 5).
EXPECTED_PNGS = (
    "orientation.png",
    "slider_kinematics.png",
    "torque_by_cause.png",
    "torque_by_body.png",
    "power.png",
    "energy.png",
    "singularity.png",
)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    """Width and height from the IHDR chunk, which must follow the signature."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert head[12:16] == b"IHDR", f"{path.name} has no IHDR chunk first"
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


def _check_figures(out: Path) -> None:
    assert sorted(p.name for p in out.iterdir()) == sorted(EXPECTED_PNGS)
    for name in EXPECTED_PNGS:
        path = out / name
        width, height = _png_size(path)
        # Figures are at least 10 in wide at 120 dpi.
        assert width >= 1200, f"{name}: {width} px wide"
        assert height >= 400, f"{name}: {height} px high"
        pixels = imread(path)  # floats in [0, 1], (height, width, RGB or RGBA)
        assert pixels.shape[:2] == (height, width)
        # Something was drawn: a blank canvas has one colour; curves, text and antialiasing give
        # hundreds. Colours packed as one integer each, so that counting them is cheap.
        rgb = np.round(pixels[..., :3] * 255).astype(np.uint32)
        packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
        assert np.unique(packed).shape[0] > 50, name


def test_module_command_writes_every_figure(
    good_csv: Path, good_summary: Path, good_params: Path, tmp_path: Path
) -> None:
    out = tmp_path / "plots" / "nested"
    files: list[str | Path] = ["--results", good_csv, "--params", good_params]
    files += ["--summary", good_summary, "--out", out]
    proc = run_ok(module("pm3r_hil", "plot", *files), timeout=300)
    assert proc.stderr == ""  # the summary agrees with the CSV: no warning
    assert proc.stdout.split() == [str(out / name) for name in EXPECTED_PNGS]
    _check_figures(out)


def plot(results: Path, summary: Path, out: Path) -> int:
    """pm3r-hil plot in this process; its exit status."""
    return main(["plot", "--results", str(results), "--summary", str(summary), "--out", str(out)])


def test_console_script_runs() -> None:
    script = Path(sys.executable).parent / "pm3r-hil"
    assert script.exists(), "pm3r-hil is not installed in this venv"
    for args in ([], ["plot"]):
        proc = run_ok([script, *args, "--help"])
        assert proc.stdout.startswith(f"usage: pm3r-hil {' '.join(args)}".rstrip())
    assert "--results CSV" in proc.stdout and "--out DIR" in proc.stdout


def test_without_summary_every_figure_is_still_written(good_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "plots"
    assert main(["plot", "--results", str(good_csv), "--out", str(out)]) == 0
    _check_figures(out)


def test_missing_column_is_refused_and_nothing_written(
    tmp_path: Path, good_summary: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    col = columns(times())
    del col["tau_slider_3"]
    csv = write_csv(tmp_path / "results.csv", col)
    out = tmp_path / "plots"
    assert plot(csv, good_summary, out) == 1
    err = capsys.readouterr().err
    assert "pm3r-hil plot: error:" in err
    assert "missing column 'tau_slider_3'" in err
    assert not out.exists()


def test_malformed_summary_is_refused_and_nothing_written(
    good_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = summary_document(columns(times()))
    del doc["trajectory"]
    bad = write_summary(tmp_path / "energy.json", doc)
    out = tmp_path / "plots"
    assert plot(good_csv, bad, out) == 1
    assert "energy.json: the summary has no key 'trajectory'" in capsys.readouterr().err
    assert not out.exists()


def test_out_that_is_a_file_is_refused(
    good_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plots"
    out.write_text("not a folder", encoding="utf-8")
    assert main(["plot", "--results", str(good_csv), "--out", str(out)]) == 1
    assert "exists and is not a folder" in capsys.readouterr().err
    assert out.read_text(encoding="utf-8") == "not a folder"


def test_summary_that_disagrees_is_warned_about(
    good_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = summary_document(columns(times()))
    motors = doc["motors"]
    assert isinstance(motors, list)
    motors[0]["work_J"] += 1.0
    summary = write_summary(tmp_path / "energy.json", doc)
    out = tmp_path / "plots"
    assert plot(good_csv, summary, out) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "motor 1 net work: summary" in err
    assert err.count("\n") == 1


def test_bad_command_line_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["plot", "--results", "x.csv"])
    assert exit_info.value.code == 2
    assert "the following arguments are required: --out" in capsys.readouterr().err


@pytest.mark.parametrize("with_files", [True, False])
def test_every_figure_names_the_trajectory_and_the_units(
    good_csv: Path, good_summary: Path, good_params: Path, with_files: bool
) -> None:
    r = read_results(good_csv)
    summary = read_summary(good_summary) if with_files else None
    limits = read_guard_limits(good_params) if with_files else None
    inp = PlotInput(r, cumulative_work(r), summary, limits, trajectory="coning-test")
    assert [name for name, _ in FIGURES] == list(EXPECTED_PNGS)
    for name, build in FIGURES:
        fig = build(inp)
        assert "trajectory 'coning-test'" in fig.get_suptitle(), name
        labelled = [ax for ax in fig.axes if ax.get_ylabel()]
        assert labelled, f"{name}: no axis has a label"
        for ax in labelled:
            # Every quantity axis carries its unit in brackets, and time is in seconds.
            assert ax.get_ylabel().endswith("]") and "[" in ax.get_ylabel(), (name, ax.get_ylabel())
            if ax.get_xlabel():
                assert ax.get_xlabel() == "time t [s]", name


def test_thresholds_and_ratings_are_shown_when_given(
    good_csv: Path, good_summary: Path, good_params: Path
) -> None:
    r = read_results(good_csv)
    inp = PlotInput(
        r, cumulative_work(r), read_summary(good_summary), read_guard_limits(good_params), "x"
    )
    figures = dict(FIGURES)
    inverse_ax, direct_ax = figures["singularity.png"](inp).axes
    # params_document's thresholds: inverse 0.3, direct 0.1, drawn as horizontal lines.
    for ax, level in ((inverse_ax, 0.3), (direct_ax, 0.1)):
        flat = [tuple(np.asarray(line.get_ydata(), dtype=float)) for line in ax.get_lines()]
        assert (level, level) in flat
    # The summary's ratings (3.8 N*m peak) against each motor's peak torque, in the titles.
    summary = read_summary(good_summary)
    for ax, m in zip(figures["torque_by_cause.png"](inp).axes, summary.motors, strict=True):
        percent = 100 * m.tau_peak / 3.8
        assert f"= {percent:.3g} % of the rated peak 3.8 N·m" in ax.get_title(loc="left")


def test_malformed_params_file_is_refused_and_nothing_written(
    good_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    params = write_summary(tmp_path / "params.json", {"limits": {"direct_index_min": 0.1}})
    out = tmp_path / "plots"
    status = main(["plot", "--results", str(good_csv), "--params", str(params), "--out", str(out)])
    assert status == 1
    assert "params.json: 'limits' has no key 'inverse_index_min'" in capsys.readouterr().err
    assert not out.exists()
