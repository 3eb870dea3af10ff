"""Every exception class pm3r_hil defines derives from the one base, Pm3rHilError, and none has
the name of a builtin (a module's `ReferenceError` would hide Python's own)."""

from __future__ import annotations

import builtins
import importlib
import inspect
import pkgutil

import pm3r_hil
from pm3r_hil.errors import Pm3rHilError


def _defined_exceptions() -> list[type[BaseException]]:
    found = []
    for info in pkgutil.walk_packages(pm3r_hil.__path__, "pm3r_hil."):
        if info.name.endswith(".__main__"):
            continue
        module = importlib.import_module(info.name)
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == module.__name__:
                found.append(obj)
    return found


def test_one_base_and_no_builtin_names() -> None:
    classes = _defined_exceptions()
    names = {c.__name__ for c in classes}
    # The ones the package has always raised, so that a module dropped from the walk fails.
    assert {"RunError", "ProtocolError", "ReferenceModelError", "BusError"} <= names
    for cls in classes:
        assert issubclass(cls, Pm3rHilError), cls.__qualname__
        assert not hasattr(builtins, cls.__name__), cls.__qualname__
