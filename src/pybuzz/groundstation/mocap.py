"""Marker identity for a single-marker swarm (one unlabeled marker per vehicle).

A motion-capture system that tracks one reflective marker per vehicle reports
*unlabeled* points: it cannot tell which marker is which vehicle.  The
:class:`MarkerTracker` gives them identities:

1. **assignment** (first frame): markers are matched to the vehicles'
   expected start positions by a minimum-total-distance assignment
   (:func:`scipy.optimize.linear_sum_assignment`); a match farther than
   ``start_gate`` is refused, so a missing vehicle is not silently given a
   stray marker;
2. **continuity** (every later frame): each tracked vehicle predicts its
   marker (last position + last velocity * dt) and the frame's markers are
   assigned to the predictions, again by a global assignment, with a gating
   distance ``gate``: a marker farther than ``gate`` from a prediction is
   never given to that vehicle.  The global assignment (not a per-vehicle
   nearest neighbour) is what keeps two vehicles that pass close to each
   other from swapping identities under noise.

A vehicle with no marker within the gate *coasts* (its position is held at
the prediction, status ``"coasting"``) for at most ``max_missing`` frames,
then its identity is **lost**: status ``"lost"``, a ``logging`` error, and
the ``on_lost`` policy -- ``"flag"`` (only the status), ``"raise"``
(:class:`IdentityLost` from :meth:`MarkerTracker.update`) or a callable
``on_lost(index, tracker)``.  A lost vehicle is not re-acquired
automatically (its marker could be anybody's); :meth:`reacquire` does it
explicitly with a new expected position.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import BuzzError

__all__ = ["MarkerTracker", "IdentityLost", "TrackStatus", "SimulatedMocap",
           "TRACKING", "COASTING", "LOST", "UNASSIGNED"]

logger = logging.getLogger(__name__)

#: per-vehicle status values
UNASSIGNED = "unassigned"
TRACKING = "tracking"
COASTING = "coasting"
LOST = "lost"

_BIG = 1e9


class IdentityLost(BuzzError):
    """The tracker lost the identity of a vehicle (``index``, ``name``)."""

    def __init__(self, index: int, name: str, frames: int) -> None:
        self.index = index
        self.name = name
        self.frames = frames
        super().__init__(f"mocap: identity of {name} lost (no marker within the gate "
                         f"for {frames} frames)")


@dataclass
class TrackStatus:
    """The track of one vehicle."""

    name: str
    status: str = UNASSIGNED
    position: Optional[NDArray[np.float64]] = None
    velocity: NDArray[np.float64] = None  # type: ignore[assignment]
    missing: int = 0           # consecutive frames without a marker
    last_time: float = -math.inf

    def __post_init__(self) -> None:
        if self.velocity is None:
            self.velocity = np.zeros(3)


OnLost = Union[str, Callable[[int, "MarkerTracker"], None]]


class MarkerTracker:
    """Identity tracking of N vehicles from unlabeled marker frames.

    Parameters
    ----------
    expected:
        (N, 3) expected start positions, one row per vehicle, in the
        vehicles' order.
    names:
        Names used in log messages and errors (default ``"vehicle <k>"``).
    gate:
        Gating distance (m) between a prediction and a marker in continuity.
    start_gate:
        Largest accepted distance (m) between an expected start position and
        its marker in the initial assignment.
    max_missing:
        Frames a vehicle may coast without a marker before its identity is lost.
    on_lost:
        ``"flag"``, ``"raise"`` or ``callable(index, tracker)``.
    smoothing:
        Low-pass factor of the velocity estimate used for the prediction
        (0: last frame difference only; 0.8: about 5 frames).
    """

    def __init__(self, expected: ArrayLike, names: Optional[Sequence[str]] = None, *,
                 gate: float = 0.15, start_gate: float = 0.3, max_missing: int = 5,
                 on_lost: OnLost = "flag", smoothing: float = 0.8) -> None:
        exp = np.asarray(expected, dtype=float)
        if exp.ndim != 2 or exp.shape[1] != 3:
            raise ValueError(f"expected positions must have shape (N, 3), got {exp.shape}")
        if gate <= 0 or start_gate <= 0 or max_missing < 0:
            raise ValueError("gate and start_gate must be > 0, max_missing >= 0")
        if not 0.0 <= smoothing < 1.0:
            raise ValueError("smoothing must be in [0, 1)")
        if not (on_lost in ("flag", "raise") or callable(on_lost)):
            raise ValueError("on_lost must be 'flag', 'raise' or a callable")
        n = exp.shape[0]
        nm = list(names) if names is not None else [f"vehicle {k}" for k in range(n)]
        if len(nm) != n:
            raise ValueError("one name per expected position")
        self.expected = exp.copy()
        self.gate = float(gate)
        self.start_gate = float(start_gate)
        self.max_missing = int(max_missing)
        self.on_lost = on_lost
        self.smoothing = float(smoothing)
        self.tracks: List[TrackStatus] = [TrackStatus(name) for name in nm]
        self.frames = 0

    # ---------------------------------------------------------------- queries
    def __len__(self) -> int:
        return len(self.tracks)

    @property
    def status(self) -> List[str]:
        """Status of each vehicle: unassigned / tracking / coasting / lost."""
        return [t.status for t in self.tracks]

    @property
    def positions(self) -> NDArray[np.float64]:
        """(N, 3) current position of each vehicle (NaN where none is known or lost)."""
        out = np.full((len(self.tracks), 3), np.nan)
        for k, t in enumerate(self.tracks):
            if t.position is not None and t.status != LOST:
                out[k] = t.position
        return out

    def ok(self, index: int) -> bool:
        """True while vehicle ``index`` has a live identity (tracking or coasting)."""
        return self.tracks[index].status in (TRACKING, COASTING)

    # ---------------------------------------------------------------- updates
    def update(self, markers: ArrayLike, t: Optional[float] = None) -> NDArray[np.float64]:
        """Process one frame of unlabeled ``markers`` ((M, 3), any order) at time ``t``.

        Returns :attr:`positions`.  Vehicles not yet assigned are assigned by
        expected start position; assigned ones by continuity.
        """
        m = np.asarray(markers, dtype=float).reshape(-1, 3)
        m = m[np.all(np.isfinite(m), axis=1)]
        now = float(self.frames) if t is None else float(t)
        self.frames += 1
        used = np.zeros(m.shape[0], dtype=bool)
        live = [k for k, tr in enumerate(self.tracks) if tr.status in (TRACKING, COASTING)]
        fresh = [k for k, tr in enumerate(self.tracks) if tr.status == UNASSIGNED]
        newly_lost: List[int] = []
        if live:
            preds = np.array([self._predict(self.tracks[k], now) for k in live])
            rows, cols = self._match(preds, m, used, self.gate)
            got = dict(zip(rows, cols))
            for r, k in enumerate(live):
                tr = self.tracks[k]
                if r in got:
                    c = got[r]
                    used[c] = True
                    self._observe(tr, m[c], now)
                else:
                    tr.missing += 1
                    tr.position = preds[r]
                    if tr.missing > self.max_missing:
                        tr.status = LOST
                        newly_lost.append(k)
                    else:
                        if tr.status != COASTING:
                            logger.warning("mocap: %s: no marker within %.3g m, coasting",
                                           tr.name, self.gate)
                        tr.status = COASTING
        if fresh:
            exp = self.expected[fresh]
            rows, cols = self._match(exp, m, used, self.start_gate)
            got = dict(zip(rows, cols))
            for r, k in enumerate(fresh):
                if r in got:
                    c = got[r]
                    used[c] = True
                    tr = self.tracks[k]
                    tr.status = TRACKING
                    tr.position = m[c].copy()
                    tr.velocity = np.zeros(3)
                    tr.missing = 0
                    tr.last_time = now
                    logger.info("mocap: %s assigned to the marker at (%.3f, %.3f, %.3f)",
                                tr.name, *m[c])
        for k in newly_lost:
            self._lost(k)
        return self.positions

    def reacquire(self, index: int, expected: ArrayLike) -> None:
        """Forget vehicle ``index``'s track; assign it again near ``expected``."""
        self.expected[index] = np.asarray(expected, dtype=float).reshape(3)
        tr = self.tracks[index]
        tr.status = UNASSIGNED
        tr.position = None
        tr.velocity = np.zeros(3)
        tr.missing = 0

    # ---------------------------------------------------------------- internals
    @staticmethod
    def _predict(tr: TrackStatus, now: float) -> NDArray[np.float64]:
        assert tr.position is not None
        dt = now - tr.last_time
        if not math.isfinite(dt) or dt <= 0:
            return tr.position.copy()
        return tr.position + tr.velocity * dt

    def _observe(self, tr: TrackStatus, p: NDArray[np.float64], now: float) -> None:
        assert tr.position is not None
        dt = now - tr.last_time
        if tr.status == TRACKING and math.isfinite(dt) and dt > 0:
            v = (p - tr.position) / dt
            a = self.smoothing                              # low-pass against noise
            tr.velocity = a * tr.velocity + (1.0 - a) * v
        else:
            tr.velocity = np.zeros(3)
        tr.position = p.copy()
        tr.last_time = now
        if tr.status == COASTING:
            logger.info("mocap: %s: marker found again after %d frames", tr.name, tr.missing)
        tr.status = TRACKING
        tr.missing = 0

    @staticmethod
    def _match(points: NDArray[np.float64], markers: NDArray[np.float64],
               used: NDArray[np.bool_], gate: float) -> tuple[List[int], List[int]]:
        """Gated minimum-cost assignment of ``points`` to the unused ``markers``."""
        from scipy.optimize import linear_sum_assignment

        free = np.flatnonzero(~used)
        if points.shape[0] == 0 or free.shape[0] == 0:
            return [], []
        d = np.linalg.norm(points[:, None, :] - markers[free][None, :, :], axis=2)
        cost = np.where(d <= gate, d, _BIG)
        rows, cols = linear_sum_assignment(cost)
        keep = cost[rows, cols] < _BIG
        return [int(r) for r in rows[keep]], [int(free[c]) for c in cols[keep]]

    def _lost(self, k: int) -> None:
        tr = self.tracks[k]
        err = IdentityLost(k, tr.name, tr.missing)
        logger.error("%s", err)
        if self.on_lost == "raise":
            raise err
        if callable(self.on_lost):
            self.on_lost(k, self)


class SimulatedMocap:
    """Unlabeled marker frames from known true positions (emulators, tests).

    ``sources`` are callables returning each body's true position; every
    frame adds Gaussian noise (``noise`` m, seeded), shuffles the markers and
    leaves out the hidden ones (:meth:`hide`: an occluded marker).
    """

    def __init__(self, sources: Sequence[Callable[[], ArrayLike]], *, noise: float = 0.0,
                 seed: int = 0) -> None:
        self.sources = list(sources)
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self._hidden: List[tuple[int, float, float]] = []

    def add(self, source: Callable[[], ArrayLike]) -> int:
        self.sources.append(source)
        return len(self.sources) - 1

    def hide(self, index: int, start: float = -math.inf, end: float = math.inf) -> None:
        """Occlude body ``index``'s marker for frames with ``start <= t < end``."""
        self._hidden.append((index, float(start), float(end)))

    def frame(self, t: float) -> NDArray[np.float64]:
        """The (M, 3) markers visible at time ``t``, in random order."""
        pts = []
        for k, src in enumerate(self.sources):
            if any(i == k and a <= t < b for i, a, b in self._hidden):
                continue
            p = np.asarray(src(), dtype=float).reshape(3)
            if self.noise > 0:
                p = p + self.rng.normal(0.0, self.noise, 3)
            pts.append(p)
        out = np.array(pts).reshape(-1, 3)
        return out[self.rng.permutation(out.shape[0])]
