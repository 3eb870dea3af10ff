"""Trajectory CSV files as spreadsheets and other systems write them (docs/input.md): a byte
order mark, CRLF or CR line ends, blank lines and spaces around fields are accepted and give
the same trajectory as the plain file; semicolon or tab separators, decimal commas and files
past the size bound are refused with a message that says so."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from pm3r_hil.model.reference import Reference, ReferenceModelError

HEADER = ",".join(["t"] + [f"{d}phi_{a}" for d in ("", "d", "dd", "ddd") for a in "xyz"])


def _rows() -> list[list[float]]:
    """A slow move about x: phi_x = 0.01 sin(t), its derivatives exact, 21 rows 0.05 s apart."""
    rows = []
    for k in range(21):
        t = 0.05 * k
        s, c = math.sin(t), math.cos(t)
        rows.append([t, 0.01 * s, 0, 0, 0.01 * c, 0, 0, -0.01 * s, 0, 0, -0.01 * c, 0, 0])
    return rows


def _text(sep: str = ",", eol: str = "\n", decimal: str = ".") -> str:
    head = HEADER.replace(",", sep)
    body = [sep.join(f"{v:.12g}".replace(".", decimal) for v in r) for r in _rows()]
    return eol.join([head, *body]) + eol


def _samples(ref: Reference, path: Path) -> list[tuple[float, ...]]:
    with ref.trajectory(path) as traj:
        out = []
        for k in range(11):
            sp = traj.sample(traj.duration * k / 10)
            out.append(tuple(float(v) for v in (*sp.phi, *sp.dphi, *sp.ddphi, *sp.dddphi)))
        return out


@pytest.mark.parametrize(
    ("name", "data"),
    [
        ("crlf", _text(eol="\r\n").encode()),
        ("cr alone (classic Mac OS)", _text(eol="\r").encode()),
        (
            "utf-8 bom and crlf (a spreadsheet's CSV UTF-8)",
            b"\xef\xbb\xbf" + _text(eol="\r\n").encode(),
        ),
        ("trailing blank lines", (_text() + "\n\n  \n\t\n").encode()),
        ("blank lines between rows", _text().replace("\n", "\n\n").encode()),
        ("spaces after the commas", _text(sep=", ").encode()),
        ("no newline at the end", _text().rstrip("\n").encode()),
    ],
)
def test_written_elsewhere_reads_as_the_plain_file(
    ref: Reference, tmp_path: Path, name: str, data: bytes
) -> None:
    plain, other = tmp_path / "plain.csv", tmp_path / "other.csv"
    plain.write_text(_text())
    other.write_bytes(data)
    assert _samples(ref, other) == _samples(ref, plain), name


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (_text(sep=";", decimal=","), "fields separated by ';'"),
        (_text(sep=";"), "fields separated by ';'"),
        (_text(sep="\t"), "fields separated by 'tab'"),
        # Decimal commas with comma separators: more fields than columns.
        (HEADER + "\n" + _text(decimal=",").split("\n", 1)[1], "(a decimal comma?"),
        (HEADER.upper() + "\n" + _text().split("\n", 1)[1], "header must be t,phi_x"),
        (_text().replace("0.05,", '"0.05",', 1), "is not a finite number"),
        (HEADER + "\n", "needs at least two rows"),
        ("\ufeff", "empty file (no header)"),
    ],
)
def test_refused_with_the_reason(ref: Reference, tmp_path: Path, data: str, message: str) -> None:
    path = tmp_path / "traj.csv"
    path.write_bytes(data.encode())
    with pytest.raises(ReferenceModelError, match=re.escape(message)):
        ref.trajectory(path)


def test_too_large_a_file_is_refused_before_it_is_read(ref: Reference, tmp_path: Path) -> None:
    path = tmp_path / "huge.csv"
    with path.open("wb") as f:  # sparse: 400 MB + 1 byte of zeros takes no disk
        f.truncate(400_000_001)
    with pytest.raises(
        ReferenceModelError, match="more than the 400000000 a trajectory file may have"
    ):
        ref.trajectory(path)
