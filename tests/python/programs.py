"""The programs the tests run, and one way to run them: the source tree's folders and default
machine; pm3r-ref, whose path and default machine `make test-python` passes in PM3R_REF_CLI and
PM3R_REF_PARAMS (the tests that need it are skipped with that reason without them); the
package's modules and the tools under the suite's own interpreter, and the tools as modules."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import pytest

TOP = Path(__file__).resolve().parents[2]
DEFAULT_MACHINE = TOP / "host" / "params" / "default.json"
REF_CLI = os.environ.get("PM3R_REF_CLI", "")
REF_PARAMS = os.environ.get("PM3R_REF_PARAMS", "")

needs_ref_cli = pytest.mark.skipif(
    not (REF_CLI and REF_PARAMS), reason="PM3R_REF_CLI / PM3R_REF_PARAMS not set (run via make)"
)


def run(
    argv: Sequence[str | Path], timeout: float | None = None
) -> subprocess.CompletedProcess[str]:
    """argv run to its end, its output captured as text; its status is the caller's to judge."""
    return subprocess.run(
        [str(a) for a in argv], capture_output=True, text=True, check=False, timeout=timeout
    )


def run_ok(
    argv: Sequence[str | Path], timeout: float | None = None
) -> subprocess.CompletedProcess[str]:
    """run(argv), which must exit 0 (else the test fails with its stderr)."""
    done = run(argv, timeout)
    assert done.returncode == 0, done.stderr
    return done


def ref_cli(*args: str | Path, timeout: float | None = None) -> subprocess.CompletedProcess[str]:
    """pm3r-ref with args."""
    return run([REF_CLI, *args], timeout)


def module(name: str, *args: str | Path) -> list[str | Path]:
    """The command line of `python -m name args` under this interpreter."""
    return [sys.executable, "-m", name, *args]


def tool(name: str, *args: str | Path) -> list[str | Path]:
    """The command line of tools/name with args under this interpreter."""
    return [sys.executable, TOP / "tools" / name, *args]


def load_tool(name: str) -> ModuleType:
    """tools/name.py, or a module of a package under tools/ (bench.goals), as a module (the
    tools import each other by their bare names)."""
    if name in sys.modules:
        return sys.modules[name]
    tools = str(TOP / "tools")
    if tools not in sys.path:
        sys.path.insert(0, tools)
    if "." in name:
        return importlib.import_module(name)
    spec = importlib.util.spec_from_file_location(name, TOP / "tools" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
