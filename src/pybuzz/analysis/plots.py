"""Figures in the style of the study (matplotlib, Agg backend, PNG).

* :func:`trajectory_plot`: the robots' horizontal paths with the formation
  triangle (dotted) drawn every ``every`` seconds (Fig. 4a / 5a);
* :func:`deviation_plot`: each robot's x (or y) deviation from its best
  constant-velocity line against time (Fig. 4b, 4c / 5b, 5c).
"""
from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike

from .deviation import detrend

__all__ = ["trajectory_plot", "deviation_plot"]

PathLike = Union[str, "os.PathLike[str]"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _finish(plt: Any, fig: Any, ax: Any, path: PathLike, title: str) -> None:
    """Legend, optional title, then save ``fig`` as the PNG ``path`` and close it."""
    ax.legend(loc="best")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)


def trajectory_plot(t: ArrayLike, positions: ArrayLike, path: PathLike,
                    robots: Optional[Sequence[str]] = None, every: float = 2.0,
                    title: str = "") -> None:
    """Save the x-y paths of ``positions`` (T, R, 2+) to the PNG ``path``."""
    plt = _pyplot()
    t = np.asarray(t, dtype=float)
    p = np.asarray(positions, dtype=float)
    R = p.shape[1]
    names = list(robots) if robots is not None else [f"robot {i + 1}" for i in range(R)]
    fig, ax = plt.subplots(figsize=(6, 5), dpi=100)
    for k in range(R):
        ax.plot(p[:, k, 0], p[:, k, 1], label=names[k])
    marks = np.arange(t[0], t[-1] + 1e-9, every)
    for tm in marks:
        i = int(np.argmin(np.abs(t - tm)))
        poly = np.vstack([p[i, :, :2], p[i, :1, :2]])
        ax.plot(poly[:, 0], poly[:, 1], ":", color="0.4", linewidth=1)
        ax.plot(p[i, :, 0], p[i, :, 1], "o", color="0.4", markersize=3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    _finish(plt, fig, ax, path, title)


def deviation_plot(t: ArrayLike, positions: ArrayLike, path: PathLike, axis: int = 0,
                   robots: Optional[Sequence[str]] = None, title: str = "") -> None:
    """Save the deviation of coordinate ``axis`` (0 = x, 1 = y) from each
    robot's best-fitting line against time (centimetres) to the PNG ``path``."""
    plt = _pyplot()
    t = np.asarray(t, dtype=float)
    p = np.asarray(positions, dtype=float)
    dev = detrend(t, p[:, :, axis])
    names = list(robots) if robots is not None else [f"robot {i + 1}" for i in range(p.shape[1])]
    fig, ax = plt.subplots(figsize=(6, 3), dpi=100)
    for k in range(p.shape[1]):
        ax.plot(t - t[0], 100.0 * dev[:, k], label=names[k])
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{'xyz'[axis]} deviation (cm)")
    _finish(plt, fig, ax, path, title)
