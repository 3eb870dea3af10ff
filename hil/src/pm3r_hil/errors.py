"""The one base class of every error pm3r_hil raises on purpose: `except Pm3rHilError` catches
all of them (a bad file, a bus that cannot be had, a run that cannot be made) and nothing else.
Each subclass also derives from the builtin class it always was (ValueError, RuntimeError), so
that code catching those still does."""

from __future__ import annotations


class Pm3rHilError(Exception):
    """An input, setup or run that cannot work; the message says why."""
