"""`pip install ./hil` into a fresh venv gives a working pm3r-hil: its dependencies come along
(declared in hil/pyproject.toml, within hil/requirements.txt's pins), the DBC and the default
machine come along as package data, and what is not package data (the reference library,
pm3r-drive) is asked for by option or variable with an error that says so.

Offline: the venv (tests/conftest.py, installed_hil) sees nothing of the project venv, and pip
takes the dependencies from the wheels `make deps` downloads into build/wheels. Every command
runs from a folder outside the source tree. tests/hil/test_installed.py runs the installed
pm3r-hil on a bus."""

from __future__ import annotations

import ast
import importlib.metadata
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from pm3r_hil.model.reference import default_library_path

TOP = Path(__file__).resolve().parents[2]
LIB = default_library_path()


# A command of the fresh venv (tests/conftest.py's run_installed).
Run = Callable[..., subprocess.CompletedProcess[str]]


@pytest.fixture(scope="module")
def installed(installed_hil: Path) -> Path:
    """The fresh venv's folder, pm3r-hil installed in it."""
    return installed_hil


def test_installed_package_is_not_the_source_tree(installed: Path, run_installed: Run) -> None:
    code = (
        "import pm3r_hil, pm3r_hil.locations as l; print(pm3r_hil.__file__); print(l.source_tree())"
    )
    done = run_installed(installed, "python", "-c", code)
    assert done.returncode == 0, done.stderr
    module, tree = done.stdout.split()
    assert Path(module).is_relative_to(installed)
    assert tree == "None"
    data = Path(module).parent / "data"
    for name, source in (
        ("pm3r.dbc", TOP / "firmware" / "protocol" / "pm3r.dbc"),
        ("default.json", TOP / "host" / "params" / "default.json"),
        ("goals.toml", TOP / "hil" / "src" / "pm3r_hil" / "data" / "goals.toml"),
    ):
        assert not (data / name).is_symlink()
        assert (data / name).read_bytes() == source.read_bytes()


def test_help_runs(run_installed: Run, tmp_path: Path) -> None:
    done = run_installed(tmp_path, "pm3r-hil", "--help")
    assert done.returncode == 0, done.stderr
    assert "run" in done.stdout and "compare" in done.stdout
    done = run_installed(tmp_path, "pm3r-hil", "compare", "--help")
    assert done.returncode == 0, done.stderr
    assert "--interface" in done.stdout and "--ref-lib" in done.stdout


def test_missing_reference_library_names_its_option(run_installed: Run, tmp_path: Path) -> None:
    argv = ["run", "--bus", "native", "--out", str(tmp_path / "o")]
    done = run_installed(tmp_path, "pm3r-hil", *argv)
    assert done.returncode == 3
    assert "give --ref-lib or set PM3R_REF_LIB" in done.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not LIB.is_file(), reason="reference library not built (make host)")
def test_run_plans_from_package_data(run_installed: Run, tmp_path: Path) -> None:
    # With the library given, the run loads the default machine and the DBC from the package
    # and plans the trajectory; it stops at the drive program, which only a source tree has.
    argv = ["run", "--bus", "native", "--duration", "0.01", "--ref-lib", str(LIB)]
    done = run_installed(tmp_path, "pm3r-hil", *argv, "--out", str(tmp_path / "o"))
    assert done.returncode == 3, done.stderr
    assert "no pm3r-drive: give --drive or set PM3R_DRIVE" in done.stderr
    assert not (tmp_path / "o").exists()


def test_dependencies_come_from_the_fresh_venv(installed: Path, run_installed: Run) -> None:
    # What the bridge imports at run time resolves inside the fresh venv, and nothing of the
    # project venv is on its path.
    code = (
        "import sys, can, cantools, numpy, matplotlib; "
        "print(*(m.__file__ for m in (can, cantools, numpy, matplotlib))); print(*sys.path)"
    )
    done = run_installed(installed, "python", "-c", code)
    assert done.returncode == 0, done.stderr
    modules, path = done.stdout.splitlines()
    assert all(Path(m).is_relative_to(installed) for m in modules.split()), modules
    project_venv = Path(sys.prefix).resolve()
    assert not any(Path(p).resolve().is_relative_to(project_venv) for p in path.split() if p)


def _third_party_imports() -> set[str]:
    """The top-level modules pm3r_hil imports that are neither its own nor the standard
    library's."""
    names: set[str] = set()
    for file in (TOP / "hil" / "src" / "pm3r_hil").rglob("*.py"):
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"pm3r_hil", "__future__"}


def _pins() -> dict[str, str]:
    pins = {}
    for line in (TOP / "hil" / "requirements.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name.strip().lower().replace("_", "-")] = version.strip()
    return pins


def test_every_import_is_declared_within_the_pins() -> None:
    # The check that the install above makes at run time, for every module: each third-party
    # import belongs to a declared dependency, and each declared range holds the venv's pin.
    project = tomllib.loads((TOP / "hil" / "pyproject.toml").read_text())["project"]
    declared = {Requirement(r).name.lower(): Requirement(r) for r in project["dependencies"]}
    dists = importlib.metadata.packages_distributions()
    imports = _third_party_imports()
    assert {"can", "cantools", "numpy", "matplotlib"} <= imports
    for module in sorted(imports):
        names = {d.lower() for d in dists.get(module, [])}
        assert names & declared.keys(), f"pm3r_hil imports {module} ({names}): not declared"
    pins = _pins()
    for name, req in declared.items():
        assert name in pins, f"{name}: declared but not pinned in hil/requirements.txt"
        assert req.specifier.contains(pins[name]), f"{name}: pin {pins[name]} not in {req}"
