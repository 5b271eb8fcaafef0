"""The Buzz-facing UAV hooks of ``docs/hooks.md``, registered on each VM.

A hook does not talk to the vehicle: it validates its arguments and
*records* the request (:class:`Command`) in the robot's
:class:`HookRecorder`.  After each ``step()`` the ground station takes the
step's commands (:meth:`HookRecorder.take`) and turns them into setpoints
through its safety filter; that is the only way a script acts on a vehicle.
A link error therefore never surfaces inside a hook: the script keeps its
state and the ground station deals with the vehicle.

Before every step :func:`publish_state` refreshes the script's view of its
own vehicle: ``pose = {.position = {.x, .y, .z, .altitude}, .orientation =
{.yaw, .pitch, .roll}, .velocity = {.x, .y, .z}}``, ``flying`` and
``armed`` (1 / 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

__all__ = ["Command", "HookRecorder", "HOOKS", "ALIASES", "register_hooks", "publish_state",
           "check_args"]

#: canonical hook name -> accepted argument counts
HOOKS: Dict[str, Tuple[int, ...]] = {
    "takeoff": (0, 1),
    "land": (0,),
    "goto": (2, 3),
    "goto_abs": (3, 4),
    "navigation": (3, 4),
    "set_velocity": (3, 4),
    "hover": (0,),
    "arm": (0,),
    "disarm": (0,),
}

#: alias -> canonical name (ROSBuzz / Spiri names)
ALIASES: Dict[str, str] = {
    "uav_takeoff": "takeoff",
    "uav_land": "land",
    "uav_moveto": "goto",
    "uav_goto": "goto_abs",
    "uav_setvelocity": "set_velocity",
    "uav_arm": "arm",
    "uav_disarm": "disarm",
}


@dataclass(frozen=True)
class Command:
    """One recorded hook call: canonical ``name`` and float arguments."""

    name: str
    args: Tuple[float, ...]


def _counts_text(counts: Sequence[int]) -> str:
    if len(counts) == 1:
        return str(counts[0])
    return " or ".join(str(c) for c in counts)


def check_args(called: str, counts: Sequence[int], args: Sequence[Any]) -> Tuple[float, ...]:
    """Validate a hook's arguments; return them as floats.

    Raises ``ValueError("goto: expected 2 or 3 numbers, got 1")`` for a wrong
    count and ``ValueError("goto: argument 2 is not a number (string)")`` for
    a non-number (Buzz integers and floats are numbers).
    """
    if len(args) not in counts:
        raise ValueError(f"{called}: expected {_counts_text(counts)} "
                         f"number{'' if tuple(counts) == (1,) else 's'}, got {len(args)}")
    out = []
    for i, a in enumerate(args, 1):
        if isinstance(a, bool) or not isinstance(a, (int, float)):
            raise ValueError(f"{called}: argument {i} is not a number ({_buzz_type(a)})")
        f = float(a)
        if not math.isfinite(f):
            raise ValueError(f"{called}: argument {i} is not finite")
        out.append(f)
    return tuple(out)


def _buzz_type(a: Any) -> str:
    if a is None:
        return "nil"
    if isinstance(a, str):
        return "string"
    if callable(a):
        return "closure"
    if hasattr(a, "keys"):
        return "table"
    return type(a).__name__


class HookRecorder:
    """Collects the hook calls of one robot during a step."""

    def __init__(self) -> None:
        self.calls: List[Command] = []
        #: every command ever recorded (bounded), for inspection and tests
        self.history: List[Command] = []
        self.max_history = 1000

    def record(self, name: str, args: Tuple[float, ...]) -> None:
        cmd = Command(name, args)
        self.calls.append(cmd)
        self.history.append(cmd)
        if len(self.history) > self.max_history:
            del self.history[: self.max_history // 2]

    def take(self) -> List[Command]:
        """The commands recorded since the last call, in call order."""
        out, self.calls = self.calls, []
        return out

    def hook(self, called: str, canonical: str) -> Callable[..., None]:
        counts = HOOKS[canonical]

        def fn(*args: Any) -> None:
            self.record(canonical, check_args(called, counts, args))
            return None

        fn.__name__ = called
        return fn


def register_hooks(vm: Any, recorder: HookRecorder, *, aliases: bool = True,
                   skip: Sequence[str] = ()) -> List[str]:
    """Register every hook (and alias) of :data:`HOOKS` in ``vm``; return the names.

    Names the script already defines as globals, and names in ``skip``, are
    left alone (a script's own ``goto`` wins, as with the hub's hooks).
    """
    names: List[Tuple[str, str]] = [(n, n) for n in HOOKS]
    if aliases:
        names += list(ALIASES.items())
    done = []
    glob = vm.globals if vm.bytecode is not None else {}
    for called, canonical in names:
        if called in skip or glob.get(called) is not None:
            continue
        vm.register(called, recorder.hook(called, canonical))
        done.append(called)
    return done


def publish_state(vm: Any, position: Sequence[float], yaw: float = 0.0,
                  velocity: Optional[Sequence[float]] = None, *, flying: bool = False,
                  armed: bool = False, pitch: float = 0.0, roll: float = 0.0) -> None:
    """Set the ``pose``, ``flying`` and ``armed`` globals of ``vm`` (docs/hooks.md)."""
    x, y, z = (float(c) for c in position)
    vx, vy, vz = (float(c) for c in velocity) if velocity is not None else (0.0, 0.0, 0.0)
    g = vm.globals
    g["pose"] = {
        "position": {"x": x, "y": y, "z": z, "altitude": z},
        "orientation": {"yaw": float(yaw), "pitch": float(pitch), "roll": float(roll)},
        "velocity": {"x": vx, "y": vy, "z": vz},
    }
    g["flying"] = 1 if flying else 0
    g["armed"] = 1 if armed else 0
