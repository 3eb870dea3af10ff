"""The User-mode Linux guest of pm3r_hil.testbed.guest, booted for real (about 3 s a boot).

What the guest promises its callers (docs/testbed.md): the host's files read-only except the
folders named and a throw-away /tmp; the command's exit status back; standard input closed; and
a time limit that ends the guest and every process of it. Needs `linux.uml` (the hil dependency
group, which make test-python installs): without it these tests fail, they are not skipped.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pm3r_hil.testbed import guest
from pm3r_hil.testbed.guest import (
    GUEST_PRIVATE,
    UML_DIR_ENV,
    BusError,
    VmJob,
    VmSetup,
    find_vm,
    run_in_vm,
)

TOP = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def setup() -> VmSetup:
    found, missing = find_vm()
    if found is None:
        pytest.fail("no guest: " + "; ".join(missing))
    return found


def _guest_processes(uml_dir: Path) -> list[int]:
    """Host processes whose command line names uml_dir (every process of that guest does)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if str(uml_dir).encode() in cmdline and b"linux.uml" in cmdline:
            found.append(int(entry.name))
    return found


def test_writes_go_only_to_the_named_folders_and_the_status_comes_back(
    setup: VmSetup,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capfd: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "out"
    monkeypatch.setenv(UML_DIR_ENV, str(tmp_path / "uml"))
    # Outside out: this tree, /etc and /usr each refuse a write, and so does tmp_path: the
    # guest's working folder, under /tmp, is the host's, shared read-only (a checkout in /tmp
    # must be seen there); the rest of /tmp is the guest's own tmpfs; stdin reads nothing. Each
    # result goes to out, then status 7.
    script = (
        'for d in "$1" /etc /usr "$2"; do '
        '  if touch "$d/guest-wrote-here" 2>/dev/null; then echo "$d: written"; '
        '  else echo "$d: refused"; fi; '
        "done > out/writes; "
        "echo t > /tmp/scratch && cat /tmp/scratch > out/tmp; "
        "cat host-file > out/host-file; wc -c > out/stdin; "
        'echo "$PM3R_PROBE" > out/env; pwd > out/pwd; '
        "echo to-stdout; echo to-stderr >&2; exit 7"
    )
    job = VmJob(
        ["/bin/sh", "-c", script, "sh", str(TOP), str(tmp_path)],
        rwdirs=[out],
        cwd=tmp_path,
        env={"PM3R_PROBE": "carried in", UML_DIR_ENV: str(tmp_path / "uml")},
        timeout_s=60.0,
    )
    # tmp_path is the guest's cwd; relative "out" is the rwdir below it.
    (tmp_path / "host-file").write_text("seen\n")
    assert run_in_vm(setup, job) == 7
    writes = (out / "writes").read_text().splitlines()
    assert writes == [f"{TOP}: refused", "/etc: refused", "/usr: refused", f"{tmp_path}: refused"]
    assert (out / "host-file").read_text() == "seen\n"
    assert not (TOP / "guest-wrote-here").exists()
    assert not (tmp_path / "guest-wrote-here").exists()
    assert (out / "tmp").read_text() == "t\n"
    assert (out / "stdin").read_text().strip() == "0"
    assert (out / "env").read_text() == "carried in\n"
    assert (out / "pwd").read_text() == f"{tmp_path}\n"
    captured = capfd.readouterr()
    # The guest's console comes out on stdout (the job's default), without UML's boot lines.
    assert "to-stdout" in captured.out
    assert "to-stderr" in captured.out
    assert "SELinux" not in captured.out + captured.err
    # The guest's private folder (UML's uml_dir among it) is gone afterwards.
    assert list((tmp_path / "uml").iterdir()) == []


def test_a_failing_command_fails_and_its_output_goes_where_the_job_says(
    setup: VmSetup,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capfd: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv(UML_DIR_ENV, str(tmp_path / "uml"))
    job = VmJob(["/bin/sh", "-c", "echo no such thing; /bin/false"], to_stderr=True, timeout_s=60.0)
    assert run_in_vm(setup, job) == 1
    captured = capfd.readouterr()
    assert "no such thing" in captured.err
    assert "no such thing" not in captured.out


def test_a_command_that_hangs_is_cut_and_nothing_of_the_guest_remains(
    setup: VmSetup, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    base = tmp_path / "uml"
    monkeypatch.setenv(UML_DIR_ENV, str(base))
    # The command says it started (and where UML keeps its files: the umid folder in the job's
    # private folder, which is in base, not ~/.uml), then hangs with a child beside it.
    script = f"ls -d {GUEST_PRIVATE}/*/ > {out}/umid; sleep 1000 & sleep 1000; echo never"
    # 13 s in all (the boot's allowance cut from 30 s): enough for a boot on a busy machine.
    monkeypatch.setattr(guest, "VM_BOOT_ALLOWANCE_S", 3.0)
    job = VmJob(["/bin/sh", "-c", script], rwdirs=[out], timeout_s=10.0)
    started = time.monotonic()
    with pytest.raises(BusError, match="did not finish"):
        run_in_vm(setup, job)
    took = time.monotonic() - started
    assert (out / "umid").is_file(), "the guest was killed before the command started"
    umid = Path((out / "umid").read_text().strip())
    assert umid.parent == Path(GUEST_PRIVATE)
    assert not (Path("~/.uml").expanduser() / umid.name).exists()
    assert _guest_processes(base) == []
    assert list(base.iterdir()) == []
    assert 13.0 <= took < 13.0 + 5.0


def test_a_caller_told_to_stop_takes_its_guest_with_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    base = tmp_path / "uml"
    # pm3r-hil vm in a process of its own, its guest hanging; then SIGTERM to that process.
    caller = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pm3r_hil",
            "vm",
            "--channel",
            "vcan0",
            "--rwdir",
            str(out),
            "--",
            "/bin/sh",
            "-c",
            f"touch {out}/started; sleep 1000",
        ],
        env={**os.environ, UML_DIR_ENV: str(base)},
        stdin=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not (out / "started").exists():
            assert caller.poll() is None, "pm3r-hil vm ended before its command started"
            assert time.monotonic() < deadline, "the guest's command did not start in 60 s"
            time.sleep(0.1)
        assert _guest_processes(base) != []
        caller.send_signal(signal.SIGTERM)
        assert caller.wait(timeout=10.0) == 1  # BusError: the guest was killed
    finally:
        caller.kill()
        caller.wait()
    assert _guest_processes(base) == []
    assert list(base.iterdir()) == []
