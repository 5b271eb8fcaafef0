# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""C kernel of :func:`pybuzz.hub.geometry.neighbor_graph`.

:func:`neighbor_lists` turns the unordered pairs that
:meth:`scipy.spatial.cKDTree.query_pairs` finds into CSR rows (both
directions of every pair), each row sorted by ``(robot id, row)``, with the
displacement ``p[j] - p[i]`` rotated into robot ``i``'s frame, in one pass
in C instead of the concatenate / argsort / fancy-indexing of numpy.
"""
from libc.math cimport hypot, sqrt
from libc.stdint cimport int32_t, int64_t, uint32_t
from libc.stdlib cimport free, malloc, qsort

import numpy as np

# Rows up to this length are sorted by insertion, longer ones by qsort.
cdef int _INSERTION_MAX = 24


cdef struct _KeyRow:
    int64_t key
    int32_t row


cdef int _cmp_keyrow(const void *a, const void *b) noexcept nogil:
    cdef const _KeyRow *x = <const _KeyRow *>a
    cdef const _KeyRow *y = <const _KeyRow *>b
    if x.key != y.key:
        return -1 if x.key < y.key else 1
    return (x.row > y.row) - (x.row < y.row)


cdef int _cmp_u32(const void *a, const void *b) noexcept nogil:
    cdef uint32_t x = (<const uint32_t *>a)[0]
    cdef uint32_t y = (<const uint32_t *>b)[0]
    return (x > y) - (x < y)


cdef class _Scratch:
    """The C buffers of one :func:`neighbor_lists` call (freed with it)."""
    cdef uint32_t *rank         # per robot: position in (id, row) order
    cdef int32_t *order         # order[rank[j]] == j
    cdef int64_t *row_off       # per robot: where its row starts in `found`
    cdef int64_t *fill          # per robot: entries placed so far
    cdef uint32_t *found        # the rows, as ranks

    def __dealloc__(self):
        free(self.rank)
        free(self.order)
        free(self.row_off)
        free(self.fill)
        free(self.found)


cdef void _sort_row(uint32_t *a, int64_t m) noexcept nogil:
    cdef int64_t i, j
    cdef uint32_t v
    if m > _INSERTION_MAX:
        qsort(a, <size_t>m, sizeof(uint32_t), _cmp_u32)
        return
    for i in range(1, m):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


def neighbor_lists(const double[:, ::1] pos, const int64_t[:, ::1] pairs,
                   const int64_t[::1] key_ids, heading_cos=None, heading_sin=None):
    """CSR rows of the pairs within range.

    ``pos``: (N, 3) float64 positions; ``pairs``: (M, 2) the pairs ``(i, j)``
    within range, each once (``cKDTree.query_pairs(r, output_type="ndarray")``);
    ``key_ids``: (N,) the ids each row is sorted by (ties: by row);
    ``heading_cos`` / ``heading_sin``: (N,) cos and sin of each observer's
    yaw, or None (no rotation).  Returns ``(ptr, indices, x, y, z, horiz,
    distance)``: the int64 row pointers, the int32 neighbour rows, and per
    entry the displacement ``p[j] - p[i]`` in observer ``i``'s frame (``x =
    c*dx + s*dy``, ``y = c*dy - s*dx``, ``z = dz``), ``horiz = hypot(x, y)``
    and ``distance = sqrt(horiz*horiz + z*z)`` (float64).
    """
    cdef Py_ssize_t n = pos.shape[0]
    cdef Py_ssize_t npairs = pairs.shape[0]
    cdef const double[::1] hc
    cdef const double[::1] hs
    cdef bint rotate = heading_cos is not None
    cdef _Scratch s = _Scratch()
    cdef int64_t i, j, e, m, nnz, a, b
    cdef double px, py, pz, ox, oy, oz, h, t
    cdef double co = 1.0, si = 0.0
    cdef bint sorted_ids
    cdef _KeyRow *kr
    if pos.shape[1] != 3:
        raise ValueError("pos must have shape (N, 3)")
    if pairs.shape[1] != 2:
        raise ValueError("pairs must have shape (M, 2)")
    if key_ids.shape[0] != n:
        raise ValueError("key_ids must have one entry per robot")
    if n >= 0x7FFFFFFF // 4:
        raise ValueError("too many robots")
    if (heading_sin is not None) != rotate:
        raise ValueError("give both heading_cos and heading_sin, or neither")
    if rotate:
        hc = heading_cos
        hs = heading_sin
        if hc.shape[0] != n or hs.shape[0] != n:
            raise ValueError("headings must have one entry per robot")
    for e in range(npairs):
        a = pairs[e, 0]
        b = pairs[e, 1]
        if a < 0 or a >= n or b < 0 or b >= n or a == b:
            raise ValueError("pairs must be distinct rows in 0 .. N-1")

    nnz = 2 * npairs
    s.rank = <uint32_t *>malloc((n + 1) * sizeof(uint32_t))
    s.order = <int32_t *>malloc((n + 1) * sizeof(int32_t))
    s.row_off = <int64_t *>malloc((n + 1) * sizeof(int64_t))
    s.fill = <int64_t *>malloc((n + 1) * sizeof(int64_t))
    s.found = <uint32_t *>malloc((nnz + 1) * sizeof(uint32_t))
    if s.rank == NULL or s.order == NULL or s.row_off == NULL or s.fill == NULL or \
            s.found == NULL:
        raise MemoryError()

    # rank of every robot in (id, row) order
    sorted_ids = True
    for i in range(1, n):
        if key_ids[i] <= key_ids[i - 1]:
            sorted_ids = False
            break
    if sorted_ids:
        for i in range(n):
            s.rank[i] = <uint32_t>i
            s.order[i] = <int32_t>i
    else:
        kr = <_KeyRow *>malloc(n * sizeof(_KeyRow))
        if kr == NULL:
            raise MemoryError()
        for i in range(n):
            kr[i].key = key_ids[i]
            kr[i].row = <int32_t>i
        qsort(kr, <size_t>n, sizeof(_KeyRow), _cmp_keyrow)
        for i in range(n):
            s.order[i] = kr[i].row
            s.rank[kr[i].row] = <uint32_t>i
        free(kr)

    # counting sort of both directions into rows, then each row by rank
    for i in range(n + 1):
        s.fill[i] = 0
    for e in range(npairs):
        s.fill[pairs[e, 0]] += 1
        s.fill[pairs[e, 1]] += 1
    s.row_off[0] = 0
    for i in range(n):
        s.row_off[i + 1] = s.row_off[i] + s.fill[i]
        s.fill[i] = 0
    for e in range(npairs):
        a = pairs[e, 0]
        b = pairs[e, 1]
        s.found[s.row_off[a] + s.fill[a]] = s.rank[b]
        s.fill[a] += 1
        s.found[s.row_off[b] + s.fill[b]] = s.rank[a]
        s.fill[b] += 1
    for i in range(n):
        _sort_row(s.found + s.row_off[i], s.row_off[i + 1] - s.row_off[i])

    # rows in robot order; per entry the displacement in the observer's frame
    ptr = np.empty(n + 1, dtype=np.int64)
    indices = np.empty(nnz, dtype=np.int32)
    xs = np.empty(nnz, dtype=np.float64)
    ys = np.empty(nnz, dtype=np.float64)
    zs = np.empty(nnz, dtype=np.float64)
    horiz = np.empty(nnz, dtype=np.float64)
    dist = np.empty(nnz, dtype=np.float64)
    cdef int64_t[::1] o_ptr = ptr
    cdef int32_t[::1] o_idx = indices
    cdef double[::1] o_x = xs
    cdef double[::1] o_y = ys
    cdef double[::1] o_z = zs
    cdef double[::1] o_h = horiz
    cdef double[::1] o_d = dist
    cdef const uint32_t *row
    o_ptr[0] = 0
    e = 0
    for i in range(n):
        if rotate:
            co = hc[i]
            si = hs[i]
        row = s.found + s.row_off[i]
        for m in range(s.row_off[i + 1] - s.row_off[i]):
            j = s.order[row[m]]
            o_idx[e] = <int32_t>j
            ox = pos[j, 0] - pos[i, 0]
            oy = pos[j, 1] - pos[i, 1]
            oz = pos[j, 2] - pos[i, 2]
            if rotate:
                t = co * ox + si * oy
                oy = co * oy - si * ox
                ox = t
            h = hypot(ox, oy)
            o_x[e] = ox
            o_y[e] = oy
            o_z[e] = oz
            o_h[e] = h
            o_d[e] = sqrt(h * h + oz * oz)
            e += 1
        o_ptr[i + 1] = e
    return ptr, indices, xs, ys, zs, horiz, dist
