"""Where PyBuzz finds the files it ships."""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["scripts_dir", "script"]

_PKG = Path(__file__).resolve().parent


def scripts_dir() -> Path:
    """The directory of the Buzz controllers shipped with PyBuzz.

    ``$PYBUZZ_SCRIPTS_DIR`` if set; else the installed ``pybuzz/buzz_scripts``;
    else, in a source checkout, the repository's ``buzz_scripts/``.
    """
    env = os.environ.get("PYBUZZ_SCRIPTS_DIR")
    if env:
        return Path(env)
    installed = _PKG / "buzz_scripts"
    if installed.is_dir():
        return installed
    return _PKG.parents[1] / "buzz_scripts"


def script(name: str) -> Path:
    """Path of a shipped Buzz script, e.g. ``script("spring_damper.bzz")``."""
    return scripts_dir() / name
