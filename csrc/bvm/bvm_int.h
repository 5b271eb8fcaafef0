/*
 * bvm_int.h -- internal header of the Buzz VM core, shared by the core
 * files (mem.c string.c table.c closure.c gc.c module.c vm.c api.c print.c)
 * and usable by the library / swarm runtime files when the public API of
 * bvm.h is not enough.
 *
 * Prefixes: bvmA_ allocator, bvmS_ strings, bvmH_ tables, bvmF_ closures and
 * natives, bvmG_ collector, bvmM_ modules, bvmV_ values and interpreter,
 * bvmE_ errors.
 *
 * Rules that hold everywhere:
 *  - every byte comes from bvmA_realloc() (accounted in vm->mem_used);
 *  - a function that can fail raises the error on the VM (bvmE_raise / the
 *    public bvm_raise) and returns a non-zero bvm_error (or NULL);
 *  - the collector runs only at interpreter safe points (bvmG_check), never
 *    inside an allocation, so C locals are safe until the next call into
 *    script code.
 */
#ifndef BVM_INT_H
#define BVM_INT_H

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include "bvm.h"
#include "bvm_opcodes.h"
#include "object.h"
#include "value.h"

#if defined(__GNUC__)
#define BVM_LIKELY(x) __builtin_expect(!!(x), 1)
#define BVM_UNLIKELY(x) __builtin_expect(!!(x), 0)
#define BVM_FORCEINLINE inline __attribute__((always_inline))
#else
#define BVM_FORCEINLINE inline
#define BVM_LIKELY(x) (x)
#define BVM_UNLIKELY(x) (x)
#endif

/* ------------------------------------------------------------ modules */
typedef struct bvm_funcdesc {
  uint32_t start, end;
  uint16_t nparams, ncaptured, nslots, maxstack;
  uint32_t name; /* string index or 0xFFFFFFFF */
  uint32_t line;
} bvm_funcdesc;

typedef struct bvm_debugent {
  uint32_t offset, file, line, col;
} bvm_debugent;

typedef struct bvm_hoist {
  uint32_t name, func;
} bvm_hoist;

#if !defined(__STDC_NO_ATOMICS__)
#include <stdatomic.h>
typedef atomic_long bvm_refcount; /* modules may be shared by VMs of several threads */
#else
typedef long bvm_refcount;
#endif

struct bvm_module {
  bvm_refcount refcount;
  size_t memory;
  uint32_t nstrings, nconsts, nfuncs, nhoist, ncode, nfiles, ndebug;
  char **str;          /* NUL-terminated copies */
  uint32_t *strlen;
  bvm_value *consts;   /* ready-made int/float values */
  bvm_funcdesc *funcs;
  bvm_hoist *hoist;
  uint32_t *code;       /* the verified instructions */
  uint32_t *xcode;      /* what the interpreter runs: code with superinstructions */
  char **files;
  bvm_debugent *debug;
};

/* Superinstructions (internal opcodes after the table of bvm_opcodes.h).
 * module.c rewrites the first word of common sequences in a copy of the
 * code (xcode); the following words stay as they were, so a jump into the
 * middle of a sequence runs the original instructions, and the handler of a
 * superinstruction falls back to the original first instruction whenever
 * its fast path does not apply (wrong types, errors).  The word keeps the
 * original argument bits.  X = LLOAD a; B = LLOAD b | PUSHI k | PUSHK c;
 * OP = ADD SUB MUL DIV MOD; CMP = EQ NEQ LT LTE GT GTE. */
enum {
  BVM_XOP_LLOAD2 = BVM_OP__COUNT, /* LLOAD a; LLOAD b */
  BVM_XOP_OPST,                   /* OP; LSTORE s */
  BVM_XOP_OP_L, BVM_XOP_OP_I, BVM_XOP_OP_K,       /* X; B; OP */
  BVM_XOP_OPST_L, BVM_XOP_OPST_I, BVM_XOP_OPST_K, /* X; B; OP; LSTORE s */
  BVM_XOP_CJ_L, BVM_XOP_CJ_I, BVM_XOP_CJ_K,       /* X; B; CMP; JUMPZ|JUMPNZ t */
  BVM_XOP_LS,                     /* LLOAD a; PUSHS s */
  BVM_XOP_GETF,                   /* LLOAD a; PUSHS s; TGET (field of a local) */
  BVM_XOP_GGETF,                  /* GLOAD g; PUSHS s; TGET (field of a global: math.abs) */
  BVM_XOP__END
};

/* --------------------------------------------------------------- VM */
/* Small blocks (<= BVMA_MAX bytes) are recycled through per-VM free lists
 * of size classes BVMA_GRAN bytes apart (mem.c). */
#define BVMA_GRAN 16u
/* Entries of the recent-string cache, and the longest string it keeps. */
#define BVMS_NCACHE 32u
#define BVMS_CACHE_MAXLEN 24u
#define BVMA_NCLASS 20u
#define BVMA_MAX (BVMA_GRAN * BVMA_NCLASS)
/* The VM record and its home area are one block of BVM_VM_BLOCK bytes from
 * the allocator: the first small blocks the VM allocates (the closures and
 * tables of its libraries, globals and functions: what every step reads)
 * are carved from the home area, so they are contiguous and bvm_prefetch()
 * fetches them without following pointers (mem.c). */
#ifndef BVM_VM_BLOCK
#define BVM_VM_BLOCK ((size_t)16 * 1024)
#endif

typedef struct bvm_frame {
  const uint32_t *pc;     /* saved pc (next instruction) while not running */
  uint32_t base;          /* stack index of slot 0 */
  uint32_t func;          /* function index */
} bvm_frame;

#define BVM_ERRMSG_MAX 512
/* Nesting limit of bvm_call from natives (each level uses C stack). */
#define BVM_MAX_CENTRY 512

struct bvm_vm {
  /* allocator and accounting */
  bvm_alloc_fn alloc;
  void *alloc_ud;
  size_t mem_used;
  size_t mem_limit;     /* 0 = none */
  size_t gc_threshold;  /* collect at the next safe point when mem_used >= this */
  int in_gc;
  /* small-block cache (mem.c): free blocks of BVMA_GRAN * c bytes in
   * freelist[c]; mem_free is their total size (held from the allocator,
   * counted by bvm_memory_used, not by the collector's debt) */
  size_t mem_free;
  void *freelist[BVMA_NCLASS + 1];
  /* home area (mem.c): small blocks are carved from home_top up to
   * home_end, the end of the block holding this record */
  char *home_top, *home_end;

  uint16_t robot_id;
  bvm_state state;
  bvm_state state_before_error;

  /* pending error (the message is at the end: rarely touched) */
  bvm_error err_code;
  int64_t err_offset;

  /* heap: all objects except strings */
  bvm_gcobj **objs;      /* every object except strings (those live in the intern set) */
  uint32_t nobjs, capobjs;
  uint32_t nold;         /* objs[0 .. nold) are old (BVMO_OLD), the rest young */
  uint8_t gc_skip;       /* markobj leaves objects with these flags alone */
  uint8_t gc_full_next;  /* the next automatic collection is a full one */
  uint16_t gc_count;     /* collections so far (wraps) */
  bvm_gcobj *gray;
  bvm_gcobj *touched;    /* old tables written since the last collection (gclist) */
  size_t gc_oldlive;     /* live bytes after the last full collection */

  /* string intern set */
  bvm_str **strtab;
  uint32_t strtab_mask;  /* size - 1 (power of 2) */
  uint32_t nstrings;
  uint32_t next_str_id;
  bvm_str **ystr;        /* the young collectable strings (a young sweep visits only these) */
  uint32_t nystr, capystr;

  /* loaded module */
  bvm_module *mod;
  const uint32_t *code;
  bvm_value *kstr;       /* module string i as a value (permanent) */
  uint32_t *gcache;      /* per module string: globals entry index + 1, 0 = unknown */
  uint32_t *fcache;      /* per module string: entry index + 1 where GETF/GGETF last found
                          * it as a field of a large table (checked by key), 0 = unknown */
  bvm_table *globals;

  /* native list */
  bvm_native_entry *natives;
  uint32_t nnatives, capnatives;

  /* value stack and frames */
  bvm_value *stack;
  uint32_t stack_size;
  uint32_t top;          /* first free stack slot (valid at safe points / outside the loop) */
  bvm_frame *frames;
  uint32_t nframes, capframes;
  uint32_t depth;        /* script frames + running natives */
  uint32_t max_depth;
  uint32_t centry;       /* nesting of bvm_execute/bvm_call entries */
  int running_main;
  int main_done;         /* the top level ran to its end (bvm_execute is then a no-op) */

  /* instruction budget */
  uint64_t icount;
  uint64_t budget;       /* 0 = unlimited */
  uint64_t ilimit;       /* next stop of the counter: budget or next check */
  bvm_check_fn check;    /* host check (NULL: none) */
  void *check_ud;
  uint64_t check_every;  /* instructions between two checks */

  /* host refs (free list threaded through int values) */
  bvm_value *refs;
  uint32_t nrefs, caprefs;
  int32_t ref_free;

  /* extensions */
  void *ext_state[BVM_EXT__COUNT];
  bvm_ext_ops ext_ops[BVM_EXT__COUNT];

  /* output of log */
  bvm_print_fn print;
  void *print_ud;

  /* recently interned short strings by a cheap hash of their bytes
   * (string.c), emptied by every sweep */
  bvm_str *scache[BVMS_NCACHE];

  char err_msg[BVM_ERRMSG_MAX];
};

/* ------------------------------------------------------------ memory */
/* Accounted (re)allocation; nsize == 0 frees and returns NULL.  On failure
 * (allocator NULL or over the memory limit) raises BVM_ERR_MEMORY and
 * returns NULL (the old block stays valid). */
void *bvmA_realloc(bvm_vm *vm, void *p, size_t osize, size_t nsize);
#define bvmA_new(vm, sz) bvmA_realloc((vm), NULL, 0, (sz))
#define bvmA_free(vm, p, sz) ((void)bvmA_realloc((vm), (p), (sz), 0))
/* Return cached free blocks to the allocator: all of them (keep == 0) or
 * as many as needed (largest first) to leave at most keep bytes (mem.c). */
void bvmA_trim(bvm_vm *vm, size_t keep);
/* Set up the home area after the record (bvm_new_alloc). */
void bvmA_home_init(bvm_vm *vm);
/* Is p inside the VM's own block (record or home area)? */
static inline int bvmA_inhome(const bvm_vm *vm, const void *p) {
  return (const char *)p >= (const char *)vm && (const char *)p < vm->home_end;
}
/* Allocate a collectable object of `size` bytes with type tag tt, listed
 * in vm->objs.  NULL (error raised) on failure. */
bvm_gcobj *bvmA_newobj(bvm_vm *vm, unsigned tt, size_t size);
/* Double the capacity *cap (from `first`) of the array of pointers whose
 * address is arrp (a T ** for some object type T); raises "too many <what>"
 * or the memory error. */
int bvmA_growptrs(bvm_vm *vm, void *arrp, uint32_t *cap, uint32_t first, const char *what);

/* ------------------------------------------------------------ errors */
/* Record an error (the first one wins while one is pending); the message
 * is bvm_error_desc(code) + ": " + detail (just the description when the
 * detail is empty).  Offset -1: filled in by the interpreter with the
 * current instruction when the error propagates through it. Returns code. */
int bvmE_raise(bvm_vm *vm, bvm_error code, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
int bvmE_vraise(bvm_vm *vm, bvm_error code, const char *fmt, va_list ap);
/* Drop the pending error without unwinding (internal retry paths). */
void bvmE_forget(bvm_vm *vm);
/* "type mismatch: expected <what>, got <type of v>" */
int bvmE_type(bvm_vm *vm, const char *what, bvm_value v);

/* ----------------------------------------------------------- strings */
/* Intern (create or find) a string; perm != 0 makes it permanent (also
 * upgrades an existing collectable string).  NULL on error (memory, NUL
 * byte inside). */
bvm_str *bvmS_intern(bvm_vm *vm, const char *s, size_t len, int perm);
/* Find an existing string without registering it; NULL if unknown. */
bvm_str *bvmS_find(const bvm_vm *vm, const char *s, size_t len);
uint32_t bvmS_hash(const char *s, size_t len);
void bvmS_freeall(bvm_vm *vm);
/* Frees the unmarked collectable strings (old ones too if full), clears the
 * marks and makes the survivors old. */
void bvmS_sweep(bvm_vm *vm, int full);
/* Compare two strings bytewise: <0, 0, >0 */
int bvmS_cmp(const bvm_str *a, const bvm_str *b);

/* ------------------------------------------------------------ tables */
bvm_table *bvmH_new(bvm_vm *vm);
/* A table with inline room for n entries (at least BVMH_MINCAP; more than
 * BVMH_MAXCAP entries make it large anyway: BVMH_MINCAP then). */
bvm_table *bvmH_new_cap(bvm_vm *vm, uint32_t n);
void bvmH_free(bvm_vm *vm, bvm_table *t);
/* 1 if k is a valid key (int, float, string), else raises the key error
 * "type mismatch: a <type> value can't be used as table key" and returns 0. */
int bvmH_checkkey(bvm_vm *vm, bvm_value k);
/* Entry index of key k (valid key required), -1 if missing. */
int32_t bvmH_find_slow(const bvm_table *t, bvm_value k);
/* Hash of a number key by its float32 value g (every pair cmp can find
 * equal shares it): an integral g in int32 range hashes like that int
 * (sequential ints fill sequential chains), anything else by its bits. */
static inline uint32_t bvmH_mixint(uint32_t x) { return x ^ (x >> 15); }
static inline uint32_t bvmH_numhash(float g) {
  uint32_t u;
  if (g >= -2147483648.0f && g < 2147483648.0f && (float)(int32_t)g == g)
    return bvmH_mixint((uint32_t)(int32_t)g); /* also maps -0.0 to 0 */
  memcpy(&u, &g, 4);
  u ^= u >> 16;
  u *= 0x85EBCA6Bu;
  u ^= u >> 13;
  u *= 0xC2B2AE35u;
  u ^= u >> 16;
  return u;
}
static inline uint32_t bvmH_inthash(int32_t i) {
  if ((uint32_t)i + 16777216u <= 33554432u) return bvmH_mixint((uint32_t)i); /* exact as float */
  return bvmH_numhash((float)i);
}
static BVM_FORCEINLINE int32_t bvmH_find(const bvm_table *t, bvm_value k) {
  int32_t i;
  if (t->count == 0) return -1;
  if (bvmH_issmall(t)) { /* identity of interned strings / of ints: a scan */
    if (bvmV_isstring(k) || (bvmV_isint(k) && !t->hasfloat)) {
      for (i = 0; i < (int32_t)t->count; i++)
        if (t->node[i].key == k) return i;
      return -1;
    }
    return bvmH_find_slow(t, k);
  }
  if (bvmV_isstring(k)) { /* interned: identity */
    i = t->hidx[bvmS_of(k)->hash & t->hmask];
    while (i >= 0 && t->node[i].key != k) i = t->node[i].hnext;
    return i;
  }
  if (bvmV_isint(k) && !t->hasfloat) { /* only int keys: exact match */
    i = t->hidx[bvmH_inthash(bvmV_toint(k)) & t->hmask];
    while (i >= 0 && t->node[i].key != k) i = t->node[i].hnext;
    return i;
  }
  return bvmH_find_slow(t, k);
}
/* Lookup (valid key required): value or nil. */
static inline bvm_value bvmH_get(const bvm_table *t, bvm_value k) {
  int32_t i = bvmH_find(t, k);
  return i < 0 ? BVMV_NIL : t->node[i].val;
}
/* t[k] = v raw (no closure rebinding); v nil deletes.  Valid key required.
 * Returns BVM_OK or BVM_ERR_MEMORY (raised). */
int bvmH_set(bvm_vm *vm, bvm_table *t, bvm_value k, bvm_value v);
/* Like bvmH_set, and reports the entry index used (-1 on delete). */
int bvmH_set_idx(bvm_vm *vm, bvm_table *t, bvm_value k, bvm_value v, int32_t *idx);
/* Move entry i to the end of its iteration bucket (overwrite semantics);
 * returns its index afterwards (entries of a small table move). */
int32_t bvmH_touch(bvm_table *t, int32_t i);
/* 1 if entry i is already the last of its iteration bucket. */
static inline int bvmH_islast(const bvm_table *t, int32_t i) {
  if (bvmH_issmall(t))
    return (uint32_t)i + 1u >= t->count || t->node[i + 1].bucket != t->node[i].bucket;
  return bvmH_btail(t)[t->node[i].bucket] == i;
}
/* Delete entry i. */
void bvmH_delnode(bvm_table *t, int32_t i);
/* Iteration in reference order: first entry index, next entry index, -1 at
 * the end.  Do not modify the table in between (use snapshots). */
int32_t bvmH_first(const bvm_table *t);
int32_t bvmH_next(const bvm_table *t, int32_t i);
uint32_t bvmH_bucket(bvm_value k);
size_t bvmH_memsize(const bvm_table *t);

/* ---------------------------------------------------------- closures */
bvm_closure *bvmF_new(bvm_vm *vm, int native, uint32_t idx, bvm_value self, uint16_t nenv);
/* Copy of c with self replaced (storing into a table). */
bvm_closure *bvmF_rebind(bvm_vm *vm, const bvm_closure *c, bvm_value self);
size_t bvmF_size(int native, uint16_t nenv);
/* Native-list index of (fn, ud), registering it once; -1 on error. */
int32_t bvmF_native_index(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud);
/* Value to store into table t: closures are rebound to t (new object
 * unless already bound to it).  Returns 0 and sets *out, or an error. */
int bvmF_bind_for_table(bvm_vm *vm, bvm_value v, bvm_table *t, bvm_value *out);
bvm_udata *bvmU_new(bvm_vm *vm, void *p);

/* ------------------------------------------------------------- GC */
void bvmG_markvalue(bvm_vm *vm, bvm_value v);
/* An automatic collection: young only, or full when the old generation
 * has grown (gc.c). */
void bvmG_collect(bvm_vm *vm);
/* A full collection (bvm_gc, and before giving up on the memory limit). */
void bvmG_fullcollect(bvm_vm *vm);
void bvmG_remember(bvm_vm *vm, bvm_table *t);
/* The VM gave back `bytes` of long-lived memory outside a collection (the
 * value stack after a deep recursion): lower the collection pacing. */
void bvmG_released(bvm_vm *vm, size_t bytes);
/* Write barrier: call after storing key k / value v into table t.  An old
 * table is not traversed by a young collection unless it is on the touched
 * list, so storing a collectable value into one puts it there. */
static inline void bvmG_barrier(bvm_vm *vm, bvm_table *t, bvm_value k, bvm_value v) {
  if (BVM_UNLIKELY((t->hdr.flags & (BVMO_OLD | BVMO_TOUCHED)) == BVMO_OLD) &&
      (bvmV_isheap(k) || bvmV_isheap(v)))
    bvmG_remember(vm, t);
}
void bvmG_freeall(bvm_vm *vm);
/* Run a collection if the debt says so (only at safe points: every live
 * value reachable from the roots, vm->top up to date). */
static inline void bvmG_check(bvm_vm *vm) {
  if (BVM_UNLIKELY(vm->mem_used >= vm->gc_threshold)) bvmG_collect(vm);
}
/* The same at a host entry point (bvm_execute, bvm_call*, bvm_process_in)
 * once its arguments are on the value stack: only for the outermost entry
 * (no script frame, no native running), where every value the embedder
 * still needs is rooted (stack, globals, refs, extensions), so garbage the
 * host created between steps is collected even when the script never
 * reaches a safe point of the interpreter. */
static inline void bvmG_hostcheck(bvm_vm *vm) {
#ifdef BVM_GC_STRESS
  if (vm->centry == 0 && vm->nframes == 0 && vm->depth == 0) bvmG_collect(vm);
#else
  if (BVM_UNLIKELY(vm->mem_used >= vm->gc_threshold) && vm->centry == 0 && vm->nframes == 0 &&
      vm->depth == 0)
    bvmG_collect(vm);
#endif
}

/* ---------------------------------------------------------- modules */
/* Position lookup (see bvm_module_position). */
int bvmM_position(const bvm_module *m, uint32_t off, const char **file, uint32_t *line,
                  uint32_t *col);

/* ----------------------------------------------------- interpreter */
/* Three-way comparison of upstream Buzz.  Returns -1, 0, 1 or
 * BVMV_UNORDERED (CLOSURE-CMP fix): two values that are different and have no
 * defined order (closure with closure, number, string or userdata;
 * userdata with number or string).  Such pairs are unequal (== gives 0,
 * != gives 1) and every ordering operator (< <= > >=) gives 0. */
#define BVMV_UNORDERED 2
int bvmV_compare(bvm_value a, bvm_value b);
/* Ensure room for n more values above vm->top (may move vm->stack). */
int bvmV_reserve(bvm_vm *vm, uint32_t n);
/* Outside any entry (no frames): shrink a value stack / frame array that a
 * deep recursion left far larger than needed, so that it stops counting
 * against the memory cap and the collector's pacing. */
void bvmV_trim(bvm_vm *vm);
/* Call the value at stack[fidx] with the argc values above it; on success
 * stack[fidx] holds the result and vm->top == fidx + 1.  On failure the
 * error is pending and vm->top == fidx. */
int bvmV_call(bvm_vm *vm, uint32_t fidx, int argc);
/* Execute frames until the frame count drops to stop_frames. */
int bvmV_run(bvm_vm *vm, uint32_t stop_frames);
/* The instruction counter reached vm->ilimit: raises BVM_ERR_BUDGET when the
 * budget is used up, else runs the host check and sets the next stop. */
int bvmV_limit(bvm_vm *vm);
/* Sets vm->ilimit for a new count from vm->icount (entry, budget change). */
void bvmV_limit_reset(bvm_vm *vm);

/* Temporary GC roots on the value stack for natives: pushes n values
 * (copies of vals, or nil when vals is NULL) and returns the stack index of
 * the first (or -1 on memory error).  Access them as vm->stack[idx + i]
 * (re-read vm->stack after any call: it may move).  Pop with
 * bvmV_poproots(vm, idx) in LIFO order. */
int64_t bvmV_pushroots(bvm_vm *vm, const bvm_value *vals, uint32_t n);
void bvmV_poproots(bvm_vm *vm, int64_t idx);

/* ------------------------------------------------------------ print */
/* Append-format a value as log prints it; snprintf semantics. */
int bvmP_format(bvm_value v, const bvm_module *m, char *buf, size_t n);

/* Provided by the library (lib.h); called by bvm_load. */
int bvm_lib_open(bvm_vm *vm);

#endif /* BVM_INT_H */
