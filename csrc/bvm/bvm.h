/*
 * bvm.h -- the Buzz virtual machine: the one public header for embedders.
 *
 * A bvm_vm is one robot's VM.  There is no global state: a process may hold
 * thousands of VMs, each with its own heap; every byte a VM allocates goes
 * through its allocator and is accounted to it (bvm_memory_used).
 *
 * Conventions
 *  - Functions returning int return BVM_OK (0) on success and a bvm_error
 *    code otherwise; the VM then holds the error (code, message, code offset)
 *    until bvm_clear_error().  No public function ever longjmps into the
 *    caller, aborts or exits.
 *  - bvm_value is an opaque 8-byte value.  nil, integers and floats are
 *    immediate; strings, tables, closures and userdata are references to heap
 *    objects owned by the VM.  A value held only by host C code may be
 *    collected at the next garbage collection: the collector runs only at
 *    safe points inside the interpreter and at the start of the outermost
 *    host entries that run script code (bvm_execute, bvm_call*,
 *    bvm_process_in; once their arguments are on the VM's stack), never
 *    inside an API call that does not run script code, so a native may keep
 *    values in C locals while it works, but values it must keep across
 *    bvm_call*() or across host calls need bvm_ref().
 */
#ifndef BVM_H
#define BVM_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BVM_VERSION "0.1.0"
#define BVM_BYTECODE_MAJOR 1
#define BVM_BYTECODE_MINOR 0
/* The first 4 bytes of a bytecode module (docs/bytecode.md); the compiler
 * (pybuzz.compiler.bytecode.MAGIC) and the tools write the same, which a
 * test checks against this value (pybuzz._bvm.BYTECODE_MAGIC). */
#define BVM_MAGIC "\x89" "BZC"
#define BVM_MAGIC_LEN 4

typedef struct bvm_vm bvm_vm;
typedef struct bvm_module bvm_module;
typedef uint64_t bvm_value;

/* ---------------------------------------------------------------- types */
typedef enum {
  BVM_TNIL = 0,
  BVM_TINT,
  BVM_TFLOAT,
  BVM_TSTRING,
  BVM_TTABLE,
  BVM_TCLOSURE,
  BVM_TUSERDATA
} bvm_type;

/* Name of a type as returned by the Buzz function type(): "nil", "integer",
 * "float", "string", "table", "closure", "userdata". */
const char *bvm_type_name(bvm_type t);

/* ------------------------------------------------------ states, errors */
typedef enum {
  BVM_STATE_NOCODE = 0, /* created, no module loaded */
  BVM_STATE_READY,      /* can execute */
  BVM_STATE_DONE,       /* top level finished */
  BVM_STATE_ERROR       /* an error is pending (see bvm_clear_error) */
} bvm_state;

/* Error codes.  The message of an error always starts with the code's
 * description (bvm_error_desc) followed by ": " and a detail, as in the
 * upstream VM, e.g. "type mismatch: expected table, got integer". */
typedef enum {
  BVM_OK = 0,        /* "none" */
  BVM_ERR_INSTR,     /* "unknown instruction" */
  BVM_ERR_STACK,     /* "stack error" (call depth exceeded, ...) */
  BVM_ERR_LNUM,      /* "wrong number of local variables" */
  BVM_ERR_PC,        /* "pc out of range" */
  BVM_ERR_FLIST,     /* "function id out of range" */
  BVM_ERR_TYPE,      /* "type mismatch" */
  BVM_ERR_STRING,    /* "unknown string id" */
  BVM_ERR_SWARM,     /* "unknown swarm id" */
  BVM_ERR_ARITH,     /* "division by zero" (message is exactly that) */
  BVM_ERR_BUDGET,    /* "instruction budget exceeded" */
  BVM_ERR_MEMORY,    /* "out of memory" */
  BVM_ERR_HOST,      /* "host function error" (a native/host hook failed) */
  BVM_ERR_STATE,     /* "invalid state" (no code loaded, call while running) */
  BVM_ERR_MESSAGE,   /* "malformed message" */
  BVM_ERR__COUNT
} bvm_error;

const char *bvm_error_desc(bvm_error code);

/* ------------------------------------------------------------- modules */
/* Verify and load a bytecode module (docs/bytecode.md).  The buffer is
 * copied.  On failure returns NULL and writes a message into err.  A module
 * is immutable and reference counted; many VMs can share one. */
bvm_module *bvm_module_new(const uint8_t *buf, size_t len, char *err, size_t errlen);
void bvm_module_retain(bvm_module *m);
void bvm_module_release(bvm_module *m);
size_t bvm_module_memory(const bvm_module *m); /* bytes held by the module */
/* Source position of a code offset (word index): the debug entry with the
 * greatest offset <= off.  Returns 0 when there is none. */
int bvm_module_position(const bvm_module *m, uint32_t off,
                        const char **file, uint32_t *line, uint32_t *col);

/* ------------------------------------------------------------ lifetime */
/* Allocator: like Lua's lua_Alloc.  nsize == 0 frees; otherwise (re)allocates.
 * Returning NULL for nsize > 0 is an out-of-memory condition. */
typedef void *(*bvm_alloc_fn)(void *ud, void *ptr, size_t osize, size_t nsize);

bvm_vm *bvm_new(uint16_t robot_id);                       /* default malloc allocator */
bvm_vm *bvm_new_alloc(uint16_t robot_id, bvm_alloc_fn f, void *ud);
void bvm_free(bvm_vm *vm);
uint16_t bvm_robot_id(const bvm_vm *vm);

/* Load a module: interns its strings (in order), hoists its named functions,
 * then creates the built-in globals of upstream Buzz (in the
 * upstream's registration order) -- id, type, int, ..., math, string, io, swarm,
 * neighbors, stigmergy -- and seeds math.rng from the clock.  The VM keeps a
 * reference to the module.  A VM loads one module in its lifetime. */
int bvm_load(bvm_vm *vm, bvm_module *m);
bvm_module *bvm_module_of(const bvm_vm *vm);

/* Run the top level to completion (state DONE). */
int bvm_execute(bvm_vm *vm);

bvm_state bvm_get_state(const bvm_vm *vm);

/* ---------------------------------------------------------------- errors */
bvm_error bvm_error_code(const bvm_vm *vm);
const char *bvm_error_message(const bvm_vm *vm);  /* "" when no error */
/* Code offset (word index) of the failing instruction, -1 when not known
 * (error raised by the host outside script code). For errors inside natives
 * it is the offset of the calling instruction. */
int64_t bvm_error_offset(const bvm_vm *vm);
/* Source position of the pending error (via the module's debug info);
 * returns 0 when unknown. */
int bvm_error_position(const bvm_vm *vm, const char **file, uint32_t *line, uint32_t *col);
/* Clear a pending error: the VM is READY (or DONE/NOCODE as before) again,
 * its stacks unwound, and it can be called again. */
void bvm_clear_error(bvm_vm *vm);
/* Raise an error (for natives): records it and returns code, so a native
 * writes `return bvm_raise(vm, BVM_ERR_TYPE, "expected %s, got %s", ...)`.
 * The description prefix is added automatically. */
int bvm_raise(bvm_vm *vm, bvm_error code, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* -------------------------------------------------------------- limits */
/* Maximum instructions per entry (bvm_execute / bvm_call*); 0 = unlimited
 * (the default).  Exceeding it raises BVM_ERR_BUDGET at the instruction
 * where it ran out; the VM stays usable after bvm_clear_error(). */
void bvm_set_budget(bvm_vm *vm, uint64_t instructions);
uint64_t bvm_instructions_executed(const bvm_vm *vm); /* during the last entry */
/* A host check (an interrupt request, a wall-time watchdog): while a script
 * runs, fn(vm, ud) is called about every `every` instructions, at the places
 * where the budget is checked (backward jumps and calls), so it costs nothing
 * in between.  It returns BVM_OK to go on, or an error raised with bvm_raise,
 * which stops the script like any runtime error (the VM stays usable).
 * fn = NULL removes it; every = 0 means 65536. */
typedef int (*bvm_check_fn)(bvm_vm *vm, void *ud);
void bvm_set_check(bvm_vm *vm, bvm_check_fn fn, void *ud, uint64_t every);
/* Maximum call depth (script and native frames), default
 * BVM_DEFAULT_MAX_DEPTH.  Script frames live on the VM's heap-allocated
 * value stack and frame array (counted against the memory cap), so the
 * limit costs no C stack; exceeding it raises BVM_ERR_STACK "call depth
 * exceeded" and the VM stays usable after bvm_clear_error(). */
#define BVM_DEFAULT_MAX_DEPTH 200000u
void bvm_set_max_depth(bvm_vm *vm, uint32_t depth);
/* Memory cap in bytes for this VM; 0 = unlimited (default).  Going over it
 * raises BVM_ERR_MEMORY (after a full collection could not free enough). */
void bvm_set_memory_limit(bvm_vm *vm, size_t bytes);
size_t bvm_memory_used(const bvm_vm *vm);
/* A hint that vm will run soon: starts fetching its most used state into
 * the CPU cache -- the VM record and the block around it where the VM's
 * first small objects live (its libraries, globals and functions), then
 * the first free block of each size, its stacks, global-lookup caches and
 * globals' entries, all bounded.  A host stepping many VMs calls it for the
 * next VM while the current one runs.  It changes nothing.
 * bvm_prefetch_part(vm, i, n) issues slice i of n of the same requests, so
 * that a host can spread them over the current VM's run (requests issued
 * in one burst hold up the current VM's own); the slices 0 .. n-1 together
 * do what bvm_prefetch does.  Out-of-range arguments do nothing. */
void bvm_prefetch(const bvm_vm *vm);
void bvm_prefetch_part(const bvm_vm *vm, unsigned part, unsigned nparts);
/* Full garbage collection now (only call outside script execution). */
void bvm_gc(bvm_vm *vm);

/* -------------------------------------------------------------- values */
bvm_value bvm_nil(void);
bvm_value bvm_int(int32_t i);
bvm_value bvm_float(float f);
bvm_type bvm_typeof(bvm_value v);
int32_t bvm_int_of(bvm_value v);     /* requires BVM_TINT */
float bvm_float_of(bvm_value v);     /* requires BVM_TFLOAT */
int bvm_truthy(bvm_value v);         /* false only for nil and integer 0 */
/* Three-way comparison of upstream Buzz, with docs/compatibility.md CLOSURE-CMP:
 * closures/userdata compare by identity (-1/1 by address otherwise). */
int bvm_compare(bvm_vm *vm, bvm_value a, bvm_value b);
int bvm_equal(bvm_vm *vm, bvm_value a, bvm_value b); /* cmp == 0 */

/* Strings: interned; identifiers are 32-bit and assigned in registration
 * order (upstream's string identifiers).  Returns nil (and raises BVM_ERR_MEMORY) on
 * failure.  NUL bytes are not allowed (BVM_ERR_TYPE). */
bvm_value bvm_string(bvm_vm *vm, const char *s, size_t len);
bvm_value bvm_cstring(bvm_vm *vm, const char *s);
const char *bvm_string_data(bvm_value s, size_t *len);  /* NUL terminated */
uint32_t bvm_string_id(bvm_value s);

/* Tables (upstream's bucket and insertion order): keys are int, float or string; int and float keys
 * with equal value are one entry; iteration visits 10 buckets in order and
 * entries in insertion order inside a bucket. */
bvm_value bvm_table_new(bvm_vm *vm);
/* A new table for about n entries (a size hint: up to 8 entries are then
 * stored in the table's own allocation; any number can be stored). */
bvm_value bvm_table_new_sized(bvm_vm *vm, uint32_t n);
/* t[k] = v; v nil deletes; a closure value is stored bound to t (self = t).
 * Errors: non-table t, invalid key. */
int bvm_table_put(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v);
/* Like bvm_table_put but stores a closure as it is (no self binding), as
 * map()/clone() results do. */
int bvm_table_put_raw(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v);
int bvm_table_get(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value *out);
/* bvm_table_get for a key looked up again and again in the same table (the
 * host's step(), a library's field): *hint remembers where the entry was
 * (start it at 0) and is tried first, which spares the hash index. */
int bvm_table_get_hint(bvm_vm *vm, bvm_value t, bvm_value k, uint32_t *hint, bvm_value *out);
/* bvm_table_put with the same kind of hint (it may share the hint of
 * bvm_table_get_hint for the same table and key). */
int bvm_table_put_hint(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v, uint32_t *hint);
int bvm_table_put_field(bvm_vm *vm, bvm_value t, const char *field, bvm_value v);
bvm_value bvm_table_get_field(bvm_vm *vm, bvm_value t, const char *field); /* nil if missing */
uint32_t bvm_table_size(bvm_value t);
/* Snapshot of the entries in iteration order (docs/compatibility.md ITER-SNAPSHOT): fills
 * keys/vals (each of capacity bvm_table_size(t)); returns the count.  The
 * snapshot makes iteration safe against modification by callbacks. */
uint32_t bvm_table_entries(bvm_value t, bvm_value *keys, bvm_value *vals, uint32_t cap);

/* Closures */
typedef int (*bvm_native_fn)(bvm_vm *vm, void *ud, bvm_value self,
                             int argc, const bvm_value *argv, bvm_value *ret);
/* A native closure (self nil).  Each call of the same (fn, ud) pair returns
 * a closure for the same native-list entry (registered once, NATIVE-DEDUP).  The
 * name is used in error reports and printing. */
bvm_value bvm_native(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud);
/* Register a native as a global (host names, registered after the runtime's own). */
int bvm_register(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud);
int bvm_closure_is_native(bvm_value c);
bvm_value bvm_closure_self(bvm_value c);
/* New closure object with a copy of c's captured record and the same self
 * (clone() semantics). */
bvm_value bvm_closure_clone(bvm_vm *vm, bvm_value c);
/* Native index (natives) or code address (script closures): what the
 * printer shows as [c-closure @I] / [n-closure @A]. */
uint32_t bvm_closure_address(bvm_value c);

/* Userdata: an opaque host pointer. */
bvm_value bvm_userdata(bvm_vm *vm, void *p);
void *bvm_userdata_ptr(bvm_value u);

/* --------------------------------------------------------------- globals */
int bvm_set_global(bvm_vm *vm, const char *name, bvm_value v);
bvm_value bvm_get_global(bvm_vm *vm, const char *name);  /* nil if unset */
/* Iterate globals (snapshot semantics as bvm_table_entries). */
bvm_value bvm_globals_table(bvm_vm *vm);

/* ---------------------------------------------------------------- calls */
/* Call a closure (script or native) with arguments; *ret receives the
 * result (nil if none; ret may be NULL).  Re-entrant: natives may call back
 * into script code.  A DONE VM is set READY first, as upstream does. */
int bvm_call(bvm_vm *vm, bvm_value closure, int argc, const bvm_value *argv, bvm_value *ret);
/* Call the global `name`; nil -> "type mismatch: cannot find function
 * 'name()'", non-closure -> "type mismatch: function 'name()': expected
 * closure, got <type>". */
int bvm_call_name(bvm_vm *vm, const char *name, int argc, const bvm_value *argv, bvm_value *ret);

/* ------------------------------------------------------------ host refs */
/* Keep a value alive across collections; returns a handle >= 0 (or -1 on
 * out-of-memory). */
int32_t bvm_ref(bvm_vm *vm, bvm_value v);
bvm_value bvm_ref_get(bvm_vm *vm, int32_t ref);
void bvm_unref(bvm_vm *vm, int32_t ref);

/* ------------------------------------------------------------ printing */
/* Format a value exactly as the reference runner's log prints it.
 * Returns the length that would have been written (snprintf semantics). */
int bvm_format_value(bvm_vm *vm, bvm_value v, char *buf, size_t n);
/* Output of the built-in `log` (registered by bvm_open_log): each call
 * receives one complete line without its newline. */
typedef void (*bvm_print_fn)(void *ud, const char *line, size_t len);
void bvm_set_print(bvm_vm *vm, bvm_print_fn fn, void *ud);
/* Register the standard `log` (args concatenated, then newline). */
int bvm_open_log(bvm_vm *vm);

/* ----------------------------------------------------------- extensions */
/* Per-VM state of runtime modules (swarm, stigmergy, messages, ...): an
 * extension owns a pointer; mark() is called by the collector so the
 * extension can mark the values it holds with bvm_mark(); destroy() when the
 * VM is freed.  Memory for it must come from bvm_alloc(). */
typedef enum {
  BVM_EXT_LIB = 0,     /* standard library state (rng, io, ...) */
  BVM_EXT_SWARM,
  BVM_EXT_NEIGHBORS,
  BVM_EXT_STIGMERGY,
  BVM_EXT_MESSAGES,
  BVM_EXT_HOST,
  BVM_EXT__COUNT
} bvm_ext_slot;
typedef struct {
  void (*mark)(bvm_vm *vm, void *state);
  void (*destroy)(bvm_vm *vm, void *state);
} bvm_ext_ops;
int bvm_ext_set(bvm_vm *vm, bvm_ext_slot slot, void *state, const bvm_ext_ops *ops);
void *bvm_ext_get(const bvm_vm *vm, bvm_ext_slot slot);
void bvm_mark(bvm_vm *vm, bvm_value v);
/* Accounted allocation (NULL on failure, which also raises BVM_ERR_MEMORY). */
void *bvm_alloc(bvm_vm *vm, void *ptr, size_t osize, size_t nsize);

/* --------------------------------------------------------- swarm runtime */
/* The per-step life cycle of a robot (as upstream's hosts run it), driven by the host:
 *   bvm_neighbors_reset; bvm_neighbor_add for each robot in range;
 *   bvm_in_push for each received message; bvm_process_in (listeners run,
 *   stigmergy and membership update); host sensor globals; bvm_call_name
 *   "step"; bvm_process_out (swarm-list timer); then bvm_out_peek/bvm_out_pop
 *   until empty or the radio budget is used.
 * Messages use the reference's wire encoding. */
int bvm_neighbors_reset(bvm_vm *vm);
int bvm_neighbor_add(bvm_vm *vm, uint16_t robot, float distance, float azimuth, float elevation);
/* Append a received message (copied) with its sender's id.  Never fails on
 * content: malformed messages are rejected, counted and skipped by
 * bvm_process_in. */
int bvm_in_push(bvm_vm *vm, uint16_t sender, const uint8_t *msg, size_t len);
int bvm_process_in(bvm_vm *vm);
int bvm_process_out(bvm_vm *vm);
/* Highest-priority outgoing message: returns its length and sets *msg (valid
 * until the next call that modifies the VM), 0 when the queue is empty. */
size_t bvm_out_peek(bvm_vm *vm, const uint8_t **msg);
void bvm_out_pop(bvm_vm *vm);
uint32_t bvm_out_count(const bvm_vm *vm);
/* Number of incoming messages rejected as malformed since the VM was created. */
uint64_t bvm_msg_rejected(const bvm_vm *vm);
/* Batch form of bvm_neighbors_reset + bvm_neighbor_add(ids[i], dist[i],
 * azi[i], ele[i]) for i = 0 .. n-1 (same tables, same order, same result):
 * one lookup of `neighbors` and of the field names for the whole step.
 * The arrays may be NULL when n == 0. */
int bvm_neighbors_set(bvm_vm *vm, uint32_t n, const uint16_t *ids, const float *dist,
                      const float *azi, const float *ele);

#ifdef __cplusplus
}
#endif
#endif /* BVM_H */
