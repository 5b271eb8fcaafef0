"""Motion-capture logs: loading, translation window, cooperation table.

CSV format (one file per flight)
--------------------------------
A header line naming at least the columns ``time,robot,x,y,z`` (any order,
extra columns ignored), then one row per robot per frame::

    time,robot,x,y,z
    0.000,cf1,0.012,-0.204,0.031
    0.000,cf2,0.351,0.011,0.029
    0.010,cf1,0.012,-0.204,0.031
    ...

* ``time``: seconds (any origin), increasing per robot;
* ``robot``: an identifier (text; numbers are kept as their text);
* ``x, y, z``: metres in the motion-capture frame (z up).

Robots may be sampled at different instants; :func:`load_csv` resamples all
of them onto the common time grid of the first robot (linear interpolation,
restricted to the interval where every robot has data).  Lines starting with
``#`` are comments.
"""
from __future__ import annotations

import csv
import logging
import os
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence, Union

import numpy as np

from .deviation import Cooperation, cooperation

__all__ = ["FlightLog", "load_csv", "write_csv", "translation_window", "flight_cooperation",
           "table_from_logs", "REQUIRED_COLUMNS"]

log = logging.getLogger(__name__)

REQUIRED_COLUMNS = ("time", "robot", "x", "y", "z")
PathLike = Union[str, "os.PathLike[str]"]


@dataclass
class FlightLog:
    """Positions of all robots on a common time grid.

    ``t``: (T,) seconds; ``positions``: (T, R, 3) metres; ``robots``: R names.
    """

    t: np.ndarray
    positions: np.ndarray
    robots: list[str]

    def window(self, start: float, duration: float) -> "FlightLog":
        """The samples with ``start <= t <= start + duration``."""
        m = (self.t >= start - 1e-12) & (self.t <= start + duration + 1e-12)
        return FlightLog(self.t[m], self.positions[m], list(self.robots))


def load_csv(path: PathLike) -> FlightLog:
    """Read a motion-capture CSV (see the module docstring)."""
    per_robot: dict[str, list[tuple[float, float, float, float]]] = {}
    with open(path, newline="") as fh:
        rows = (line for line in fh if line.strip() and not line.lstrip().startswith("#"))
        reader = csv.DictReader(rows)
        if reader.fieldnames is None:
            raise ValueError(f"{path}: empty file")
        names = [f.strip() for f in reader.fieldnames]
        missing = [c for c in REQUIRED_COLUMNS if c not in names]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; "
                             f"expected header with {','.join(REQUIRED_COLUMNS)}")
        reader.fieldnames = names
        for lineno, row in enumerate(reader, start=2):
            try:
                rec = (float(row["time"]), float(row["x"]), float(row["y"]), float(row["z"]))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{path}: bad number in data row {lineno - 1}: {exc}") from None
            per_robot.setdefault(row["robot"].strip(), []).append(rec)
    if len(per_robot) == 0:
        raise ValueError(f"{path}: no data rows")
    robots = list(per_robot)
    arrays = {r: np.array(sorted(v), dtype=float) for r, v in per_robot.items()}
    t0 = max(a[0, 0] for a in arrays.values())
    t1 = min(a[-1, 0] for a in arrays.values())
    ref = arrays[robots[0]][:, 0]
    t = ref[(ref >= t0) & (ref <= t1)]
    if t.size < 2:
        raise ValueError(f"{path}: the robots' time ranges do not overlap")
    pos = np.empty((t.size, len(robots), 3))
    for k, r in enumerate(robots):
        a = arrays[r]
        for c in range(3):
            pos[:, k, c] = np.interp(t, a[:, 0], a[:, c + 1])
    return FlightLog(t, pos, robots)


def write_csv(path: PathLike, flight: FlightLog) -> None:
    """Write a :class:`FlightLog` in the format :func:`load_csv` reads."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(REQUIRED_COLUMNS)
        for i, ti in enumerate(flight.t):
            for k, r in enumerate(flight.robots):
                x, y, z = flight.positions[i, k]
                w.writerow([f"{ti:.6f}", r, f"{x:.6f}", f"{y:.6f}", f"{z:.6f}"])


def translation_window(flight: FlightLog, duration: float = 7.0,
                       min_height: Optional[float] = None) -> float:
    """Start time of the ``duration``-second window of steadiest translation.

    Among windows (starting at every sample) fully inside the log, and, if
    ``min_height`` is given, with every robot above it, pick the one whose
    fleet centroid has the largest horizontal displacement per unit of
    deviation from a straight constant-velocity path, i.e. the best
    signal-to-noise ratio of "linear translation".
    """
    t = flight.t
    if t[-1] - t[0] < duration - 1e-9:
        raise ValueError(f"log lasts {t[-1] - t[0]:.3f} s, shorter than the {duration} s window")
    c = flight.positions[:, :, :2].mean(axis=1)
    best, best_score = None, -np.inf
    ends = np.searchsorted(t, t + duration - 1e-9)
    step = max(1, t.size // 400)
    for i in range(0, t.size, step):
        j = ends[i]
        if j >= t.size:
            break
        sl = slice(i, j + 1)
        if min_height is not None and np.min(flight.positions[sl, :, 2]) < min_height:
            continue
        tt = t[sl] - t[i]
        A = np.stack([np.ones_like(tt), tt], axis=1)
        coef, *_ = np.linalg.lstsq(A, c[sl], rcond=None)
        resid = c[sl] - A @ coef
        disp = np.hypot(*coef[1]) * duration
        score = disp / (np.sqrt(np.mean(np.sum(resid ** 2, axis=1))) + 1e-9)
        if score > best_score:
            best, best_score = float(t[i]), score
    if best is None:
        raise ValueError("no window satisfies the height constraint")
    return best


def flight_cooperation(flight: FlightLog, start: Optional[float] = None,
                       duration: float = 7.0, min_height: Optional[float] = None) -> Cooperation:
    """The study's metric on the translation window (found automatically when
    ``start`` is None)."""
    if start is None:
        start = translation_window(flight, duration, min_height)
    w = flight.window(start, duration)
    return cooperation(w.t, w.positions)


def table_from_logs(logs: Mapping[str, Sequence[PathLike]], duration: float = 7.0,
                    min_height: Optional[float] = None) -> dict[str, list[Cooperation]]:
    """``{condition: [csv paths]}`` -> ``{condition: [Cooperation]}`` for
    :func:`pybuzz.analysis.tables.markdown_table` / ``csv_table``."""
    out: dict[str, list[Cooperation]] = {}
    for name, paths in logs.items():
        out[name] = []
        for p in paths:
            res = flight_cooperation(load_csv(p), duration=duration, min_height=min_height)
            log.info("%s %s: rho_x=%.3f rho_y=%.3f", name, p, res.rho_x, res.rho_y)
            out[name].append(res)
    return out
