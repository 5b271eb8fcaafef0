/*
 * lib.h -- the built-in library of the Buzz VM (upstream's library), written
 * as natives against the public API of bvm.h (like Lua's lbaselib over lua.h).
 *
 * bvm_lib_open() creates every built-in global of upstream Buzz, registering
 * the names in exactly upstream's order (this order decides the
 * string identifiers and therefore the table iteration order):
 *
 *   get filter kin nonkin foreach map reduce count broadcast listen ignore
 *   neighbors                                      (bvm_lib_open_neighbors)
 *   id
 *   type int float clone size foreach map reduce filter
 *   isnil isint isfloat isstring istable isclosure isuserdata
 *   stigmergy create                               (bvm_lib_open_stigmergy)
 *   swarm create union intersection difference id (bvm_lib_open_swarm)
 *   math abs floor ceil round log log2 log10 exp sqrt sin cos tan asin acos
 *   atan min max pi rng setseed uniform gaussian exponential
 *   fopen fclose fsize fforeach fwrite io errno error_message "No error"
 *   length sub concat tostring toint tofloat string
 *
 * and seeds math.rng from the clock.  The library's per-VM state (random
 * generator, open files, GC roots of running iterations) lives in the
 * extension slot BVM_EXT_LIB.
 */
#ifndef BVM_LIB_H
#define BVM_LIB_H

#include <stddef.h>
#include <stdint.h>

#include "bvm.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Entry point, called by bvm_load() after the module's strings are interned
 * and its functions hoisted.  Returns BVM_OK or an error code (the VM then
 * holds the error). */
int bvm_lib_open(bvm_vm *vm);

/* Provided by the swarm runtime (swarm.c, neighbors.c, stigmergy.c): each
 * creates its global table, interning its names in the reference order. */
int bvm_lib_open_neighbors(bvm_vm *vm);
int bvm_lib_open_stigmergy(bvm_vm *vm);
int bvm_lib_open_swarm(bvm_vm *vm);

/* ------------------------------------------------ internal (lib_*.c only) */

/* A set of values kept alive by the library's mark() while a native calls
 * back into script code (snapshots of foreach/map/..., result tables, ...).
 * Frames are pushed/popped in LIFO order on the C stack. */
typedef struct lib_roots {
  struct lib_roots *prev;
  bvm_value *vals;
  uint32_t n;
} lib_roots;

typedef struct lib_file {
  void *fp;       /* FILE *, NULL never stored */
  uintptr_t id;   /* the value of the handle userdata */
} lib_file;

#define LIB_MT_N 624

typedef struct lib_state {
  /* math.rng: MT19937 (lazily allocated 624 words) */
  uint32_t *mt;
  uint32_t mt_index;     /* LIB_MT_N + 1: not yet initialised from seed */
  uint32_t seed;
  /* io */
  lib_file *files;
  uint32_t nfiles, capfiles;
  uintptr_t next_file_id;
  bvm_value io_table;    /* nil until io is opened; marked */
  /* roots of natives currently calling back into script code */
  lib_roots *roots;
} lib_state;

lib_state *lib_get(bvm_vm *vm);

/* Root frames. */
void lib_roots_push(bvm_vm *vm, lib_roots *r, bvm_value *vals, uint32_t n);
void lib_roots_pop(bvm_vm *vm, lib_roots *r);

/* Intern `name` as a permanent string and return it; nil on error. */
bvm_value lib_name(bvm_vm *vm, const char *name);
/* Intern a NULL-terminated list of names in order. */
int lib_names(bvm_vm *vm, const char *const *names);
/* Store a native into table t under field (bound to t). */
int lib_put_native(bvm_vm *vm, bvm_value t, const char *field, bvm_native_fn fn);

/* Argument checks raising the reference messages. */
int lib_argc_exact(bvm_vm *vm, int argc, int n);  /* "expected N parameters, got M" */
int lib_type_err(bvm_vm *vm, const char *expected, bvm_value got);
int lib_expect(bvm_vm *vm, bvm_value v, bvm_type t, const char *expected);

/* Growable byte buffer on the VM allocator. */
typedef struct {
  bvm_vm *vm;
  char *data;
  size_t len, cap;
  char small[256];
} lib_buf;
void lib_buf_init(lib_buf *b, bvm_vm *vm);
int lib_buf_reserve(lib_buf *b, size_t extra);
int lib_buf_add(lib_buf *b, const char *s, size_t n);
int lib_buf_add_value(lib_buf *b, bvm_value v);  /* as log prints it */
void lib_buf_free(lib_buf *b);

/* Fast paths for the string library, provided by string.c / print.c.
 * bvmS_intern_nonul: intern (collectable) text the caller knows is free of
 * NUL bytes; nil with the error raised on failure ("string too long" or
 * memory).  bvmS_concat: intern the concatenation of n >= 0 values that must
 * all be strings, without building it in a temporary buffer; nil with the
 * error raised on failure.  Both register new strings exactly like
 * bvm_string() (same identifiers). */
bvm_value bvmS_intern_nonul(bvm_vm *vm, const char *s, size_t len);
bvm_value bvmS_concat(bvm_vm *vm, const bvm_value *parts, int n);
/* v in decimal, exactly as printf("%d") writes it: at most 11 characters
 * plus a NUL into out[12]; returns the number of characters. */
#define BVMP_INTBUF 12
int bvmP_itoa(int32_t v, char *out);

/* Module openers (called by bvm_lib_open in order). */
int lib_open_core(bvm_vm *vm);
int lib_open_math(bvm_vm *vm);
int lib_open_rng(bvm_vm *vm, bvm_value math);
int lib_open_io(bvm_vm *vm);
int lib_open_string(bvm_vm *vm);

/* io state teardown (closes every file still open). */
void lib_io_destroy(bvm_vm *vm, lib_state *st);

/* MT19937 with the reference's signed seeding (exposed for tests). */
void lib_mt_seed(uint32_t *mt, uint32_t seed);
void lib_mt_twist(uint32_t *mt);
uint32_t lib_mt_temper(uint32_t y);

#ifdef __cplusplus
}
#endif
#endif /* BVM_LIB_H */
