"""The robot I/O contract: what a Buzz script may ask of its body, and what it sees.

One table, used by every host of PyBuzz -- :class:`pybuzz.CommHub` and
``pybuzz swarm`` (kinematic bodies), the fabric experiment and
:class:`pybuzz.GroundStation` (real or emulated vehicles) -- so that a script
means the same thing wherever it runs.  ``docs/hooks.md`` is its
user-facing description.

**Hooks** (:data:`HOOKS`): host functions registered in every robot's VM.  A
hook validates its arguments in C (a wrong count or a non-number stops the
script with an error at the call, e.g. ``goto(1): expected 2 or 3
numbers``) and records the call; after the step the host turns the step's
calls into :class:`Command` records and acts on them.  Hooks return nil.

**Frames and units**, the same everywhere:

* distances in the hub's length unit (metres unless ``CommHub(unit=...)``),
  time in seconds, angles in radians;
* *relative* commands (``goto``, ``set_velocity``/``velocity``) are in the
  robot's own frame: x forward, y left (the world frame rotated by the
  robot's yaw about z), z up -- the frame of ``neighbors`` bearings;
* *absolute* commands (``goto_abs``, ``navigation``) and ``pose`` are in the
  world frame (right-handed, z up).

**Sensors** (:data:`SENSOR_GLOBALS`), refreshed before every ``step()``:
``pose = {.position = {.x, .y, .z, .altitude}, .orientation = {.yaw, .pitch,
.roll}, .velocity = {.x, .y, .z}}`` (``pose`` is nil while the robot's
position is unknown, e.g. a lost motion-capture marker), ``flying`` and
``armed`` (1 or 0).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Iterable, List, Sequence, Tuple

__all__ = ["HookSpec", "Command", "HOOKS", "HOOK_NAMES", "SENSOR_GLOBALS", "hook_spec",
           "commands"]


@dataclass(frozen=True)
class HookSpec:
    """One hook of the contract.

    ``counts``: the accepted argument counts (every argument a number);
    ``aliases``: other names the same hook is registered under (ROSBuzz,
    ARGoS); ``frame``: ``"robot"``, ``"world"`` or ``""`` (no geometry).
    """

    name: str
    counts: Tuple[int, ...]
    aliases: Tuple[str, ...] = ()
    frame: str = ""
    summary: str = ""

    @property
    def mask(self) -> int:
        """The accepted counts as a bit mask (bit n: n arguments)."""
        m = 0
        for c in self.counts:
            m |= 1 << c
        return m


#: The hooks, in registration order (which fixes their string ids).
HOOKS: Tuple[HookSpec, ...] = (
    HookSpec("takeoff", (0, 1), ("uav_takeoff",), "",
             "takeoff([h]): take off to height h (default 1.0), world z"),
    HookSpec("land", (0,), ("uav_land",), "", "land(): descend and stop the motors"),
    HookSpec("goto", (2, 3), ("uav_moveto",), "robot",
             "goto(dx, dy[, dz]): go to the point offset from the current position"),
    HookSpec("goto_abs", (3, 4), ("uav_goto",), "world",
             "goto_abs(x, y, z[, yaw]): go to an absolute position"),
    HookSpec("navigation", (3, 4), (), "world",
             "navigation(x, y, z[, yaw]): hold an absolute position setpoint"),
    HookSpec("set_velocity", (2, 3, 4), ("velocity", "uav_setvelocity"), "robot",
             "set_velocity(vx, vy[, vz[, yaw_rate]]): fly at this velocity"),
    HookSpec("hover", (0,), (), "", "hover(): hold the current position"),
    HookSpec("arm", (0,), ("uav_arm",), "", "arm(): arm the motors"),
    HookSpec("disarm", (0,), ("uav_disarm",), "", "disarm(): disarm (refused when airborne)"),
)

_BY_NAME: Dict[str, HookSpec] = {}
for _h in HOOKS:
    _BY_NAME[_h.name] = _h
    for _a in _h.aliases:
        _BY_NAME[_a] = _h
del _h

#: Every name a VM gets: ``(called name, canonical name, accepted-count mask)``.
HOOK_NAMES: Tuple[Tuple[str, str, int], ...] = tuple(
    (called, h.name, h.mask) for h in HOOKS for called in (h.name, *h.aliases))

#: The globals a host refreshes before every step.
SENSOR_GLOBALS: Tuple[str, ...] = ("pose", "flying", "armed")


def hook_spec(name: str) -> HookSpec:
    """The :class:`HookSpec` of a hook name or alias (``KeyError`` if none)."""
    return _BY_NAME[name]


@dataclass(frozen=True)
class Command:
    """One recorded hook call: canonical ``name`` and its arguments as floats
    (in the frame and unit of :data:`HOOKS`)."""

    name: str
    args: Tuple[float, ...]


def commands(calls: Iterable[Tuple[str, Sequence[Any]]]) -> List[Command]:
    """The :class:`Command` records of one robot's hook calls (``CommHub.outputs``
    rows); calls of hooks outside the contract are left out."""
    out = []
    for name, args in calls:
        spec = _BY_NAME.get(name)
        if spec is None:
            continue
        out.append(Command(spec.name, tuple(float(a) for a in args)))
    return out
