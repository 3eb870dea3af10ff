"""`pip install ./hil` into a fresh venv gives a working pm3r-hil: the DBC and the default machine
come along as package data, and what is not package data (the reference library, pm3r-drive) is
asked for by option or variable with an error that says so.

Offline and in a few seconds: the venv is made without pip, sees the project venv's packages
(numpy, python-can, cantools, setuptools as the build backend) through a .pth file, and the
project venv's pip installs a copy of hil/ (its data links resolved) into it with --no-deps
--no-build-isolation --no-index. Every command runs from a folder outside the source tree."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from pm3r_hil.reference import default_library_path

TOP = Path(__file__).resolve().parents[2]
LIB = default_library_path()


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fresh venv's folder, pm3r-hil installed in it."""
    work = tmp_path_factory.mktemp("install")
    source = work / "hil"
    shutil.copytree(
        TOP / "hil",
        source,
        ignore=shutil.ignore_patterns("*.egg-info", "__pycache__", "build"),
    )
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(site, "project_venv.pth").write_text(sysconfig.get_path("purelib") + "\n")
    pip = [sys.executable, "-m", "pip", "--python", str(python), "--disable-pip-version-check"]
    done = subprocess.run(
        [*pip, "install", "-q", "--no-deps", "--no-build-isolation", "--no-index", str(source)],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return venv


def _run(venv: Path, cwd: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PM3R_")}
    return subprocess.run(
        [str(venv / "bin" / "pm3r-hil"), *argv],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        env=env,
        timeout=120,
    )


def test_installed_package_is_not_the_source_tree(installed: Path) -> None:
    done = subprocess.run(
        [
            installed / "bin" / "python",
            "-c",
            "import pm3r_hil, pm3r_hil.locations as l; print(pm3r_hil.__file__); "
            "print(l.source_tree())",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=installed,
    )
    module, tree = done.stdout.split()
    assert Path(module).is_relative_to(installed)
    assert tree == "None"
    data = Path(module).parent / "data"
    for name, source in (
        ("pm3r.dbc", TOP / "firmware" / "protocol" / "pm3r.dbc"),
        ("default.json", TOP / "host" / "params" / "default.json"),
    ):
        assert not (data / name).is_symlink()
        assert (data / name).read_bytes() == source.read_bytes()


def test_help_runs(installed: Path, tmp_path: Path) -> None:
    done = _run(installed, tmp_path, "--help")
    assert done.returncode == 0, done.stderr
    assert "run" in done.stdout and "compare" in done.stdout
    done = _run(installed, tmp_path, "compare", "--help")
    assert done.returncode == 0, done.stderr
    assert "--interface" in done.stdout and "--ref-lib" in done.stdout


def test_missing_reference_library_names_its_option(installed: Path, tmp_path: Path) -> None:
    done = _run(installed, tmp_path, "run", "--bus", "native", "--out", str(tmp_path / "o"))
    assert done.returncode == 3
    assert "give --ref-lib or set PM3R_REF_LIB" in done.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not LIB.is_file(), reason="reference library not built (make host)")
def test_run_plans_from_package_data(installed: Path, tmp_path: Path) -> None:
    # With the library given, the run loads the default machine and the DBC from the package
    # and plans the trajectory; it stops at the drive program, which only a source tree has.
    argv = ["run", "--bus", "native", "--duration", "0.01", "--ref-lib", str(LIB)]
    done = _run(installed, tmp_path, *argv, "--out", str(tmp_path / "o"))
    assert done.returncode == 3, done.stderr
    assert "no pm3r-drive: give --drive or set PM3R_DRIVE" in done.stderr
    assert not (tmp_path / "o").exists()
