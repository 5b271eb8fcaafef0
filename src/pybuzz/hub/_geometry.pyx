# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""C kernel of :func:`pybuzz.hub.geometry.neighbor_graph`.

:func:`neighbor_lists` finds every ordered pair of robots ``(i, j)``, ``i != j``,
whose squared distance, computed as ``((0 + dx*dx) + dy*dy) + dz*dz`` with
``d = p[i] - p[j]``, is ``<= r*r`` -- the test (and the summation order) of
``scipy.spatial.cKDTree.query_pairs``, so both select the same pairs -- and
returns them as CSR rows sorted by ``(robot id, row)``, with the displacement
``p[j] - p[i]`` rotated into robot ``i``'s frame.

Candidates come from a uniform grid of cubic cells (side slightly larger
than the range): a robot is only compared with the robots of its own and
the 26 surrounding cells, so the cost is linear in the number of robots at
constant density.  The cells are numbered densely (x fastest, so the three
cells of a row are one run of candidates) when the bounding box holds at
most ``4 N + 64`` of them, else hashed by their integer coordinates.
"""
from libc.math cimport floor, hypot, isfinite, sqrt
from libc.stdint cimport int32_t, int64_t, uint32_t, uint64_t
from libc.stdlib cimport calloc, free, malloc, qsort, realloc

import numpy as np

# Cell side = range * (1 + _CELL_MARGIN): absorbs the rounding of the cell
# coordinates, so two robots within range are always in adjacent cells.
cdef double _CELL_MARGIN = 1e-6
# At most 2**20 cells per axis (the cell side grows when the robots are
# spread over more than 2**20 ranges): three 21-bit coordinates make a
# hash key.
cdef double _MAX_CELLS = 1048576.0
# Smallest cell side: pairs whose squared distance underflows to 0
# (|d| < 1e-161) are still in adjacent cells.
cdef double _MIN_CELL = 1e-150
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


cdef inline uint64_t _hash(uint64_t key, int shift) noexcept nogil:
    return (key * <uint64_t>0x9E3779B97F4A7C15) >> shift


cdef inline int32_t _find(const uint64_t *hkeys, const int32_t *hvals, uint64_t mask,
                          int shift, uint64_t key) noexcept nogil:
    """Cell number of ``key`` in the open-addressing table, -1 if absent."""
    cdef uint64_t h = _hash(key, shift)
    while hvals[h] >= 0:
        if hkeys[h] == key:
            return hvals[h]
        h = (h + 1) & mask
    return -1


cdef class _Scratch:
    """The C buffers of one :func:`neighbor_lists` call (freed with it)."""
    cdef int32_t *coord         # per robot: integer cell coordinates x y z
    cdef int32_t *cell_of       # per robot: cell number
    cdef int32_t *cell_start    # per cell: first member (CSR over members)
    cdef int32_t *members       # robots grouped by cell (increasing rows per cell)
    cdef double *mpos           # members' positions, x y z, in member order
    cdef uint32_t *mrank        # members' ranks, in member order
    cdef uint32_t *rank         # per robot: position in (id, row) order
    cdef int32_t *order         # order[rank[j]] == j
    cdef uint64_t *hkeys        # hash table (sparse grids): cell key
    cdef int32_t *hvals         # hash table: cell number (-1: empty)
    cdef int64_t *row_off       # per robot: its row in `found`...
    cdef int32_t *row_len       # ... and its length
    cdef uint32_t *found        # the rows, in cell order, as ranks (grows)
    cdef int64_t cap_found

    def __dealloc__(self):
        free(self.coord)
        free(self.cell_of)
        free(self.cell_start)
        free(self.members)
        free(self.mpos)
        free(self.mrank)
        free(self.rank)
        free(self.order)
        free(self.hkeys)
        free(self.hvals)
        free(self.row_off)
        free(self.row_len)
        free(self.found)

    cdef int grow(self, int64_t need) except -1:
        """Make room for ``need`` entries in ``found``."""
        cdef int64_t cap = self.cap_found
        cdef void *p
        if need <= cap:
            return 0
        while cap < need:
            cap *= 2
        p = realloc(self.found, cap * sizeof(uint32_t))
        if p == NULL:
            raise MemoryError()
        self.found = <uint32_t *>p
        self.cap_found = cap
        return 0


cdef inline uint64_t _pack(int64_t x, int64_t y, int64_t z) noexcept nogil:
    return (<uint64_t>x << 42) | (<uint64_t>y << 21) | <uint64_t>z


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


def neighbor_lists(const double[:, ::1] pos, double comm_range, const int64_t[::1] key_ids,
                   heading_cos=None, heading_sin=None):
    """Robots within ``comm_range`` of each other, as CSR rows.

    ``pos``: (N, 3) float64 positions (finite, else ValueError); ``key_ids``:
    (N,) the ids each row is sorted by (ties: by row); ``heading_cos`` /
    ``heading_sin``: (N,) cos and sin of each observer's yaw, or None (no
    rotation).  Returns ``(ptr, indices, x, y, z, horiz, distance)``: the
    int64 row pointers, the int32 neighbour rows, and per entry the
    displacement ``p[j] - p[i]`` in observer ``i``'s frame (``x = c*dx +
    s*dy``, ``y = c*dy - s*dx``, ``z = dz``), ``horiz = hypot(x, y)`` and
    ``distance = sqrt(horiz*horiz + z*z)`` (float64).
    """
    cdef Py_ssize_t n = pos.shape[0]
    cdef const double[::1] hc
    cdef const double[::1] hs
    cdef bint rotate = heading_cos is not None
    cdef _Scratch s = _Scratch()
    cdef int64_t i, j, e, ei, me, m, nnz, ncell, hsize, base, first, last
    cdef int a, ddx, ddy, ddz, nrange, shift = 0
    cdef int32_t c, cj
    cdef int32_t rlo[27]            # candidate runs of the current cell
    cdef int32_t rhi[27]
    cdef int64_t cx[3]
    cdef int64_t dims[3]            # cells per axis
    cdef double lo[3]
    cdef double hi[3]
    cdef double extent, cell, d, r2, dsq, px, py, pz, ox, oy, oz, h, t
    cdef double co = 1.0, si = 0.0
    cdef bint one_cell, dense, sorted_ids
    cdef uint64_t key, hh, mask = 0
    cdef _KeyRow *kr
    if pos.shape[1] != 3:
        raise ValueError("pos must have shape (N, 3)")
    if key_ids.shape[0] != n:
        raise ValueError("key_ids must have one entry per robot")
    if n >= 0x7FFFFFFF // 4:
        raise ValueError("too many robots")
    if comm_range < 0:
        raise ValueError("comm_range must be >= 0")
    if (heading_sin is not None) != rotate:
        raise ValueError("give both heading_cos and heading_sin, or neither")
    if rotate:
        hc = heading_cos
        hs = heading_sin
        if hc.shape[0] != n or hs.shape[0] != n:
            raise ValueError("headings must have one entry per robot")

    # bounding box (and the finiteness check)
    for a in range(3):
        lo[a] = 0.0
        hi[a] = 0.0
    for i in range(n):
        for a in range(3):
            d = pos[i, a]
            if not isfinite(d):
                raise ValueError("positions must be finite")
            if i == 0 or d < lo[a]:
                lo[a] = d
            if i == 0 or d > hi[a]:
                hi[a] = d
    extent = 0.0
    for a in range(3):
        if hi[a] - lo[a] > extent:
            extent = hi[a] - lo[a]
    cell = comm_range * (1.0 + _CELL_MARGIN)
    if cell < extent / _MAX_CELLS:
        cell = extent / _MAX_CELLS
    if cell < _MIN_CELL:
        cell = _MIN_CELL
    # infinite range (or box): every robot in one cell; NaN range: no pair
    one_cell = not (isfinite(cell) and isfinite(extent))
    r2 = comm_range * comm_range

    s.coord = <int32_t *>malloc((3 * n + 1) * sizeof(int32_t))
    s.cell_of = <int32_t *>malloc((n + 1) * sizeof(int32_t))
    s.members = <int32_t *>malloc((n + 1) * sizeof(int32_t))
    s.mpos = <double *>malloc((3 * n + 1) * sizeof(double))
    s.mrank = <uint32_t *>malloc((n + 1) * sizeof(uint32_t))
    s.rank = <uint32_t *>malloc((n + 1) * sizeof(uint32_t))
    s.order = <int32_t *>malloc((n + 1) * sizeof(int32_t))
    s.row_off = <int64_t *>malloc((n + 1) * sizeof(int64_t))
    s.row_len = <int32_t *>malloc((n + 1) * sizeof(int32_t))
    s.cap_found = 16 * n + 64
    s.found = <uint32_t *>malloc(s.cap_found * sizeof(uint32_t))
    if s.coord == NULL or s.cell_of == NULL or s.members == NULL or s.mpos == NULL or \
            s.mrank == NULL or s.rank == NULL or s.order == NULL or s.row_off == NULL or \
            s.row_len == NULL or s.found == NULL:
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

    # integer cell coordinates (0 .. 2**20 per axis)
    for a in range(3):
        dims[a] = 1
    for i in range(n):
        for a in range(3):
            c = 0 if one_cell else <int32_t>floor((pos[i, a] - lo[a]) / cell)
            s.coord[3 * i + a] = c
            if c + 1 > dims[a]:
                dims[a] = c + 1
    dense = <double>dims[0] * <double>dims[1] * <double>dims[2] <= 4.0 * n + 64.0

    # cell numbers: dense (x fastest) or in order of first appearance (hashed)
    if dense:
        ncell = dims[0] * dims[1] * dims[2]
        for i in range(n):
            s.cell_of[i] = <int32_t>((s.coord[3 * i + 2] * dims[1] + s.coord[3 * i + 1]) * dims[0]
                                     + s.coord[3 * i])
    else:
        hsize = 4
        shift = 62
        while hsize < 2 * n:
            hsize *= 2
            shift -= 1
        mask = <uint64_t>(hsize - 1)
        s.hkeys = <uint64_t *>malloc(hsize * sizeof(uint64_t))
        s.hvals = <int32_t *>malloc(hsize * sizeof(int32_t))
        if s.hkeys == NULL or s.hvals == NULL:
            raise MemoryError()
        for hh in range(<uint64_t>hsize):
            s.hvals[hh] = -1
        ncell = 0
        for i in range(n):
            key = _pack(s.coord[3 * i], s.coord[3 * i + 1], s.coord[3 * i + 2])
            hh = _hash(key, shift)
            while s.hvals[hh] >= 0 and s.hkeys[hh] != key:
                hh = (hh + 1) & mask
            if s.hvals[hh] < 0:
                s.hkeys[hh] = key
                s.hvals[hh] = <int32_t>ncell
                ncell += 1
            s.cell_of[i] = s.hvals[hh]

    # group the robots by cell (counting sort; increasing rows in a cell)
    s.cell_start = <int32_t *>calloc(ncell + 2, sizeof(int32_t))
    if s.cell_start == NULL:
        raise MemoryError()
    for i in range(n):
        s.cell_start[s.cell_of[i] + 1] += 1
    for c in range(ncell):
        s.cell_start[c + 1] += s.cell_start[c]
    for i in range(n):
        c = s.cell_of[i]
        s.members[s.cell_start[c]] = <int32_t>i
        s.cell_start[c] += 1
    for c in range(ncell, 0, -1):       # back to the starts
        s.cell_start[c] = s.cell_start[c - 1]
    s.cell_start[0] = 0
    for e in range(n):
        j = s.members[e]
        s.mpos[3 * e] = pos[j, 0]
        s.mpos[3 * e + 1] = pos[j, 1]
        s.mpos[3 * e + 2] = pos[j, 2]
        s.mrank[e] = s.rank[j]

    # rows, cell by cell: the candidates are the members of the (up to 27)
    # cells around, as runs of members; a row keeps those within range,
    # sorted by rank
    nnz = 0
    me = 0
    while me < n:
        c = s.cell_of[s.members[me]]
        for a in range(3):
            cx[a] = s.coord[3 * s.members[me] + a]
        nrange = 0
        if dense:
            first = cx[0] - 1 if cx[0] > 0 else 0
            last = cx[0] + 1 if cx[0] + 1 < dims[0] else cx[0]
            for ddz in range(-1, 2):
                if cx[2] + ddz < 0 or cx[2] + ddz >= dims[2]:
                    continue
                for ddy in range(-1, 2):
                    if cx[1] + ddy < 0 or cx[1] + ddy >= dims[1]:
                        continue
                    base = ((cx[2] + ddz) * dims[1] + cx[1] + ddy) * dims[0]
                    rlo[nrange] = s.cell_start[base + first]
                    rhi[nrange] = s.cell_start[base + last + 1]
                    nrange += rhi[nrange] > rlo[nrange]
        else:
            for ddx in range(-1, 2):
                if cx[0] + ddx < 0 or cx[0] + ddx >= dims[0]:
                    continue
                for ddy in range(-1, 2):
                    if cx[1] + ddy < 0 or cx[1] + ddy >= dims[1]:
                        continue
                    for ddz in range(-1, 2):
                        if cx[2] + ddz < 0 or cx[2] + ddz >= dims[2]:
                            continue
                        cj = _find(s.hkeys, s.hvals, mask, shift,
                                   _pack(cx[0] + ddx, cx[1] + ddy, cx[2] + ddz))
                        if cj >= 0:
                            rlo[nrange] = s.cell_start[cj]
                            rhi[nrange] = s.cell_start[cj + 1]
                            nrange += 1
        m = 0
        for a in range(nrange):
            m += rhi[a] - rlo[a]
        for ei in range(s.cell_start[c], s.cell_start[c + 1]):
            s.grow(nnz + m)
            px = s.mpos[3 * ei]
            py = s.mpos[3 * ei + 1]
            pz = s.mpos[3 * ei + 2]
            j = nnz
            for a in range(nrange):
                for e in range(rlo[a], rhi[a]):
                    d = px - s.mpos[3 * e]
                    dsq = 0.0
                    dsq = dsq + d * d
                    d = py - s.mpos[3 * e + 1]
                    dsq = dsq + d * d
                    d = pz - s.mpos[3 * e + 2]
                    dsq = dsq + d * d
                    s.found[j] = s.mrank[e]      # kept if in range and not itself (branch-free)
                    j += (dsq <= r2) & (e != ei)
            _sort_row(s.found + nnz, j - nnz)
            s.row_off[s.members[ei]] = nnz
            s.row_len[s.members[ei]] = <int32_t>(j - nnz)
            nnz = j
        me = s.cell_start[c + 1]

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
        for m in range(s.row_len[i]):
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
