# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Python binding of the Buzz virtual machine (``csrc/bvm``).

:class:`BuzzVM` is one robot's VM.  Values cross the boundary as follows:

=================  ==========================================================
Buzz               Python
=================  ==========================================================
nil                ``None``
integer            ``int`` (Python ints wrap to 32 bits on the way in)
float              ``float`` (rounded to float32 on the way in)
string             ``str`` (UTF-8; invalid bytes round-trip via surrogateescape)
table              :class:`BuzzTable` (a live ``MutableMapping`` proxy);
                   ``dict``/``Mapping`` (recursively), ``list``/``tuple``
                   (keys 0..n-1) become new tables
closure            :class:`BuzzClosure` (callable); a Python callable becomes
                   a native closure
userdata           :class:`BuzzUserdata`
=================  ==========================================================

A ``BuzzVM`` is not thread-safe: the GIL is held while the VM runs.
"""
cimport cython
from libc.stdint cimport uint8_t, uint16_t, uint32_t, int32_t, int64_t, uint64_t
from libc.stdlib cimport calloc, malloc, realloc, free
from libc.string cimport memcpy, memset, strlen
from libc.math cimport isfinite, isnan
from cpython.mem cimport PyMem_Malloc, PyMem_Free
from cpython.ref cimport PyObject, Py_INCREF
from cpython.exc cimport PyErr_CheckSignals
from cpython.tuple cimport PyTuple_New, PyTuple_SET_ITEM
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

from pybuzz.cbvm cimport *

import collections.abc
import inspect
import logging
import numbers
import operator
import os
import sys

from pybuzz.errors import (
    ERROR_CLASSES,
    BuzzBytecodeError,
    BuzzError,
    BuzzHostError,
    BuzzRuntimeError,
    BuzzStateError,
)

cdef extern from "Python.h":
    long long PyLong_AsLongLongAndOverflow(object o, int *overflow) except? -1
    object PyUnicode_DecodeUTF8(const char *s, Py_ssize_t size, const char *errors)

cdef extern from *:
    """
    #include "bvm_opcodes.h"
    typedef struct { const char *name; const char *arg; int pop; int push; } pybuzz_opinfo;
    static const pybuzz_opinfo pybuzz_opinfo_table[] = {
    #define PYBUZZ_OPROW(n, a, p, q) {#n, #a, p, q},
      BVM_OPCODES(PYBUZZ_OPROW)
    #undef PYBUZZ_OPROW
    };
    static const int pybuzz_opinfo_count =
        (int)(sizeof pybuzz_opinfo_table / sizeof pybuzz_opinfo_table[0]);
    """
    ctypedef struct pybuzz_opinfo:
        const char *name
        const char *arg
        int pop
        int push
    const pybuzz_opinfo *pybuzz_opinfo_table
    const int pybuzz_opinfo_count

_log = logging.getLogger("pybuzz.vm")

#: Version of the C VM and of the bytecode format it reads.
VM_VERSION = BVM_VERSION.decode("ascii")
BYTECODE_VERSION = (BVM_BYTECODE_MAJOR, BVM_BYTECODE_MINOR)
#: the first bytes of a bytecode module, as the VM checks them
BYTECODE_MAGIC = (<const char *>BVM_MAGIC)[:BVM_MAGIC_LEN]

#: VM error code names, indexed by the C ``bvm_error`` value.
ERROR_CODE_NAMES = ("NONE", "INSTR", "STACK", "LNUM", "PC", "FLIST", "TYPE", "STRING",
                    "SWARM", "ARITH", "BUDGET", "MEMORY", "HOST", "STATE", "MESSAGE")
_CODE_NUMBERS = {name: i for i, name in enumerate(ERROR_CODE_NAMES)}
_STATE_NAMES = ("nocode", "ready", "done", "error")
_Mapping = collections.abc.Mapping
_POS_KINDS = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)


def opcode_table():
    """The instruction table of the C VM (``BVM_OPCODES`` X-macro).

    Returns a list of ``(name, argkind, pop, push)`` in opcode order; ``pop``
    is -1 for "argument + 1" (``CALL``).
    """
    cdef int i
    return [(pybuzz_opinfo_table[i].name.decode("ascii"),
             pybuzz_opinfo_table[i].arg.decode("ascii"),
             pybuzz_opinfo_table[i].pop, pybuzz_opinfo_table[i].push)
            for i in range(pybuzz_opinfo_count)]


def error_description(code):
    """The description of an error code name (``"TYPE"`` -> ``"type mismatch"``)."""
    return bvm_error_desc(<bvm_error>_CODE_NUMBERS[code]).decode("utf-8")


cdef inline int32_t _wrap32(object x) except? -1:
    """A Python int wrapped to a signed 32-bit integer."""
    cdef int overflow = 0
    cdef long long v = PyLong_AsLongLongAndOverflow(x, &overflow)
    if overflow:
        v = <long long>(x & 0xFFFFFFFF)
    return <int32_t><uint32_t>(<unsigned long long>v & 0xFFFFFFFFULL)


cdef inline bytes _cname(object name):
    """A Buzz name as a NUL-free UTF-8 C string."""
    if not isinstance(name, str):
        raise TypeError(f"Buzz names are strings, not {type(name).__name__}")
    b = (<str>name).encode("utf-8", "surrogateescape")
    if b"\0" in b:
        raise ValueError("Buzz names cannot contain NUL characters")
    return b


def _arity(fn):
    """``(min, max)`` positional arguments of ``fn`` (max -1: unbounded)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return 0, -1
    nmin = 0
    nmax = 0
    for p in sig.parameters.values():
        if p.kind in _POS_KINDS:
            nmax += 1
            if p.default is p.empty:
                nmin += 1
        elif p.kind == inspect.Parameter.VAR_POSITIONAL:
            return nmin, -1
    return nmin, nmax


def _count_text(nmin, nmax):
    """How the arity of a hook reads in an LNUM error message."""
    if nmax < 0:
        return f"expected at least {nmin} parameters"
    if nmin == nmax:
        return f"expected {nmin} parameters"
    counts = [str(i) for i in range(nmin, nmax + 1)]
    if len(counts) == 2:
        return f"expected {counts[0]} or {counts[1]} parameters"
    last = counts.pop()
    return f"expected {', '.join(counts)}, or {last} parameters"


# ---------------------------------------------------------------- hooks
@cython.final
@cython.no_gc_clear
cdef class _Hook:
    """A Python callable registered as a native function of one VM."""
    cdef object fn
    cdef PyObject *owner     # the BuzzVM (borrowed: the VM keeps its hooks alive)
    cdef int nmin
    cdef int nmax
    cdef bytes name


cdef int _hook_cb(bvm_vm *vm, void *ud, bvm_value self_, int argc,
                  const bvm_value *argv, bvm_value *ret) noexcept:
    """Trampoline of every Python hook: never lets a Python exception into C."""
    cdef _Hook h = <_Hook>ud
    cdef BuzzVM owner = <BuzzVM>h.owner
    cdef object result
    cdef object fn = h.fn
    cdef int i
    try:
        if argc < h.nmin or (h.nmax >= 0 and argc > h.nmax):
            text = f"{_count_text(h.nmin, h.nmax)}, got {argc}".encode("utf-8")
            return bvm_raise(vm, BVM_ERR_LNUM, "%s", <const char *>text)
        if argc == 0:
            result = fn()
        elif argc == 1:
            result = fn(owner._to_py(argv[0]))
        elif argc == 2:
            result = fn(owner._to_py(argv[0]), owner._to_py(argv[1]))
        elif argc == 3:
            result = fn(owner._to_py(argv[0]), owner._to_py(argv[1]), owner._to_py(argv[2]))
        else:
            result = fn(*[owner._to_py(argv[i]) for i in range(argc)])
        if result is None:
            ret[0] = bvm_nil()
        else:
            ret[0] = owner._from_py(result)
        if bvm_get_state(vm) == BVM_STATE_ERROR:
            # an error is still pending (the wrapper clears the ones it
            # raises): it must not be lost, so the call fails with it.
            return bvm_error_code(vm)
        return BVM_OK
    except BaseException as exc:
        return _hook_failed(owner, vm, exc)


cdef int _hook_failed(BuzzVM owner, bvm_vm *vm, object exc) noexcept:
    """Record a hook's exception and put the VM into the matching error."""
    cdef bytes text
    cdef int code = BVM_ERR_HOST
    try:
        owner._pending_exc = exc
        if (isinstance(exc, BuzzRuntimeError) and not getattr(exc, "_pybuzz_from_vm", False)
                and exc.code in _CODE_NUMBERS and exc.code not in ("NONE", "HOST")):
            # a hook signalling a Buzz error on purpose, e.g.
            # raise BuzzTypeError("type mismatch: expected integer, got string")
            code = _CODE_NUMBERS[exc.code]
            desc = bvm_error_desc(<bvm_error>code).decode("utf-8")
            detail = str(exc.message)
            if detail.startswith(desc + ": "):
                detail = detail[len(desc) + 2:]
            elif detail == desc:
                detail = ""
            text = detail.encode("utf-8", "surrogateescape").replace(b"\0", b"?")
        else:
            detail = str(exc)
            msg = type(exc).__name__ + (": " + detail if detail else "")
            text = msg.encode("utf-8", "surrogateescape").replace(b"\0", b"?")
        return bvm_raise(vm, <bvm_error>code, "%s", <const char *>text)
    except BaseException:
        return bvm_raise(vm, BVM_ERR_HOST, "%s", b"exception in a Python hook")


cdef inline double _monotonic() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return <double>ts.tv_sec + <double>ts.tv_nsec * 1e-9


#: instructions between two host checks (Ctrl-C, watchdog): well under a
#: millisecond of VM time
_CHECK_EVERY = 1 << 15


cdef int _check_cb(bvm_vm *vm, void *ud) noexcept:
    """The VM's periodic host check: pending signals (Ctrl-C) and the watchdog."""
    cdef BuzzVM self = <BuzzVM>ud
    if self._deadline > 0.0 and _monotonic() > self._deadline:
        return bvm_raise(vm, BVM_ERR_BUDGET, "%s", <const char *>self._watchdog_msg)
    try:
        PyErr_CheckSignals()
    except BaseException as exc:
        # KeyboardInterrupt and friends propagate unchanged (_raise_error)
        self._pending_exc = exc
        return bvm_raise(vm, BVM_ERR_HOST, "%s", b"interrupted")
    return BVM_OK


cdef void _print_cb(void *ud, const char *line, size_t n) noexcept:
    """Output of Buzz's ``log``: one line, without its newline."""
    cdef BuzzVM self = <BuzzVM>ud
    try:
        text = PyUnicode_DecodeUTF8(line, <Py_ssize_t>n, "surrogateescape")
        if self._log is None:
            sys.stdout.write(text + "\n")
        else:
            self._log(text)
    except BaseException as exc:
        if self._log_exc is None:
            self._log_exc = exc


# --------------------------------------------------------------- modules
@cython.final
cdef class BuzzModule:
    """A verified bytecode module; one module can be loaded by many VMs.

    ``BuzzModule(bytecode)`` raises :class:`~pybuzz.BuzzBytecodeError` when the
    bytes are not a valid module (docs/bytecode.md).
    """

    def __cinit__(self, bytecode):
        cdef char err[256]
        cdef const uint8_t[::1] view
        self.mod = NULL
        data = bytes(bytecode)
        err[0] = 0
        if len(data) == 0:
            raise BuzzBytecodeError("empty bytecode module")
        view = data
        self.mod = bvm_module_new(&view[0], <size_t>len(data), err, sizeof(err))
        if self.mod == NULL:
            raise BuzzBytecodeError(err.decode("utf-8", "replace") or "invalid bytecode module")
        self.bytecode = data

    def __dealloc__(self):
        if self.mod != NULL:
            bvm_module_release(self.mod)
            self.mod = NULL

    @property
    def names(self):
        """The names the module's code can use (its string table, as the
        compiler wrote it): a ``frozenset`` of ``str``.  ``"pose" in
        mod.names`` tells whether the script can read the ``pose`` global."""
        if self._names is None:
            from pybuzz.compiler.bytecode import Module

            self._names = frozenset(
                s.decode("utf-8", "surrogateescape") if isinstance(s, bytes) else s
                for s in Module.from_bytes(self.bytecode).strings)
        return self._names

    @property
    def memory(self):
        """Bytes held by the module (shared by every VM that loads it)."""
        return bvm_module_memory(self.mod)

    def position(self, offset):
        """``(file, line, col)`` of a code offset, or ``None``."""
        cdef const char *f = NULL
        cdef uint32_t line = 0, col = 0
        if offset < 0 or not bvm_module_position(self.mod, <uint32_t>offset, &f, &line, &col):
            return None
        return (f.decode("utf-8", "surrogateescape") if f != NULL else None, line, col)


# ------------------------------------------------------------------ VM
@cython.no_gc_clear
cdef class BuzzVM:
    """One Buzz virtual machine (one robot).

    ``BuzzVM(robot_id=1, script=None, *, log=None, include_path=None,
    budget=None, max_depth=200000, memory_limit=None, seed=None, watchdog=None)``

    * ``script``: loaded at once with :meth:`load` when given;
    * ``log``: callable receiving each line written by Buzz's ``log(...)``
      (without newline); by default the line and ``"\\n"`` go to ``sys.stdout``;
    * ``include_path``: directories searched by ``include`` when compiling;
    * ``budget``: maximum number of VM instructions per entry call (``None``:
      unlimited); ``max_depth``: maximum call depth; ``memory_limit``: cap on
      the bytes this VM may allocate (``None``: unlimited);
    * ``seed``: when given, ``math.rng.setseed(seed)`` is called after loading
      and before the top level runs;
    * ``watchdog``: longest wall time (seconds) of one entry call (``load``,
      ``call``, ``step``); a script still running then stops with a
      :class:`~pybuzz.BuzzBudgetError` (``None``: no limit).

    Ctrl-C (SIGINT) is honoured while a script runs: the running call stops
    with :class:`KeyboardInterrupt` within a fraction of a millisecond of VM
    time, and the VM stays usable.
    """

    def __cinit__(self, *args, **kwargs):
        self.vm = NULL
        self._depth = 0
        self._watchdog = 0.0
        self._deadline = 0.0
        self._watchdog_msg = b""
        self._hooks = []
        self._hook_by_id = {}
        self._pending_register = []

    def __init__(self, int robot_id=1, script=None, *, log=None, include_path=None,
                 budget=None, max_depth=200000, memory_limit=None, seed=None,
                 watchdog=None):
        if self.vm != NULL:
            raise BuzzStateError("invalid state: BuzzVM.__init__ called twice")
        if not 0 <= robot_id <= 0xFFFF:
            raise ValueError(f"robot_id must be in 0..65535, got {robot_id}")
        if log is not None and not callable(log):
            raise TypeError("log must be a callable taking one str")
        self.vm = bvm_new(<uint16_t>robot_id)
        if self.vm == NULL:
            raise MemoryError("cannot create a Buzz VM")
        self._log = log
        self._include_path = include_path
        self._seed = seed
        bvm_set_print(self.vm, _print_cb, <void *>self)
        bvm_set_check(self.vm, _check_cb, <void *>self, _CHECK_EVERY)
        self.watchdog = watchdog
        self.budget = budget
        self.max_depth = max_depth
        self.memory_limit = memory_limit
        if script is not None:
            self.load(script)

    def __dealloc__(self):
        if self.vm != NULL:
            bvm_free(self.vm)
            self.vm = NULL

    # ------------------------------------------------------- internals
    cdef int _check_open(self) except -1:
        if self.vm == NULL:
            raise BuzzStateError("invalid state: the VM is closed", code="STATE")
        return 0

    cdef int _raise_error(self) except -1:
        """Raise the VM's pending error as a BuzzRuntimeError subclass.

        The error is then cleared so that the VM stays usable.  Inside a
        nested entry (a hook calling back into the VM) the C VM has already
        unwound the failed call only, so the hook may catch the exception and
        go on; if it lets it propagate, the outer call fails with a
        BuzzHostError caused by it.
        """
        cdef const char *f = NULL
        cdef uint32_t line = 0, col = 0
        cdef int code = bvm_error_code(self.vm)
        cdef int64_t off = bvm_error_offset(self.vm)
        name = ERROR_CODE_NAMES[code] if 0 <= code < len(ERROR_CODE_NAMES) else "NONE"
        msg = bvm_error_message(self.vm).decode("utf-8", "surrogateescape")
        if not msg:
            msg = bvm_error_desc(<bvm_error>code).decode("utf-8")
        if bvm_error_position(self.vm, &f, &line, &col) and f != NULL:
            fname = f.decode("utf-8", "surrogateescape")
            pline = line
            pcol = col
        else:
            fname = pline = pcol = None
        cls = ERROR_CLASSES.get(name, BuzzRuntimeError)
        exc = cls(msg, fname, pline, pcol, off if off >= 0 else None, code=name)
        exc._pybuzz_from_vm = True
        bvm_clear_error(self.vm)
        cause = self._pending_exc
        self._pending_exc = None
        if cause is not None:
            if not isinstance(cause, Exception):
                raise cause          # KeyboardInterrupt, SystemExit: not Buzz errors
            raise exc from cause
        raise exc

    cdef int _after_entry(self, int rc) except -1:
        """Error handling after bvm_execute / bvm_call*."""
        if rc != BVM_OK or bvm_get_state(self.vm) == BVM_STATE_ERROR:
            self._raise_error()
        self._pending_exc = None
        if self._log_exc is not None and self._depth == 0:
            exc = self._log_exc
            self._log_exc = None
            if not isinstance(exc, Exception):
                raise exc
            text = type(exc).__name__ + (": " + str(exc) if str(exc) else "")
            raise BuzzHostError(f"host function error: {text}", code="HOST") from exc
        return 0

    cdef void _begin(self, bint arm) noexcept:
        """Enter the VM (before bvm_execute / bvm_call* / bvm_process_*).

        At the outermost entry the pending host errors are forgotten and,
        with ``arm``, the watchdog's deadline starts (a host that runs one
        robot step as several entries arms it at the first only).
        """
        if self._depth == 0:
            self._pending_exc = None
            self._log_exc = None
            if arm:
                self._deadline = _monotonic() + self._watchdog if self._watchdog > 0 else 0.0
        self._depth += 1

    cdef bint _end(self, int rc) noexcept:
        """Leave the VM; true when the entry succeeded (else call _after_entry)."""
        self._depth -= 1
        return rc == BVM_OK and bvm_get_state(self.vm) != BVM_STATE_ERROR and self._log_exc is None

    cdef object _wrap(self, object cls, bvm_value v):
        cdef _Handle h = cls.__new__(cls)
        cdef int32_t ref = bvm_ref(self.vm, v)
        if ref < 0:
            if bvm_get_state(self.vm) == BVM_STATE_ERROR:
                self._raise_error()
            raise MemoryError("cannot keep a Buzz value alive (bvm_ref failed)")
        h._vm = self
        h._ref = ref
        return h

    cdef object _to_py(self, bvm_value v):
        cdef bvm_type t = bvm_typeof(v)
        cdef size_t n = 0
        cdef const char *s
        if t == BVM_TINT:
            return bvm_int_of(v)
        if t == BVM_TFLOAT:
            return <double>bvm_float_of(v)
        if t == BVM_TNIL:
            return None
        if t == BVM_TSTRING:
            s = bvm_string_data(v, &n)
            return PyUnicode_DecodeUTF8(s, <Py_ssize_t>n, "surrogateescape")
        if t == BVM_TTABLE:
            return self._wrap(BuzzTable, v)
        if t == BVM_TCLOSURE:
            return self._wrap(BuzzClosure, v)
        return self._wrap(BuzzUserdata, v)

    cdef bvm_value _string(self, object s) except? 0:
        cdef bytes b
        cdef bvm_value v
        if isinstance(s, str):
            b = (<str>s).encode("utf-8", "surrogateescape")
        else:
            b = bytes(s)
        if b"\0" in b:
            raise ValueError("Buzz strings cannot contain NUL characters")
        v = bvm_string(self.vm, b, <size_t>len(b))
        if bvm_typeof(v) != BVM_TSTRING:
            self._raise_error()
        return v

    cdef bvm_value _key_from(self, object k) except? 0:
        cdef type tk = type(k)
        if tk is int or tk is bool:
            return bvm_int(_wrap32(k))
        if tk is str:
            return self._string(k)
        if tk is float:
            return bvm_float(<float>(<double>k))
        if isinstance(k, numbers.Integral):
            return bvm_int(_wrap32(operator.index(k)))
        if isinstance(k, numbers.Real):
            return bvm_float(<float>float(k))
        if isinstance(k, str):
            return self._string(str(k))
        if k is None:
            raise TypeError("a nil value can't be used as table key")
        if isinstance(k, (_Mapping, BuzzTable)):
            raise TypeError("a table value can't be used as table key")
        if callable(k):
            raise TypeError("a closure value can't be used as table key")
        raise TypeError(f"a {type(k).__name__} value can't be used as table key")

    cdef bvm_value _from_py(self, object x, dict memo=None) except? 0:
        cdef type tx = type(x)
        cdef _Handle h
        if tx is int:
            return bvm_int(_wrap32(x))
        if tx is float:
            return bvm_float(<float>(<double>x))
        if x is None:
            return bvm_nil()
        if tx is str:
            return self._string(x)
        if tx is bool:
            return bvm_int(1 if x else 0)
        if isinstance(x, _Handle):
            h = <_Handle>x
            if h._vm is self:
                return h._value()
            if isinstance(x, BuzzTable):
                return self._table_from(x.to_dict(), memo)
            raise TypeError(f"a {type(x).__name__} of another BuzzVM cannot be used in this VM")
        if isinstance(x, (dict, _Mapping, list, tuple)):
            return self._table_from(x, memo)
        if isinstance(x, numbers.Integral):
            return bvm_int(_wrap32(operator.index(x)))
        if isinstance(x, numbers.Real):
            return bvm_float(<float>float(x))
        if isinstance(x, str):
            return self._string(str(x))
        if isinstance(x, (bytes, bytearray)):
            return self._string(x)
        if callable(x):
            return self._native_of(x)
        if hasattr(x, "tolist"):            # numpy arrays and scalars
            return self._from_py(x.tolist(), memo)
        raise TypeError(f"cannot convert {type(x).__name__} to a Buzz value")

    cdef bvm_value _table_from(self, object items, dict memo) except? 0:
        """A new table from a mapping (or a sequence: keys 0..n-1)."""
        cdef bint own = memo is None
        cdef bvm_value t, kv, vv
        cdef int32_t ref
        cdef int rc
        if own:
            memo = {}
        key = id(items)
        if key in memo:
            return bvm_ref_get(self.vm, memo[key][0])
        t = bvm_table_new(self.vm)
        if bvm_typeof(t) != BVM_TTABLE:
            self._raise_error()
        ref = bvm_ref(self.vm, t)
        if ref < 0:
            self._raise_error()
        memo[key] = (ref, items)   # keep `items` alive so that its id stays unique
        try:
            pairs = items.items() if isinstance(items, _Mapping) else enumerate(items)
            for k, v in pairs:
                if v is None:
                    continue
                kv = self._key_from(k)
                vv = self._from_py(v, memo)
                rc = bvm_table_put(self.vm, t, kv, vv)
                if rc != BVM_OK:
                    self._raise_error()
        finally:
            if own:
                for r, _ in memo.values():
                    bvm_unref(self.vm, r)
        return t

    cdef object _hook_for(self, object fn, object name):
        cdef _Hook h = self._hook_by_id.get(id(fn))
        if h is not None:
            return h
        h = _Hook.__new__(_Hook)
        h.fn = fn
        h.owner = <PyObject *>self
        nmin, nmax = _arity(fn)
        h.nmin = nmin
        h.nmax = nmax
        h.name = _cname(name)
        self._hooks.append(h)
        self._hook_by_id[id(fn)] = h
        return h

    cdef bvm_value _native_of(self, object fn, object name=None) except? 0:
        cdef _Hook h
        cdef bvm_value v
        if name is None:
            name = getattr(fn, "__name__", None) or "<python>"
            if not isinstance(name, str):
                name = "<python>"
        h = self._hook_for(fn, name)
        v = bvm_native(self.vm, h.name, _hook_cb, <void *>h)
        if bvm_typeof(v) != BVM_TCLOSURE:
            self._raise_error()
        return v

    cdef object _call_value(self, bvm_value fn, tuple args):
        return self._entry(fn, None, args)

    cdef object _call_name(self, bytes name, tuple args):
        return self._entry(0, name, args)

    cdef object _entry(self, bvm_value fn, bytes name, tuple args):
        """Call a closure (name None) or a global function by name."""
        cdef int argc = len(args)
        cdef bvm_value small[8]
        cdef bvm_value *argv = small
        cdef bvm_value ret = bvm_nil()
        cdef int rc, i
        cdef int32_t ref
        cdef list keep = None
        self._check_open()
        if bvm_module_of(self.vm) == NULL:
            raise BuzzStateError("invalid state: no code loaded", code="STATE")
        if argc > 8:
            argv = <bvm_value *>PyMem_Malloc(argc * sizeof(bvm_value))
            if argv == NULL:
                raise MemoryError()
        try:
            for i in range(argc):
                argv[i] = self._from_py(args[i])
                if bvm_typeof(argv[i]) >= BVM_TSTRING:
                    # keep heap arguments alive while the others are converted
                    ref = bvm_ref(self.vm, argv[i])
                    if ref < 0:
                        self._raise_error()
                    if keep is None:
                        keep = []
                    keep.append(ref)
            self._begin(True)
            try:
                if name is None:
                    rc = bvm_call(self.vm, fn, argc, argv, &ret)
                else:
                    rc = bvm_call_name(self.vm, name, argc, argv, &ret)
            finally:
                self._end(BVM_OK)
            self._after_entry(rc)
            return self._to_py(ret)
        finally:
            if keep is not None and self.vm != NULL:
                for ref in keep:
                    bvm_unref(self.vm, ref)
            if argv != small:
                PyMem_Free(argv)

    # ------------------------------------------------------- loading
    def load(self, x):
        """Load a script and run its top level.

        ``x`` is a path (``.bzz`` source, compiled with its includes, or
        ``.bo`` bytecode; ``str`` or ``os.PathLike``), Buzz source text
        (``str``), bytecode (``bytes``) or a :class:`BuzzModule`.  A VM loads
        one script in its lifetime.  Raises BuzzCompileError,
        BuzzBytecodeError or a BuzzRuntimeError from the top level.
        """
        cdef BuzzModule mod
        cdef _Hook h
        cdef int rc
        self._check_open()
        if self._bytecode is not None or bvm_module_of(self.vm) != NULL:
            raise BuzzStateError("invalid state: a script is already loaded in this VM",
                                 code="STATE")
        if self._depth:
            raise BuzzStateError("invalid state: the VM is running", code="STATE")
        from pybuzz.loader import load_module

        mod = load_module(x, include_path=self._include_path)
        rc = bvm_load(self.vm, mod.mod)
        if rc != BVM_OK:
            self._raise_error()
        self._bytecode = mod.bytecode
        self._module = mod
        if self._seed is not None:
            self._setseed(self._seed)
        rc = bvm_open_log(self.vm)
        if rc != BVM_OK:
            self._raise_error()
        pending = self._pending_register
        self._pending_register = []
        for name, h in pending:
            rc = bvm_register(self.vm, _cname(name), _hook_cb, <void *>h)
            if rc != BVM_OK:
                self._raise_error()
        self._begin(True)
        try:
            rc = bvm_execute(self.vm)
        finally:
            self._end(BVM_OK)
        self._after_entry(rc)

    def _setseed(self, seed):
        cdef bvm_value fn, arg
        fn = bvm_table_get_field(self.vm, bvm_table_get_field(
            self.vm, bvm_get_global(self.vm, b"math"), b"rng"), b"setseed")
        if bvm_typeof(fn) != BVM_TCLOSURE:
            raise BuzzStateError("invalid state: math.rng.setseed is missing", code="STATE")
        self._call_value(fn, (seed,))

    # ------------------------------------------------------- calling
    def call(self, name, *args):
        """Call the script's global function ``name`` with ``args``; returns its result.

        Raises BuzzTypeError ``type mismatch: cannot find function 'name()'``
        when there is no such function.
        """
        return self._call_name(_cname(name), args)

    def step(self):
        """Call the script's ``step()`` (one control step); returns its result."""
        return self._call_name(b"step", ())

    def register(self, name, fn):
        """Make the Python callable ``fn`` the Buzz global function ``name``.

        ``fn(*args)`` receives the script's arguments converted to Python and
        returns the result (``None`` is nil).  When ``fn`` has a fixed
        signature, a call with another argument count fails with
        ``wrong number of local variables: expected N parameters, got M``.
        An exception raised by ``fn`` stops the script with a BuzzHostError
        whose ``__cause__`` is that exception.  Registering before
        :meth:`load` is allowed (the name is registered after the runtime's
        built-ins, as hosts do).
        """
        cdef int rc
        self._check_open()
        if not callable(fn):
            raise TypeError(f"hook {name!r} is not callable")
        cname = _cname(name)
        h = self._hook_for(fn, name)
        if bvm_module_of(self.vm) == NULL:
            self._pending_register.append((name, h))
            return
        rc = bvm_register(self.vm, cname, _hook_cb, <void *>h)
        if rc != BVM_OK:
            self._raise_error()

    # ------------------------------------------------------- state
    @property
    def globals(self):
        """The VM's global variables as a live ``MutableMapping``."""
        self._check_open()
        return BuzzGlobals(self)     # not cached: no reference cycle VM <-> proxy

    @property
    def module(self):
        """The loaded :class:`BuzzModule` (``None`` before :meth:`load`)."""
        return self._module

    @property
    def bytecode(self):
        """The loaded module as bytes (``None`` before :meth:`load`)."""
        return self._bytecode

    @property
    def state(self):
        """``"nocode"``, ``"ready"``, ``"done"``, ``"error"`` or ``"closed"``."""
        if self.vm == NULL:
            return "closed"
        return _STATE_NAMES[<int>bvm_get_state(self.vm)]

    @property
    def closed(self):
        return self.vm == NULL

    @property
    def robot_id(self):
        self._check_open()
        return bvm_robot_id(self.vm)

    @property
    def memory_used(self):
        """Bytes allocated by this VM (its heap, stacks and tables; not the shared module)."""
        self._check_open()
        return bvm_memory_used(self.vm)

    @property
    def instructions(self):
        """Instructions executed during the last entry call."""
        self._check_open()
        return bvm_instructions_executed(self.vm)

    @property
    def budget(self):
        """Instruction budget per entry call (``None``: unlimited)."""
        return self._budget

    @budget.setter
    def budget(self, value):
        self._check_open()
        if value is not None and value < 0:
            raise ValueError("budget must be >= 0 or None")
        bvm_set_budget(self.vm, <uint64_t>(value or 0))
        self._budget = value or None

    @property
    def watchdog(self):
        """Longest wall time (s) of one entry call (``None``: no limit)."""
        return self._watchdog if self._watchdog > 0 else None

    @watchdog.setter
    def watchdog(self, value):
        if value is None or value == 0:
            self._watchdog = 0.0
            return
        value = float(value)
        if not value > 0:
            raise ValueError("watchdog must be > 0 seconds or None")
        self._watchdog = value
        self._watchdog_msg = (f"ran longer than the {value * 1000:g} ms wall-time watchdog"
                              .encode("ascii"))

    @property
    def max_depth(self):
        """Maximum call depth (script and native frames)."""
        return self._max_depth

    @max_depth.setter
    def max_depth(self, value):
        self._check_open()
        if value is None or value < 1:
            raise ValueError("max_depth must be >= 1")
        bvm_set_max_depth(self.vm, <uint32_t>value)
        self._max_depth = value

    @property
    def memory_limit(self):
        """Memory cap in bytes (``None``: unlimited)."""
        return self._memory_limit

    @memory_limit.setter
    def memory_limit(self, value):
        self._check_open()
        if value is not None and value < 0:
            raise ValueError("memory_limit must be >= 0 or None")
        bvm_set_memory_limit(self.vm, <size_t>(value or 0))
        self._memory_limit = value or None

    def gc(self):
        """Run a full garbage collection now."""
        self._check_open()
        if self._depth:
            raise BuzzStateError("invalid state: cannot collect while the VM runs", code="STATE")
        bvm_gc(self.vm)

    def close(self):
        """Free the C VM (idempotent).  Tables and closures of it become unusable."""
        if self.vm == NULL:
            return
        if self._depth:
            raise BuzzStateError("invalid state: cannot close a VM while it runs", code="STATE")
        bvm_free(self.vm)
        self.vm = NULL
        self._hooks = []
        self._hook_by_id = {}
        self._pending_register = []

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
        return False

    def format_value(self, value):
        """``value`` as Buzz's ``log`` prints it."""
        cdef char buf[256]
        cdef int n
        cdef bvm_value v
        cdef char *big
        self._check_open()
        v = self._from_py(value)
        n = bvm_format_value(self.vm, v, buf, sizeof(buf))
        if n < <int>sizeof(buf):
            return buf[:n].decode("utf-8", "surrogateescape")
        big = <char *>PyMem_Malloc(n + 1)
        if big == NULL:
            raise MemoryError()
        try:
            bvm_format_value(self.vm, v, big, n + 1)
            return big[:n].decode("utf-8", "surrogateescape")
        finally:
            PyMem_Free(big)

    def __repr__(self):
        if self.vm == NULL:
            return "<BuzzVM closed>"
        return f"<BuzzVM robot_id={bvm_robot_id(self.vm)} state={self.state}>"


# --------------------------------------------------------------- handles
@cython.no_gc_clear
cdef class _Handle:
    """A Buzz heap value kept alive for Python (``bvm_ref``)."""

    def __cinit__(self):
        self._vm = None
        self._ref = -1

    def __dealloc__(self):
        if self._vm is not None and self._ref >= 0 and self._vm.vm != NULL:
            bvm_unref(self._vm.vm, self._ref)
        self._ref = -1

    cdef bvm_value _value(self) except? 0:
        if self._vm is None or self._vm.vm == NULL:
            raise BuzzStateError("invalid state: the VM is closed", code="STATE")
        return bvm_ref_get(self._vm.vm, self._ref)

    @property
    def vm(self):
        """The :class:`BuzzVM` this value lives in."""
        return self._vm

    def _raw(self):
        """The raw 8-byte VM value (for identity checks)."""
        return self._value()

    def same(self, other):
        """True when ``other`` is the very same Buzz object (identity)."""
        cdef _Handle o
        if not isinstance(other, _Handle):
            return False
        o = <_Handle>other
        return o._vm is self._vm and o._value() == self._value()


cdef class _TableBase(_Handle):
    """Implementation of :class:`BuzzTable` (the Mapping mixin is added below)."""

    cdef bvm_value _lookup(self, object key, bvm_value *k) except? 0:
        """The value at ``key`` (its Buzz key in ``*k``); KeyError if absent."""
        cdef BuzzVM vm = self._vm
        cdef bvm_value t = self._value()       # first: raises if the VM is closed
        cdef bvm_value out = bvm_nil()
        try:
            k[0] = vm._key_from(key)
        except TypeError:
            raise KeyError(key) from None
        if bvm_table_get(vm.vm, t, k[0], &out) != BVM_OK:
            vm._raise_error()
        if bvm_typeof(out) == BVM_TNIL:
            raise KeyError(key)
        return out

    def __getitem__(self, key):
        cdef bvm_value k
        return self._vm._to_py(self._lookup(key, &k))

    def __setitem__(self, key, value):
        cdef BuzzVM vm = self._vm
        cdef bvm_value t = self._value()
        cdef bvm_value k = vm._key_from(key)
        cdef int32_t ref = -1
        cdef bvm_value v
        if bvm_typeof(k) == BVM_TSTRING:
            ref = bvm_ref(vm.vm, k)
        try:
            v = vm._from_py(value)
            if bvm_table_put(vm.vm, t, k, v) != BVM_OK:
                vm._raise_error()
        finally:
            if ref >= 0:
                bvm_unref(vm.vm, ref)

    def __delitem__(self, key):
        cdef BuzzVM vm = self._vm
        cdef bvm_value k
        self._lookup(key, &k)
        if bvm_table_put(vm.vm, self._value(), k, bvm_nil()) != BVM_OK:
            vm._raise_error()

    def __len__(self):
        return bvm_table_size(self._value())

    def _entries(self, bint want_values):
        """Snapshot of the entries in Buzz iteration order."""
        cdef BuzzVM vm = self._vm
        cdef bvm_value t = self._value()
        cdef uint32_t n = bvm_table_size(t)
        cdef uint32_t i, got
        cdef bvm_value *keys
        cdef bvm_value *vals
        if n == 0:
            return []
        keys = <bvm_value *>PyMem_Malloc(2 * n * sizeof(bvm_value))
        if keys == NULL:
            raise MemoryError()
        vals = keys + n
        try:
            got = bvm_table_entries(t, keys, vals, n)
            if want_values:
                return [(vm._to_py(keys[i]), vm._to_py(vals[i])) for i in range(got)]
            return [vm._to_py(keys[i]) for i in range(got)]
        finally:
            PyMem_Free(keys)

    def __iter__(self):
        return iter(self._entries(False))

    def __contains__(self, key):
        try:
            self[key]
        except KeyError:
            return False
        return True

    def to_dict(self):
        """A plain ``dict`` copy, nested tables converted recursively."""
        return _to_dict(self, {})

    def __repr__(self):
        if self._vm is None or self._vm.vm == NULL:
            return "BuzzTable(<closed VM>)"
        return f"BuzzTable({self.to_dict()!r})"


def _to_dict(table, memo):
    key = table._raw()
    if key in memo:
        return memo[key]
    out = {}
    memo[key] = out
    for k, v in table._entries(True):
        out[k] = _to_dict(v, memo) if isinstance(v, BuzzTable) else v
    return out


class BuzzTable(_TableBase, collections.abc.MutableMapping):
    """A live view of a Buzz table (``collections.abc.MutableMapping``).

    Keys are ints, floats and strs; assigning ``None`` deletes an entry.
    Iteration follows Buzz's order.  ``==`` compares contents with any
    mapping (so a table equals the dict with the same entries);
    :meth:`to_dict` makes a recursive copy; :meth:`same` tests identity.
    """

    __slots__ = ()
    __hash__ = None

    def __eq__(self, other):
        if isinstance(other, collections.abc.Mapping):
            if isinstance(other, BuzzTable) and self.same(other):
                return True
            return len(self) == len(other) and dict(self._entries(True)) == dict(other.items())
        return NotImplemented


cdef class BuzzClosure(_Handle):
    """A Buzz closure; calling it runs it in its VM and returns the result."""

    def __call__(self, *args):
        cdef bvm_value c = self._value()
        return self._vm._call_value(c, args)

    @property
    def is_native(self):
        """True for a C or Python native function, False for script code."""
        return bool(bvm_closure_is_native(self._value()))

    @property
    def address(self):
        """Native index or code address (as printed by ``log``)."""
        return bvm_closure_address(self._value())

    @property
    def self(self):
        """The table the closure is bound to (``self`` in Buzz), or None."""
        return self._vm._to_py(bvm_closure_self(self._value()))

    def __eq__(self, other):
        if isinstance(other, BuzzClosure):
            return self.same(other)
        return NotImplemented

    def __hash__(self):
        return hash((id(self._vm), self._value()))

    def __repr__(self):
        if self._vm is None or self._vm.vm == NULL:
            return "<BuzzClosure of a closed VM>"
        return f"<BuzzClosure {self._vm.format_value(self)}>"


cdef class BuzzUserdata(_Handle):
    """An opaque host pointer stored in the VM."""

    @property
    def address(self):
        return <size_t>bvm_userdata_ptr(self._value())

    def __eq__(self, other):
        if isinstance(other, BuzzUserdata):
            return self.same(other)
        return NotImplemented

    def __hash__(self):
        return hash((id(self._vm), self._value()))

    def __repr__(self):
        return f"<BuzzUserdata @0x{self.address:x}>"


class BuzzGlobals(collections.abc.MutableMapping):
    """The global variables of a VM as a live ``MutableMapping``.

    Reading a missing (nil) global raises ``KeyError``; assigning ``None``
    sets it to nil, which removes it.
    """

    __slots__ = ("_vm",)

    def __init__(self, vm):
        self._vm = vm

    def __getitem__(self, name):
        cdef BuzzVM vm = self._vm
        cdef bvm_value v
        vm._check_open()
        if not isinstance(name, str):
            raise KeyError(name)
        v = bvm_get_global(vm.vm, _cname(name))
        if bvm_typeof(v) == BVM_TNIL:
            raise KeyError(name)
        return vm._to_py(v)

    def __setitem__(self, name, value):
        cdef BuzzVM vm = self._vm
        cdef bvm_value v
        vm._check_open()
        if bvm_module_of(vm.vm) == NULL:
            raise BuzzStateError("invalid state: no code loaded", code="STATE")
        cname = _cname(name)
        v = vm._from_py(value)
        if bvm_set_global(vm.vm, cname, v) != BVM_OK:
            vm._raise_error()

    def __delitem__(self, name):
        if name not in self:
            raise KeyError(name)
        self[name] = None

    def __contains__(self, name):
        cdef BuzzVM vm = self._vm
        vm._check_open()
        if not isinstance(name, str):
            return False
        return bvm_typeof(bvm_get_global(vm.vm, _cname(name))) != BVM_TNIL

    def _table(self):
        cdef BuzzVM vm = self._vm
        vm._check_open()
        return vm._to_py(bvm_globals_table(vm.vm))

    def __iter__(self):
        return iter(self._table()._entries(False))

    def __len__(self):
        return len(self._table())

    def to_dict(self):
        """A plain ``dict`` of all globals (tables converted recursively)."""
        return self._table().to_dict()

    def __repr__(self):
        return f"BuzzGlobals({list(self)!r})"


# The swarm hub's per-step loop (pybuzz.hub.CommHub) is part of this
# extension, so that it calls the VM directly.
include "_hubloop.pxi"
