"""Where the HIL runs find a SocketCAN bus: native vcan, or a User-mode Linux guest that has one.

Native first: a CAN interface of that name that is up (ARPHRD_CAN in /sys/class/net), or, as root
on a kernel with the vcan module, one created here (`modprobe vcan`, `ip link add ... type vcan`,
mtu 72 for CAN FD, up). Otherwise a guest (docs/testbed.md): Debian's User-mode Linux
(`linux.uml`, a Linux kernel that runs as an ordinary host process, no emulator; its modules
include vcan.ko and can-raw.ko) boots with this machine's / as its root through hostfs, read-only;
the folders the caller names (the run's output) are mounted read-write over themselves, /tmp and
the like are tmpfs. The command given runs inside, after the same vcan set-up, with its exit
status handed back (through a file in the guest's private folder, build/uml/).

Nothing here is specific to one command: `pm3r-hil run` re-runs its exchange inside the guest, and
the HIL test suite runs one pytest session inside one guest.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Final

from pm3r_hil.errors import Pm3rHilError

ARPHRD_CAN: Final = 280  # include/uapi/linux/if_arp.h: the link type of every CAN interface
IFF_UP: Final = 0x1
CAN_FD_MTU: Final = 72  # bytes: struct canfd_frame
# An interface name: at most IFNAMSIZ - 1 = 15 characters, nothing the shell would read.
_CHANNEL_RE: Final = re.compile(r"[A-Za-z0-9_.-]{1,15}")

#: Debian packages the guest needs (tools/ensure-deps.sh group "hil") and what each provides.
VM_PACKAGES: Final = {
    "user-mode-linux": "linux.uml, a Linux kernel run as a process, and its modules (vcan.ko)",
}
UML_KERNEL: Final = "linux.uml"
UML_MODULES: Final = Path("/usr/lib/uml/modules")  # one folder per release, as the package has it
# Seconds allowed for the guest's boot and power-off on top of a command's own time limit: they
# take 2 to 4 s on these machines with the other core busy (docs/testbed.md).
VM_BOOT_ALLOWANCE_S: Final = 30.0
# The guest's memory: UML takes it from a host tmpfs file as it is touched, not all at boot.
GUEST_MEMORY: Final = "2G"
# Throw-away folders in the guest (tmpfs); everything else of the host's / is read-only there.
GUEST_TMPFS: Final = ("/tmp", "/var/tmp", "/dev/shm", "/run")
# The job's private folder (the init, the status) in the guest, mounted read-write under /run.
GUEST_PRIVATE: Final = "/run/pm3r-guest"
# The command's environment besides the project's (PM3R_*): what a shell there needs.
GUEST_BASE_ENV: Final = {
    "PATH": "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
    "HOME": "/tmp",
    "LANG": "C.UTF-8",
    "TERM": "dumb",  # the console is a tty; no colours or cursor moves into a log
}
# Where UML's own files go (uml_dir; default: uml_base()).
UML_DIR_ENV: Final = "PM3R_UML_DIR"
# What UML itself prints on every boot and power-off (not the guest's): the lines starting so are
# left out of the output.
_UML_NOISE: Final = (
    b"SELinux: ",
    b"mmapper_init - find_iomem failed",
    b"Failed to initialize ubd device 0 ",
    b"sysrq: Power Off",
    b"reboot: Power down",
)
# The plant's own bus in a closed-loop run (pm3r-plant's and pm3r-drive's default), raised
# beside the drives' wherever a bus is provisioned.
PLANT_CHANNEL: Final = "vcan1"
# The environment variable that tells a process it runs inside the guest this module started.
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
    """What a guest boot needs, all found."""

    kernel: Path  # linux.uml: User-mode Linux, a Linux kernel that runs as a host process
    modules: Path  # its modules, /usr/lib/uml/modules/VERSION (vcan.ko, can-raw.ko, can-gw.ko)


def _kernel_version(kernel: Path) -> str | None:
    """The release `linux.uml --version` prints (its first line, e.g. 6.1.176)."""
    code, text = _run_quiet([str(kernel), "--version"])
    first = text.splitlines()[0].strip() if text else ""
    return first if code == 0 and re.fullmatch(r"[0-9][0-9A-Za-z.+~_-]*", first) else None


def find_vm() -> tuple[VmSetup | None, list[str]]:
    """The guest's parts, or None and one line per missing part saying how to get it."""
    found = shutil.which(UML_KERNEL)
    if found is None:
        return None, [f"{UML_KERNEL}: apt-get install user-mode-linux"]
    kernel = Path(found)
    version = _kernel_version(kernel)
    if version is None:
        return None, [f"{kernel} --version did not name its release: reinstall user-mode-linux"]
    modules = UML_MODULES / version
    if not any((modules / "kernel" / "drivers" / "net" / "can").glob("vcan.ko*")):
        return None, [
            f"{modules}: no vcan.ko for {kernel}'s release {version} "
            "(apt-get install --reinstall user-mode-linux)"
        ]
    return VmSetup(kernel=kernel, modules=modules), []


def no_bus_message(channel: str, native: NativeVerdict, missing: Sequence[str]) -> str:
    """What to install or run when neither a native bus nor the guest can be had."""
    lines = [
        f"no CAN bus for {channel}: native: {native.reason}; the guest lacks:",
        *(f"  - {m}" for m in missing),
        "Install the guest's parts with (as root):",
        "  tools/ensure-deps.sh apt hil",
        f"  (Debian packages: {' '.join(VM_PACKAGES)})",
        "or, on a kernel with CAN support:",
        f"  sudo modprobe vcan && sudo ip link add dev {channel} type vcan"
        f" && sudo ip link set {channel} mtu {CAN_FD_MTU} up",
    ]
    return "\n".join(lines)


def project_env() -> dict[str, str]:
    """The project's own settings of this shell (PM3R_*), what a VmJob takes into the guest;
    nothing else of the environment goes in."""
    return {k: v for k, v in os.environ.items() if k.startswith("PM3R_")}


def _hostfs_path(path: Path) -> str:
    # mount(8) splits -o at commas, and the init script is line-based.
    text = str(path)
    if not path.is_absolute() or any(c in text for c in ",\n\r"):
        raise BusError(f"{text}: the guest can share only absolute paths without , or newlines")
    return text


@dataclass(frozen=True)
class VmJob:
    """One command to run in the guest.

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


def vm_script(setup: VmSetup, job: VmJob, private: Path) -> str:
    """The guest's init, a /bin/sh script run as PID 1 (the root is the host's / read-only).

    It mounts what processes need (proc, sysfs, devtmpfs, devpts, a tmpfs on each of
    GUEST_TMPFS), the kernel's modules (hostfs of setup.modules, read-only, at
    /lib/modules/VERSION), the job's private folder read-write at GUEST_PRIVATE and each rwdir
    read-write over itself; raises each vcan (the drives' bus, and the plant's for a closed
    loop); runs argv in cwd with env only (plus IN_VM_ENV=1 and GUEST_BASE_ENV), its standard
    input closed; writes its exit status to GUEST_PRIVATE/status; unmounts the shared folders
    (their writes are on the host's disk once umount returns) and powers off."""
    names = list(dict.fromkeys([job.channel, *job.extra_channels]))
    for channel in names:
        check_channel_name(channel)
    q = shlex.quote
    modules = f"/lib/modules/{q(setup.modules.name)}"
    shared = [_hostfs_path(d.resolve()) for d in dict.fromkeys(job.rwdirs)]
    cwd = (job.cwd or Path.cwd()).resolve()
    # A working folder under one of the guest's tmpfs (a checkout in /tmp, as a CI's
    # `mktemp -d` clone is) would be hidden there by the throw-away /tmp: it is shared read-only
    # at its own path, before the rwdirs below it are mounted read-write over themselves.
    hidden = [_hostfs_path(cwd)] if any(cwd.is_relative_to(d) for d in GUEST_TMPFS) else []
    env = {**GUEST_BASE_ENV, **(job.env or {}), IN_VM_ENV: "1"}
    lines = [
        "#!/bin/sh",
        "# pm3r's guest init (pm3r_hil.testbed.guest.vm_script), run as PID 1 by linux.uml.",
        # Power off at once (sysrq o); init must not return (the kernel would panic), so wait.
        "off() { echo o > /proc/sysrq-trigger; while :; do sleep 1; done; }",
        'die() { echo "pm3r guest: $*" >&2; off; }',
        "mount -t proc proc /proc",
        "mount -t sysfs sysfs /sys",
        "mountpoint -q /dev || mount -t devtmpfs devtmpfs /dev",
        "mkdir -p /dev/pts /dev/shm",
        "mount -t devpts devpts /dev/pts",
        "ln -sf /proc/self/fd /dev/fd && ln -sf fd/0 /dev/stdin",
        "ln -sf fd/1 /dev/stdout && ln -sf fd/2 /dev/stderr",
        *(f"mount -t tmpfs -o mode=1777 tmpfs {d}" for d in GUEST_TMPFS),
        "mount -t tmpfs -o mode=755 tmpfs /lib/modules",
        f"mkdir -p {modules} {GUEST_PRIVATE}",
        f"mount -t hostfs -o ro,{q(_hostfs_path(setup.modules))} hostfs {modules}",
        f"mount -t hostfs -o {q(_hostfs_path(private))} hostfs {GUEST_PRIVATE}"
        f" || die 'cannot mount {GUEST_PRIVATE}'",
        *(
            f"mkdir -p {q(d)} && mount -t hostfs -o ro,{q(d)} hostfs {q(d)}"
            f" || die cannot mount {q(d)}"
            for d in hidden
        ),
        # A folder under one of the tmpfs (pytest's under /tmp) needs its mount point made there.
        *(
            f"mkdir -p {q(d)} && mount -t hostfs -o {q(d)} hostfs {q(d)} || die cannot mount {q(d)}"
            for d in shared
        ),
        # The console is a tty: no CR before each LF in what comes out.
        "stty -onlcr 2>/dev/null",
        "ip link set up lo",
        "modprobe vcan",
    ]
    for channel in names:
        lines += [
            f"ip link add dev {channel} type vcan",
            f"ip link set {channel} mtu {CAN_FD_MTU}",
            f"ip link set up {channel}",
        ]
    assignments = [f"{k}={v}" for k, v in sorted(env.items())]
    lines += [
        f"cd {q(str(cwd))} && env -i {shlex.join([*assignments, *job.argv])} </dev/null",
        f"echo $? > {GUEST_PRIVATE}/status",
        "sync",
        *(f"umount {q(d)} 2>/dev/null" for d in reversed([*hidden, *shared])),
        f"umount {GUEST_PRIVATE}",
        "off",
    ]
    return "\n".join(lines) + "\n"


def vm_command(setup: VmSetup, init: Path, uml_dir: Path, memory: str = GUEST_MEMORY) -> list[str]:
    """The linux.uml command line: the host's / as the root (hostfs, read-only), init the job's
    script, UML's own files in uml_dir, the console (con0) on standard output and nothing read
    from standard input (docs/testbed.md)."""
    return [
        str(setup.kernel),
        f"mem={memory}",
        "root=/dev/root",
        "rootfstype=hostfs",
        "rootflags=/",
        "ro",
        "quiet",
        f"init={init}",
        f"uml_dir={uml_dir}",
        "con=null",
        "con0=null,fd:1",
    ]


def uml_base() -> Path:
    """Where each guest's private folder goes: $PM3R_UML_DIR, else build/uml of the source tree
    this package runs from, else pm3r-uml in the temporary folder (never the home folder's
    ~/.uml, UML's default)."""
    env = os.environ.get(UML_DIR_ENV)
    if env:
        return Path(env).absolute()
    top = Path(__file__).resolve().parents[4]
    if (top / "Makefile").is_file() and (top / "hil" / "hil.mk").is_file():
        return top / "build" / "uml"
    return Path(tempfile.gettempdir()) / "pm3r-uml"


def run_in_vm(setup: VmSetup, job: VmJob) -> int:
    """Boots the guest, runs the job inside (output passed through), returns its exit status.

    On timeout every process of the guest is killed and BusError raised; BusError too when the
    guest ends without the command's status (its output says why).
    """
    if not job.argv or not Path(job.argv[0]).is_absolute():
        raise BusError(f"{job.argv[:1]}: the guest needs an absolute path (its PATH is not ours)")
    for d in job.rwdirs:
        _hostfs_path(d.resolve())
        d.mkdir(parents=True, exist_ok=True)
    here = (job.cwd or Path.cwd()).resolve()
    base = uml_base()
    base.mkdir(parents=True, exist_ok=True)
    private = Path(tempfile.mkdtemp(prefix="guest-", dir=base))
    try:
        init = private / "init"
        init.write_text(vm_script(setup, job, private))
        init.chmod(0o755)
        command = vm_command(setup, init, private)
        status = _boot(command, job, here)
        try:
            return int((private / "status").read_text().strip())
        except (OSError, ValueError):
            raise BusError(
                f"the guest ended (linux.uml status {status}) without the command's exit "
                "status; its output above says why"
            ) from None
    finally:
        shutil.rmtree(private, ignore_errors=True)


def _boot(command: Sequence[str], job: VmJob, here: Path) -> int:
    """Runs linux.uml to its end (or the job's limit, boot allowed for) and returns its status."""
    limit = job.timeout_s + VM_BOOT_ALLOWANCE_S
    # Its own session: UML is a process per guest address space plus helpers, all in the process
    # group of the first, so a timeout kills the whole guest with one killpg (and nothing else).
    # Its output comes through a pipe and is copied to ours without UML's own boot messages.
    proc = subprocess.Popen(
        command,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=here,
        start_new_session=True,
    )
    sink = sys.stderr if job.to_stderr else sys.stdout
    pump = threading.Thread(target=_copy_output, args=(proc, sink.buffer), daemon=True)
    pump.start()
    deadline = time.monotonic() + limit
    try:
        with _signals_raise():
            # Waited for without reaping (WNOWAIT): while the first process is a zombie, its
            # group cannot be another's, so the killpg below reaches only what is left of it.
            while os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None:
                if time.monotonic() > deadline:
                    raise BusError(f"the guest did not finish within {limit:.0f} s; killed")
                time.sleep(0.05)
    finally:
        _kill_guest(proc)
        pump.join(timeout=5.0)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode is not None
    return proc.returncode


@contextlib.contextmanager
def _signals_raise() -> Iterator[None]:
    """SIGTERM and SIGHUP raise BusError while the guest runs, so that a caller that is told to
    stop takes its guest with it (the guest is in a session of its own and would otherwise run
    on to its time limit). Only the main thread can have signal handlers; elsewhere, nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, _frame: object) -> None:
        raise BusError(f"{signal.Signals(signum).name} received: the guest was killed")

    previous = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _kill_guest(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL to every process of the guest (its process group), then the first one reaped."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _copy_output(proc: subprocess.Popen[bytes], out: BinaryIO) -> None:
    """Copies the guest's console to out as it comes, without UML's own lines (_UML_NOISE).

    A line is held back only while it may still be one of those; the rest of a line (pytest's
    progress dots, a prompt) goes through at once."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    held = b""  # the start of a line that may yet be one of UML's
    passing = False  # a part of the current line was written: the rest follows as it comes
    while chunk := os.read(fd, 65536):
        kept = []
        for piece in chunk.splitlines(keepends=True):
            complete = piece.endswith(b"\n")
            if passing:
                kept.append(piece)
            else:
                held += piece
                if complete:
                    if not held.startswith(_UML_NOISE):
                        kept.append(held)
                    held = b""
                elif not any(n.startswith(held) or held.startswith(n) for n in _UML_NOISE):
                    kept.append(held)
                    held, passing = b"", True
            if complete:
                passing = False
        if kept:
            out.write(b"".join(kept))
            out.flush()
    if held and not held.startswith(_UML_NOISE):
        out.write(held)
        out.flush()


def in_vm() -> bool:
    """Whether this process runs inside a guest started by run_in_vm."""
    return os.environ.get(IN_VM_ENV) == "1"
