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

# The C extension and the subpackages are imported lazily, on first use, so
# that ``import pybuzz`` is quick and pure-Python parts (the compiler) work
# in a source tree that has not been built yet.
_LAZY = {
    # the VM
    "BuzzVM": ("pybuzz._bvm", "BuzzVM"),
    "BuzzModule": ("pybuzz._bvm", "BuzzModule"),
    "BuzzTable": ("pybuzz._bvm", "BuzzTable"),
    "BuzzClosure": ("pybuzz._bvm", "BuzzClosure"),
    "BuzzUserdata": ("pybuzz._bvm", "BuzzUserdata"),
    "BuzzGlobals": ("pybuzz._bvm", "BuzzGlobals"),
    "load_module": ("pybuzz.loader", "load_module"),
    "compile_source": ("pybuzz.compiler", "compile_source"),
    "compile_file": ("pybuzz.compiler", "compile_file"),
    # the robot I/O contract
    "Command": ("pybuzz.robot", "Command"),
    "HookSpec": ("pybuzz.robot", "HookSpec"),
    "HOOKS": ("pybuzz.robot", "HOOKS"),
    # many robots
    "CommHub": ("pybuzz.hub", "CommHub"),
    "ChannelModel": ("pybuzz.hub", "ChannelModel"),
    "HubStats": ("pybuzz.hub", "HubStats"),
    "RobotError": ("pybuzz.hub", "RobotError"),
    # flying
    "GroundStation": ("pybuzz.groundstation", "GroundStation"),
    "GroundStationError": ("pybuzz.groundstation", "GroundStationError"),
    "FlightReport": ("pybuzz.groundstation", "FlightReport"),
    "VehicleStatus": ("pybuzz.groundstation", "VehicleStatus"),
    "SafetyConfig": ("pybuzz.groundstation", "SafetyConfig"),
    "Link": ("pybuzz.links", "Link"),
    "LinkError": ("pybuzz.links", "LinkError"),
    # studies: run_sweep(config, client=None, out=...) runs a sweep file
    "run_sweep": ("pybuzz.sweep.runner", "sweep"),
    # subpackages
    "sweep": ("pybuzz.sweep", None),
    "physics": ("pybuzz.physics", None),
    "analysis": ("pybuzz.analysis", None),
    "experiments": ("pybuzz.experiments", None),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        module = importlib.import_module(mod)
        value = module if attr is None else getattr(module, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pybuzz' has no attribute {name!r}")


__all__ = ["__version__", *_errors_all, *_LAZY]


def __dir__() -> list[str]:
    """The public names (the lazy ones too), for tab completion."""
    return sorted(__all__)
