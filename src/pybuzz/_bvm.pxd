# Declarations of the extension types of pybuzz._bvm, so that other Cython
# modules (the swarm hub) can reach the C VM of a BuzzVM directly:
#     from pybuzz._bvm cimport BuzzVM
#     cdef bvm_vm *raw = (<BuzzVM>vm).vm
from libc.stdint cimport int32_t
from pybuzz.cbvm cimport bvm_vm, bvm_value, bvm_module


cdef class BuzzModule:
    cdef bvm_module *mod
    cdef readonly bytes bytecode
    cdef object _names


cdef class BuzzVM:
    cdef bvm_vm *vm
    cdef object _log
    cdef object _pending_exc
    cdef object _log_exc
    cdef list _hooks
    cdef dict _hook_by_id
    cdef list _pending_register
    cdef object _bytecode
    cdef object _module
    cdef object _include_path
    cdef object _seed
    cdef int _depth
    cdef double _watchdog           # seconds per entry (0: off)
    cdef double _deadline           # monotonic time the running entry must end by
    cdef bytes _watchdog_msg
    cdef object _budget
    cdef object _max_depth
    cdef object _memory_limit
    cdef object __weakref__

    cdef int _check_open(self) except -1
    cdef int _raise_error(self) except -1
    cdef int _after_entry(self, int rc) except -1
    cdef void _begin(self, bint arm) noexcept
    cdef bint _end(self, int rc) noexcept
    cdef object _to_py(self, bvm_value v)
    cdef bvm_value _from_py(self, object x, dict memo=*) except? 0
    cdef bvm_value _key_from(self, object k) except? 0
    cdef bvm_value _string(self, object s) except? 0
    cdef bvm_value _table_from(self, object items, dict memo) except? 0
    cdef bvm_value _native_of(self, object fn, object name=*) except? 0
    cdef object _hook_for(self, object fn, object name)
    cdef object _call_value(self, bvm_value fn, tuple args)
    cdef object _call_name(self, bytes name, tuple args)
    cdef object _entry(self, bvm_value fn, bytes name, tuple args)
    cdef object _wrap(self, object cls, bvm_value v)


cdef class _Handle:
    cdef BuzzVM _vm
    cdef int32_t _ref
    cdef bvm_value _value(self) except? 0
