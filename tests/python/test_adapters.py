"""`pm3r-hil run --attach --interface NAME`: the whole command through a python-can adapter
other than SocketCAN (here python-can's in-process `virtual` one, against the TEST DOUBLE
drive of drive_double.py), and the combinations that cannot work refused before any bus is
opened."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from drive_double import DriveDouble

from pm3r_hil.can.protocol import Protocol
from pm3r_hil.cli.main import main
from pm3r_hil.model.reference import ParamsStruct, Reference, default_library_path

LIB = default_library_path()
pytestmark = pytest.mark.skipif(not LIB.is_file(), reason=f"{LIB} not built (run via make)")


def _argv(tmp_path: Path, *extra: str) -> list[str]:
    return [
        "run", "--quiet", "--no-plots", "--rate", "200", "--duration", "0.05",
        "--step-timeout", "0.5", "--out", str(tmp_path / "out"), *extra,
    ]  # fmt: skip


def test_attach_through_the_virtual_interface(
    tmp_path: Path, ref: Reference, params: ParamsStruct
) -> None:
    channel = f"adapter-{os.getpid()}"
    with DriveDouble(channel, Protocol(), ref, params):
        status = main(
            _argv(tmp_path, "--attach", "--interface", "virtual", "--channel", channel,
                  "--bitrate", "1000000", "--data-bitrate", "5000000")
        )  # fmt: skip
    assert status == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["passed"] is True
    statuses = [r for r in report["rows"] if r["check"] == "statuses"]
    assert [r["detail"] for r in statuses] == ["11/11 received"] * 3  # 0.05 s at 200 Hz


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--interface", "pcan"], "only socketcan starts local drives"),
        (["--interface", "virtual", "--attach", "--closed-loop"], "only socketcan starts"),
        (["--interface", "kvaser", "--attach", "--bus", "vm"], "the guest has SocketCAN only"),
        (["--bitrate", "500000"], "a SocketCAN interface's bit rates are set on it"),
        (
            ["--interface", "gs_usb", "--attach", "--bitrate", "1000000", "--data-bitrate",
             "500000"],
            "--data-bitrate 500000 is below --bitrate 1000000",
        ),
    ],
)  # fmt: skip
def test_what_cannot_work_is_refused(
    tmp_path: Path, extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_argv(tmp_path, *extra)) == 3
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unknown_interface_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["run", "--interface", "nosuch"])
    assert info.value.code == 2
    assert "socketcan" in capsys.readouterr().err  # the choices are listed
