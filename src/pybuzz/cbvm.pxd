# Cython declarations of the public C API of the Buzz VM (csrc/bvm/bvm.h).
# cimport this from other Cython modules:  from pybuzz.cbvm cimport *
from libc.stdint cimport uint8_t, uint16_t, uint32_t, int32_t, int64_t, uint64_t

cdef extern from "bvm.h":
    const char *BVM_VERSION
    int BVM_BYTECODE_MAJOR
    int BVM_BYTECODE_MINOR
    const char *BVM_MAGIC
    int BVM_MAGIC_LEN

    ctypedef struct bvm_vm:
        pass
    ctypedef struct bvm_module:
        pass
    ctypedef uint64_t bvm_value

    ctypedef enum bvm_type:
        BVM_TNIL
        BVM_TINT
        BVM_TFLOAT
        BVM_TSTRING
        BVM_TTABLE
        BVM_TCLOSURE
        BVM_TUSERDATA
    const char *bvm_type_name(bvm_type t)

    ctypedef enum bvm_state:
        BVM_STATE_NOCODE
        BVM_STATE_READY
        BVM_STATE_DONE
        BVM_STATE_ERROR

    ctypedef enum bvm_error:
        BVM_OK
        BVM_ERR_INSTR
        BVM_ERR_STACK
        BVM_ERR_LNUM
        BVM_ERR_PC
        BVM_ERR_FLIST
        BVM_ERR_TYPE
        BVM_ERR_STRING
        BVM_ERR_SWARM
        BVM_ERR_ARITH
        BVM_ERR_BUDGET
        BVM_ERR_MEMORY
        BVM_ERR_HOST
        BVM_ERR_STATE
        BVM_ERR_MESSAGE
        BVM_ERR__COUNT
    const char *bvm_error_desc(bvm_error code)

    # modules
    bvm_module *bvm_module_new(const uint8_t *buf, size_t len, char *err, size_t errlen)
    void bvm_module_retain(bvm_module *m)
    void bvm_module_release(bvm_module *m)
    size_t bvm_module_memory(const bvm_module *m)
    int bvm_module_position(const bvm_module *m, uint32_t off,
                            const char **file, uint32_t *line, uint32_t *col)

    # lifetime
    ctypedef void *(*bvm_alloc_fn)(void *ud, void *ptr, size_t osize, size_t nsize)
    bvm_vm *bvm_new(uint16_t robot_id)
    bvm_vm *bvm_new_alloc(uint16_t robot_id, bvm_alloc_fn f, void *ud)
    void bvm_free(bvm_vm *vm)
    uint16_t bvm_robot_id(const bvm_vm *vm)
    int bvm_load(bvm_vm *vm, bvm_module *m)
    bvm_module *bvm_module_of(const bvm_vm *vm)
    int bvm_execute(bvm_vm *vm)
    bvm_state bvm_get_state(const bvm_vm *vm)

    # errors
    bvm_error bvm_error_code(const bvm_vm *vm)
    const char *bvm_error_message(const bvm_vm *vm)
    int64_t bvm_error_offset(const bvm_vm *vm)
    int bvm_error_position(const bvm_vm *vm, const char **file, uint32_t *line, uint32_t *col)
    void bvm_clear_error(bvm_vm *vm)
    int bvm_raise(bvm_vm *vm, bvm_error code, const char *fmt, ...)

    # limits
    void bvm_set_budget(bvm_vm *vm, uint64_t instructions)
    ctypedef int (*bvm_check_fn)(bvm_vm *vm, void *ud) noexcept
    void bvm_set_check(bvm_vm *vm, bvm_check_fn fn, void *ud, uint64_t every)
    uint64_t bvm_instructions_executed(const bvm_vm *vm)
    void bvm_set_max_depth(bvm_vm *vm, uint32_t depth)
    void bvm_set_memory_limit(bvm_vm *vm, size_t bytes)
    size_t bvm_memory_used(const bvm_vm *vm)
    void bvm_gc(bvm_vm *vm)
    void bvm_prefetch(const bvm_vm *vm)
    void bvm_prefetch_part(const bvm_vm *vm, unsigned part, unsigned nparts)

    # values
    bvm_value bvm_nil()
    bvm_value bvm_int(int32_t i)
    bvm_value bvm_float(float f)
    bvm_type bvm_typeof(bvm_value v)
    int32_t bvm_int_of(bvm_value v)
    float bvm_float_of(bvm_value v)
    int bvm_truthy(bvm_value v)
    int bvm_compare(bvm_vm *vm, bvm_value a, bvm_value b)
    int bvm_equal(bvm_vm *vm, bvm_value a, bvm_value b)

    bvm_value bvm_string(bvm_vm *vm, const char *s, size_t len)
    bvm_value bvm_cstring(bvm_vm *vm, const char *s)
    const char *bvm_string_data(bvm_value s, size_t *len)
    uint32_t bvm_string_id(bvm_value s)

    bvm_value bvm_table_new(bvm_vm *vm)
    bvm_value bvm_table_new_sized(bvm_vm *vm, uint32_t n)
    int bvm_table_put(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v)
    int bvm_table_put_raw(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v)
    int bvm_table_get(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value *out)
    int bvm_table_get_hint(bvm_vm *vm, bvm_value t, bvm_value k, uint32_t *hint, bvm_value *out)
    int bvm_table_put_field(bvm_vm *vm, bvm_value t, const char *field, bvm_value v)
    bvm_value bvm_table_get_field(bvm_vm *vm, bvm_value t, const char *field)
    uint32_t bvm_table_size(bvm_value t)
    uint32_t bvm_table_entries(bvm_value t, bvm_value *keys, bvm_value *vals, uint32_t cap)

    ctypedef int (*bvm_native_fn)(bvm_vm *vm, void *ud, bvm_value self,
                                  int argc, const bvm_value *argv, bvm_value *ret)
    bvm_value bvm_native(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud)
    int bvm_register(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud)
    int bvm_closure_is_native(bvm_value c)
    bvm_value bvm_closure_self(bvm_value c)
    bvm_value bvm_closure_clone(bvm_vm *vm, bvm_value c)
    uint32_t bvm_closure_address(bvm_value c)

    bvm_value bvm_userdata(bvm_vm *vm, void *p)
    void *bvm_userdata_ptr(bvm_value u)

    # globals
    int bvm_set_global(bvm_vm *vm, const char *name, bvm_value v)
    bvm_value bvm_get_global(bvm_vm *vm, const char *name)
    bvm_value bvm_globals_table(bvm_vm *vm)

    # calls
    int bvm_call(bvm_vm *vm, bvm_value closure, int argc, const bvm_value *argv, bvm_value *ret)
    int bvm_call_name(bvm_vm *vm, const char *name, int argc, const bvm_value *argv, bvm_value *ret)

    # host refs
    int32_t bvm_ref(bvm_vm *vm, bvm_value v)
    bvm_value bvm_ref_get(bvm_vm *vm, int32_t ref)
    void bvm_unref(bvm_vm *vm, int32_t ref)

    # printing
    int bvm_format_value(bvm_vm *vm, bvm_value v, char *buf, size_t n)
    ctypedef void (*bvm_print_fn)(void *ud, const char *line, size_t len)
    void bvm_set_print(bvm_vm *vm, bvm_print_fn fn, void *ud)
    int bvm_open_log(bvm_vm *vm)

    # extensions
    ctypedef enum bvm_ext_slot:
        BVM_EXT_LIB
        BVM_EXT_SWARM
        BVM_EXT_NEIGHBORS
        BVM_EXT_STIGMERGY
        BVM_EXT_MESSAGES
        BVM_EXT_HOST
        BVM_EXT__COUNT
    ctypedef struct bvm_ext_ops:
        void (*mark)(bvm_vm *vm, void *state)
        void (*destroy)(bvm_vm *vm, void *state)
    int bvm_ext_set(bvm_vm *vm, bvm_ext_slot slot, void *state, const bvm_ext_ops *ops)
    void *bvm_ext_get(const bvm_vm *vm, bvm_ext_slot slot)
    void bvm_mark(bvm_vm *vm, bvm_value v)
    void *bvm_alloc(bvm_vm *vm, void *ptr, size_t osize, size_t nsize)

    # swarm runtime
    int bvm_neighbors_reset(bvm_vm *vm)
    int bvm_neighbor_add(bvm_vm *vm, uint16_t robot, float distance, float azimuth, float elevation)
    int bvm_neighbors_set(bvm_vm *vm, uint32_t n, const uint16_t *ids, const float *dist,
                          const float *azi, const float *ele)
    int bvm_in_push(bvm_vm *vm, uint16_t sender, const uint8_t *msg, size_t len)
    int bvm_process_in(bvm_vm *vm)
    int bvm_process_out(bvm_vm *vm)
    size_t bvm_out_peek(bvm_vm *vm, const uint8_t **msg)
    void bvm_out_pop(bvm_vm *vm)
    uint32_t bvm_out_count(const bvm_vm *vm)
    uint64_t bvm_msg_rejected(const bvm_vm *vm)
