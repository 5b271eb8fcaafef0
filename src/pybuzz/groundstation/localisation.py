"""Localisation: where each vehicle of the ground station is, every tick.

Two sources, per vehicle: **motion capture** (unlabelled markers, given
identities by :class:`~pybuzz.groundstation.mocap.MarkerTracker`; the
``emu://`` Crazyflies the station creates are seen through a simulated mocap
of their emulators) or **telemetry** (the link's own position estimate).  An
unknown position is NaN, never a guess; staleness is measured on the loop's
clock, so it is the same on the virtual and on the wall clock.
"""
from __future__ import annotations

from typing import Any, Callable, List, Optional, Sequence

import numpy as np
from numpy.typing import NDArray

from ..links.base import LinkError
from .mocap import COASTING, LOST, TRACKING, MarkerTracker, SimulatedMocap

__all__ = ["Localisation"]


class Localisation:
    """Positions of the vehicles of one ground station.

    ``mocap``: an unlabelled marker source (``frame(t) -> (M, 3)`` or a
    callable ``f(t)``) or None; ``gate``, ``max_missing``: the tracker's
    gating distance (m) and frames of coasting before an identity is lost;
    ``noise``: noise (m) of the simulated mocap of the station's emulators.
    """

    def __init__(self, mocap: Any = None, *, gate: float = 0.15, max_missing: int = 5,
                 noise: float = 0.0) -> None:
        self.mocap = mocap
        self.gate = float(gate)
        self.max_missing = int(max_missing)
        self.sim_mocap = SimulatedMocap([], noise=noise)
        self.tracker: Optional[MarkerTracker] = None
        self.tracked: List[Any] = []

    def add_emulator(self, position: Callable[[], Any]) -> int:
        """See an emulator through the simulated mocap; returns its marker index."""
        return self.sim_mocap.add(position)

    def start(self, vehicles: Sequence[Any]) -> None:
        """Assign markers to the mocap-localised ``vehicles`` (by start position)."""
        if not vehicles:
            return
        self.tracker = MarkerTracker([v.start for v in vehicles], [v.name for v in vehicles],
                                     gate=self.gate, start_gate=max(0.3, 2 * self.gate),
                                     max_missing=self.max_missing, on_lost="flag")
        self.tracked = list(vehicles)

    def frame(self, t: float) -> NDArray[np.float64]:
        """Every marker seen at time ``t`` (external source, then simulated)."""
        parts = []
        if self.mocap is not None:
            src = self.mocap
            frame = src.frame(t) if hasattr(src, "frame") else src(t)
            parts.append(np.asarray(frame, dtype=float).reshape(-1, 3))
        if self.sim_mocap.sources:
            parts.append(self.sim_mocap.frame(t))
        return np.vstack(parts) if parts else np.empty((0, 3))

    def update(self, vehicles: Sequence[Any], now: float) -> List[Any]:
        """Refresh every vehicle's ``position``, ``velocity``, ``yaw`` and
        ``last_update``; return the vehicles whose mocap identity was just lost."""
        lost: List[Any] = []
        if self.tracker is not None:
            before = self.tracker.status
            self.tracker.update(self.frame(now), now)
            for k, v in enumerate(self.tracked):
                tr = self.tracker.tracks[k]
                v.identity = tr.status
                if tr.status in (TRACKING, COASTING):
                    assert tr.position is not None
                    v.position = tr.position.copy()
                    v.velocity = tr.velocity.copy()
                    if tr.status == TRACKING:
                        v.last_update = now
                else:
                    v.position = np.full(3, np.nan)
                if tr.status == LOST and before[k] != LOST:
                    lost.append(v)
        for v in vehicles:
            if v.link is None or not v.link.is_open:
                continue
            if v.source == "link":
                try:
                    st = v.link.state
                except LinkError:
                    continue
                if st.timestamp > 0:
                    v.position = np.asarray(st.position, dtype=float).copy()
                    v.velocity = np.asarray(st.velocity, dtype=float).copy()
                    v.yaw = float(st.yaw)
                    # new telemetry, on the loop's clock; a NaN position is no
                    # position: it does not refresh the link timeout (the
                    # vehicle lands if it lasts)
                    if not np.all(np.isfinite(v.position)):
                        v.position = np.full(3, np.nan)
                    elif st.timestamp != v.last_stamp:
                        v.last_stamp = st.timestamp
                        v.last_update = now
            elif v.emulator is not None:
                v.yaw = float(v.emulator.body.yaw)
        return lost
