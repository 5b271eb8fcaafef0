# ------------------------------------------------------------ swarm hub loop
# The C-level fast path of pybuzz.hub.CommHub.
#
# HubLoop runs one control step of every robot of the hub in one
# C loop, in the per-step order of docs/hooks.md: for each robot, in hub order,
#
# 1. reset ``neighbors.poses`` and add every robot in range (with its distance,
#    azimuth and elevation, already computed by the geometry/channel layer);
# 2. push the messages delivered to it this step (each sender's messages in
#    the order they were collected, senders in increasing id order);
# 3. ``bvm_process_in`` (listeners run, stigmergy and membership update);
# 4. the sensor globals (``pose``, ``flying``, ``armed``: the robot I/O contract);
# 5. ``step()``;
# 6. ``bvm_process_out`` (swarm-list timer);
# 7. collect the outgoing queue into this step's Outbox within the
#    per-robot packet budget.
#
# Messages are copied once per sender per step into the Outbox; a
# later step fans them out to the receivers chosen at send time (the plan
# attached with Outbox.plan).
#
# This file is part of the ``pybuzz._bvm`` extension (included at the end of
# ``_bvm.pyx``): the hub calls the VM's C functions directly and enters and
# leaves a BuzzVM through its own ``_begin`` / ``_end``, so there is
# one boundary between Python and the VM.

cdef object _np_module = None


cdef object _numpy():
    """numpy, imported on first use (a lone BuzzVM does not need it)."""
    global _np_module
    if _np_module is None:
        import numpy
        _np_module = numpy
    return _np_module


# stages reported with errors
STAGE_NEIGHBORS = "neighbors"
STAGE_MESSAGES = "messages"
STAGE_PROCESS_IN = "process_in"
STAGE_POSE = "pose"
STAGE_STEP = "step"
STAGE_PROCESS_OUT = "process_out"
STAGE_COLLECT = "collect"


# ------------------------------------------------------------ recorders
cdef object _snapshot(BuzzVM owner, bvm_value v, int depth):
    """A Python copy of a Buzz value: tables become dicts, recursively (to a
    depth of 32); everything else converts as :meth:`BuzzVM._to_py` does."""
    cdef uint32_t cnt, i
    cdef bvm_value *keys
    cdef bvm_value *vals
    if bvm_typeof(v) == BVM_TTABLE and depth < 32:
        cnt = bvm_table_size(v)
        out = {}
        if cnt == 0:
            return out
        keys = <bvm_value *>malloc(2 * cnt * sizeof(bvm_value))
        if keys == NULL:
            raise MemoryError()
        vals = keys + cnt
        try:
            cnt = bvm_table_entries(v, keys, vals, cnt)
            for i in range(cnt):
                out[_snapshot(owner, keys[i], depth + 1)] = _snapshot(owner, vals[i], depth + 1)
        finally:
            free(keys)
        return out
    return owner._to_py(v)


# the names the loop uses in every step: the sensor globals' (the robot I/O
# contract, pybuzz.robot), in registration order, then the step function's
cdef const char *_NAMES[14]
_NAMES[:] = [b"pose", b"position", b"orientation", b"x", b"y", b"z",
             b"yaw", b"pitch", b"roll", b"altitude", b"velocity", b"flying", b"armed",
             b"step"]
DEF N_NAMES = 14
DEF N_POSE_NAMES = 13
DEF NAME_STEP = 13

# columns of the host state array given to run_step
DEF STATE_COLS = 11             # x y z yaw pitch roll vx vy vz flying armed


DEF REC_MAXARGS = 6


cdef struct _CallRec:
    int32_t hook                    # index in Recorder.hooks
    int32_t obj                     # >= 0: the args tuple is Recorder.objs[obj]
    int32_t argc
    uint8_t tags[REC_MAXARGS]       # BVM_TINT, BVM_TFLOAT or BVM_TNIL
    double vals[REC_MAXARGS]


@cython.final
cdef class Recorder:
    """Per-robot host state of the hub: hook-call recording and cached names.

    ``calls`` is the list of ``(hook name, args tuple)`` of the current step,
    in call order; arguments are snapshots (tables become dicts).  The
    recording natives stay valid as long as the VM (they are kept in the
    VM's hook list); after :meth:`detach` they record nothing.

    A call whose arguments are all numbers or nil (``goto(x, y)``, the
    common case) is kept in a C record; the Python tuples are built when
    ``calls`` is read, and :meth:`last_numeric` reads the records directly.
    Thousands of robots stepping without anyone reading their calls thus
    create no Python objects.  Calls with other arguments are snapshotted
    when they are made, as the values may change or be collected later.

    The names the loop needs in every step (pose fields, ``step``) are
    interned and pinned in the VM the first time they are needed.
    """
    #: build the ``pose`` tables for this robot (False: its code never names ``pose``)
    cdef public bint publish_pose
    cdef BuzzVM vm
    cdef bint detached
    cdef bint have_pose_names       # names[0 .. N_POSE_NAMES-1] are pinned
    cdef bint have_step_name        # names[NAME_STEP] is pinned
    cdef uint32_t step_hint         # where step was found in the globals
    cdef bvm_value names[N_NAMES]
    cdef list hooks                 # registered hook names, by index
    cdef _CallRec *recs             # recs[0 .. nrec): this step's calls
    cdef int nrec, caprec
    cdef list objs                  # snapshotted argument tuples
    cdef list cache                 # the calls as a list, until the next call

    def __cinit__(self, BuzzVM vm):
        self.vm = vm
        self.detached = False
        self.publish_pose = True
        self.have_pose_names = False
        self.have_step_name = False
        self.step_hint = 0
        self.hooks = []
        self.recs = NULL
        self.nrec = self.caprec = 0
        self.objs = []
        self.cache = None

    def __dealloc__(self):
        free(self.recs)

    @property
    def calls(self):
        """This step's hook calls: a list of ``(hook name, args tuple)``."""
        cdef int i, j
        cdef _CallRec *r
        cdef tuple args
        if self.cache is None:
            out = []
            for i in range(self.nrec):
                r = &self.recs[i]
                if r.obj >= 0:
                    args = self.objs[r.obj]
                else:
                    args = PyTuple_New(r.argc)
                    for j in range(r.argc):
                        if r.tags[j] == BVM_TINT:
                            v = <int32_t>r.vals[j]
                        elif r.tags[j] == BVM_TFLOAT:
                            v = r.vals[j]
                        else:
                            v = None
                        Py_INCREF(v)
                        PyTuple_SET_ITEM(args, j, v)
                out.append((self.hooks[r.hook], args))
            self.cache = out
        return self.cache

    def last_numeric(self, name, double[::1] row not None):
        """Write the numeric arguments of this step's last ``name(...)`` call
        into ``row`` (one per element; others stay as they are).  True if
        there was such a call."""
        cdef int i, j, n = <int>row.shape[0]
        cdef _CallRec *r
        for i in range(self.nrec - 1, -1, -1):
            r = &self.recs[i]
            if self.hooks[r.hook] != name:
                continue
            if r.obj >= 0:
                for j, a in enumerate(self.objs[r.obj][:n]):
                    if isinstance(a, (int, float)):
                        row[j] = a
            else:
                for j in range(min(n, r.argc)):
                    if r.tags[j] != BVM_TNIL:
                        row[j] = r.vals[j]
            return True
        return False

    cdef inline void clear(self) noexcept:
        """Forget the calls of the last step."""
        if self.nrec:
            self.nrec = 0
            self.cache = None
            if self.objs:
                self.objs = []

    cdef int add(self, int hook, int argc, const bvm_value *argv) except -1:
        """Record a call (snapshotting its arguments unless all are numbers or nil)."""
        cdef int i
        cdef bvm_type t
        cdef _CallRec *r
        cdef bint scalar = argc <= REC_MAXARGS
        cdef tuple args
        for i in range(argc if scalar else 0):
            t = bvm_typeof(argv[i])
            if t != BVM_TINT and t != BVM_TFLOAT and t != BVM_TNIL:
                scalar = False
                break
        if self.nrec == self.caprec:
            r = <_CallRec *>realloc(self.recs, (2 * self.caprec + 4) * sizeof(_CallRec))
            if r == NULL:
                raise MemoryError()
            self.recs = r
            self.caprec = 2 * self.caprec + 4
        r = &self.recs[self.nrec]
        r.hook = hook
        r.argc = argc
        r.obj = -1
        if scalar:
            for i in range(argc):
                t = bvm_typeof(argv[i])
                r.tags[i] = <uint8_t>t
                if t == BVM_TINT:
                    r.vals[i] = bvm_int_of(argv[i])
                elif t == BVM_TFLOAT:
                    r.vals[i] = <double>bvm_float_of(argv[i])
                else:
                    r.vals[i] = 0.0
        else:
            args = PyTuple_New(argc)
            for i in range(argc):
                v = _snapshot(self.vm, argv[i], 0)
                Py_INCREF(v)
                PyTuple_SET_ITEM(args, i, v)
            r.obj = len(self.objs)
            self.objs.append(args)
        self.nrec += 1
        self.cache = None
        return 0

    def register(self, name, canonical=None, unsigned int counts=0):
        """Register ``name`` in the VM as a recording native (VM must be loaded).

        Its calls are recorded as ``canonical`` (default ``name``).  With
        ``counts`` (a bit mask: bit n set = n arguments accepted) a call must
        pass an accepted number of arguments, all finite numbers, or the
        script stops with an error at the call (the robot I/O contract's
        hooks, :mod:`pybuzz.robot`).
        """
        cdef _RecHook h = _RecHook.__new__(_RecHook)
        cdef int rc
        h.rec = self
        h.name = str(name)
        h.mask = counts
        h.idx = len(self.hooks)
        cname = h.name.encode("utf-8")
        if self.vm.vm == NULL or bvm_module_of(self.vm.vm) == NULL:
            raise RuntimeError("Recorder.register needs a loaded VM")
        rc = bvm_register(self.vm.vm, cname, _rec_cb, <void *>h)
        if rc != BVM_OK:
            self.vm._raise_error()
        self.hooks.append(h.name if canonical is None else str(canonical))
        self.vm._hooks.append(h)     # lives as long as the VM's natives

    def detach(self):
        """Stop recording (the robot left the hub; its VM may still be used)."""
        self.detached = True
        self.clear()

    cdef inline int pose_names(self, bvm_vm *vm) noexcept:
        """Pin the pose names (once); BVM_OK or an error code."""
        if not self.have_pose_names:
            if self._pin(vm, 0, N_POSE_NAMES) != BVM_OK:
                return BVM_ERR_MEMORY
            self.have_pose_names = True
        return BVM_OK

    cdef inline int step_name(self, bvm_vm *vm) noexcept:
        """Pin ``step`` (once); BVM_OK or an error code."""
        if not self.have_step_name:
            if self._pin(vm, NAME_STEP, NAME_STEP + 1) != BVM_OK:
                return BVM_ERR_MEMORY
            self.have_step_name = True
        return BVM_OK

    cdef int _pin(self, bvm_vm *vm, int first, int end) noexcept:
        cdef int i
        cdef bvm_value v
        for i in range(first, end):
            v = bvm_string(vm, _NAMES[i], strlen(_NAMES[i]))
            if bvm_typeof(v) != BVM_TSTRING or bvm_ref(vm, v) < 0:
                return BVM_ERR_MEMORY
            self.names[i] = v
        return BVM_OK


@cython.final
cdef class _RecHook:
    cdef Recorder rec
    cdef str name
    cdef int idx
    cdef unsigned int mask          # accepted argument counts (0: any arguments)


cdef int _rec_cb(bvm_vm *vm, void *ud, bvm_value self_, int argc,
                 const bvm_value *argv, bvm_value *ret) noexcept:
    cdef _RecHook h = <_RecHook>ud
    cdef int i
    cdef bvm_type t
    ret[0] = bvm_nil()
    if h.mask:
        if argc >= 32 or not (h.mask >> argc) & 1:
            return _bad_hook_call(h, vm, argc, argv, 0)
        for i in range(argc):
            t = bvm_typeof(argv[i])
            if t == BVM_TINT:
                continue
            if t != BVM_TFLOAT or not isfinite(bvm_float_of(argv[i])):
                return _bad_hook_call(h, vm, argc, argv, i + 1)
    if h.rec.detached:
        return BVM_OK
    try:
        h.rec.add(h.idx, argc, argv)
        return BVM_OK
    except BaseException as exc:
        text = (type(exc).__name__ + ": " + str(exc)).encode("utf-8", "replace").replace(b"\0", b"?")
        return bvm_raise(vm, BVM_ERR_HOST, "%s", <const char *>text)


cdef int _bad_hook_call(_RecHook h, bvm_vm *vm, int argc, const bvm_value *argv,
                        int bad) noexcept:
    """Raise the error of a contract hook called with wrong arguments:
    ``goto(1): expected 2 or 3 numbers`` (count) or ``goto(1, "a"):
    argument 2 is a string, expected a number`` (``bad``: 1-based index)."""
    cdef int i
    cdef bytes msg
    try:
        shown = []
        for i in range(min(argc, 8)):
            shown.append(_arg_text(h.rec.vm, argv[i]))
        if argc > 8:
            shown.append("...")
        call = f"{h.name}({', '.join(shown)})"
        if bad == 0:
            counts = [str(c) for c in range(32) if (h.mask >> c) & 1]
            want = counts[0] if len(counts) == 1 else (
                ", ".join(counts[:len(counts) - 1]) + " or " + counts[len(counts) - 1])
            msg = _c_text(f"{call}: expected {want} number{'' if want == '1' else 's'}")
            return bvm_raise(vm, BVM_ERR_LNUM, "%s", <const char *>msg)
        t = bvm_typeof(argv[bad - 1])
        what = ("a non-finite number" if t == BVM_TFLOAT else
                "nil" if t == BVM_TNIL else "a " + bvm_type_name(t).decode("ascii"))
        msg = _c_text(f"{call}: argument {bad} is {what}, expected a number")
        return bvm_raise(vm, BVM_ERR_TYPE, "%s", <const char *>msg)
    except BaseException:
        return bvm_raise(vm, BVM_ERR_TYPE, "%s", b"wrong arguments to a hook")


cdef object _arg_text(BuzzVM owner, bvm_value v):
    cdef bvm_type t = bvm_typeof(v)
    if t == BVM_TSTRING:
        return repr(owner._to_py(v)).replace("'", '"')
    if t == BVM_TINT or t == BVM_TFLOAT:
        return str(owner._to_py(v))
    return bvm_type_name(t).decode("ascii")


cdef bytes _c_text(str text):
    return text.encode("utf-8", "replace").replace(b"\0", b"?")


# --------------------------------------------------------------- outbox
@cython.final
cdef class Outbox:
    """The messages collected in one step: per sender row, its messages.

    Row ``r`` is the robot at hub slot ``r`` when the step ran (``ids[r]``).
    Message ``m`` is ``data[moff[m]:moff[m+1]]``; sender row ``r`` owns
    messages ``mptr[r] .. mptr[r+1]-1`` in collection (priority) order.
    """
    cdef readonly int nrows
    cdef uint16_t *ids
    cdef int64_t *mptr
    cdef int64_t *moff
    cdef uint8_t *data
    cdef int64_t nmsg, capmsg
    cdef int64_t nbytes, capbytes
    # delivery plan (receiver-major adjacency of the send step)
    cdef readonly object plan_ptr
    cdef readonly object plan_src
    cdef readonly object plan_keep
    cdef const int64_t *pptr        # the plan's arrays (alive as plan_ptr/src/keep)
    cdef const int32_t *psrc
    cdef const uint8_t *pkeep
    cdef public int64_t deliver_at

    def __cinit__(self, int nrows):
        if nrows < 0:
            raise ValueError("nrows must be >= 0")
        self.nrows = nrows
        # zeroed: an outbox no loop has filled has rows of id 0 without messages
        self.ids = <uint16_t *>calloc(nrows + 1, sizeof(uint16_t))
        self.mptr = <int64_t *>calloc(nrows + 1, sizeof(int64_t))
        self.capmsg = 64
        self.moff = <int64_t *>malloc((self.capmsg + 1) * sizeof(int64_t))
        self.capbytes = 1024
        self.data = <uint8_t *>malloc(self.capbytes)
        if self.ids == NULL or self.mptr == NULL or self.moff == NULL or self.data == NULL:
            raise MemoryError()
        self.nmsg = 0
        self.nbytes = 0
        self.moff[0] = 0
        self.mptr[0] = 0
        self.deliver_at = -1

    def __dealloc__(self):
        free(self.ids)
        free(self.mptr)
        free(self.moff)
        free(self.data)

    cdef int _append(self, const uint8_t *msg, size_t n) except -1:
        cdef int64_t need = self.nbytes + <int64_t>n
        cdef int64_t cap
        cdef void *p
        if need > self.capbytes:
            cap = self.capbytes * 2
            while cap < need:
                cap *= 2
            p = realloc(self.data, cap)
            if p == NULL:
                raise MemoryError()
            self.data = <uint8_t *>p
            self.capbytes = cap
        if self.nmsg + 1 > self.capmsg:
            cap = self.capmsg * 2
            p = realloc(self.moff, (cap + 1) * sizeof(int64_t))
            if p == NULL:
                raise MemoryError()
            self.moff = <int64_t *>p
            self.capmsg = cap
        if n > 0:
            memcpy(self.data + self.nbytes, msg, n)
        self.nbytes = need
        self.nmsg += 1
        self.moff[self.nmsg] = self.nbytes
        return 0

    @property
    def total_messages(self):
        return self.nmsg

    @property
    def total_bytes(self):
        return self.nbytes

    def robot_ids(self):
        """Sender robot id of every row (numpy uint16 array)."""
        cdef int r
        out = _numpy().empty(self.nrows, dtype=_numpy().uint16)
        cdef uint16_t[::1] o = out
        for r in range(self.nrows):
            o[r] = self.ids[r]
        return out

    def counts(self):
        """``(messages, bytes)`` sent by each row (two int64 arrays)."""
        cdef int r
        nm = _numpy().empty(self.nrows, dtype=_numpy().int64)
        nb = _numpy().empty(self.nrows, dtype=_numpy().int64)
        cdef int64_t[::1] a = nm
        cdef int64_t[::1] b = nb
        for r in range(self.nrows):
            a[r] = self.mptr[r + 1] - self.mptr[r]
            b[r] = self.moff[self.mptr[r + 1]] - self.moff[self.mptr[r]]
        return nm, nb

    def messages(self, int row):
        """The messages of sender ``row`` as a list of bytes."""
        cdef int64_t m
        if not 0 <= row < self.nrows:
            raise IndexError(row)
        return [self.data[self.moff[m]:self.moff[m + 1]] for m in range(self.mptr[row], self.mptr[row + 1])]

    def plan(self, ptr, src, keep, int64_t deliver_at):
        """Attach the receivers: row ``r`` receives the packets of sender rows
        ``src[ptr[r]:ptr[r+1]]`` for which ``keep`` is true."""
        ptr = _numpy().ascontiguousarray(ptr, dtype=_numpy().int64)
        src = _numpy().ascontiguousarray(src, dtype=_numpy().int32)
        keep = _numpy().ascontiguousarray(keep, dtype=_numpy().uint8)
        cdef const int64_t[::1] p = ptr
        cdef const int32_t[::1] sr = src
        cdef Py_ssize_t r, e
        cdef bint ok = p.shape[0] == self.nrows + 1 and sr.shape[0] == keep.shape[0]
        if ok:
            ok = p[0] == 0 and p[self.nrows] == sr.shape[0]
        r = 0
        while ok and r < self.nrows:
            ok = p[r + 1] >= p[r]
            r += 1
        e = 0
        while ok and e < sr.shape[0]:
            ok = 0 <= sr[e] < self.nrows
            e += 1
        if not ok:
            raise ValueError("inconsistent delivery plan")
        cdef const uint8_t[::1] kp = keep
        self.plan_ptr = ptr
        self.plan_src = src
        self.plan_keep = keep
        self.pptr = &p[0]
        self.psrc = &sr[0] if sr.shape[0] else NULL
        self.pkeep = &kp[0] if kp.shape[0] else NULL
        self.deliver_at = deliver_at

    cdef int push_row(self, bvm_vm *vm, int32_t row) noexcept:
        """Push the kept messages that receiver ``row`` gets (plan attached)
        into ``vm``'s incoming queue: each sender's in collection order,
        senders as the plan lists them.  BVM_OK or the first error code."""
        cdef int64_t e, m
        cdef int32_t src
        cdef int rc
        for e in range(self.pptr[row], self.pptr[row + 1]):
            if not self.pkeep[e]:
                continue
            src = self.psrc[e]
            for m in range(self.mptr[src], self.mptr[src + 1]):
                rc = bvm_in_push(vm, self.ids[src], self.data + self.moff[m],
                                 <size_t>(self.moff[m + 1] - self.moff[m]))
                if rc != BVM_OK:
                    return rc
        return BVM_OK

    def rows_for(self, const int64_t[::1] ids, active):
        """Row of each current hub slot in this outbox (int32 array).

        Slot ``k`` is robot ``ids[k]``; its row is -1 when that robot was not
        a sender of this outbox or when ``active[k]`` (bool array) is false.
        """
        cdef const uint8_t[::1] act = _numpy().ascontiguousarray(active, dtype=_numpy().bool_).view(_numpy().uint8)
        cdef Py_ssize_t n = ids.shape[0], k
        cdef int r
        cdef int32_t *lut
        cdef bint same = n == self.nrows
        if act.shape[0] != n:
            raise ValueError("active must have one flag per slot")
        rows = _numpy().empty(n, dtype=_numpy().int32)
        cdef int32_t[::1] o = rows
        k = 0
        while same and k < n:
            same = ids[k] == self.ids[k]
            k += 1
        if same:
            for k in range(n):
                o[k] = <int32_t>k if act[k] else -1
            return rows
        lut = <int32_t *>malloc(65536 * sizeof(int32_t))
        if lut == NULL:
            raise MemoryError()
        memset(lut, 0xFF, 65536 * sizeof(int32_t))     # -1
        for r in range(self.nrows):
            lut[self.ids[r]] = r
        for k in range(n):
            o[k] = lut[ids[k]] if act[k] and 0 <= ids[k] <= 0xFFFF else -1
        free(lut)
        return rows

    def delivery_counts(self, const int32_t[::1] rows):
        """``(delivered messages, delivered bytes, dropped messages)`` of the plan
        when slot ``k`` receives as row ``rows[k]`` (-1: none).

        Counted per message and receiver row: delivered when the packet is
        kept and the row has a receiver, dropped otherwise.
        """
        cdef const int64_t[::1] ptr
        cdef const int32_t[::1] src
        cdef const uint8_t[::1] keep
        cdef uint8_t *present
        cdef Py_ssize_t k
        cdef int r
        cdef int32_t sr
        cdef int64_t e, msgs, delivered = 0, nbytes = 0, dropped = 0
        if self.plan_ptr is None:
            raise ValueError("the outbox has no delivery plan")
        ptr = self.plan_ptr
        src = self.plan_src
        keep = self.plan_keep
        present = <uint8_t *>calloc(self.nrows + 1, 1)
        if present == NULL:
            raise MemoryError()
        for k in range(rows.shape[0]):
            if rows[k] >= self.nrows:
                free(present)
                raise IndexError("row out of range")
            if rows[k] >= 0:
                present[rows[k]] = 1
        for r in range(self.nrows):
            for e in range(ptr[r], ptr[r + 1]):
                sr = src[e]
                msgs = self.mptr[sr + 1] - self.mptr[sr]
                if keep[e] and present[r]:
                    delivered += msgs
                    nbytes += self.moff[self.mptr[sr + 1]] - self.moff[self.mptr[sr]]
                else:
                    dropped += msgs
        free(present)
        return delivered, nbytes, dropped


# ---------------------------------------------------------------- loop
@cython.final
cdef class HubLoop:
    """The robots of a hub as C arrays, and the per-step loop over them."""
    cdef int n
    cdef bvm_vm **raw
    cdef uint16_t *ids
    cdef uint8_t *active
    cdef list vms
    cdef list recorders
    cdef readonly double vm_time
    cdef readonly double hub_time
    cdef readonly int64_t rejected
    cdef readonly list oversized
    cdef readonly list errors

    def __cinit__(self):
        self.n = 0
        self.raw = NULL
        self.ids = NULL
        self.active = NULL
        self.vms = []
        self.recorders = []
        self.oversized = []
        self.errors = []

    def __dealloc__(self):
        free(self.raw)
        free(self.ids)
        free(self.active)

    def set_robots(self, list vms, list recorders, active, ids):
        """Install the robots (BuzzVM list, Recorder list, active flags, robot ids)."""
        cdef int n = len(vms), k
        cdef BuzzVM bv
        if len(recorders) != n or len(active) != n or len(ids) != n:
            raise ValueError("set_robots: lists of different lengths")
        for k in range(n):
            if not isinstance(vms[k], BuzzVM):
                raise TypeError("set_robots: vms must be BuzzVM objects")
            if not isinstance(recorders[k], Recorder):
                raise TypeError("set_robots: recorders must be Recorder objects")
            if not 0 <= ids[k] <= 0xFFFF:
                raise ValueError("set_robots: robot ids must be in 0..65535")
        self.n = 0
        free(self.raw)
        free(self.ids)
        free(self.active)
        self.raw = <bvm_vm **>malloc((n + 1) * sizeof(bvm_vm *))
        self.ids = <uint16_t *>malloc((n + 1) * sizeof(uint16_t))
        self.active = <uint8_t *>malloc(n + 1)
        if self.raw == NULL or self.ids == NULL or self.active == NULL:
            self.n = 0
            raise MemoryError()
        for k in range(n):
            bv = <BuzzVM>vms[k]
            self.raw[k] = bv.vm
            self.ids[k] = <uint16_t>ids[k]
            if bv.vm == NULL:       # closed: kept as an inactive slot
                self.active[k] = 0
                continue
            self.active[k] = 1 if active[k] else 0
        self.n = n
        self.vms = list(vms)
        self.recorders = list(recorders)

    def begin_step(self):
        """Forget the errors and oversized messages of the previous step (call
        before this step's :meth:`deliver`/:meth:`push`, whose failures are
        then reported with those of :meth:`run_step`)."""
        self.errors = []
        self.oversized = []

    def active_flags(self):
        """Current active flag of each slot (bool array)."""
        cdef int k
        out = _numpy().zeros(self.n, dtype=bool)
        for k in range(self.n):
            out[k] = self.active[k] != 0
        return out

    cdef int _fail(self, int k, str stage, int rc) except -1:
        """Turn robot k's pending error into an exception; deactivate it."""
        cdef BuzzVM bv = <BuzzVM>self.vms[k]
        self.active[k] = 0
        try:
            bv._after_entry(rc)
        except Exception as exc:
            self.errors.append((k, stage, exc))
            return 0
        except BaseException:
            # Ctrl-C: not the robot's fault; it stays active, the step stops
            self.active[k] = 1
            raise
        # rc != OK but no pending error in the VM: report it anyway
        self.errors.append((k, stage, RuntimeError(f"VM call failed with code {rc}")))
        return 0


    def push(self, int k, int sender, const uint8_t[::1] msg):
        """Append a raw message to slot k's incoming queue (for tests/injection)."""
        cdef int rc
        if not 0 <= k < self.n:
            raise IndexError(k)
        if not 0 <= sender <= 0xFFFF:
            raise ValueError("sender must be in 0..65535")
        if (<BuzzVM>self.vms[k]).vm == NULL or not self.active[k]:
            return
        if msg.shape[0] == 0:
            rc = bvm_in_push(self.raw[k], <uint16_t>sender, NULL, 0)
        else:
            rc = bvm_in_push(self.raw[k], <uint16_t>sender, &msg[0], <size_t>msg.shape[0])
        if rc != BVM_OK:
            self._fail(k, STAGE_MESSAGES, rc)

    def deliver(self, Outbox inbox, const int32_t[::1] rows):
        """Push every kept message of ``inbox`` now (slot k receives row rows[k])."""
        cdef int k, rc
        cdef int32_t row
        if rows.shape[0] != self.n:
            raise ValueError("rows must have n entries")
        if inbox.plan_ptr is None:
            raise ValueError("the outbox has no delivery plan")
        for k in range(self.n):
            if rows[k] >= inbox.nrows:
                raise ValueError("inbox row out of range")
        for k in range(self.n):
            row = rows[k]
            if row < 0 or not self.active[k] or (<BuzzVM>self.vms[k]).vm == NULL:
                continue
            rc = inbox.push_row(self.raw[k], row)
            if rc != BVM_OK:
                self._fail(k, STAGE_MESSAGES, rc)

    def run_step(self, const int64_t[::1] nb_ptr, const int32_t[::1] nb_idx,
                 const float[::1] dist, const float[::1] azim, const float[::1] elev,
                 pose, Outbox inbox, inbox_rows, int64_t budget, bint have_vel=False,
                 bint have_status=False):
        """Run one step of every active robot; returns the step's Outbox.

        ``nb_ptr``/``nb_idx``: CSR over slots, row k = the slots robot k sees
        (in the order they are added); ``dist``/``azim``/``elev`` per entry.
        ``pose``: float64 (n, 11) array x y z yaw pitch roll vx vy vz flying
        armed (the sensor globals; x NaN: position unknown, ``pose`` nil), or
        None; ``have_vel``/``have_status``: columns 6-8 / 9-10 are given.
        ``inbox``: the Outbox delivered this step (or None) and
        ``inbox_rows[k]`` the row of slot k in it (-1: none).
        ``budget``: packet size in bytes (<= 0: unlimited).
        Errors are appended to :attr:`errors` as ``(slot, stage, exception)``.
        """
        cdef int n = self.n, k
        cdef int64_t e
        cdef uint16_t *nb_ids
        cdef const double[:, ::1] pz
        cdef const int32_t[::1] in_rows
        cdef bint have_pose = pose is not None
        cdef bint have_in = inbox is not None and inbox.plan_ptr is not None
        if nb_ptr.shape[0] != n + 1:
            raise ValueError("nb_ptr must have n + 1 entries")
        if nb_idx.shape[0] != nb_ptr[n] or dist.shape[0] != nb_idx.shape[0] or \
                azim.shape[0] != nb_idx.shape[0] or elev.shape[0] != nb_idx.shape[0]:
            raise ValueError("neighbour arrays of inconsistent lengths")
        if have_pose:
            pz = pose
            if pz.shape[0] != n or pz.shape[1] != STATE_COLS:
                raise ValueError("pose must be an (n, 11) float64 array")
        if have_in:
            in_rows = inbox_rows
            if in_rows.shape[0] != n:
                raise ValueError("inbox_rows must have n entries")
            for k in range(n):
                if in_rows[k] >= inbox.nrows:
                    raise ValueError("inbox row out of range")
        for e in range(nb_idx.shape[0]):
            if nb_idx[e] < 0 or nb_idx[e] >= n:
                raise ValueError("neighbour index out of range")
        # robot id of every neighbour entry (for bvm_neighbors_set)
        nb_ids = <uint16_t *>malloc((nb_idx.shape[0] + 1) * sizeof(uint16_t))
        if nb_ids == NULL:
            raise MemoryError()
        try:
            for e in range(nb_idx.shape[0]):
                nb_ids[e] = self.ids[nb_idx[e]]
            return self._run_robots(nb_ptr, nb_ids, dist, azim, elev, pose, inbox, inbox_rows,
                                    budget, have_vel, have_status)
        finally:
            free(nb_ids)

    cdef Outbox _run_robots(self, const int64_t[::1] nb_ptr, const uint16_t *nb_ids,
                            const float[::1] dist, const float[::1] azim, const float[::1] elev,
                            pose, Outbox inbox, inbox_rows, int64_t budget, bint have_vel,
                            bint have_status):
        """The loop of :meth:`run_step` over the robots (arguments checked)."""
        cdef int n = self.n, k, rc
        cdef int64_t e0
        cdef uint32_t deg
        cdef int32_t row
        cdef bvm_vm *vm
        cdef bvm_vm *nxt
        cdef BuzzVM bv
        cdef Outbox out = Outbox(n)
        cdef double t0, t1, t_start, vm_acc = 0.0
        cdef const double[:, ::1] pz
        cdef const int32_t[::1] in_rows
        cdef bint have_pose = pose is not None
        cdef bint have_in = inbox is not None and inbox.plan_ptr is not None
        cdef const uint8_t *msg
        cdef size_t mlen
        cdef int64_t used
        cdef uint64_t rej0
        cdef int64_t rej_acc = 0
        cdef Recorder rec
        if have_pose:
            pz = pose
        if have_in:
            in_rows = inbox_rows
        t_start = _monotonic()
        for k in range(n):
            if (k & 255) == 255:
                PyErr_CheckSignals()    # Ctrl-C between robots of a large swarm
            out.ids[k] = self.ids[k]
            out.mptr[k + 1] = out.mptr[k]
            rec = <Recorder>self.recorders[k]
            rec.clear()
            if not self.active[k]:
                continue
            bv = <BuzzVM>self.vms[k]
            vm = bv.vm
            # the next robot's state is cold with thousands of robots: fetch
            # it while this one runs, a slice before each stage (requests in
            # one burst would stall this robot's own)
            nxt = (<BuzzVM>self.vms[k + 1]).vm if k + 1 < n and self.active[k + 1] else NULL
            bvm_prefetch_part(nxt, 0, 4)
            if vm == NULL:          # closed by its owner since set_robots
                self.active[k] = 0
                self.errors.append((k, STAGE_NEIGHBORS, _closed_error()))
                continue
            self.raw[k] = vm
            if bvm_get_state(vm) == BVM_STATE_ERROR:
                self._fail(k, STAGE_NEIGHBORS, BVM_ERR_STATE)
                continue
            # 1. neighbours
            e0 = nb_ptr[k]
            deg = <uint32_t>(nb_ptr[k + 1] - e0)
            if deg == 0:
                rc = bvm_neighbors_set(vm, 0, NULL, NULL, NULL, NULL)
            else:
                rc = bvm_neighbors_set(vm, deg, nb_ids + e0, &dist[e0], &azim[e0], &elev[e0])
            if rc != BVM_OK:
                self._fail(k, STAGE_NEIGHBORS, rc)
                continue
            # 2. messages delivered this step
            if have_in:
                row = in_rows[k]
                if row >= 0:
                    rc = inbox.push_row(vm, row)
                    if rc != BVM_OK:
                        self._fail(k, STAGE_MESSAGES, rc)
                        continue
            bvm_prefetch_part(nxt, 1, 4)
            # 3. incoming messages (listeners run)
            rej0 = bvm_msg_rejected(vm)
            t0 = _monotonic()
            bv._begin(True)          # the watchdog covers the whole robot step
            rc = bvm_process_in(vm)
            if not bv._end(rc):
                vm_acc += _monotonic() - t0
                rej_acc += <int64_t>(bvm_msg_rejected(vm) - rej0)
                self._fail(k, STAGE_PROCESS_IN, rc)
                continue
            t1 = _monotonic()
            vm_acc += t1 - t0
            rej_acc += <int64_t>(bvm_msg_rejected(vm) - rej0)
            # 4. host sensor globals
            if have_pose:
                rc = rec.pose_names(vm)      # registered either way: same string ids
                if rc == BVM_OK and rec.publish_pose:
                    rc = _put_pose(vm, rec.names, &pz[k, 0], have_vel)
                if rc == BVM_OK and have_status:
                    rc = _put_status(vm, rec.names, &pz[k, 0])
                if rc != BVM_OK:
                    self._fail(k, STAGE_POSE, rc)
                    continue
            bvm_prefetch_part(nxt, 2, 4)
            # 5. step()
            t0 = _monotonic()
            bv._begin(False)
            rc = rec.step_name(vm)
            if rc == BVM_OK:
                rc = _call_step(vm, rec.names[NAME_STEP], &rec.step_hint)
            if not bv._end(rc):
                vm_acc += _monotonic() - t0
                self._fail(k, STAGE_STEP, rc)
                continue
            # 6. outgoing processing (swarm-list timer)
            bv._begin(False)
            rc = bvm_process_out(vm)
            if not bv._end(rc):
                vm_acc += _monotonic() - t0
                self._fail(k, STAGE_PROCESS_OUT, rc)
                continue
            vm_acc += _monotonic() - t0
            bvm_prefetch_part(nxt, 3, 4)
            # 7. collect within the packet budget (2-byte id + (2-byte length + payload)*)
            used = 2
            while True:
                mlen = bvm_out_peek(vm, &msg)
                if mlen == 0:
                    break
                if budget > 0:
                    if <int64_t>mlen + 4 > budget:
                        self.oversized.append((k, <int64_t>mlen, msg[0]))
                        bvm_out_pop(vm)
                        continue
                    if used + 2 + <int64_t>mlen > budget:
                        break
                used += 2 + <int64_t>mlen
                out._append(msg, mlen)
                bvm_out_pop(vm)
            out.mptr[k + 1] = out.nmsg
            # (no explicit collection: the VM collects the neighbour tables,
            # pose and decoded messages the hub creates at its next host
            # entry, bvm_process_in / bvm_call, when its debt is due)
        t1 = _monotonic()
        self.vm_time = vm_acc
        self.hub_time = (t1 - t_start) - vm_acc
        self.rejected = rej_acc
        return out


cdef int _put_pose(bvm_vm *vm, const bvm_value *nm, const double *st, bint have_vel) noexcept:
    """The ``pose`` global from one row of the host state (``st``: x y z yaw
    pitch roll vx vy vz): ``{.position = {.x, .y, .z, .altitude}, .orientation
    = {.yaw, .pitch, .roll}[, .velocity = {.x, .y, .z}]}``, or nil when the
    position is unknown (x is NaN).  ``nm``: the pinned names
    (:meth:`Recorder.pose_names`).
    """
    cdef bvm_value tp, tpos, tori, tvel
    cdef int rc, i
    if isnan(st[0]):
        return bvm_table_put(vm, bvm_globals_table(vm), nm[0], bvm_nil())
    tp = bvm_table_new_sized(vm, 3 if have_vel else 2)
    tpos = bvm_table_new_sized(vm, 4)
    tori = bvm_table_new_sized(vm, 3)
    if bvm_typeof(tp) != BVM_TTABLE or bvm_typeof(tpos) != BVM_TTABLE or \
            bvm_typeof(tori) != BVM_TTABLE:
        return BVM_ERR_MEMORY
    rc = BVM_OK
    for i in range(3):                  # position.x y z, orientation.yaw pitch roll
        if rc == BVM_OK:
            rc = bvm_table_put(vm, tpos, nm[3 + i], bvm_float(<float>st[i]))
    if rc == BVM_OK:
        rc = bvm_table_put(vm, tpos, nm[9], bvm_float(<float>st[2]))      # altitude
    for i in range(3):
        if rc == BVM_OK:
            rc = bvm_table_put(vm, tori, nm[6 + i], bvm_float(<float>st[3 + i]))
    if rc == BVM_OK:
        rc = bvm_table_put(vm, tp, nm[1], tpos)
    if rc == BVM_OK:
        rc = bvm_table_put(vm, tp, nm[2], tori)
    if rc == BVM_OK and have_vel:
        tvel = bvm_table_new_sized(vm, 3)
        if bvm_typeof(tvel) != BVM_TTABLE:
            return BVM_ERR_MEMORY
        for i in range(3):
            if rc == BVM_OK:
                rc = bvm_table_put(vm, tvel, nm[3 + i], bvm_float(<float>st[6 + i]))
        if rc == BVM_OK:
            rc = bvm_table_put(vm, tp, nm[10], tvel)
    if rc == BVM_OK:
        rc = bvm_table_put(vm, bvm_globals_table(vm), nm[0], tp)
    return rc


cdef int _put_status(bvm_vm *vm, const bvm_value *nm, const double *st) noexcept:
    """The ``flying`` and ``armed`` globals (1 / 0) from columns 9 and 10 of
    one row of the host state."""
    cdef int rc = bvm_table_put(vm, bvm_globals_table(vm), nm[11],
                                bvm_int(1 if st[9] != 0.0 else 0))
    if rc == BVM_OK:
        rc = bvm_table_put(vm, bvm_globals_table(vm), nm[12], bvm_int(1 if st[10] != 0.0 else 0))
    return rc


cdef int _call_step(bvm_vm *vm, bvm_value name, uint32_t *hint) noexcept:
    """``bvm_call_name(vm, "step", 0, NULL, NULL)`` with the name already
    interned (``name``, pinned): the same lookup, errors and call."""
    cdef bvm_value f
    cdef bvm_type t
    cdef int rc = bvm_table_get_hint(vm, bvm_globals_table(vm), name, hint, &f)
    if rc != BVM_OK:
        return rc
    t = bvm_typeof(f)
    if t == BVM_TNIL:
        return bvm_raise(vm, BVM_ERR_TYPE, "cannot find function '%s()'", b"step")
    if t != BVM_TCLOSURE:
        return bvm_raise(vm, BVM_ERR_TYPE, "function '%s()': expected closure, got %s", b"step",
                         bvm_type_name(t))
    return bvm_call(vm, f, 0, NULL, NULL)


def _closed_error():
    from pybuzz.errors import BuzzStateError
    return BuzzStateError("invalid state: the VM is closed", code="STATE")

