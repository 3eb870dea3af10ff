"""pm3r_hil.bus on the host: names, the guest's command, the message when there is no bus.

The VM itself is exercised by the HIL suite (tests/hil, `make test-hil`), which runs inside it.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from pm3r_hil.bus import (
    IN_VM_ENV,
    BusError,
    NativeVerdict,
    VmSetup,
    check_channel_name,
    no_bus_message,
    provision_native,
    vm_command,
    vm_script,
)


@pytest.mark.parametrize("bad", ["", "vcan0; reboot", "a" * 16, "vcan 0", "$(x)"])
def test_bad_channel_names_are_refused(bad: str) -> None:
    with pytest.raises(BusError, match="interface name"):
        check_channel_name(bad)
    with pytest.raises(BusError, match="interface name"):
        provision_native(bad)


def test_guest_script_raises_vcan_then_runs_the_command() -> None:
    argv = ["/venv/bin/python", "-m", "pm3r_hil", "run", "--out", "/tmp/a b"]
    script = vm_script("vcan1", argv, Path("/work/x y"), {"PM3R_REF_LIB": "/l/lib.so"})
    steps = script.split(" && ")
    # The vcan set-up of docs/testbed.md, in that order, then the command in the folder given.
    assert steps[:4] == [
        "modprobe vcan",
        "ip link add dev vcan1 type vcan",
        "ip link set vcan1 mtu 72",
        "ip link set up vcan1",
    ]
    assert shlex.split(steps[4]) == ["cd", "/work/x y"]
    words = shlex.split(steps[5])
    assert words[:2] == ["exec", "env"]
    assert f"{IN_VM_ENV}=1" in words
    assert "PM3R_REF_LIB=/l/lib.so" in words
    assert words[-len(argv) :] == argv


def test_vng_command_line() -> None:
    setup = VmSetup(
        vng=Path("/v/vng"), kernel=Path("/boot/vmlinuz-6.1.0-58-amd64"), qemu=Path("/q")
    )
    argv = vm_command(setup, "true", [Path("/out/1"), Path("/out/2")])
    assert argv[0] == "/v/vng"
    assert "--disable-kvm" in argv  # nested KVM does not boot here (docs/testbed.md)
    assert argv[argv.index("--run") + 1] == "/boot/vmlinuz-6.1.0-58-amd64"
    assert argv[argv.index("--exec") + 1] == "true"
    rw = [argv[k + 1] for k, a in enumerate(argv) if a == "--rwdir"]
    assert rw == ["/out/1", "/out/2"]


def test_no_bus_message_says_what_to_install() -> None:
    text = no_bus_message(
        "vcan0",
        NativeVerdict(False, False, "this kernel has no vcan"),
        ["qemu-system-x86_64: apt-get install qemu-system-x86"],
    )
    assert "this kernel has no vcan" in text
    assert "apt-get install qemu-system-x86" in text
    assert "tools/ensure-deps.sh apt hil" in text
    assert "sudo ip link add dev vcan0 type vcan" in text
