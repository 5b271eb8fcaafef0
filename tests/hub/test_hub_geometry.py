"""neighbor_graph (cKDTree pairs, rows built by the C kernel) against the
all-numpy formulation it replaced: the same pairs, in the same order, with
bit-identical distance, azimuth and elevation."""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pybuzz.hub import neighbor_graph
from pybuzz.hub.geometry import NeighborGraph, relative_bearing


def reference_graph(pos: np.ndarray, comm_range: float, headings: Optional[np.ndarray] = None,
                    ids: Optional[np.ndarray] = None) -> NeighborGraph:
    """The former implementation: cKDTree pairs, one stable sort, numpy bearings."""
    pos = np.asarray(pos, dtype=np.float64)
    if pos.shape[1] == 2:
        pos = np.column_stack([pos, np.zeros(pos.shape[0])])
    n = pos.shape[0]
    key_ids = np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    if n < 2:
        pairs = np.empty((0, 2), dtype=np.int64)
    else:
        pairs = cKDTree(pos).query_pairs(float(comm_range), output_type="ndarray")
    src = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.int64, copy=False)
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.int64, copy=False)
    order = np.argsort(src * 65536 + key_ids[dst], kind="stable")
    src, dst = src[order], dst[order]
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=ptr[1:])
    head = None if headings is None else np.asarray(headings, dtype=np.float64)[src]
    dist, az, el = relative_bearing(pos[dst] - pos[src], head)
    return NeighborGraph(ptr, dst.astype(np.int32), dist, az, el)


def assert_same(g: NeighborGraph, ref: NeighborGraph) -> None:
    assert g.ptr.dtype == np.int64 and g.indices.dtype == np.int32
    assert np.array_equal(g.ptr, ref.ptr)
    assert np.array_equal(g.indices, ref.indices)
    for name in ("distance", "azimuth", "elevation"):
        a, b = getattr(g, name), getattr(ref, name)
        assert a.dtype == np.float64
        assert np.array_equal(a.view(np.int64), b.view(np.int64)), name   # bit for bit


@pytest.mark.parametrize("n", [0, 1, 2, 3, 17, 200, 1500])
def test_random_clouds_match_the_kdtree_formulation(n: int) -> None:
    rng = np.random.default_rng(n)
    side = max(math.sqrt(n), 1.0)
    pos = rng.uniform(-side, side, (n, 3))
    pos[:, 2] *= 0.2
    heads = rng.uniform(-4.0, 4.0, n)
    ids = rng.permutation(np.arange(0, 3 * n, 3))
    for r in (0.0, 0.7, 1.5, 4.0):
        assert_same(neighbor_graph(pos, r), reference_graph(pos, r))
        assert_same(neighbor_graph(pos, r, headings=heads, ids=ids),
                    reference_graph(pos, r, heads, ids))


def test_flat_swarm_with_zero_headings() -> None:
    """The hub's usual call: z = 0, every heading 0, ids in hub order."""
    rng = np.random.default_rng(7)
    pos = rng.uniform(0, 30, (900, 3))
    pos[:, 2] = 0.0
    ids = np.arange(900)[::-1].copy()
    z = np.zeros(900)
    assert_same(neighbor_graph(pos, 1.5, headings=z, ids=ids), reference_graph(pos, 1.5, z, ids))


def test_lattices_at_exactly_the_range() -> None:
    """Distances equal to the range (inclusive) and to sqrt(2), sqrt(3) ranges."""
    g1 = np.stack(np.meshgrid(np.arange(6.0), np.arange(5.0), np.arange(3.0)), -1).reshape(-1, 3)
    for scale in (1.0, 0.1, 1.5, 1e-3, 1e3):
        pos = g1 * scale
        for r in (scale, math.sqrt(2) * scale, math.sqrt(3) * scale, 2 * scale,
                  np.nextafter(scale, 0)):
            assert_same(neighbor_graph(pos, r), reference_graph(pos, r))


def test_coincident_and_degenerate_clouds() -> None:
    same = np.full((5, 3), 2.5)
    for r in (0.0, 1.0):
        g = neighbor_graph(same, r)
        assert g.nnz == 20
        assert set(g.distance.tolist()) == {0.0} and set(g.azimuth.tolist()) == {0.0}
        assert_same(g, reference_graph(same, r))
    pairs = np.array([[0.0, 0, 0], [0, 0, 0], [1e-170, 0, 0], [3.0, 0, 0], [3.0, 0, 1e-200]])
    assert_same(neighbor_graph(pairs, 0.0), reference_graph(pairs, 0.0))
    # robots spread over far more than 2**20 ranges, and far from the origin
    rng = np.random.default_rng(3)
    far = np.concatenate([rng.uniform(0, 1e7, (300, 3)), 5e6 + rng.uniform(0, 3, (40, 3))])
    assert_same(neighbor_graph(far, 1.0), reference_graph(far, 1.0))
    off = 1e9 + rng.uniform(0, 5, (200, 3))
    assert_same(neighbor_graph(off, 1.0), reference_graph(off, 1.0))
    # infinite range: everyone sees everyone
    pos = rng.uniform(-1e3, 1e3, (30, 2))
    g = neighbor_graph(pos, math.inf)
    assert g.nnz == 30 * 29
    assert_same(g, reference_graph(pos, math.inf))


def test_dense_cluster_rows_are_long_and_sorted() -> None:
    rng = np.random.default_rng(11)
    pos = rng.uniform(0, 1, (300, 3))
    ids = rng.permutation(300)
    g = neighbor_graph(pos, 5.0, ids=ids)
    assert g.nnz == 300 * 299
    for i in (0, 150, 299):
        assert np.all(np.diff(ids[g.neighbors_of(i)]) > 0)
    assert_same(g, reference_graph(pos, 5.0, ids=ids))


def test_equal_ids_keep_row_order() -> None:
    pos = np.zeros((4, 3))
    g = neighbor_graph(pos, 1.0, ids=[5, 1, 5, 1])
    assert g.indices.tolist() == [1, 3, 2, 3, 0, 2, 1, 3, 0, 1, 0, 2]


def test_infinite_positions_are_rejected() -> None:
    with pytest.raises(ValueError, match="must be finite"):
        neighbor_graph(np.array([[0.0, 0, 0], [np.inf, 0, 0]]), 1.0)


def test_unknown_positions_see_nobody_and_nobody_sees_them() -> None:
    # row 1 is a robot whose position is unknown (NaN): it has no neighbour,
    # and the others do not count it, although the origin is near them
    pos = np.array([[0.0, 0, 0], [np.nan, 0, 0], [0.5, 0, 0], [0.0, np.nan, np.nan]])
    g = neighbor_graph(pos, 1.0)
    assert g.neighbors_of(0).tolist() == [2]
    assert g.neighbors_of(1).tolist() == []
    assert g.neighbors_of(2).tolist() == [0]
    assert g.neighbors_of(3).tolist() == []
    assert g.distance.tolist() == [0.5, 0.5]


def test_kernel_rejects_bad_pairs() -> None:
    from pybuzz.hub import _geometry

    pos = np.zeros((3, 3))
    ids = np.arange(3, dtype=np.int64)
    for bad in ([[0, 3]], [[-1, 0]], [[1, 1]]):
        with pytest.raises(ValueError, match="pairs must be distinct rows"):
            _geometry.neighbor_lists(pos, np.array(bad, dtype=np.int64), ids)
    with pytest.raises(ValueError, match="pairs must have shape"):
        _geometry.neighbor_lists(pos, np.zeros((2, 3), dtype=np.int64), ids)
