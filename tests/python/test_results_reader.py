"""The results CSV and energy summary readers, on good and malformed input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from synthetic_run import columns, summary_document, times, write_csv, write_summary

from pm3r_hil.model.results import (
    REQUIRED_COLUMNS,
    ResultsFormatError,
    read_guard_limits,
    read_results,
    read_summary,
)


def _write_text(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _small_columns(rows: int = 4) -> dict[str, np.ndarray]:
    """Every required column, filled with distinct values: column j, row k holds 100 j + k, so a
    value read back names its own place. t is then 0, 1, 2, .. (column 0)."""
    return {
        name: np.array([100.0 * j + k for k in range(rows)])
        for j, name in enumerate(REQUIRED_COLUMNS)
    }


def test_reads_every_column_into_its_place(tmp_path: Path) -> None:
    col = columns(times())
    path = write_csv(tmp_path / "r.csv", col)
    r = read_results(path)
    assert r.samples == times().shape[0]
    np.testing.assert_array_equal(r.t, col["t"])
    np.testing.assert_array_equal(r.phi[:, 2], col["phi_z"])
    for k in range(3):
        m = k + 1
        np.testing.assert_array_equal(r.q[:, k], col[f"q_{m}"])
        np.testing.assert_array_equal(r.qddd[:, k], col[f"qddd_{m}"])
        np.testing.assert_array_equal(r.tau_cause["vel"][:, k], col[f"tau_vel_{m}"])
        np.testing.assert_array_equal(r.tau_body["screw"][:, k], col[f"tau_screw_{m}"])
        np.testing.assert_array_equal(r.tau_body_with_external["ext"][:, k], col[f"tau_ext_{m}"])
        np.testing.assert_array_equal(r.power[:, k], col[f"P_{m}"])
        np.testing.assert_array_equal(r.power_cause["grav"][:, k], col[f"P_grav_{m}"])
    np.testing.assert_array_equal(r.direct_index, col["direct_index"])


def test_columns_are_found_by_name_in_any_order_and_unknown_ones_kept(tmp_path: Path) -> None:
    col = _small_columns()
    col["theta_2"] = np.array([7.0, 8.0, 9.0, 10.0])  # a column the reader does not know
    order = ["theta_2", *reversed(REQUIRED_COLUMNS)]
    r = read_results(write_csv(tmp_path / "r.csv", col, order))
    j_tau_acc_2 = REQUIRED_COLUMNS.index("tau_acc_2")
    np.testing.assert_array_equal(r.tau_cause["acc"][:, 1], 100.0 * j_tau_acc_2 + np.arange(4))
    np.testing.assert_array_equal(r.t, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(r.columns["theta_2"], [7.0, 8.0, 9.0, 10.0])


def test_arrays_are_read_only(good_csv: Path) -> None:
    r = read_results(good_csv)
    with pytest.raises(ValueError, match="read-only"):
        r.q[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        r.t[0] = 1.0


def test_body_parts_of_analytic_run_sum_to_total(good_csv: Path) -> None:
    # synthetic_run shares each cause among the bodies with shares adding up to 1 (plus the
    # external force as the sixth body), so the reader's mapping must give back the total.
    r = read_results(good_csv)
    total = sum(r.tau_body_with_external.values(), np.zeros_like(r.tau))
    np.testing.assert_allclose(total, r.tau, rtol=0.0, atol=1e-12)


def test_missing_column_is_named(tmp_path: Path) -> None:
    col = _small_columns()
    del col["tau_acc_2"]
    with pytest.raises(ResultsFormatError, match=r"missing column 'tau_acc_2'"):
        read_results(write_csv(tmp_path / "r.csv", col))


def test_several_missing_columns_are_all_named(tmp_path: Path) -> None:
    col = _small_columns()
    for name in ("q_1", "direct_index"):
        del col[name]
    with pytest.raises(ResultsFormatError, match=r"missing columns 'q_1', 'direct_index'"):
        read_results(write_csv(tmp_path / "r.csv", col))


def test_non_number_names_row_and_column(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "r.csv", _small_columns())
    lines = path.read_text(encoding="utf-8").splitlines()
    fields = lines[2].split(",")
    fields[REQUIRED_COLUMNS.index("qd_3")] = "abc"
    lines[2] = ",".join(fields)
    _write_text(path, "\n".join(lines) + "\n")
    with pytest.raises(ResultsFormatError, match=r"data row 2: column 'qd_3' is not a number"):
        read_results(path)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_value_is_refused(tmp_path: Path, bad: str) -> None:
    path = write_csv(tmp_path / "r.csv", _small_columns())
    lines = path.read_text(encoding="utf-8").splitlines()
    fields = lines[3].split(",")
    fields[REQUIRED_COLUMNS.index("P_1")] = bad
    lines[3] = ",".join(fields)
    _write_text(path, "\n".join(lines) + "\n")
    with pytest.raises(ResultsFormatError, match=r"data row 3 .*column 'P_1' is not finite"):
        read_results(path)


def test_short_row_is_refused(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "r.csv", _small_columns())
    lines = path.read_text(encoding="utf-8").splitlines()
    lines[4] = lines[4].rsplit(",", 1)[0]
    _write_text(path, "\n".join(lines) + "\n")
    n = len(REQUIRED_COLUMNS)
    with pytest.raises(ResultsFormatError, match=rf"data row 4 has {n - 1} fields, .* has {n}"):
        read_results(path)


def test_stopped_table_reads_with_where_it_stopped(tmp_path: Path) -> None:
    # pm3r-ref simulate's final line for a run the guard stopped: read, not taken for a row.
    path = write_csv(tmp_path / "r.csv", _small_columns())
    mark = "t = 4 s: direct index 0.09 below its threshold 0.1"
    with path.open("a", encoding="utf-8") as f:
        f.write(f"# stopped: {mark}\n")
    r = read_results(path)
    assert r.samples == 4 and r.stopped == mark
    assert read_results(write_csv(tmp_path / "whole.csv", _small_columns())).stopped is None


def test_stop_mark_among_the_rows_is_refused(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "r.csv", _small_columns())
    lines = path.read_text(encoding="utf-8").splitlines()
    lines.insert(3, "# stopped: t = 2 s: direct index 0.09 below its threshold 0.1")
    _write_text(path, "\n".join(lines) + "\n")
    with pytest.raises(ResultsFormatError, match=r"data row 3 has 1 fields"):
        read_results(path)


def test_time_must_increase(tmp_path: Path) -> None:
    col = _small_columns()
    col["t"] = np.array([0.0, 0.1, 0.1, 0.3])
    with pytest.raises(ResultsFormatError, match=r"'t' must increase strictly: data row 3"):
        read_results(write_csv(tmp_path / "r.csv", col))


def test_duplicate_column_is_refused(tmp_path: Path) -> None:
    col = _small_columns()
    header = ",".join([*REQUIRED_COLUMNS, "q_2"])
    rows = [",".join(f"{col[n][k]}" for n in [*REQUIRED_COLUMNS, "q_2"]) for k in range(4)]
    path = _write_text(tmp_path / "r.csv", "\n".join([header, *rows]) + "\n")
    with pytest.raises(ResultsFormatError, match=r"column 'q_2' appears twice"):
        read_results(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        (",".join(REQUIRED_COLUMNS) + "\n", "0 data rows, at least 2"),
        (
            ",".join(REQUIRED_COLUMNS) + "\n" + ",".join(["1"] * len(REQUIRED_COLUMNS)) + "\n",
            "1 data rows, at least 2",
        ),
    ],
)
def test_empty_or_too_short_file_is_refused(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ResultsFormatError, match=message):
        read_results(_write_text(tmp_path / "r.csv", text))


def test_missing_file_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.csv"
    with pytest.raises(ResultsFormatError, match=r"nowhere\.csv: cannot read"):
        read_results(missing)


def test_reader_leaves_the_file_unchanged(good_csv: Path) -> None:
    before = good_csv.read_bytes()
    read_results(good_csv)
    assert good_csv.read_bytes() == before


# The energy summary.


def test_summary_reads_every_field(good_summary: Path) -> None:
    doc = json.loads(good_summary.read_text(encoding="utf-8"))
    s = read_summary(good_summary)
    assert s.trajectory == "coning"
    assert s.quadrature == "trapezoid"
    assert s.duration == 2.0
    for k, m in enumerate(s.motors):
        raw = doc["motors"][k]
        assert m.motor == k + 1
        assert (m.work, m.work_no_regen, m.tau_peak, m.tau_rms, m.power_peak) == (
            raw["work_J"],
            raw["work_no_regen_J"],
            raw["tau_peak_Nm"],
            raw["tau_rms_Nm"],
            raw["power_peak_W"],
        )
        assert (m.torque_peak_rated, m.torque_continuous_rated) == (3.8, 1.3)


def test_summary_motors_in_any_order_extra_keys_ignored(tmp_path: Path) -> None:
    doc = summary_document(columns(times()))
    motors = doc["motors"]
    assert isinstance(motors, list)
    doc["motors"] = [motors[2], motors[0], motors[1]]
    doc["generator"] = "pm3r-ref 0.1"
    for entry in motors:
        del entry["torque_peak_rated_Nm"], entry["torque_continuous_rated_Nm"]
    s = read_summary(write_summary(tmp_path / "e.json", doc))
    assert [m.motor for m in s.motors] == [1, 2, 3]
    assert s.motors[2].work == motors[2]["work_J"]
    assert s.motors[0].torque_peak_rated is None
    assert s.motors[0].torque_continuous_rated is None


def _broken(doc: dict[str, object], change: str) -> dict[str, object]:
    motors = doc["motors"]
    assert isinstance(motors, list)
    if change == "no trajectory":
        del doc["trajectory"]
    elif change == "motor twice":
        motors[1]["motor"] = 1
    elif change == "motor 4":
        motors[2]["motor"] = 4
    elif change == "work is text":
        motors[0]["work_J"] = "12"
    elif change == "work is bool":
        motors[0]["work_J"] = True
    elif change == "no tau_rms":
        del motors[1]["tau_rms_Nm"]
    elif change == "two motors":
        doc["motors"] = motors[:2]
    elif change == "negative duration":
        doc["duration_s"] = -1.0
    return doc


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("no trajectory", r"has no key 'trajectory'"),
        ("motor twice", r"motor 1 appears twice"),
        ("motor 4", r"motors\[2\]\.motor must be one of 1, 2, 3, got 4"),
        ("work is text", r"motors\[0\]\.work_J must be a number, got \"12\""),
        ("work is bool", r"motors\[0\]\.work_J must be a number, got true"),
        ("no tau_rms", r"motors\[1\] has no key 'tau_rms_Nm'"),
        ("two motors", r"'motors' must be a list of 3 objects"),
        ("negative duration", r"'duration_s' must be positive"),
    ],
)
def test_malformed_summary_is_refused(tmp_path: Path, change: str, message: str) -> None:
    doc = _broken(summary_document(columns(times())), change)
    with pytest.raises(ResultsFormatError, match=message):
        read_summary(write_summary(tmp_path / "e.json", doc))


def test_summary_with_non_finite_number_is_refused(tmp_path: Path) -> None:
    doc = summary_document(columns(times()))
    motors = doc["motors"]
    assert isinstance(motors, list)
    motors[0]["power_peak_W"] = math.inf  # json.dumps writes Infinity, which json.loads accepts
    with pytest.raises(ResultsFormatError, match=r"motors\[0\]\.power_peak_W is not finite"):
        read_summary(write_summary(tmp_path / "e.json", doc))


def test_summary_that_is_not_json_is_refused(tmp_path: Path) -> None:
    path = _write_text(tmp_path / "e.json", '{"motors": [\n')
    with pytest.raises(ResultsFormatError, match=r"not valid JSON: .* at line 2"):
        read_summary(path)


# The guard thresholds of a machine parameter file.


def test_guard_limits_are_read(good_params: Path) -> None:
    lim = read_guard_limits(good_params)
    assert (lim.inverse_index_min, lim.direct_index_min) == (0.3, 0.1)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"chains": []}, r"the parameter file has no key 'limits'"),
        ({"limits": [0.5, 0.1]}, r"'limits' must be an object"),
        ({"limits": {"inverse_index_min": 0.5}}, r"'limits' has no key 'direct_index_min'"),
        (
            {"limits": {"inverse_index_min": "0.5", "direct_index_min": 0.1}},
            r"limits\.inverse_index_min must be a number",
        ),
    ],
)
def test_malformed_guard_limits_are_refused(
    tmp_path: Path, doc: dict[str, object], message: str
) -> None:
    with pytest.raises(ResultsFormatError, match=message):
        read_guard_limits(write_summary(tmp_path / "params.json", doc))
