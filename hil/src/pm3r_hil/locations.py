"""Where the programs and libraries pm3r_hil drives are: the reference library, pm3r-drive,
pm3r-plant, pm3r-ref. Each comes from its option or its PM3R_* variable; where neither is given
and this package runs from a pm3r source tree (an editable install, `make`), from that tree's
build/ folder; an installed package has no such tree, and a missing location is then an error
that names the option and the variable. The DBC and the default machine are package data
(pm3r_hil.can.protocol.package_data), never looked up here."""

from __future__ import annotations

import os
from collections.abc import Sequence
from functools import cache
from pathlib import Path

from pm3r_hil.errors import Pm3rHilError

# What marks the top folder of a pm3r source tree (this package's own pyproject beside the
# firmware's DBC).
_TREE_MARKERS = ("hil/pyproject.toml", "firmware/protocol/pm3r.dbc")


class LocationError(Pm3rHilError, FileNotFoundError):
    """A program or library that was not given and has no default here."""


@cache
def source_tree() -> Path | None:
    """The pm3r source tree this package is running from, or None for an installed copy."""
    for folder in Path(__file__).resolve().parents:
        if all((folder / marker).is_file() for marker in _TREE_MARKERS):
            return folder
    return None


def built(variable: str, option: str, candidates: Sequence[str], make: str) -> Path:
    """$variable if set; else the first of the source tree's build paths (candidates, relative
    to its top) that exists, the first if none does (the caller says what to build); without a
    source tree, LocationError naming option and variable."""
    env = os.environ.get(variable)
    if env:
        return Path(env)
    top = source_tree()
    if top is None:
        raise LocationError(
            f"no {Path(candidates[0]).name}: give {option} or set {variable} (pm3r-hil is "
            f"installed outside a pm3r source tree, whose `make {make}` builds it)"
        )
    paths = [top / c for c in candidates]
    return next((p for p in paths if p.is_file()), paths[0])


def default_drive_path() -> Path:
    """$PM3R_DRIVE, else the source tree's pm3r-drive where its make targets put it (the
    first found)."""
    candidates = ("build/fw-host/pm3r-drive", "build/drive/pm3r-drive", "build/firmware/pm3r-drive")
    return built("PM3R_DRIVE", "--drive", candidates, "drive")


def default_plant_path() -> Path:
    """$PM3R_PLANT, else the source tree's build/host/pm3r-plant (make plant)."""
    return built("PM3R_PLANT", "--plant", ("build/host/pm3r-plant",), "plant")
