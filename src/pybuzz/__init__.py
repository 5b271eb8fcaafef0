"""PyBuzz: the Buzz swarm language for Python ground stations.

Write a behaviour once in Buzz, test it on N emulated robots, fly the same
script on Crazyflies or MAVLink vehicles.

>>> import pybuzz
>>> vm = pybuzz.BuzzVM(robot_id=3, script='x = 6 * 7')
>>> vm.globals["x"]
42
"""
from __future__ import annotations

from typing import Any

from .errors import *  # noqa: F401,F403
from .errors import __all__ as _errors_all

__version__ = "0.1.0"

# The C extension is imported lazily so that pure-Python parts (the compiler)
# work in a source tree that has not been built yet.
_LAZY = {
    "BuzzVM": ("pybuzz._bvm", "BuzzVM"),
    "BuzzTable": ("pybuzz._bvm", "BuzzTable"),
    "BuzzClosure": ("pybuzz._bvm", "BuzzClosure"),
    "BuzzModule": ("pybuzz._bvm", "BuzzModule"),
    "load_module": ("pybuzz.loader", "load_module"),
    "Command": ("pybuzz.robot", "Command"),
    "HookSpec": ("pybuzz.robot", "HookSpec"),
    "HOOKS": ("pybuzz.robot", "HOOKS"),
    "CommHub": ("pybuzz.hub", "CommHub"),
    "ChannelModel": ("pybuzz.hub", "ChannelModel"),
    "GroundStation": ("pybuzz.groundstation", "GroundStation"),
    "compile_source": ("pybuzz.compiler", "compile_source"),
    "compile_file": ("pybuzz.compiler", "compile_file"),
    "sweep": ("pybuzz.sweep", "_self"),  # the package; calling it runs pybuzz.sweep.sweep()
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(mod), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pybuzz' has no attribute {name!r}")


__all__ = ["__version__", *_errors_all, *_LAZY]
