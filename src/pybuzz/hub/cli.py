"""``pybuzz swarm``: run a Buzz script on N emulated robots.

::

    pybuzz swarm SCRIPT [--robots 50] [--steps 500] [--range 1.5]
                 [--layout grid|random|line] [--spacing S] [--seed 1]
                 [--save traj.npz|traj.csv] [--report final.csv|final.json]
                 [--globals a,b] [--unit m|cm|mm] [--dt 0.1] [--max-speed 0.5]
                 [--loss P] [--latency L] [--budget BYTES]
                 [--range-noise M] [--bearing-noise RAD] [--no-progress]

Robots get ids 0..N-1 and a simple kinematic body: a holonomic point that
keeps its heading (yaw 0, so its frame is the world frame) and moves in the
XY plane, commanded by two host functions the script may call each step:

* ``goto(x, y)`` -- move towards the point (x, y) given relative to the
  robot, in its frame and in the hub's distance unit (``--unit``), at most
  ``--max-speed`` m/s; the target is kept until reached or replaced;
* ``velocity(vx, vy)`` -- move with this velocity (unit per second, robot
  frame, clipped to ``--max-speed``) until the next command.

The script must define ``init()`` (called once per robot after the top
level) and ``step()`` (called every control step).  Each robot's ``log``
lines are printed prefixed with ``[R<id>] ``; a progress bar (tqdm) goes to
standard error, and so do failures (identical errors of many robots once,
with the list of robots), warnings and the summary: a table of the final
values of the reported globals over the robots.  ``--report`` writes those
values per robot (CSV or JSON); ``--save`` writes the positions, the hook
calls and the log lines of every step.  Exit status: 0, 1 if a robot
failed, 2 on a usage error.

The module exposes :func:`add_parser` (registers the sub-command on an
``argparse`` sub-parsers object, with ``func=run``) and :func:`run`.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from typing import TYPE_CHECKING, Any, Iterable, Optional, Sequence, TextIO

import numpy as np

from ..cliutil import (CommandError, UsageError, check_input_file, check_output_file,
                       float_range, int_range, nonneg_float, nonneg_int, positive_float,
                       positive_int, probability, split_names)

if TYPE_CHECKING:
    from numpy.typing import NDArray

__all__ = ["add_parser", "run", "main", "Kinematics", "layout_positions"]

logger = logging.getLogger("pybuzz.hub.cli")

LAYOUTS = ("grid", "random", "line")


def layout_positions(n: int, layout: str, spacing: float,
                     rng: np.random.Generator, altitude: float = 0.0) -> "NDArray[np.float64]":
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


def _value_text(a: Any) -> str:
    """A hook argument as the script wrote it: ``nil``, ``1``, ``0.5``, ``'s'``, ``table``."""
    if a is None:
        return "nil"
    if isinstance(a, str):
        return repr(a)
    if isinstance(a, float):
        return f"{a:g}"
    if isinstance(a, int):
        return str(a)
    return type(a).__name__


def _call_text(args: tuple[Any, ...]) -> str:
    """``(1, nil)`` for the arguments of a hook call."""
    return "(" + ", ".join(_value_text(a) for a in args) + ")"


class Kinematics:
    """Holonomic point robots driven by the ``goto``/``velocity`` hook calls."""

    def __init__(self, positions: "NDArray[np.float64]", *, dt: float, max_speed: float,
                 scale: float) -> None:
        self.pos = np.array(positions, dtype=np.float64)
        n = self.pos.shape[0]
        self.dt = float(dt)
        self.max_speed = float(max_speed)
        self.scale = float(scale)           # hub unit per metre
        self.target = np.full((n, 3), np.nan)
        self.vel = np.zeros((n, 3))
        #: ignored calls of the current step: message -> robots
        self.bad_calls: dict[str, list[int]] = {}
        self._reported: set[str] = set()

    def command(self, k: int, calls: Iterable[tuple[str, tuple[Any, ...]]],
                robot_id: Optional[int] = None) -> None:
        """Apply robot k's hook calls of this step (the last one wins).  A call
        whose arguments are not 2 or 3 numbers is ignored and noted in
        :attr:`bad_calls` (reported once per step by :meth:`report`)."""
        for name, args in calls:
            nums = [float(a) for a in args[:3] if isinstance(a, (int, float))]
            if len(nums) < 2 or len(nums) != len(args):
                self.bad_calls.setdefault(f"{name}{_call_text(args)}: expected 2 or 3 numbers",
                                          []).append(k if robot_id is None else robot_id)
                continue
            vec = np.zeros(3)
            vec[:2] = nums[:2]
            vec /= self.scale
            if name == "goto":
                self.target[k] = self.pos[k] + vec
                self.vel[k] = 0.0
            elif name == "velocity":
                self.target[k] = np.nan
                self.vel[k] = vec

    def report(self, stream: TextIO, step: int) -> None:
        """Print this step's ignored calls, identical ones once with their robots."""
        for text, rids in self.bad_calls.items():
            if text not in self._reported:
                self._reported.add(text)
                stream.write(f"[{robot_ranges(rids)}] step {step}: {text} (call ignored; "
                             "further ones are not reported)\n")
        self.bad_calls.clear()

    def advance(self) -> None:
        """Move every robot by one time step."""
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
                    "(pybuzz.CommHub) and simple kinematic bodies moved by the hooks "
                    "goto(x, y) and velocity(vx, vy). The script must define init() and "
                    "step(). Prints each robot's log lines, then a summary table of the "
                    "final values of the globals.")
    p.add_argument("script", help="the .bzz script (or .bo module)")
    p.add_argument("-n", "--robots", type=positive_int, default=50,
                   help="number of robots (ids 0..N-1)")
    p.add_argument("-s", "--steps", type=nonneg_int, default=500, help="control steps")
    p.add_argument("-r", "--range", type=positive_float, default=1.5, dest="comm_range",
                   help="communication range in metres")
    p.add_argument("--layout", choices=LAYOUTS, default="grid", help="initial placement")
    p.add_argument("--spacing", type=positive_float, default=None,
                   help="distance between robots of the layout in metres (default: 0.8 x "
                        "the range)")
    p.add_argument("--altitude", type=float_range(), default=0.0,
                   help="z of every robot (metres)")
    p.add_argument("--seed", type=int, default=1,
                   help="seed of the layout, the channel and the robots' math.rng")
    p.add_argument("--save", metavar="FILE",
                   help="write the positions, hook calls and log lines of every step: "
                        "FILE.npz, or FILE.csv (positions) and FILE.events.csv (calls, logs) "
                        "(default: not saved)")
    p.add_argument("--report", metavar="FILE",
                   help="write the final value of the globals of every robot: FILE.csv "
                        "(a row per robot) or FILE.json (default: not written)")
    p.add_argument("--globals", type=split_names, default=None, metavar="NAME,NAME",
                   dest="report_globals",
                   help="globals of the summary and of --report (default: every global "
                        "holding a number or a string, built-ins excepted)")
    p.add_argument("--unit", choices=("m", "cm", "mm"), default="m",
                   help="distance unit seen by the scripts (cm for simulator scripts)")
    p.add_argument("--dt", type=positive_float, default=0.1, help="seconds per control step")
    p.add_argument("--max-speed", type=positive_float, default=0.5, help="m/s")
    p.add_argument("--loss", type=probability, default=0.0, help="packet loss probability")
    p.add_argument("--latency", type=nonneg_int, default=0, help="extra steps in transit")
    p.add_argument("--budget", type=int_range(5), default=None,
                   help="packet size in bytes per step (default: unlimited)")
    p.add_argument("--range-noise", type=nonneg_float, default=0.0, help="metres (std)")
    p.add_argument("--bearing-noise", type=nonneg_float, default=0.0, help="radians (std)")
    p.add_argument("-I", "--include", action="append", default=[], metavar="DIR",
                   help="directory searched by include (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


class Events:
    """What the robots did, step by step: hook calls and log lines."""

    def __init__(self) -> None:
        #: (step, robot id, hook name, arguments)
        self.calls: list[tuple[int, int, str, tuple[Any, ...]]] = []
        #: (step, robot id, line)
        self.logs: list[tuple[int, int, str]] = []


def _json_args(args: tuple[Any, ...]) -> str:
    def plain(v: Any) -> Any:
        if isinstance(v, (int, float, str)) or v is None:
            return v
        if hasattr(v, "to_dict"):
            return {str(k): plain(x) for k, x in v.to_dict().items()}
        return repr(v)

    return json.dumps([plain(a) for a in args])


def _save(path: str, traj: "NDArray[np.float64]", ids: Sequence[int], dt: float,
          events: Optional[Events] = None) -> None:
    ev = events if events is not None else Events()
    if path.endswith(".csv"):
        with open(path, "w", encoding="utf-8") as f:
            f.write("step,time,robot,x,y,z\n")
            for t in range(traj.shape[0]):
                for k, rid in enumerate(ids):
                    x, y, z = traj[t, k]
                    f.write(f"{t},{t * dt:.6g},{rid},{x:.9g},{y:.9g},{z:.9g}\n")
        import csv

        with open(_events_path(path), "w", encoding="utf-8", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(["step", "time", "robot", "kind", "name", "text"])
            rows = [(t, rid, "call", name, _json_args(args)) for t, rid, name, args in ev.calls]
            rows += [(t, rid, "log", "", line) for t, rid, line in ev.logs]
            rows.sort(key=lambda r: (r[0], r[1]))
            for t, rid, kind, name, text in rows:
                w.writerow([t, f"{t * dt:.6g}", rid, kind, name, text])
    else:
        np.savez_compressed(
            path, positions=traj, ids=np.asarray(ids, dtype=np.int64), dt=np.float64(dt),
            call_step=np.asarray([c[0] for c in ev.calls], dtype=np.int64),
            call_robot=np.asarray([c[1] for c in ev.calls], dtype=np.int64),
            call_name=np.asarray([c[2] for c in ev.calls], dtype=str),
            call_args=np.asarray([_json_args(c[3]) for c in ev.calls], dtype=str),
            log_step=np.asarray([e[0] for e in ev.logs], dtype=np.int64),
            log_robot=np.asarray([e[1] for e in ev.logs], dtype=np.int64),
            log_line=np.asarray([e[2] for e in ev.logs], dtype=str))


def _events_path(path: str) -> str:
    return path[:-len(".csv")] + ".events.csv"


def robot_ranges(ids: Iterable[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"R0-R2, R5"``."""
    out: list[str] = []
    run_: list[int] = []
    for i in sorted(set(ids)):
        if run_ and i == run_[-1] + 1:
            run_.append(i)
            continue
        if run_:
            out.append(f"R{run_[0]}" if len(run_) == 1 else f"R{run_[0]}-R{run_[-1]}")
        run_ = [i]
    if run_:
        out.append(f"R{run_[0]}" if len(run_) == 1 else f"R{run_[0]}-R{run_[-1]}")
    return ", ".join(out)


class ErrorReporter:
    """Prints robot failures grouped: identical errors of many robots in one
    step are one line ``[R0-R19] step 1 (step): message``."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.seen = 0

    def flush(self, errors: Sequence[Any]) -> None:
        """Report the errors after the ``seen`` first ones."""
        new = errors[self.seen:]
        self.seen = len(errors)
        groups: dict[tuple[int, str, str], list[int]] = {}
        for e in new:
            groups.setdefault((e.step, e.stage, str(e.error)), []).append(e.robot_id)
        for (step, stage, text), rids in groups.items():
            self.stream.write(f"[{robot_ranges(rids)}] step {step} ({stage}): {text}\n")


class _DropRobotErrors(logging.Filter):
    """Leaves robot failures to :class:`ErrorReporter` (which groups them)."""

    def filter(self, record: logging.LogRecord) -> bool:
        from .commhub import RobotError

        return not (record.args and isinstance(record.args, tuple)
                    and any(isinstance(a, RobotError) for a in record.args))


def _check_args(args: argparse.Namespace) -> None:
    """Every check that needs no work: before anything runs."""
    if args.save:
        if not args.save.endswith((".npz", ".csv")):
            raise UsageError(f"--save {args.save}: needs a .npz or .csv file name")
        check_output_file(args.save, "--save")
        if args.save.endswith(".csv"):
            check_output_file(_events_path(args.save), "--save")
    if args.report:
        if not args.report.endswith((".json", ".csv")):
            raise UsageError(f"--report {args.report}: needs a .csv or .json file name")
        check_output_file(args.report, "--report")
    check_input_file(args.script)


def run(args: argparse.Namespace, *, stdout: Optional[TextIO] = None,
        stderr: Optional[TextIO] = None) -> int:
    """Execute ``pybuzz swarm`` with parsed arguments; returns the exit status."""
    from .channel import ChannelModel

    out = stdout if stdout is not None else sys.stdout
    err = stderr if stderr is not None else sys.stderr
    try:
        _check_args(args)
    except UsageError as exc:
        err.write(f"pybuzz swarm: {exc}\n")
        return 2
    except CommandError as exc:
        err.write(f"pybuzz swarm: {exc}\n")
        return 1
    rng = np.random.default_rng(args.seed)
    spacing = args.spacing if args.spacing is not None else 0.8 * args.comm_range
    pos0 = layout_positions(args.robots, args.layout, spacing, rng, args.altitude)
    channel = ChannelModel(loss=args.loss, latency=args.latency, budget=args.budget,
                           range_noise=args.range_noise, bearing_noise=args.bearing_noise,
                           seed=args.seed)
    events = Events()
    clock = [0]

    def log(rid: int, line: str) -> None:
        out.write(f"[R{rid}] {line}\n")
        events.logs.append((clock[0], rid, line))

    # robot failures (grouped by ErrorReporter) and oversized messages: on our stderr
    hub_log = logging.getLogger("pybuzz.hub")
    handler = logging.StreamHandler(err)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.addFilter(_DropRobotErrors())
    old_propagate = hub_log.propagate
    hub_log.addHandler(handler)
    hub_log.propagate = False
    try:
        return _simulate(args, channel, pos0, rng, log, out, err, events, clock)
    finally:
        hub_log.removeHandler(handler)
        hub_log.propagate = old_propagate


def _script_bytes(path: str, include: Optional[list[str]]) -> bytes:
    if path.endswith(".bo"):
        with open(path, "rb") as f:
            return f.read()
    from ..compiler import compile_file

    return compile_file(path, include_path=include)


def _warn_undefined(bytecode: bytes, provided: Iterable[str], err: TextIO) -> None:
    from ..compiler.lint import undefined_calls

    try:
        found = undefined_calls(bytecode, set(provided))
    except Exception:  # noqa: BLE001 - a lint problem never stops a run
        logger.debug("undefined-call check failed", exc_info=True)
        return
    for u in found:
        err.write(f"pybuzz swarm: {u}\n")


def _scalar(v: Any) -> bool:
    return isinstance(v, (int, float, str)) and not isinstance(v, bool)


def final_globals(hub: Any, names: Optional[Sequence[str]], builtin: Iterable[str]
                  ) -> tuple[list[str], list[dict[str, Any]]]:
    """The reported global names and, per robot, ``{"robot": id, name: value}``.

    Without ``names``: every global that holds a number or a string in some
    robot, except the built-ins (``builtin``)."""
    skip = set(builtin) | {"id"}
    rows: list[dict[str, Any]] = []
    found: dict[str, None] = {}
    for rid, vm in zip(hub.ids, hub.vms):
        g = vm.globals
        row: dict[str, Any] = {"robot": rid}
        if names is None:
            for k in g.keys():
                if isinstance(k, str) and k not in skip:
                    v = g[k]
                    if _scalar(v):
                        row[k] = v
                        found[k] = None
        else:
            for k in names:
                v = g.get(k)
                row[k] = v if _scalar(v) or v is None else vm.format_value(v)
        rows.append(row)
    cols = list(names) if names is not None else sorted(found)
    return cols, rows


def summary_table(cols: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text table: one line per global, with min / mean / max over the
    robots (numbers) or the distinct values (strings)."""
    if not cols:
        return ""
    lines = [f"{'global':<16} {'robots':>6}  {'min':>12} {'mean':>12} {'max':>12}"]
    for c in cols:
        vals = [r.get(c) for r in rows]
        nums = [float(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if nums and len(nums) == len([v for v in vals if v is not None]):
            lines.append(f"{c:<16} {len(nums):>6}  {min(nums):>12.6g} "
                         f"{sum(nums) / len(nums):>12.6g} {max(nums):>12.6g}")
        else:
            distinct = sorted({str(v) for v in vals if v is not None})
            shown = ", ".join(distinct[:4]) + (", ..." if len(distinct) > 4 else "")
            n = len([v for v in vals if v is not None])
            lines.append(f"{c:<16} {n:>6}  {shown}")
    return "\n".join(lines) + "\n"


def _write_report(path: str, cols: Sequence[str], rows: Sequence[dict[str, Any]]) -> None:
    if path.endswith(".json"):
        with open(path, "w", encoding="utf-8") as f:
            json.dump([{k: r.get(k) for k in ("robot", *cols)} for r in rows], f, indent=1)
            f.write("\n")
        return
    import csv

    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["robot", *cols])
        for r in rows:
            w.writerow([r["robot"], *("" if r.get(c) is None else r.get(c) for c in cols)])


def _simulate(args: argparse.Namespace, channel: Any, pos0: "NDArray[np.float64]",
              rng: np.random.Generator, log: Any, out: TextIO, err: TextIO,
              events: Optional[Events] = None, clock: Optional[list[int]] = None) -> int:
    from .._bvm import BuzzModule
    from ..compiler.lint import builtin_names
    from .commhub import CommHub
    from .geometry import UNITS

    events = events if events is not None else Events()
    clock = clock if clock is not None else [0]
    hub = CommHub(comm_range=args.comm_range, channel=channel, unit=args.unit, log=log)
    seeds = rng.integers(0, 65536, args.robots)
    include = list(args.include) if args.include else None
    try:
        data = _script_bytes(args.script, include)
    except OSError as exc:
        err.write(f"pybuzz swarm: {args.script}: {exc.strerror or exc}\n")
        return 1
    module = BuzzModule(data)
    builtin = builtin_names()
    _warn_undefined(data, builtin | set(hub.hooks) | {"pose"}, err)
    reporter = ErrorReporter(err)
    for rid in range(args.robots):
        hub.spawn([rid], module, seed=int(seeds[rid]))
    reporter.flush(hub.errors)
    body = Kinematics(pos0, dt=args.dt, max_speed=args.max_speed, scale=UNITS[args.unit])
    traj = np.empty((args.steps + 1, args.robots, 3))
    traj[0] = body.pos
    progress = _Progress(args.steps, not args.no_progress, err)
    record = bool(args.save)
    try:
        for t in range(args.steps):
            clock[0] = t + 1
            hub.step(body.pos)
            for k, (rid, calls) in enumerate(hub.outputs.items()):
                if calls:
                    body.command(k, calls, rid)
                    if record:
                        events.calls.extend((t + 1, rid, name, tuple(a)) for name, a in calls)
            body.advance()
            traj[t + 1] = body.pos
            reporter.flush(hub.errors)
            body.report(err, t + 1)
            progress.update()
    finally:
        progress.close()
        out.flush()
    if args.save:
        _save(args.save, traj, hub.ids, args.dt, events)
    cols, rows = final_globals(hub, args.report_globals, builtin | set(hub.hooks) | {"pose"})
    if args.report:
        _write_report(args.report, cols, rows)
    err.write(summary_table(cols, rows))
    tot = hub.totals
    err.write(f"pybuzz swarm: {args.robots} robots, {args.steps} steps, "
              f"{len(hub.errors)} failed; messages sent {tot.sent}, delivered "
              f"{tot.delivered}, dropped {tot.dropped}, oversized {tot.oversized}\n")
    hub.close()
    return 1 if hub.errors else 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Stand-alone entry point: ``python -m pybuzz.hub.cli SCRIPT ...``."""
    from ..cli import main as pybuzz_main

    return pybuzz_main(["swarm", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
