"""Where the HIL runs find a SocketCAN bus: native vcan, or a small VM that has one.

Native first: a CAN interface of that name that is up (ARPHRD_CAN in /sys/class/net), or, as root
on a kernel with the vcan module, one created here (`modprobe vcan`, `ip link add ... type vcan`,
mtu 72 for CAN FD, up). Otherwise a VM (docs/testbed.md): virtme-ng from the project
venv boots Debian's kernel (linux-image-amd64 ships vcan.ko) under QEMU with TCG
(`--disable-kvm`: nested KVM does not boot here), sharing this machine's files read-only; one
folder (the run's output) is mounted read-write. The command given runs inside, after the same
vcan set-up, with the guest's exit status handed back.

Nothing here is specific to one command: `pm3r-hil run` re-runs itself inside the VM, and the HIL
test suite runs one pytest session inside one VM.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Final

from pm3r_hil.errors import Pm3rHilError

ARPHRD_CAN: Final = 280  # include/uapi/linux/if_arp.h: the link type of every CAN interface
IFF_UP: Final = 0x1
CAN_FD_MTU: Final = 72  # bytes: struct canfd_frame
# An interface name: at most IFNAMSIZ - 1 = 15 characters, nothing the shell would read.
_CHANNEL_RE: Final = re.compile(r"[A-Za-z0-9_.-]{1,15}")

#: Debian packages the VM needs (tools/ensure-deps.sh group "hil") and what each provides.
VM_PACKAGES: Final = {
    "qemu-system-x86": "qemu-system-x86_64",
    "linux-image-amd64": "a kernel with vcan.ko (/boot/vmlinuz-*-amd64)",
    "busybox-static": "busybox for virtme-ng's initramfs",
}
# Seconds a VM boot took on these machines under TCG (docs/testbed.md: 25-40 s); allowed on top of a
# command's own time limit.
VM_BOOT_ALLOWANCE_S: Final = 120.0
# The plant's own bus in a closed-loop run (pm3r-plant's and pm3r-drive's default), raised
# beside the drives' wherever a bus is provisioned.
PLANT_CHANNEL: Final = "vcan1"
# The environment variable that tells a process it runs inside the VM this module started.
IN_VM_ENV: Final = "PM3R_HIL_IN_VM"


class BusError(Pm3rHilError, RuntimeError):
    """No bus can be had; the message says what to install or run."""


def check_channel_name(channel: str) -> str:
    if not _CHANNEL_RE.fullmatch(channel):
        raise BusError(
            f"{channel!r} is not a network interface name (1 to 15 of A-Z a-z 0-9 _ . -)"
        )
    return channel


def _sys_net(channel: str) -> Path:
    return Path("/sys/class/net") / channel


def channel_is_can(channel: str) -> bool:
    """Whether an interface of that name exists and is a CAN interface."""
    try:
        return int((_sys_net(channel) / "type").read_text().strip()) == ARPHRD_CAN
    except (OSError, ValueError):
        return False


def channel_is_up(channel: str) -> bool:
    try:
        return bool(int((_sys_net(channel) / "flags").read_text().strip(), 16) & IFF_UP)
    except (OSError, ValueError):
        return False


def _is_root() -> bool:
    return os.geteuid() == 0


def _run_quiet(argv: Sequence[str]) -> tuple[int, str]:
    try:
        proc = subprocess.run(
            argv, capture_output=True, text=True, check=False, timeout=30, stdin=subprocess.DEVNULL
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return 127, str(exc)
    return proc.returncode, (proc.stderr or proc.stdout).strip()


@dataclass(frozen=True)
class NativeVerdict:
    """Whether this kernel gives a usable bus; when not, why (one line)."""

    usable: bool
    created: bool  # True when this call created and raised the interface
    reason: str


def provision_native(channel: str) -> NativeVerdict:
    """Makes `channel` a usable CAN interface on this kernel if it can; never raises."""
    check_channel_name(channel)
    if channel_is_can(channel):
        return _raise_existing(channel)
    if _sys_net(channel).exists():
        return NativeVerdict(False, False, f"{channel} exists and is not a CAN interface")
    if not _is_root():
        return NativeVerdict(
            False, False, f"no {channel} and not root, so it cannot be created here"
        )
    return _create_vcan(channel)


def _raise_existing(channel: str) -> NativeVerdict:
    if channel_is_up(channel):
        return NativeVerdict(True, False, f"{channel} is up")
    if not _is_root():
        return NativeVerdict(
            False, False, f"{channel} exists but is down (sudo ip link set up {channel})"
        )
    code, text = _run_quiet(["ip", "link", "set", "up", channel])
    if code != 0:
        return NativeVerdict(False, False, f"ip link set up {channel}: {text}")
    return NativeVerdict(True, True, f"{channel} raised")


def _create_vcan(channel: str) -> NativeVerdict:
    # modprobe fails harmlessly where vcan is built in; `ip link add` is the real test.
    _run_quiet(["modprobe", "vcan"])
    code, text = _run_quiet(["ip", "link", "add", "dev", channel, "type", "vcan"])
    if code != 0:
        return NativeVerdict(False, False, f"this kernel has no vcan ({text})")
    for argv in (
        ["ip", "link", "set", channel, "mtu", str(CAN_FD_MTU)],
        ["ip", "link", "set", "up", channel],
    ):
        code, text = _run_quiet(argv)
        if code != 0:
            return NativeVerdict(False, True, f"{shlex.join(argv)}: {text}")
    return NativeVerdict(True, True, f"{channel} created (vcan, mtu {CAN_FD_MTU})")


@dataclass(frozen=True)
class VmSetup:
    """What a VM boot needs, all found."""

    vng: Path  # virtme-ng's `vng`, in the venv of the running interpreter
    kernel: Path  # /boot/vmlinuz-VERSION with vcan.ko in /lib/modules/VERSION
    qemu: Path


def _venv_bin() -> Path:
    # The interpreter's own folder, not resolved: .venv/bin/python is a symlink to the system
    # python, and vng is installed beside the symlink.
    return Path(sys.executable).parent


def _kernels() -> list[tuple[Path, str]]:
    """(image, version) of the kernels in /boot whose modules include vcan, newest first."""
    found = []
    for image in sorted(Path("/boot").glob("vmlinuz-*"), reverse=True):
        version = image.name.removeprefix("vmlinuz-")
        can_dir = Path("/lib/modules") / version / "kernel" / "drivers" / "net" / "can"
        if any(can_dir.glob("vcan.ko*")):
            found.append((image, version))
    return found


def find_vm() -> tuple[VmSetup | None, list[str]]:
    """The VM's parts, or None and one line per missing part saying how to get it."""
    missing: list[str] = []
    vng = _venv_bin() / "vng"
    if not os.access(vng, os.X_OK):
        missing.append(
            f"virtme-ng: not in {_venv_bin()} (tools/ensure-deps.sh venv, which installs "
            "hil/requirements.txt)"
        )
    qemu = shutil.which("qemu-system-x86_64")
    if qemu is None:
        missing.append("qemu-system-x86_64: apt-get install qemu-system-x86")
    if shutil.which("busybox") is None:
        missing.append("busybox: apt-get install busybox-static")
    env_kernel = os.environ.get("PM3R_HIL_KERNEL")
    kernel: Path | None = None
    if env_kernel:
        kernel = Path(env_kernel)
        if not kernel.is_file():
            missing.append(f"PM3R_HIL_KERNEL={env_kernel}: no such file")
    else:
        kernels = _kernels()
        if kernels:
            kernel = kernels[0][0]
        else:
            missing.append(
                "a kernel with vcan.ko in /boot and /lib/modules: apt-get install linux-image-amd64"
            )
    if missing or kernel is None or qemu is None:
        return None, missing
    return VmSetup(vng=vng, kernel=kernel, qemu=Path(qemu)), []


def no_bus_message(channel: str, native: NativeVerdict, missing: Sequence[str]) -> str:
    """What to install or run when neither a native bus nor the VM can be had."""
    lines = [
        f"no CAN bus for {channel}: native: {native.reason}; the VM lacks:",
        *(f"  - {m}" for m in missing),
        "Install the VM's parts with (as root):",
        "  tools/ensure-deps.sh apt hil && tools/ensure-deps.sh venv",
        f"  (Debian packages: {' '.join(VM_PACKAGES)}; virtme-ng from hil/requirements.txt)",
        "or, on a kernel with CAN support:",
        f"  sudo modprobe vcan && sudo ip link add dev {channel} type vcan"
        f" && sudo ip link set {channel} mtu {CAN_FD_MTU} up",
    ]
    return "\n".join(lines)


def project_env() -> dict[str, str]:
    """The project's own settings of this shell (PM3R_*), what a VmJob takes into the guest;
    nothing else of the environment goes in."""
    return {k: v for k, v in os.environ.items() if k.startswith("PM3R_")}


def vm_script(
    channels: str | Sequence[str], argv: Sequence[str], cwd: Path, env: Mapping[str, str]
) -> str:
    """The guest's shell command: each vcan up (the drives' bus, and the plant's for a closed
    loop), then argv in cwd with env (its status is the VM's)."""
    names = [channels] if isinstance(channels, str) else list(dict.fromkeys(channels))
    steps = ["modprobe vcan"]
    for channel in names:
        check_channel_name(channel)
        steps += [
            f"ip link add dev {channel} type vcan",
            f"ip link set {channel} mtu {CAN_FD_MTU}",
            f"ip link set up {channel}",
        ]
    assignments = [f"{k}={v}" for k, v in sorted({**env, IN_VM_ENV: "1"}.items())]
    steps += [f"cd {shlex.quote(str(cwd))}", "exec env " + shlex.join([*assignments, *argv])]
    return " && ".join(steps)


def vm_command(
    setup: VmSetup,
    script: str,
    rwdirs: Sequence[Path],
    cpus: int = 2,
    memory: str = "2G",
) -> list[str]:
    """The vng command line (docs/testbed.md's, with the rwdirs this run writes to)."""
    argv = [str(setup.vng), "--disable-kvm", "--cpus", str(cpus), "--memory", memory]
    for d in rwdirs:
        argv += ["--rwdir", str(d)]
    argv += ["--user", "root", "--run", str(setup.kernel), "--exec", script]
    return argv


@dataclass(frozen=True)
class VmJob:
    """One command to run in the VM.

    argv[0] must be an absolute path: the guest's PATH is not this shell's. rwdirs are the only
    places the guest can write to that outlive it (created first). env is set for the command
    (with IN_VM_ENV=1); cwd defaults to the current folder, seen read-only in the guest.
    """

    argv: Sequence[str]
    channel: str = "vcan0"
    extra_channels: Sequence[str] = ()  # more interfaces, e.g. the plant's PLANT_CHANNEL
    rwdirs: Sequence[Path] = ()
    timeout_s: float = 600.0  # the command's own time; the boot is allowed for on top
    cwd: Path | None = None
    env: Mapping[str, str] | None = None
    # Where the guest's output goes here: stdout when it is the command's output (pm3r-hil vm),
    # stderr when it is only messages (pm3r-hil run's exchange, whose table comes after).
    to_stderr: bool = False


def run_in_vm(setup: VmSetup, job: VmJob) -> int:
    """Boots the VM, runs the job inside (output passed through), returns its exit status.

    On timeout the VM is killed and BusError raised.
    """
    if not job.argv or not Path(job.argv[0]).is_absolute():
        raise BusError(f"{job.argv[:1]}: the VM needs an absolute path (its PATH is not ours)")
    for d in job.rwdirs:
        d.mkdir(parents=True, exist_ok=True)
    here = (job.cwd or Path.cwd()).resolve()
    script = vm_script([job.channel, *job.extra_channels], job.argv, here, job.env or {})
    command = vm_command(setup, script, [d.resolve() for d in job.rwdirs])
    # vng runs virtme-run and friends by name: put the venv's bin first on PATH.
    child_env = {**os.environ, "PATH": f"{_venv_bin()}{os.pathsep}{os.environ.get('PATH', '')}"}
    limit = job.timeout_s + VM_BOOT_ALLOWANCE_S
    # Its own session, so that a timeout kills QEMU with it (and nothing else). Its output comes
    # through a pipe and is copied to ours: QEMU handed our stdout itself reopens it and, where
    # that is a file (a CI log), truncates everything written to it before.
    proc = subprocess.Popen(
        command,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=child_env,
        cwd=here,
        start_new_session=True,
    )
    sink = sys.stderr if job.to_stderr else sys.stdout
    pump = threading.Thread(target=_copy_output, args=(proc, sink.buffer), daemon=True)
    pump.start()
    try:
        status = proc.wait(timeout=limit)
        pump.join(timeout=5.0)
        return status
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise BusError(f"the VM did not finish within {limit:.0f} s; killed") from None
    except KeyboardInterrupt:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait()
        raise


def _copy_output(proc: subprocess.Popen[bytes], out: BinaryIO) -> None:
    """Copies the VM's output to out as it comes."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    while chunk := os.read(fd, 65536):
        out.write(chunk)
        out.flush()


def in_vm() -> bool:
    """Whether this process runs inside a VM started by run_in_vm."""
    return os.environ.get(IN_VM_ENV) == "1"
