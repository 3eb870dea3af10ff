"""The DBC and the default machine come with the package (pm3r_hil/data, importlib.resources),
so that an installed pm3r-hil finds them without the source tree; in the source tree they are
the very files of firmware/protocol and host/params."""

from __future__ import annotations

from pathlib import Path

import pytest

from pm3r_hil.can.protocol import default_dbc_path, package_data
from pm3r_hil.cli.run import DEFAULT_PARAMS

TOP = Path(__file__).resolve().parents[2]


def test_package_data_is_the_source_trees_files(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PM3R_DBC", raising=False)
    dbc = TOP / "firmware" / "protocol" / "pm3r.dbc"
    machine = TOP / "host" / "params" / "default.json"
    assert default_dbc_path().read_bytes() == dbc.read_bytes()
    assert package_data("default.json").read_bytes() == machine.read_bytes()
    assert DEFAULT_PARAMS.read_bytes() == machine.read_bytes()


def test_dbc_variable_wins(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("PM3R_DBC", str(tmp_path / "other.dbc"))
    assert default_dbc_path() == tmp_path / "other.dbc"
