"""Who is in range of whom, and where each neighbour is in the observer's frame.

:func:`neighbor_graph` finds the pairs of robots within communication range
with :class:`scipy.spatial.cKDTree` and returns them as a CSR adjacency
(row ``i``: the robots robot ``i`` sees, sorted by robot id; built in C by
:mod:`pybuzz.hub._geometry`) with, for every entry, the quantities a
range-and-bearing sensor reports (the ``neighbors`` structure):

* ``distance`` -- Euclidean distance (metres, the unit of the positions);
* ``azimuth`` -- angle in the observer's horizontal (XY) plane,
  counter-clockwise from its forward (x) axis, in (-pi, pi];
* ``elevation`` -- angle above the observer's XY plane, in [-pi/2, pi/2].

The observer's frame is the world frame rotated by its heading (yaw) about
the z axis; pitch and roll are ignored (the robots are assumed level).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from . import _geometry

__all__ = ["NeighborGraph", "neighbor_graph", "relative_bearing", "UNITS"]

#: Length units a hub can report distances in: name -> factor from metres.
UNITS: dict[str, float] = {"m": 1.0, "cm": 100.0, "mm": 1000.0}


@dataclass(frozen=True)
class NeighborGraph:
    """Directed neighbour lists in CSR form (both directions of every pair).

    ``indices[ptr[i]:ptr[i+1]]`` are the rows (hub slots) seen by robot ``i``;
    ``distance``, ``azimuth``, ``elevation`` are aligned with ``indices``.
    """

    ptr: NDArray[np.int64]
    indices: NDArray[np.int32]
    distance: NDArray[np.float64]
    azimuth: NDArray[np.float64]
    elevation: NDArray[np.float64]

    @property
    def n(self) -> int:
        """Number of robots (rows)."""
        return int(self.ptr.shape[0] - 1)

    @property
    def nnz(self) -> int:
        """Number of directed neighbour entries."""
        return int(self.indices.shape[0])

    def rows(self) -> NDArray[np.int32]:
        """The observer row of every entry."""
        return np.repeat(np.arange(self.n, dtype=np.int32), np.diff(self.ptr))

    def neighbors_of(self, i: int) -> NDArray[np.int32]:
        """The rows robot ``i`` sees."""
        return self.indices[self.ptr[i]:self.ptr[i + 1]]

    def to_sparse(self):  # -> scipy.sparse.csr_matrix
        """The (unweighted) adjacency as a scipy CSR matrix."""
        from scipy.sparse import csr_matrix

        data = np.ones(self.nnz, dtype=np.int8)
        return csr_matrix((data, self.indices, self.ptr), shape=(self.n, self.n))


def relative_bearing(delta: NDArray[np.float64],
                     heading: Optional[NDArray[np.float64]] = None
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Distance, azimuth and elevation of displacement vectors ``delta`` (M, 3).

    ``heading`` (M,) is the observer's yaw in radians (None: 0).  The azimuth
    is in (-pi, pi] (``-pi`` is mapped to ``pi``).
    """
    delta = np.asarray(delta, dtype=np.float64)
    dx, dy, dz = delta[:, 0], delta[:, 1], delta[:, 2]
    if heading is not None:
        c = np.cos(heading)
        s = np.sin(heading)
        dx, dy = c * dx + s * dy, c * dy - s * dx
    horiz = np.hypot(dx, dy)
    dist = np.sqrt(horiz * horiz + dz * dz)
    az, el = _angles(dx, dy, dz, horiz)
    return dist, az, el


def _angles(x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64],
            horiz: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Azimuth in (-pi, pi] (``-pi`` is mapped to ``pi``) and elevation of
    displacements (x, y, z) already in the observer's frame, ``horiz = hypot(x, y)``."""
    az = np.arctan2(y, x)
    az[az <= -np.pi] = np.pi
    return az, np.arctan2(z, horiz)


def neighbor_graph(positions: ArrayLike, comm_range: float, *,
                   headings: Optional[ArrayLike] = None,
                   ids: Optional[ArrayLike] = None) -> NeighborGraph:
    """The robots within ``comm_range`` of each other (distance <= range).

    ``positions``: (N, 3) (or (N, 2): z = 0) in metres; ``headings``: (N,) yaw
    in radians; ``ids``: (N,) robot ids used to order each row (default: the
    row numbers; equal ids keep row order).  A robot never sees itself;
    coincident robots see each other at distance 0, azimuth 0, elevation 0.
    A row with a NaN coordinate is a robot whose position is unknown:
    it sees nobody and nobody sees it.  The values are those of
    :func:`relative_bearing` of ``positions[j] - positions[i]`` with observer
    ``i``'s heading.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"positions must have shape (N, 3) or (N, 2), got {pos.shape}")
    if pos.shape[1] == 2:
        pos = np.column_stack([pos, np.zeros(pos.shape[0])])
    if np.isinf(pos).any():
        raise ValueError("positions must be finite (NaN marks an unknown position)")
    known = ~np.isnan(pos).any(axis=1)
    everyone = bool(known.all())
    if not everyone:
        pos = np.where(known[:, None], pos, 0.0)
    n = pos.shape[0]
    if comm_range < 0:
        raise ValueError("comm_range must be >= 0")
    cos_h: Optional[NDArray[np.float64]] = None
    sin_h: Optional[NDArray[np.float64]] = None
    if headings is not None:
        head = np.asarray(headings, dtype=np.float64).reshape(-1)
        if head.shape[0] != n:
            raise ValueError(f"headings must have shape ({n},), got {np.shape(headings)}")
        cos_h = np.cos(head)
        sin_h = np.sin(head)
    key_ids = (np.arange(n, dtype=np.int64) if ids is None
               else np.ascontiguousarray(ids, dtype=np.int64).reshape(-1))
    if key_ids.shape[0] != n:
        raise ValueError("ids must have one entry per robot")
    pos = np.ascontiguousarray(pos)
    rows = None if everyone else np.flatnonzero(known)
    searched = pos if rows is None else pos[rows]
    if searched.shape[0] < 2:
        pairs = np.empty((0, 2), dtype=np.int64)
    else:
        # a midpoint-split tree builds faster and finds the same pairs (each
        # candidate is tested exactly); rows are sorted by id afterwards
        tree = cKDTree(searched, balanced_tree=False, compact_nodes=False)
        pairs = np.ascontiguousarray(
            tree.query_pairs(float(comm_range), output_type="ndarray"), dtype=np.int64)
        if rows is not None:
            pairs = np.ascontiguousarray(rows[pairs], dtype=np.int64)
    ptr, indices, x, y, z, horiz, dist = _geometry.neighbor_lists(pos, pairs, key_ids, cos_h, sin_h)
    az, el = _angles(x, y, z, horiz)
    return NeighborGraph(ptr, indices, dist, az, el)
