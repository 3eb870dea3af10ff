"""pm3r_hil.testbed.guest on the host: names, the guest's command, the message when there is no bus.

The guest itself boots in tests/python/test_guest.py, and the HIL suite (tests/hil, `make
test-hil`) runs inside one.
"""

from __future__ import annotations

import io
import shlex
import subprocess
from pathlib import Path

import pytest

from pm3r_hil.testbed.guest import (
    GUEST_PRIVATE,
    IN_VM_ENV,
    UML_DIR_ENV,
    BusError,
    NativeVerdict,
    VmJob,
    VmSetup,
    _copy_output,
    check_channel_name,
    no_bus_message,
    provision_native,
    uml_base,
    vm_command,
    vm_script,
)


@pytest.mark.parametrize("bad", ["", "vcan0; reboot", "a" * 16, "vcan 0", "$(x)"])
def test_bad_channel_names_are_refused(bad: str) -> None:
    with pytest.raises(BusError, match="interface name"):
        check_channel_name(bad)
    with pytest.raises(BusError, match="interface name"):
        provision_native(bad)


SETUP = VmSetup(kernel=Path("/usr/bin/linux.uml"), modules=Path("/usr/lib/uml/modules/6.1.9"))


def test_guest_init_mounts_raises_vcan_runs_the_command_and_hands_back_its_status() -> None:
    argv = ["/venv/bin/python", "-m", "pm3r_hil", "run", "--out", "/tmp/a b"]
    job = VmJob(
        argv,
        channel="vcan1",
        extra_channels=["vcan2", "vcan1"],
        rwdirs=[Path("/out/r w")],
        cwd=Path("/work/x y"),
        env={"PM3R_REF_LIB": "/l/lib.so"},
    )
    lines = vm_script(SETUP, job, Path("/b/uml/guest-1")).splitlines()
    assert lines[0] == "#!/bin/sh"

    def at(line: str) -> int:
        assert line in lines, f"{line!r} not in the init"
        return lines.index(line)

    # Throw-away tmpfs where processes write; the modules of this UML release, read-only.
    for d in ("/tmp", "/dev/shm", "/run"):
        at(f"mount -t tmpfs -o mode=1777 tmpfs {d}")
    modules = at("mount -t hostfs -o ro,/usr/lib/uml/modules/6.1.9 hostfs /lib/modules/6.1.9")
    private = at(
        f"mount -t hostfs -o /b/uml/guest-1 hostfs {GUEST_PRIVATE}"
        f" || die 'cannot mount {GUEST_PRIVATE}'"
    )
    # The rwdir read-write over itself, after the tmpfs (it may lie under /tmp).
    rw = at(
        "mkdir -p '/out/r w' && mount -t hostfs -o '/out/r w' hostfs '/out/r w'"
        " || die cannot mount '/out/r w'"
    )
    assert at("mount -t tmpfs -o mode=1777 tmpfs /tmp") < rw
    # Each channel once, in order, with docs/testbed.md's set-up, before the command.
    vcan = at("modprobe vcan")
    assert lines[vcan + 1 : vcan + 7] == [
        "ip link add dev vcan1 type vcan",
        "ip link set vcan1 mtu 72",
        "ip link set up vcan1",
        "ip link add dev vcan2 type vcan",
        "ip link set vcan2 mtu 72",
        "ip link set up vcan2",
    ]
    run = next(k for k, line in enumerate(lines) if line.startswith("cd "))
    assert max(modules, private, rw, vcan) < run
    words = shlex.split(lines[run])
    assert words[:4] == ["cd", "/work/x y", "&&", "env"]
    assert words[4] == "-i"  # nothing of init's own environment
    assert words[-1] == "</dev/null"  # standard input closed
    assignments = words[5 : -1 - len(argv)]
    assert words[-1 - len(argv) : -1] == argv
    assert f"{IN_VM_ENV}=1" in assignments
    assert "PM3R_REF_LIB=/l/lib.so" in assignments
    assert any(a.startswith("PATH=") and "/usr/bin" in a[5:].split(":") for a in assignments)
    # The status to the private folder, then the shared folders flushed and off.
    assert lines[run + 1] == f"echo $? > {GUEST_PRIVATE}/status"
    assert lines.index("umount '/out/r w' 2>/dev/null") > run + 1
    assert lines[-1] == "off"


def test_guest_init_refuses_what_hostfs_or_the_script_cannot_carry() -> None:
    with pytest.raises(BusError, match="interface name"):
        vm_script(SETUP, VmJob(["/bin/true"], channel="vcan0;x"), Path("/p"))
    with pytest.raises(BusError, match="without , or newlines"):
        vm_script(SETUP, VmJob(["/bin/true"], rwdirs=[Path("/out/a,b")]), Path("/p"))


def test_uml_command_line() -> None:
    argv = vm_command(SETUP, Path("/b/uml/guest-1/init"), Path("/b/uml/guest-1"))
    assert argv[0] == "/usr/bin/linux.uml"
    # The host's / as the root, read-only, through hostfs; init the job's script.
    for word in ("root=/dev/root", "rootfstype=hostfs", "rootflags=/", "ro"):
        assert word in argv
    assert "rw" not in argv
    assert "init=/b/uml/guest-1/init" in argv
    # UML's own files in the build tree, not ~/.uml; the console on stdout, no input.
    assert "uml_dir=/b/uml/guest-1" in argv
    assert "con0=null,fd:1" in argv
    assert "con=null" in argv


def test_uml_files_go_to_the_build_tree_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(UML_DIR_ENV, raising=False)
    top = Path(__file__).resolve().parents[2]
    assert uml_base() == top / "build" / "uml"
    monkeypatch.setenv(UML_DIR_ENV, "/elsewhere/uml")
    assert uml_base() == Path("/elsewhere/uml")


def test_no_bus_message_says_what_to_install() -> None:
    text = no_bus_message(
        "vcan0",
        NativeVerdict(False, False, "this kernel has no vcan"),
        ["linux.uml: apt-get install user-mode-linux"],
    )
    assert "this kernel has no vcan" in text
    assert "apt-get install user-mode-linux" in text
    assert "tools/ensure-deps.sh apt hil" in text
    assert "sudo ip link add dev vcan0 type vcan" in text


def test_the_guest_output_loses_only_umls_own_lines() -> None:
    # UML's boot and power-off lines go; the guest's lines, a line that only starts like one of
    # UML's and a last line without its newline (a progress line) come through as they were.
    text = (
        "SELinux: CONFIG_SECURITY_SELINUX_CHECKREQPROT_VALUE is non-zero.\n"
        "mmapper_init - find_iomem failed\n"
        "guest line 1\n"
        "SELinux\n"
        "sysrq: Power Off\n"
        "reboot: Power down\n"
        "....."
    )
    proc = subprocess.Popen(["/bin/sh", "-c", 'printf "%s" "$0"', text], stdout=subprocess.PIPE)
    out = io.BytesIO()
    _copy_output(proc, out)
    proc.wait()
    assert proc.stdout is not None
    proc.stdout.close()
    assert out.getvalue() == b"guest line 1\nSELinux\n....."
