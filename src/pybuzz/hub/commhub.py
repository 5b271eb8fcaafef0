"""CommHub: many Buzz VMs in one process, talking through an emulated radio.

>>> import numpy as np, pybuzz
>>> hub = pybuzz.CommHub(comm_range=1.5)
>>> vms = hub.spawn(range(3), 'function init() {}\\nfunction step() { x = neighbors.count() }')
>>> stats = hub.step(np.array([[0, 0, 0], [1, 0, 0], [5, 0, 0]]))
>>> [vm.globals["x"] for vm in vms]
[1, 1, 0]

Each :meth:`CommHub.step` follows the per-step life cycle of a Buzz robot host
for every robot, in the order the robots were added: neighbours (robots
within ``comm_range`` at the positions given to this step) -> messages
delivered this step -> process incoming messages -> ``pose`` global ->
``step()`` -> process outgoing messages -> collect the outgoing queue.  The
messages a robot sends in step *t* go to the robots in range of it in step
*t* and, on a lossless zero-latency channel, are processed at step *t + 1*.

The hot loop is ``HubLoop`` of the VM extension (Cython, one C loop
over the robots); neighbour pairs come from scipy's cKDTree, their rows and
bearings from a C kernel (:mod:`pybuzz.hub._geometry`), and the channel is
vectorised numpy.
"""
from __future__ import annotations

import logging
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import BuzzError
from ..loader import load_module
from ..robot import HOOK_NAMES, Command, commands, hook_spec
from .._bvm import HubLoop, Recorder
from .channel import ChannelModel
from .geometry import UNITS, NeighborGraph, neighbor_graph
from .stats import HubStats

__all__ = ["CommHub", "RobotError"]

logger = logging.getLogger("pybuzz.hub")


#: default supervision of a robot step: instructions (a flocking step takes
#: a few thousand) and wall time
DEFAULT_BUDGET = 10_000_000
DEFAULT_WATCHDOG = 0.5

#: oversized-message warnings logged per step (the rest are counted)
_MAX_WARNINGS = 10


@dataclass(frozen=True)
class RobotError:
    """A robot that failed: at which step (0 = start-up), in which stage."""

    step: int
    robot_id: int
    stage: str
    error: BaseException

    def __str__(self) -> str:
        return f"[R{self.robot_id}] step {self.step} ({self.stage}): {self.error}"


class _Robot:
    __slots__ = ("vm", "id", "recorder", "failed")

    def __init__(self, vm: Any, rid: int, recorder: Any) -> None:
        self.vm = vm
        self.id = rid
        self.recorder = recorder
        self.failed = False


class CommHub:
    """Steps a swarm of :class:`pybuzz.BuzzVM` robots with emulated communication.

    Parameters
    ----------
    comm_range:
        Communication range in metres (robots at distance <= range hear each
        other, both ways).
    channel:
        A :class:`ChannelModel` (default: lossless, zero latency, unlimited).
    unit:
        Unit of the distances reported in ``neighbors.poses``: ``"m"``
        (default) or ``"cm"`` (scripts written for the simulator host, whose
        range-and-bearing sensor reports centimetres) or ``"mm"``.  Positions
        given to :meth:`step` and the ``pose`` global are always metres.
    contract:
        Register the hooks of the robot I/O contract (:mod:`pybuzz.robot`,
        ``docs/hooks.md``: ``takeoff``, ``land``, ``goto``, ``goto_abs``,
        ``set_velocity``/``velocity``...) in every robot; their calls are
        checked (argument count and numbers) and recorded, readable as
        :attr:`outputs` and :meth:`commands`.
    hooks:
        Names of more host functions registered in every robot whose calls
        are recorded as they are (any arguments); a name the script or the
        contract already defines is left alone.
    pose:
        Publish the global ``pose`` (the contract's sensor schema) before
        each ``step()``.  The tables are only built for scripts that name
        ``pose`` somewhere (no other code can read them); the names are
        registered in every VM all the same, so string identifiers do not
        depend on it.
    budget, watchdog:
        Supervision of every robot step: at most ``budget`` VM instructions
        and ``watchdog`` seconds of wall time (``None``: no limit) for
        one robot's step (listeners, ``step()``, outgoing processing), and
        for ``init()``.  A robot that overruns fails (:attr:`errors`); the
        others go on.  VMs added with their own limits keep them.
    log:
        ``log(robot_id, line)`` for the robots made by :meth:`spawn`;
        default: ``"[R<id>] line"`` on standard output.
    """

    def __init__(self, comm_range: float = 1.5, channel: Optional[ChannelModel] = None, *,
                 unit: str = "m", contract: bool = True, hooks: Iterable[str] = (),
                 pose: bool = True, log: Optional[Callable[[int, str], None]] = None,
                 budget: Optional[int] = DEFAULT_BUDGET,
                 watchdog: Optional[float] = DEFAULT_WATCHDOG) -> None:
        if comm_range < 0:
            raise ValueError("comm_range must be >= 0")
        if unit not in UNITS:
            raise ValueError(f"unit must be one of {sorted(UNITS)}, got {unit!r}")
        self.comm_range = float(comm_range)
        self.channel = channel if channel is not None else ChannelModel()
        self.unit = unit
        if budget is not None and budget < 1:
            raise ValueError("budget must be >= 1 instruction or None")
        if watchdog is not None and not watchdog > 0:
            raise ValueError("watchdog must be > 0 seconds or None")
        self.contract = bool(contract)
        self.hooks = tuple(hooks)
        self.pose = bool(pose)
        self.budget = budget
        self.watchdog = watchdog
        self.log = log
        self._robots: list[_Robot] = []
        self._by_id: dict[int, _Robot] = {}
        self._loop = HubLoop()
        self._dirty = True
        self._in_flight: deque[Any] = deque()
        self._injected: list[tuple[int, int, bytes]] = []
        self._module_cache: dict[Any, Any] = {}
        #: every robot failure, in order
        self.errors: list[RobotError] = []
        #: messages removed for never fitting the budget: (step, robot id, bytes, kind)
        self.oversized: deque[tuple[int, int, int, int]] = deque(maxlen=10000)
        #: counters of the last step / of all steps
        self.stats = HubStats()
        self.totals = HubStats()
        #: number of steps run
        self.step_count = 0
        #: neighbour graph of the last step (true geometry, before noise)
        self.graph: Optional[NeighborGraph] = None
        self._last_out: Any = None
        self._ids = np.empty(0, dtype=np.int64)
        self._active = np.empty(0, dtype=bool)

    # ------------------------------------------------------------- robots
    def __len__(self) -> int:
        return len(self._robots)

    def __iter__(self) -> Iterator[Any]:
        return iter([r.vm for r in self._robots])

    def __contains__(self, robot_id: object) -> bool:
        return robot_id in self._by_id

    def __getitem__(self, robot_id: int) -> Any:
        """The VM of robot ``robot_id``."""
        return self._by_id[robot_id].vm

    @property
    def ids(self) -> list[int]:
        """Robot ids in hub order (the row order of the positions given to :meth:`step`)."""
        return [r.id for r in self._robots]

    @property
    def vms(self) -> list[Any]:
        """The VMs in hub order."""
        return [r.vm for r in self._robots]

    @property
    def failed(self) -> list[int]:
        """Ids of the robots that failed (they stay in the hub but do not run)."""
        return [r.id for r in self._robots if r.failed]

    def add(self, vm: Any, *, init: bool = True) -> Any:
        """Add a loaded :class:`pybuzz.BuzzVM` (its top level has run).

        Registers the recording hooks and, unless ``init=False``, calls the
        script's ``init()`` (the host's start-up; a missing ``init`` is an
        error, as in robot hosts).  A failure makes the robot failed (see
        :attr:`errors`), it is still added.  Returns ``vm``.
        """
        from .._bvm import BuzzVM

        if not isinstance(vm, BuzzVM):
            raise TypeError(f"expected a pybuzz.BuzzVM, got {type(vm).__name__}")
        if vm.closed or vm.bytecode is None:
            raise ValueError("the VM must be open and have a script loaded")
        rid = int(vm.robot_id)
        if rid in self._by_id:
            raise ValueError(f"robot id {rid} is already in the hub")
        rec = Recorder(vm)
        rec.publish_pose = self.pose and "pose" in vm.module.names
        robot = _Robot(vm, rid, rec)
        self._robots.append(robot)
        self._by_id[rid] = robot
        self._dirty = True
        if vm.budget is None and self.budget is not None:
            vm.budget = self.budget
        if vm.watchdog is None and self.watchdog is not None:
            vm.watchdog = self.watchdog
        try:
            glob = vm.globals
            if self.contract:
                for called, canonical, counts in HOOK_NAMES:
                    if glob.get(called) is None:
                        rec.register(called, canonical, counts)
            for name in self.hooks:
                if glob.get(name) is None:
                    rec.register(name)
            if vm.state == "error":
                raise BuzzError("invalid state: the VM is in the error state")
            if init:
                vm.call("init")
        except BuzzError as exc:
            self._record_error(robot, "init", exc)
        return vm

    def spawn(self, ids: Union[int, Iterable[int]], script: Any, *, init: bool = True,
              **vm_kwargs: Any) -> list[Any]:
        """Create, load and :meth:`add` one VM per robot id (``int n``: ids 0..n-1).

        ``script`` is anything :meth:`pybuzz.BuzzVM.load` accepts; it is
        compiled once and the bytecode module is shared by all the VMs.
        ``vm_kwargs`` go to :class:`pybuzz.BuzzVM` (``budget``, ``seed``...);
        ``log`` defaults to the hub's logger (``[R<id>] `` prefix).
        """
        from .._bvm import BuzzVM

        id_list = list(range(ids)) if isinstance(ids, int) else [int(i) for i in ids]
        module = self._module_for(script, vm_kwargs.get("include_path"))
        made = []
        for rid in id_list:
            if rid in self._by_id:
                raise ValueError(f"robot id {rid} is already in the hub")
            kw = dict(vm_kwargs)
            kw.setdefault("log", self._logger_for(rid))
            vm = BuzzVM(robot_id=rid, **kw)
            try:
                vm.load(module)
            except BuzzError as exc:
                # top level failed: keep the robot, failed
                rec = Recorder(vm)
                robot = _Robot(vm, rid, rec)
                self._robots.append(robot)
                self._by_id[rid] = robot
                self._dirty = True
                self._record_error(robot, "load", exc)
                made.append(vm)
                continue
            made.append(self.add(vm, init=init))
        return made

    def remove(self, robot_id: int) -> Any:
        """Take robot ``robot_id`` out of the hub (e.g. a failed robot); returns its VM.

        Messages still in flight to it are dropped; those it sent are still
        delivered.
        """
        robot = self._by_id.pop(robot_id)
        self._robots.remove(robot)
        robot.recorder.detach()
        self._dirty = True
        return robot.vm

    def close(self) -> None:
        """Remove and close every VM."""
        for r in self._robots:
            r.recorder.detach()
            r.vm.close()
        self._robots.clear()
        self._by_id.clear()
        self._in_flight.clear()
        self._dirty = True

    def inject(self, robot_id: int, sender: int, message: bytes) -> None:
        """Queue raw message bytes for robot ``robot_id`` as if sent by ``sender``.

        They are pushed into its incoming queue at the start of the next
        step (processed in that step), whatever the range and the channel.
        """
        if robot_id not in self._by_id:
            raise KeyError(robot_id)
        self._injected.append((int(robot_id), int(sender), bytes(message)))

    # ------------------------------------------------------------ outputs
    @property
    def outputs(self) -> dict[int, list[tuple[str, tuple[Any, ...]]]]:
        """The hook calls of the last step: ``{robot id: [(name, args), ...]}``."""
        return {r.id: list(r.recorder.calls) for r in self._robots}

    def calls(self, robot_id: int) -> list[tuple[str, tuple[Any, ...]]]:
        """Robot ``robot_id``'s hook calls in the last step, ``(name, args)``
        as the script passed them (one row of :attr:`outputs`)."""
        return list(self._by_id[robot_id].recorder.calls)

    def commands(self, robot_id: int) -> list[Command]:
        """The contract's :class:`~pybuzz.robot.Command` records of robot
        ``robot_id``'s hook calls in the last step, in call order."""
        return commands(self._by_id[robot_id].recorder.calls)

    def last_call(self, name: str, nargs: int) -> NDArray[np.float64]:
        """(N, nargs) array of the numeric arguments of each robot's last
        ``name(...)`` call in the last step (NaN: not called / not a number).
        A contract hook's alias names the hook (``velocity``: ``set_velocity``)."""
        try:
            name = hook_spec(name).name
        except KeyError:
            pass
        out = np.full((len(self._robots), nargs), np.nan)
        for k, r in enumerate(self._robots):
            r.recorder.last_numeric(name, out[k])
        return out

    def sent_messages(self, robot_id: int) -> list[bytes]:
        """The messages (their wire bytes) robot ``robot_id`` sent in the last step."""
        out = self._last_out
        if out is None:
            return []
        rows = np.flatnonzero(out.robot_ids() == robot_id)
        return out.messages(int(rows[0])) if rows.shape[0] else []

    # --------------------------------------------------------------- step
    def step(self, positions: ArrayLike, headings: Optional[ArrayLike] = None, *,
             velocities: Optional[ArrayLike] = None,
             status: Optional[ArrayLike] = None) -> HubStats:
        """Run one control step of every robot.

        ``positions``: (N, 3) (or (N, 2)) metres, one row per robot in
        :attr:`ids` order; a row with a NaN is a robot whose position is
        unknown (it has no neighbours, nobody hears it, its ``pose`` is nil).
        ``headings``: (N,) yaw or (N, 3) yaw, pitch, roll in radians (None:
        0).  ``velocities``: (N, 3) m/s, published as ``pose.velocity``
        (None: no ``velocity`` field).  ``status``: (N, 2) flying, armed
        (true/false), published as the globals ``flying`` and ``armed``
        (None: not published).  Returns this step's :class:`HubStats` (also
        :attr:`stats`).
        """
        t_start = time.perf_counter()
        n = len(self._robots)
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim == 2 and pos.shape[1] == 2:
            pos = np.column_stack([pos, np.zeros(pos.shape[0])])
        if pos.shape != (n, 3):
            raise ValueError(f"positions must have shape ({n}, 3), got {np.shape(positions)}")
        if np.isinf(pos).any():
            raise ValueError("positions must be finite (NaN: unknown position)")
        # the sensor globals' values of every robot (pybuzz.robot):
        # x y z yaw pitch roll vx vy vz flying armed
        frame = np.zeros((n, 11))
        frame[:, :3] = pos
        frame[np.isnan(pos).any(axis=1), 0] = np.nan
        if velocities is not None:
            vel = np.asarray(velocities, dtype=np.float64)
            if vel.shape != (n, 3):
                raise ValueError(f"velocities must have shape ({n}, 3), got {vel.shape}")
            frame[:, 6:9] = np.nan_to_num(vel)
        if status is not None:
            st = np.asarray(status, dtype=np.float64)
            if st.shape != (n, 2):
                raise ValueError(f"status must have shape ({n}, 2), got {st.shape}")
            frame[:, 9:11] = st
        if headings is not None:
            h = np.asarray(headings, dtype=np.float64)
            if h.shape == (n,):
                frame[:, 3] = h
            elif h.shape == (n, 3):
                frame[:, 3:6] = h
            else:
                raise ValueError(f"headings must have shape ({n},) or ({n}, 3), got {h.shape}")
        self.step_count += 1
        t = self.step_count
        if self._dirty:
            self._loop.set_robots([r.vm for r in self._robots],
                                  [r.recorder for r in self._robots],
                                  [not r.failed for r in self._robots],
                                  [r.id for r in self._robots])
            self._ids = np.fromiter((r.id for r in self._robots), dtype=np.int64, count=n)
            self._active = self._loop.active_flags()
            self._dirty = False
        ids = self._ids
        active = self._active

        # neighbours and measurements
        graph = neighbor_graph(pos, self.comm_range, headings=frame[:, 3], ids=ids)
        self.graph = graph
        dist, az, el = self.channel.perturb(graph.distance, graph.azimuth, graph.elevation)
        scale = UNITS[self.unit]
        if scale != 1.0:
            dist = dist * scale
        dist32 = np.ascontiguousarray(dist, dtype=np.float32)
        az32 = np.ascontiguousarray(az, dtype=np.float32)
        el32 = np.ascontiguousarray(el, dtype=np.float32)
        pose = frame

        self._loop.begin_step()
        # messages due now
        due = []
        while self._in_flight and self._in_flight[0].deliver_at <= t:
            due.append(self._in_flight.popleft())
        stats = HubStats(step=t, robots=n, links=graph.nnz)
        rows_list = []
        for box in due:
            rows = box.rows_for(ids, active)
            rows_list.append(rows)
            d, b, dr = box.delivery_counts(rows)
            stats.delivered += d
            stats.bytes_delivered += b
            stats.dropped += dr
        for k in range(len(due) - 1):
            self._loop.deliver(due[k], rows_list[k])
        if self._injected:
            slot = {r.id: k for k, r in enumerate(self._robots)}
            for rid, sender, msg in self._injected:
                if rid in slot:
                    self._loop.push(slot[rid], sender, msg)
            self._injected.clear()
        inbox = due[-1] if due else None
        inbox_rows = rows_list[-1] if due else None

        budget = self.channel.budget or 0
        out = self._loop.run_step(graph.ptr, graph.indices, dist32, az32, el32, pose,
                                  inbox, inbox_rows, budget, velocities is not None,
                                  status is not None)
        for k, stage, exc in self._loop.errors:
            self._record_error(self._robots[k], stage, exc)
        for i, (k, size, kind) in enumerate(self._loop.oversized):
            rid = self._robots[k].id
            self.oversized.append((t, rid, size, kind))
            if i < _MAX_WARNINGS:
                logger.warning("[R%d] step %d: message of %d bytes (kind %d) can never fit "
                               "the %d-byte packet budget: discarded", rid, t, size, kind, budget)
        if len(self._loop.oversized) > _MAX_WARNINGS:
            logger.warning("step %d: %d more oversized messages discarded", t,
                           len(self._loop.oversized) - _MAX_WARNINGS)
        stats.oversized = len(self._loop.oversized)
        stats.errors = len(self._loop.errors)
        stats.rejected = self._loop.rejected
        stats.sent = out.total_messages
        stats.bytes_sent = out.total_bytes

        self._last_out = out
        # receivers of this step's messages: the robots in range now
        keep = self.channel.keep_mask(graph.nnz)
        out.plan(graph.ptr, graph.indices, keep, t + 1 + self.channel.latency)
        if out.total_messages:
            self._in_flight.append(out)
            if len(self._in_flight) > 1 and self._in_flight[-2].deliver_at > out.deliver_at:
                self._in_flight = deque(sorted(self._in_flight, key=lambda b: b.deliver_at))

        if self._loop.errors:
            self._active = self._loop.active_flags()
        stats.active = int(np.count_nonzero(self._active))
        stats.vm_time = self._loop.vm_time
        stats.feed_time = self._loop.hub_time
        stats.hub_time = max(time.perf_counter() - t_start - stats.vm_time, 0.0)
        self.stats = stats
        self.totals.accumulate(stats)
        return stats

    def run(self, positions: Union[ArrayLike, Callable[[int], ArrayLike]], steps: int,
            headings: Optional[ArrayLike] = None) -> HubStats:
        """Run ``steps`` steps with fixed ``positions`` (or ``positions(t)``)."""
        for _ in range(steps):
            p = positions(self.step_count + 1) if callable(positions) else positions
            self.step(p, headings)
        return self.totals

    # ---------------------------------------------------------- internals
    def _record_error(self, robot: _Robot, stage: str, exc: BaseException) -> None:
        robot.failed = True
        self._dirty = True
        err = RobotError(self.step_count, robot.id, stage, exc)
        self.errors.append(err)
        logger.error("%s", err)

    def _logger_for(self, rid: int) -> Callable[[str], None]:
        user = self.log
        if user is not None:
            return lambda line: user(rid, line)
        prefix = f"[R{rid}] "
        return lambda line: sys.stdout.write(prefix + line + "\n")

    def _module_for(self, script: Any, include_path: Any) -> Any:
        """The shared module of ``script`` (:func:`pybuzz.load_module`), cached
        for scripts given again the same way."""
        try:
            key = (script, tuple(include_path) if include_path else None)
            hash(key)
        except TypeError:
            key = None
        if key is not None and key in self._module_cache:
            return self._module_cache[key]
        module = load_module(script, include_path=include_path)
        if key is not None:
            self._module_cache[key] = module
        return module
