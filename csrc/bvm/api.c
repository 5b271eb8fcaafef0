/*
 * api.c -- VM lifetime, loading, entry points, errors, limits, globals,
 * refs and extensions (the public API of bvm.h not covered elsewhere).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm_int.h"

/* ------------------------------------------------------------ errors */
static const char *const error_desc[BVM_ERR__COUNT] = {
    "none",
    "unknown instruction",
    "stack error",
    "wrong number of local variables",
    "pc out of range",
    "function id out of range",
    "type mismatch",
    "unknown string id",
    "unknown swarm id",
    "division by zero",
    "instruction budget exceeded",
    "out of memory",
    "host function error",
    "invalid state",
    "malformed message",
};

const char *bvm_error_desc(bvm_error code) {
  if ((unsigned)code >= BVM_ERR__COUNT) return "unknown error";
  return error_desc[code];
}

int bvmE_vraise(bvm_vm *vm, bvm_error code, const char *fmt, va_list ap) {
  size_t n;
  if (code == BVM_OK) code = BVM_ERR_HOST;
  if ((unsigned)code >= BVM_ERR__COUNT) code = BVM_ERR_HOST;
  if (vm->err_code != BVM_OK) return (int)vm->err_code; /* the first error wins */
  vm->err_code = code;
  vm->err_offset = -1;
  n = (size_t)snprintf(vm->err_msg, sizeof vm->err_msg, "%s", bvm_error_desc(code));
  if (fmt != NULL && fmt[0] != '\0' && n + 2 < sizeof vm->err_msg) {
    char detail[BVM_ERRMSG_MAX];
    vsnprintf(detail, sizeof detail, fmt, ap);
    if (detail[0] != '\0') snprintf(vm->err_msg + n, sizeof vm->err_msg - n, ": %s", detail);
  }
  if (vm->state != BVM_STATE_ERROR) {
    vm->state_before_error = vm->state;
    vm->state = BVM_STATE_ERROR;
  }
  return (int)code;
}

int bvmE_raise(bvm_vm *vm, bvm_error code, const char *fmt, ...) {
  va_list ap;
  int rc;
  va_start(ap, fmt);
  rc = bvmE_vraise(vm, code, fmt, ap);
  va_end(ap);
  return rc;
}

int bvm_raise(bvm_vm *vm, bvm_error code, const char *fmt, ...) {
  va_list ap;
  int rc;
  va_start(ap, fmt);
  rc = bvmE_vraise(vm, code, fmt, ap);
  va_end(ap);
  return rc;
}

int bvmE_type(bvm_vm *vm, const char *what, bvm_value v) {
  return bvmE_raise(vm, BVM_ERR_TYPE, "expected %s, got %s", what, bvm_type_name(bvmV_type(v)));
}

void bvmE_forget(bvm_vm *vm) {
  if (vm->err_code == BVM_OK) return;
  vm->err_code = BVM_OK;
  vm->err_offset = -1;
  vm->err_msg[0] = '\0';
  if (vm->state == BVM_STATE_ERROR) vm->state = vm->state_before_error;
}

bvm_error bvm_error_code(const bvm_vm *vm) { return vm->err_code; }
const char *bvm_error_message(const bvm_vm *vm) { return vm->err_code ? vm->err_msg : ""; }
int64_t bvm_error_offset(const bvm_vm *vm) { return vm->err_code ? vm->err_offset : -1; }

int bvm_error_position(const bvm_vm *vm, const char **file, uint32_t *line, uint32_t *col) {
  if (vm->err_code == BVM_OK || vm->err_offset < 0 || vm->mod == NULL) return 0;
  return bvmM_position(vm->mod, (uint32_t)vm->err_offset, file, line, col);
}

void bvm_clear_error(bvm_vm *vm) {
  if (vm->err_code == BVM_OK && vm->state != BVM_STATE_ERROR) return;
  vm->err_code = BVM_OK;
  vm->err_offset = -1;
  vm->err_msg[0] = '\0';
  if (vm->state == BVM_STATE_ERROR) vm->state = vm->state_before_error;
  if (vm->state == BVM_STATE_ERROR) vm->state = vm->mod ? BVM_STATE_READY : BVM_STATE_NOCODE;
  if (vm->centry == 0) {
    vm->nframes = 0;
    vm->depth = 0;
    vm->top = 0;
  }
}

/* ---------------------------------------------------------- lifetime */
static void *default_alloc(void *ud, void *ptr, size_t osize, size_t nsize) {
  (void)ud;
  (void)osize;
  if (nsize == 0) {
    free(ptr);
    return NULL;
  }
  return realloc(ptr, nsize);
}

bvm_vm *bvm_new(uint16_t robot_id) { return bvm_new_alloc(robot_id, default_alloc, NULL); }

bvm_vm *bvm_new_alloc(uint16_t robot_id, bvm_alloc_fn f, void *ud) {
  bvm_vm *vm;
  if (f == NULL) f = default_alloc;
  vm = (bvm_vm *)f(ud, NULL, 0, BVM_VM_BLOCK);
  if (vm == NULL) return NULL;
  memset(vm, 0, sizeof *vm);
  vm->alloc = f;
  vm->alloc_ud = ud;
  bvmA_home_init(vm);
  vm->mem_used = sizeof(bvm_vm);
  vm->gc_threshold = (size_t)64 * 1024;
  vm->robot_id = robot_id;
  vm->state = BVM_STATE_NOCODE;
  vm->state_before_error = BVM_STATE_NOCODE;
  vm->err_code = BVM_OK;
  vm->err_offset = -1;
  vm->objs = NULL;
  vm->nobjs = vm->capobjs = 0;
  vm->gray = NULL;
  vm->strtab = NULL;
  vm->mod = NULL;
  vm->kstr = NULL;
  vm->gcache = NULL;
  vm->natives = NULL;
  vm->stack = NULL;
  vm->frames = NULL;
  vm->refs = NULL;
  vm->ref_free = -1;
  vm->max_depth = BVM_DEFAULT_MAX_DEPTH;
  vm->ilimit = UINT64_MAX;
  vm->print = NULL;
  vm->print_ud = NULL;
  vm->globals = bvmH_new(vm);
  if (vm->globals == NULL) {
    bvm_free(vm);
    return NULL;
  }
  return vm;
}

/* Entries of the per-module-string arrays (kstr, gcache, fcache): at least one. */
static uint32_t kstr_count(const bvm_module *m) { return m->nstrings ? m->nstrings : 1; }

void bvm_free(bvm_vm *vm) {
  int i;
  bvm_alloc_fn f;
  void *ud;
  if (vm == NULL) return;
  for (i = BVM_EXT__COUNT - 1; i >= 0; i--) {
    void *st = vm->ext_state[i];
    if (st != NULL) {
      vm->ext_state[i] = NULL;
      if (vm->ext_ops[i].destroy != NULL) vm->ext_ops[i].destroy(vm, st);
    }
  }
  bvmG_freeall(vm);
  if (vm->stack) bvmA_free(vm, vm->stack, sizeof(bvm_value) * vm->stack_size);
  if (vm->frames) bvmA_free(vm, vm->frames, sizeof(bvm_frame) * vm->capframes);
  if (vm->refs) bvmA_free(vm, vm->refs, sizeof(bvm_value) * vm->caprefs);
  if (vm->natives) bvmA_free(vm, vm->natives, sizeof(bvm_native_entry) * vm->capnatives);
  if (vm->mod != NULL) {
    if (vm->kstr) bvmA_free(vm, vm->kstr, sizeof(bvm_value) * kstr_count(vm->mod));
    if (vm->gcache) bvmA_free(vm, vm->gcache, 2 * sizeof(uint32_t) * kstr_count(vm->mod));
    bvm_module_release(vm->mod);
  }
  bvmA_trim(vm, 0);
  f = vm->alloc;
  ud = vm->alloc_ud;
  f(ud, vm, BVM_VM_BLOCK, 0);
}

uint16_t bvm_robot_id(const bvm_vm *vm) { return vm->robot_id; }
bvm_state bvm_get_state(const bvm_vm *vm) { return vm->state; }
bvm_module *bvm_module_of(const bvm_vm *vm) { return vm->mod; }

int bvm_load(bvm_vm *vm, bvm_module *m) {
  uint32_t i;
  int rc;
  if (vm->err_code != BVM_OK) return (int)vm->err_code;
  if (m == NULL) return bvmE_raise(vm, BVM_ERR_STATE, "no module given");
  if (vm->mod != NULL) return bvmE_raise(vm, BVM_ERR_STATE, "a module is already loaded");
  if (vm->centry != 0) return bvmE_raise(vm, BVM_ERR_STATE, "cannot load while running");
  bvm_module_retain(m);
  vm->mod = m;
  vm->code = m->xcode;
  vm->kstr = (bvm_value *)bvmA_new(vm, sizeof(bvm_value) * kstr_count(m));
  /* gcache and fcache: one block */
  vm->gcache = (uint32_t *)bvmA_new(vm, 2 * sizeof(uint32_t) * kstr_count(m));
  if (vm->kstr == NULL || vm->gcache == NULL) goto fail;
  vm->fcache = vm->gcache + kstr_count(m);
  for (i = 0; i < kstr_count(m); i++) {
    vm->kstr[i] = BVMV_NIL;
    vm->gcache[i] = vm->fcache[i] = 0;
  }
  /* 1. module strings, in module order (upstream's order) */
  for (i = 0; i < m->nstrings; i++) {
    bvm_str *s = bvmS_intern(vm, m->str[i], m->strlen[i], 1);
    if (s == NULL) goto fail;
    vm->kstr[i] = bvmS_val(s);
  }
  /* 2. hoisting of named functions */
  for (i = 0; i < m->nhoist; i++) {
    const bvm_funcdesc *fd = &m->funcs[m->hoist[i].func];
    bvm_closure *c = bvmF_new(vm, 0, m->hoist[i].func, BVMV_NIL, (uint16_t)(fd->ncaptured - 1));
    if (c == NULL) goto fail;
    if (bvmH_set(vm, vm->globals, vm->kstr[m->hoist[i].name], bvmF_val(c)) != BVM_OK) goto fail;
  }
  vm->state = BVM_STATE_READY;
  /* 3. built-in globals (upstream's runtime names, in its order) */
  rc = bvm_lib_open(vm);
  if (rc != BVM_OK || vm->err_code != BVM_OK) {
    if (vm->err_code == BVM_OK) bvmE_raise(vm, BVM_ERR_HOST, "opening the library failed");
    return (int)vm->err_code;
  }
  return BVM_OK;
fail:
  if (vm->err_code == BVM_OK) bvmE_raise(vm, BVM_ERR_MEMORY, "loading the module");
  return (int)vm->err_code;
}

static int entry_check(bvm_vm *vm) {
  if (vm->err_code != BVM_OK) return (int)vm->err_code;
  return BVM_OK;
}

int bvm_execute(bvm_vm *vm) {
  uint32_t fidx, nframes, depth;
  bvm_closure *c;
  int rc = entry_check(vm);
  if (rc != BVM_OK) return rc;
  if (vm->mod == NULL) return bvmE_raise(vm, BVM_ERR_STATE, "no code loaded");
  if (vm->centry != 0) return bvmE_raise(vm, BVM_ERR_STATE, "cannot execute the top level while running");
  if (vm->state == BVM_STATE_DONE || vm->main_done) return BVM_OK;
  if (vm->running_main) return bvmE_raise(vm, BVM_ERR_STATE, "the top level is already running");
  vm->icount = 0;
  bvmV_limit_reset(vm);
  if (bvmV_reserve(vm, 1) != BVM_OK) return (int)vm->err_code;
  c = bvmF_new(vm, 0, 0, BVMV_NIL, 0);
  if (c == NULL) return (int)vm->err_code;
  fidx = vm->top;
  vm->stack[vm->top++] = bvmF_val(c);
  bvmG_hostcheck(vm);
  nframes = vm->nframes;
  depth = vm->depth;
  vm->centry++;
  vm->running_main = 1;
  rc = bvmV_call(vm, fidx, 0);
  vm->running_main = 0;
  vm->centry--;
  if (vm->centry == 0 && BVM_UNLIKELY(vm->stack_size > 4096u)) bvmV_trim(vm);
  if (rc == BVM_OK) vm->main_done = 1;
  if (rc != BVM_OK) {
    vm->nframes = nframes;
    vm->depth = depth;
  }
  vm->top = fidx;
  return rc;
}

int bvm_call(bvm_vm *vm, bvm_value closure, int argc, const bvm_value *argv, bvm_value *ret) {
  uint32_t fidx;
  int rc, i;
  if (ret) *ret = BVMV_NIL;
  rc = entry_check(vm);
  if (rc != BVM_OK) return rc;
  if (argc < 0) return bvmE_raise(vm, BVM_ERR_STATE, "negative argument count");
  if (!bvmV_isclosure(closure)) return bvmE_type(vm, "closure", closure);
  if (vm->mod == NULL && !bvmF_of(closure)->native)
    return bvmE_raise(vm, BVM_ERR_STATE, "no code loaded");
  if (vm->state == BVM_STATE_DONE) vm->state = BVM_STATE_READY;
  if (bvmV_reserve(vm, (uint32_t)argc + 1) != BVM_OK) return (int)vm->err_code;
  fidx = vm->top;
  vm->stack[fidx] = closure;
  for (i = 0; i < argc; i++) vm->stack[fidx + 1 + (uint32_t)i] = argv[i] == BVMV_ABSENT ? BVMV_NIL : argv[i];
  vm->top = fidx + 1 + (uint32_t)argc;
  bvmG_hostcheck(vm);
  if (vm->centry == 0) {
    vm->icount = 0;
    bvmV_limit_reset(vm);
  }
  if (vm->centry >= BVM_MAX_CENTRY) {
    vm->top = fidx;
    return bvmE_raise(vm, BVM_ERR_STACK, "call depth exceeded (too many nested native calls)");
  }
  vm->centry++;
  rc = bvmV_call(vm, fidx, argc);
  vm->centry--;
  if (rc == BVM_OK && ret) *ret = vm->stack[fidx];
  vm->top = fidx;
  if (vm->centry == 0 && BVM_UNLIKELY(vm->stack_size > 4096u)) bvmV_trim(vm);
  return rc;
}

int bvm_call_name(bvm_vm *vm, const char *name, int argc, const bvm_value *argv, bvm_value *ret) {
  bvm_str *s;
  bvm_value f;
  int rc;
  if (ret) *ret = BVMV_NIL;
  rc = entry_check(vm);
  if (rc != BVM_OK) return rc;
  if (name == NULL) name = "";
  if (vm->mod == NULL) return bvmE_raise(vm, BVM_ERR_STATE, "no code loaded");
  s = bvmS_intern(vm, name, strlen(name), 0);
  if (s == NULL) return (int)vm->err_code;
  f = bvmH_get(vm->globals, bvmS_val(s));
  if (f == BVMV_NIL) return bvmE_raise(vm, BVM_ERR_TYPE, "cannot find function '%s()'", name);
  if (!bvmV_isclosure(f))
    return bvmE_raise(vm, BVM_ERR_TYPE, "function '%s()': expected closure, got %s", name,
                      bvm_type_name(bvmV_type(f)));
  return bvm_call(vm, f, argc, argv, ret);
}

/* ------------------------------------------------------------ limits */
void bvm_set_budget(bvm_vm *vm, uint64_t instructions) {
  vm->budget = instructions;
  bvmV_limit_reset(vm);
}
void bvm_set_check(bvm_vm *vm, bvm_check_fn fn, void *ud, uint64_t every) {
  vm->check = fn;
  vm->check_ud = ud;
  vm->check_every = every ? every : 65536u;
  bvmV_limit_reset(vm);
}
uint64_t bvm_instructions_executed(const bvm_vm *vm) { return vm->icount; }
void bvm_set_max_depth(bvm_vm *vm, uint32_t depth) { vm->max_depth = depth ? depth : 1; }
void bvm_set_memory_limit(bvm_vm *vm, size_t bytes) {
  vm->mem_limit = bytes;
  if (bytes != 0 && vm->gc_threshold > vm->mem_used + (bytes > vm->mem_used ? (bytes - vm->mem_used) / 2 : 0))
    vm->gc_threshold = vm->mem_used + (bytes > vm->mem_used ? (bytes - vm->mem_used) / 2 : 0);
}
size_t bvm_memory_used(const bvm_vm *vm) {
  /* live and cached blocks, and the part of the home area still unused */
  return vm->mem_used + vm->mem_free + (size_t)(vm->home_end - vm->home_top);
}

/* ------------------------------------------------------------ values */
bvm_value bvm_nil(void) { return BVMV_NIL; }
bvm_value bvm_int(int32_t i) { return bvmV_mkint(i); }
bvm_value bvm_float(float f) { return bvmV_mkfloat(f); }
bvm_type bvm_typeof(bvm_value v) { return bvmV_type(v); }
int32_t bvm_int_of(bvm_value v) { return bvmV_isint(v) ? bvmV_toint(v) : 0; }
float bvm_float_of(bvm_value v) { return bvmV_isfloat(v) ? bvmV_tofloat(v) : 0.0f; }
int bvm_truthy(bvm_value v) { return bvmV_truthy(v); }

/* ----------------------------------------------------------- globals */
int bvm_set_global(bvm_vm *vm, const char *name, bvm_value v) {
  bvm_str *s;
  if (name == NULL) name = "";
  if (v == BVMV_ABSENT) v = BVMV_NIL;
  s = bvmS_intern(vm, name, strlen(name), 1);
  if (s == NULL) return (int)vm->err_code;
  return bvmH_set(vm, vm->globals, bvmS_val(s), v);
}

bvm_value bvm_get_global(bvm_vm *vm, const char *name) {
  bvm_str *s = name == NULL ? NULL : bvmS_find(vm, name, strlen(name));
  return s == NULL ? BVMV_NIL : bvmH_get(vm->globals, bvmS_val(s));
}

bvm_value bvm_globals_table(bvm_vm *vm) { return bvmH_val(vm->globals); }

int bvm_register(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud) {
  bvm_value c;
  if (name == NULL) name = "";
  c = bvm_native(vm, name, fn, ud);
  if (c == BVMV_NIL) return vm->err_code ? (int)vm->err_code : BVM_ERR_MEMORY;
  return bvm_set_global(vm, name, c);
}

/* -------------------------------------------------------------- refs */
/* Free slots hold an ABSENT-tagged word whose payload is the next free slot
 * (+1, 0 ends), so a double bvm_unref is detected and ignored. */
#define REF_FREE(next) (((bvm_value)(uint32_t)((next) + 1) << 32) | BVMV_TABSENT)
#define REF_ISFREE(v) (bvmV_tag(v) == BVMV_TABSENT)
#define REF_NEXT(v) ((int32_t)(uint32_t)((v) >> 32) - 1)

int32_t bvm_ref(bvm_vm *vm, bvm_value v) {
  int32_t i;
  if (v == BVMV_ABSENT) v = BVMV_NIL;
  if (vm->ref_free >= 0) {
    i = vm->ref_free;
    vm->ref_free = REF_NEXT(vm->refs[i]);
    vm->refs[i] = v;
    return i;
  }
  if (vm->nrefs == vm->caprefs) {
    uint32_t nc = vm->caprefs ? vm->caprefs * 2 : 16;
    bvm_value *nr;
    if (nc > 0x40000000u) return -1;
    nr = (bvm_value *)bvmA_realloc(vm, vm->refs, sizeof(bvm_value) * vm->caprefs,
                                   sizeof(bvm_value) * nc);
    if (nr == NULL) return -1;
    vm->refs = nr;
    vm->caprefs = nc;
  }
  vm->refs[vm->nrefs] = v;
  return (int32_t)vm->nrefs++;
}

bvm_value bvm_ref_get(bvm_vm *vm, int32_t ref) {
  if (ref < 0 || (uint32_t)ref >= vm->nrefs || REF_ISFREE(vm->refs[ref])) return BVMV_NIL;
  return vm->refs[ref];
}

void bvm_unref(bvm_vm *vm, int32_t ref) {
  if (ref < 0 || (uint32_t)ref >= vm->nrefs || REF_ISFREE(vm->refs[ref])) return;
  vm->refs[ref] = REF_FREE(vm->ref_free);
  vm->ref_free = ref;
}

/* -------------------------------------------------------- extensions */
int bvm_ext_set(bvm_vm *vm, bvm_ext_slot slot, void *state, const bvm_ext_ops *ops) {
  if ((unsigned)slot >= BVM_EXT__COUNT)
    return bvmE_raise(vm, BVM_ERR_STATE, "extension slot %d out of range", (int)slot);
  vm->ext_state[slot] = state;
  if (ops != NULL) {
    vm->ext_ops[slot] = *ops;
  } else {
    vm->ext_ops[slot].mark = NULL;
    vm->ext_ops[slot].destroy = NULL;
  }
  return BVM_OK;
}

void *bvm_ext_get(const bvm_vm *vm, bvm_ext_slot slot) {
  if ((unsigned)slot >= BVM_EXT__COUNT) return NULL;
  return vm->ext_state[slot];
}

/* ------------------------------------------------------------- print */
void bvm_set_print(bvm_vm *vm, bvm_print_fn fn, void *ud) {
  vm->print = fn;
  vm->print_ud = ud;
}

/* Prefetch up to n bytes from p, one request per cache line. */
static void prefetch_range(const void *p, size_t n) {
  const char *c = (const char *)p;
  size_t i;
  for (i = 0; i < n; i += 64) __builtin_prefetch(c + i, 1);
}

void bvm_prefetch_part(const bvm_vm *vm, unsigned part, unsigned nparts) {
  const char *c = (const char *)vm, *lo, *hi;
  size_t i;
  if (vm == NULL || nparts == 0 || part >= nparts) return;
  /* slice `part` of the record and its home area: a fixed range, so the
   * first slice follows no pointer; the later ones stop at the part of the
   * home area in use (the record's first line is on its way by then) */
  lo = c + (BVM_VM_BLOCK / nparts * part & ~(size_t)63);
  hi = part + 1 == nparts ? c + BVM_VM_BLOCK : c + (BVM_VM_BLOCK / nparts * (part + 1) & ~(size_t)63);
  if (part > 0 && hi > vm->home_top) hi = vm->home_top;
  for (; lo < hi; lo += 64) __builtin_prefetch(lo, 0, 3);
  if (part + 1 < nparts) return;
  /* with the last slice, what lies outside the block: the first free
   * block of each size (the next allocations), and what outgrew the home
   * area (bounded) */
  for (i = 1; i <= BVMA_NCLASS; i++)
    if (vm->freelist[i] != NULL && !bvmA_inhome(vm, vm->freelist[i]))
      __builtin_prefetch(vm->freelist[i], 1);
  for (i = 0; i < BVM_EXT__COUNT; i++)
    if (vm->ext_state[i] != NULL && !bvmA_inhome(vm, vm->ext_state[i]))
      __builtin_prefetch(vm->ext_state[i], 1);
  if (vm->stack != NULL && !bvmA_inhome(vm, vm->stack)) prefetch_range(vm->stack, 256);
  if (vm->frames != NULL && !bvmA_inhome(vm, vm->frames)) prefetch_range(vm->frames, 64);
  if (vm->mod != NULL && vm->gcache != NULL && !bvmA_inhome(vm, vm->gcache)) {
    size_t n = 2 * sizeof(uint32_t) * kstr_count(vm->mod);
    prefetch_range(vm->gcache, n < 1024 ? n : 1024);
  }
  if (vm->globals != NULL && !bvmA_inhome(vm, vm->globals->node)) {
    size_t n = (size_t)vm->globals->nused * sizeof(bvm_tnode);
    prefetch_range(vm->globals->node, n < 4096 ? n : 4096);
  }
}

void bvm_prefetch(const bvm_vm *vm) { bvm_prefetch_part(vm, 0, 1); }
