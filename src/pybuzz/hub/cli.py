"""``pybuzz swarm``: run a Buzz script on N emulated robots.

::

    pybuzz swarm SCRIPT [--robots 50] [--steps 500] [--range 1.5]
                 [--layout grid|random|line] [--spacing S] [--seed 1]
                 [--save traj.npz|traj.csv] [--unit m|cm] [--dt 0.1]
                 [--max-speed 0.5] [--loss P] [--latency L] [--packet-size BYTES]
                 [--budget N] [--watchdog S]
                 [--range-noise M] [--bearing-noise RAD] [--no-progress]

Robots get ids 0..N-1 and a simple kinematic body (:class:`Kinematics`): a
holonomic point that keeps its heading (yaw 0, so its frame is the world
frame), driven by the hooks of the robot I/O contract (docs/hooks.md) as a
vehicle would be: ``goto(dx, dy[, dz])`` and ``set_velocity`` /
``velocity(vx, vy[, vz])`` in the robot frame and the hub's distance unit
(``--unit``), ``goto_abs``, ``takeoff``, ``land``, ``hover``...; at most
``--max-speed`` m/s.  ``pose`` (with ``velocity``), ``flying`` and
``armed`` are published before every step.

Each robot's ``log`` lines are printed prefixed with ``[R<id>] ``; a progress
bar (tqdm) goes to standard error,
and so do failures and a summary.  Exit status: 0, or 1 if a robot failed.

The module exposes :func:`add_parser` (registers the sub-command on an
``argparse`` sub-parsers object, with ``func=run``) and :func:`run`.
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
from typing import Any, Iterable, Optional, Sequence, TextIO

import numpy as np
from numpy.typing import NDArray

__all__ = ["add_parser", "run", "main", "Kinematics", "layout_positions"]

logger = logging.getLogger("pybuzz.hub.cli")

LAYOUTS = ("grid", "random", "line")


def layout_positions(n: int, layout: str, spacing: float,
                     rng: np.random.Generator, altitude: float = 0.0) -> NDArray[np.float64]:
    """Initial positions (n, 3) in metres.

    ``grid``: ceil(sqrt(n)) columns, ``spacing`` apart; ``line``: along x;
    ``random``: uniform in a square of side ``spacing * sqrt(n)`` (same
    density as the grid).
    """
    pos = np.zeros((n, 3))
    if layout == "grid":
        cols = max(1, math.ceil(math.sqrt(n)))
        k = np.arange(n)
        pos[:, 0] = (k % cols) * spacing
        pos[:, 1] = (k // cols) * spacing
    elif layout == "line":
        pos[:, 0] = np.arange(n) * spacing
    elif layout == "random":
        side = spacing * math.sqrt(max(n, 1))
        pos[:, :2] = rng.uniform(0.0, side, (n, 2))
    else:
        raise ValueError(f"unknown layout {layout!r} (expected one of {', '.join(LAYOUTS)})")
    pos[:, 2] = altitude
    return pos


class Kinematics:
    """Holonomic point robots that obey the robot I/O contract (:mod:`pybuzz.robot`).

    Each robot keeps its heading (yaw 0: its frame is the world frame) and
    moves at most ``max_speed`` m/s.  Commands, the last of a step winning:
    ``goto(dx, dy[, dz])`` / ``set_velocity(vx, vy[, vz])`` (alias
    ``velocity``) in the robot frame and the hub's distance unit (as
    ``neighbors`` reports it); ``goto_abs`` / ``navigation`` to a world
    position in metres (as ``pose`` reports it); ``hover`` stops;
    ``takeoff([h])`` climbs to ``h`` m (default 1.0) and ``land`` descends to
    the ground (``flying`` is 1 from take-off until landed); ``arm`` /
    ``disarm`` set ``armed``.  A target is kept until reached or replaced.
    """

    def __init__(self, positions: NDArray[np.float64], *, dt: float, max_speed: float,
                 scale: float) -> None:
        self.pos = np.array(positions, dtype=np.float64)
        n = self.pos.shape[0]
        self.dt = float(dt)
        self.max_speed = float(max_speed)
        self.scale = float(scale)           # hub unit per metre
        self.target = np.full((n, 3), np.nan)
        self.vel = np.zeros((n, 3))
        self.last_vel = np.zeros((n, 3))    # velocity of the last advance (pose.velocity)
        #: flying, armed of every robot (the sensor globals)
        self.status = np.zeros((n, 2))

    def command(self, k: int, commands: Iterable[Any]) -> None:
        """Apply robot k's :class:`~pybuzz.robot.Command` records of this step."""
        for c in commands:
            a = c.args
            if c.name == "goto":
                vec = np.array([a[0], a[1], a[2] if len(a) > 2 else 0.0]) / self.scale
                self.target[k] = self.pos[k] + vec
                self.vel[k] = 0.0
            elif c.name in ("goto_abs", "navigation"):
                self.target[k] = a[:3]
                self.vel[k] = 0.0
            elif c.name == "set_velocity":
                self.target[k] = np.nan
                self.vel[k] = np.array([a[0], a[1], a[2] if len(a) > 2 else 0.0]) / self.scale
            elif c.name == "hover":
                self.target[k] = np.nan
                self.vel[k] = 0.0
            elif c.name == "takeoff":
                self.target[k] = (self.pos[k, 0], self.pos[k, 1], a[0] if a else 1.0)
                self.vel[k] = 0.0
                self.status[k] = (1.0, 1.0)
            elif c.name == "land":
                self.target[k] = (self.pos[k, 0], self.pos[k, 1], 0.0)
                self.vel[k] = 0.0
            elif c.name == "arm":
                self.status[k, 1] = 1.0
            elif c.name == "disarm" and not self.status[k, 0]:
                self.status[k, 1] = 0.0

    def advance(self) -> None:
        """Move every robot by one time step."""
        before = self.pos.copy()
        reach = self.max_speed * self.dt
        has_target = ~np.isnan(self.target[:, 0])
        if has_target.any():
            d = self.target[has_target] - self.pos[has_target]
            norm = np.linalg.norm(d, axis=1)
            f = np.where(norm > reach, reach / np.maximum(norm, 1e-12), 1.0)
            self.pos[has_target] += d * f[:, None]
            arrived = np.flatnonzero(has_target)[norm <= reach]
            self.target[arrived] = np.nan
        speed = np.linalg.norm(self.vel, axis=1)
        f = np.where(speed > self.max_speed, self.max_speed / np.maximum(speed, 1e-12), 1.0)
        self.pos += self.vel * f[:, None] * self.dt
        landed = (self.status[:, 0] != 0) & (self.pos[:, 2] <= 1e-9) & \
            np.isnan(self.target[:, 0]) & (self.vel[:, 2] <= 0)
        self.status[landed, 0] = 0.0
        self.last_vel = (self.pos - before) / self.dt


class _Progress:
    """A tqdm progress bar on ``stream`` (nothing when disabled)."""

    def __init__(self, total: int, enabled: bool, stream: TextIO) -> None:
        from tqdm import tqdm

        self.bar: Any = tqdm(total=total, unit="step", file=stream, leave=False) if enabled else None

    def update(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def add_parser(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]"
               ) -> argparse.ArgumentParser:
    """Register ``swarm`` on an argparse sub-parsers object (``func=run``)."""
    p = subparsers.add_parser(
        "swarm", help="run a script on N emulated robots",
        description="Run a Buzz script on N emulated robots with an emulated radio "
                    "(pybuzz.CommHub) and simple kinematic bodies moved by goto/velocity.")
    p.add_argument("script", help="the .bzz script (or .bo module)")
    p.add_argument("-n", "--robots", type=int, default=50, help="number of robots (ids 0..N-1)")
    p.add_argument("-s", "--steps", type=int, default=500, help="control steps")
    p.add_argument("-r", "--range", type=float, default=1.5, dest="comm_range",
                   help="communication range in metres")
    p.add_argument("--layout", choices=LAYOUTS, default="grid", help="initial placement")
    p.add_argument("--spacing", type=float, default=None,
                   help="distance between robots of the layout (default: 0.8 x range)")
    p.add_argument("--altitude", type=float, default=0.0, help="z of every robot (metres)")
    p.add_argument("--seed", type=int, default=1,
                   help="seed of the layout, the channel and the robots' math.rng")
    p.add_argument("--save", metavar="FILE", help="write the trajectories (.npz or .csv)")
    p.add_argument("--unit", choices=("m", "cm", "mm"), default="m",
                   help="distance unit seen by the scripts (cm for simulator scripts)")
    p.add_argument("--dt", type=float, default=0.1, help="seconds per control step")
    p.add_argument("--max-speed", type=float, default=0.5, help="m/s")
    p.add_argument("--loss", type=float, default=0.0, help="packet loss probability")
    p.add_argument("--latency", type=int, default=0, help="extra steps in transit")
    p.add_argument("--packet-size", type=int, default=None, metavar="BYTES",
                   help="radio packet size per robot and step (default: unlimited)")
    p.add_argument("--budget", type=int, default=10_000_000, metavar="N",
                   help="instructions each robot's VM may run per call (0: unlimited; "
                        "default 10000000): a runaway robot fails, the others go on")
    p.add_argument("--watchdog", type=float, default=0.5, metavar="S",
                   help="wall time (s) a robot's call may take (0: unlimited; default 0.5)")
    p.add_argument("--range-noise", type=float, default=0.0, help="metres (std)")
    p.add_argument("--bearing-noise", type=float, default=0.0, help="radians (std)")
    p.add_argument("-I", "--include", action="append", default=[], metavar="DIR",
                   help="directory searched by include (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def _save(path: str, traj: NDArray[np.float64], ids: Sequence[int], dt: float) -> None:
    if path.endswith(".csv"):
        with open(path, "w", encoding="utf-8") as f:
            f.write("step,time,robot,x,y,z\n")
            for t in range(traj.shape[0]):
                for k, rid in enumerate(ids):
                    x, y, z = traj[t, k]
                    f.write(f"{t},{t * dt:.6g},{rid},{x:.9g},{y:.9g},{z:.9g}\n")
    else:
        np.savez_compressed(path, positions=traj, ids=np.asarray(ids, dtype=np.int64),
                            dt=np.float64(dt))


def run(args: argparse.Namespace, *, stdout: Optional[TextIO] = None,
        stderr: Optional[TextIO] = None) -> int:
    """Execute ``pybuzz swarm`` with parsed arguments; returns the exit status."""
    from .channel import ChannelModel

    out = stdout if stdout is not None else sys.stdout
    err = stderr if stderr is not None else sys.stderr
    if args.robots < 1 or args.steps < 0:
        err.write("pybuzz swarm: --robots must be >= 1 and --steps >= 0\n")
        return 2
    if args.save and not args.save.endswith((".npz", ".csv")):
        err.write("pybuzz swarm: --save needs a .npz or .csv file name\n")
        return 2
    rng = np.random.default_rng(args.seed)
    spacing = args.spacing if args.spacing is not None else 0.8 * args.comm_range
    pos0 = layout_positions(args.robots, args.layout, spacing, rng, args.altitude)
    channel = ChannelModel(loss=args.loss, latency=args.latency, budget=args.packet_size,
                           range_noise=args.range_noise, bearing_noise=args.bearing_noise,
                           seed=args.seed)

    def log(rid: int, line: str) -> None:
        out.write(f"[R{rid}] {line}\n")

    # robot failures and oversized messages: once each, on our stderr
    hub_log = logging.getLogger("pybuzz.hub")
    handler = logging.StreamHandler(err)
    handler.setFormatter(logging.Formatter("%(message)s"))
    old_propagate = hub_log.propagate
    hub_log.addHandler(handler)
    hub_log.propagate = False
    try:
        return _simulate(args, channel, pos0, rng, log, out, err)
    finally:
        hub_log.removeHandler(handler)
        hub_log.propagate = old_propagate


def _simulate(args: argparse.Namespace, channel: Any, pos0: NDArray[np.float64],
              rng: np.random.Generator, log: Any, out: TextIO, err: TextIO) -> int:
    from .commhub import CommHub
    from .geometry import UNITS

    hub = CommHub(comm_range=args.comm_range, channel=channel, unit=args.unit, log=log,
                  budget=args.budget or None, watchdog=args.watchdog or None)
    seeds = rng.integers(0, 65536, args.robots)
    include = list(args.include) if args.include else None
    module = hub._module_for(args.script, include)
    for rid in range(args.robots):
        hub.spawn([rid], module, seed=int(seeds[rid]))
    body = Kinematics(pos0, dt=args.dt, max_speed=args.max_speed, scale=UNITS[args.unit])
    traj = np.empty((args.steps + 1, args.robots, 3))
    traj[0] = body.pos
    progress = _Progress(args.steps, not args.no_progress, err)
    try:
        for t in range(args.steps):
            hub.step(body.pos, velocities=body.last_vel, status=body.status)
            for k, rid in enumerate(hub.ids):
                cmds = hub.commands(rid)
                if cmds:
                    body.command(k, cmds)
            body.advance()
            traj[t + 1] = body.pos
            progress.update()
    finally:
        progress.close()
        out.flush()
    if args.save:
        _save(args.save, traj, hub.ids, args.dt)
    tot = hub.totals
    err.write(f"pybuzz swarm: {args.robots} robots, {args.steps} steps, "
              f"{len(hub.errors)} failed; messages sent {tot.sent}, delivered "
              f"{tot.delivered}, dropped {tot.dropped}, oversized {tot.oversized}\n")
    hub.close()
    return 1 if hub.errors else 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Stand-alone entry point: ``python -m pybuzz.hub.cli SCRIPT ...``."""
    from ..errors import BuzzError

    parser = argparse.ArgumentParser(prog="pybuzz")
    sub = parser.add_subparsers(dest="command")
    sub.required = True
    add_parser(sub)
    args = parser.parse_args(["swarm", *(sys.argv[1:] if argv is None else argv)])
    try:
        return run(args)
    except BuzzError as exc:
        sys.stderr.write(f"{exc}\n")
        return 1
    except OSError as exc:
        sys.stderr.write(f"pybuzz swarm: {exc}\n")
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
