/*
 * lib_core.c -- the core functions of upstream Buzz: type int float clone
 * size foreach map reduce filter isnil isint isfloat isstring istable
 * isclosure isuserdata.
 *
 * foreach/map/reduce/filter iterate a snapshot of the table taken at the
 * start (ITER-SNAPSHOT) in iteration order and call native callbacks exactly like
 * script ones (NATIVE-CALLBACK fixed, bvm_call).  clone() preserves sharing and cycles
 * (CLONE-CYCLES fixed).
 */
#include <string.h>

#include "lib.h"

/* ------------------------------------------------------------ helpers */

static int32_t float_to_int(float f) {
  /* C conversion; out of range and NaN give INT32_MIN (x86 behaviour) */
  if (f >= -2147483648.0f && f < 2147483648.0f) return (int32_t)f;
  return INT32_MIN;
}

/* ------------------------------------------------------------- type */

static int n_type(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  int rc;
  bvm_value s;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  s = bvm_cstring(vm, bvm_type_name(bvm_typeof(argv[0])));
  if (bvm_typeof(s) != BVM_TSTRING) return BVM_ERR_MEMORY;
  *ret = s;
  return BVM_OK;
}

static int n_int(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  int rc;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  switch (bvm_typeof(argv[0])) {
    case BVM_TINT: *ret = argv[0]; return BVM_OK;
    case BVM_TFLOAT: *ret = bvm_int(float_to_int(bvm_float_of(argv[0]))); return BVM_OK;
    default: return lib_type_err(vm, "int or float", argv[0]);
  }
}

static int n_float(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  int rc;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  switch (bvm_typeof(argv[0])) {
    case BVM_TINT: *ret = bvm_float((float)bvm_int_of(argv[0])); return BVM_OK;
    case BVM_TFLOAT: *ret = argv[0]; return BVM_OK;
    default: return lib_type_err(vm, "int or float", argv[0]);
  }
}

static int n_size(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  int rc;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[0], BVM_TTABLE, "table")) != BVM_OK) return rc;
  *ret = bvm_int((int32_t)bvm_table_size(argv[0]));
  return BVM_OK;
}

/* ------------------------------------------------------------ is* */

#define IS_NATIVE(NAME, T)                                                          \
  static int NAME(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv, \
                  bvm_value *ret) {                                                 \
    int rc;                                                                         \
    (void)ud; (void)self;                                                           \
    if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;                    \
    *ret = bvm_int(bvm_typeof(argv[0]) == (T) ? 1 : 0);                             \
    return BVM_OK;                                                                  \
  }
IS_NATIVE(n_isnil, BVM_TNIL)
IS_NATIVE(n_isint, BVM_TINT)
IS_NATIVE(n_isfloat, BVM_TFLOAT)
IS_NATIVE(n_isstring, BVM_TSTRING)
IS_NATIVE(n_istable, BVM_TTABLE)
IS_NATIVE(n_isclosure, BVM_TCLOSURE)
IS_NATIVE(n_isuserdata, BVM_TUSERDATA)
#undef IS_NATIVE

/* ------------------------------------------------------- iteration */

/* Snapshot of a table plus extra rooted slots, all kept alive while the
 * callbacks run.  Layout of vals: [extra..., keys[n], vals[n]]. */
typedef struct {
  lib_roots roots;
  bvm_value *buf;
  uint32_t nextra, n, cap;
  bvm_value local[32];
} snapshot;

static int snap_take(bvm_vm *vm, snapshot *s, bvm_value t, const bvm_value *extra,
                     uint32_t nextra) {
  uint32_t n = bvm_table_size(t);
  uint32_t cap;
  uint32_t i;
  if (n > (UINT32_MAX - nextra) / 2 - 1) return bvm_raise(vm, BVM_ERR_MEMORY, "table too large");
  cap = nextra + 2 * n;
  if (cap <= sizeof(s->local) / sizeof(s->local[0])) {
    s->buf = s->local;
    s->cap = 0;
  } else {
    s->buf = (bvm_value *)bvm_alloc(vm, NULL, 0, sizeof(bvm_value) * cap);
    if (s->buf == NULL) return BVM_ERR_MEMORY;
    s->cap = cap;
  }
  for (i = 0; i < nextra; i++) s->buf[i] = extra[i];
  s->nextra = nextra;
  s->n = n == 0 ? 0 : bvm_table_entries(t, s->buf + nextra, s->buf + nextra + n, n);
  if (s->n < n) { /* keep the layout dense: move vals down */
    memmove(s->buf + nextra + s->n, s->buf + nextra + n, sizeof(bvm_value) * s->n);
  }
  for (i = nextra + 2 * s->n; i < nextra + 2 * n; i++) s->buf[i] = bvm_nil();
  lib_roots_push(vm, &s->roots, s->buf, nextra + 2 * s->n);
  return BVM_OK;
}

static bvm_value snap_key(const snapshot *s, uint32_t i) { return s->buf[s->nextra + i]; }
static bvm_value snap_val(const snapshot *s, uint32_t i) { return s->buf[s->nextra + s->n + i]; }

static void snap_free(bvm_vm *vm, snapshot *s) {
  lib_roots_pop(vm, &s->roots);
  if (s->cap > 0) bvm_alloc(vm, s->buf, sizeof(bvm_value) * s->cap, 0);
  s->buf = NULL;
  s->cap = 0;
}

/* Common argument checks of foreach/map/reduce/filter. */
static int iter_args(bvm_vm *vm, int argc, const bvm_value *argv, int n) {
  int rc;
  if ((rc = lib_argc_exact(vm, argc, n)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[0], BVM_TTABLE, "table")) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[1], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  return BVM_OK;
}

static int n_foreach(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  uint32_t i;
  snapshot s;
  bvm_value extra[2];
  (void)ud; (void)self;
  if ((rc = iter_args(vm, argc, argv, 2)) != BVM_OK) return rc;
  extra[0] = argv[0];
  extra[1] = argv[1];
  if ((rc = snap_take(vm, &s, extra[0], extra, 2)) != BVM_OK) return rc;
  for (i = 0; i < s.n; i++) {
    bvm_value a[2];
    a[0] = snap_key(&s, i);
    a[1] = snap_val(&s, i);
    rc = bvm_call(vm, s.buf[1], 2, a, NULL);
    if (rc != BVM_OK) break;
  }
  snap_free(vm, &s);
  *ret = bvm_nil();
  return rc;
}

/* map(t, f) and filter(t, f): a new table built from f(key, value) over a
 * snapshot of t; map keeps each non-nil result, filter each value whose
 * result is truthy.  Closures are stored as they are (no rebinding). */
static int build_from_callback(bvm_vm *vm, int argc, const bvm_value *argv, bvm_value *ret,
                               int filter) {
  int rc;
  uint32_t i;
  snapshot s;
  bvm_value extra[3];
  if ((rc = iter_args(vm, argc, argv, 2)) != BVM_OK) return rc;
  extra[0] = argv[0];
  extra[1] = argv[1];
  extra[2] = bvm_table_new(vm);
  if (bvm_typeof(extra[2]) != BVM_TTABLE) return BVM_ERR_MEMORY;
  if ((rc = snap_take(vm, &s, extra[0], extra, 3)) != BVM_OK) return rc;
  for (i = 0; i < s.n; i++) {
    bvm_value a[2];
    bvm_value r = bvm_nil();
    a[0] = snap_key(&s, i);
    a[1] = snap_val(&s, i);
    rc = bvm_call(vm, s.buf[1], 2, a, &r);
    if (rc != BVM_OK) break;
    if (filter ? bvm_truthy(r) : bvm_typeof(r) != BVM_TNIL) {
      rc = bvm_table_put_raw(vm, s.buf[2], a[0], filter ? a[1] : r);
      if (rc != BVM_OK) break;
    }
  }
  *ret = s.buf[2];
  snap_free(vm, &s);
  if (rc != BVM_OK) *ret = bvm_nil();
  return rc;
}

static int n_map(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  (void)ud; (void)self;
  return build_from_callback(vm, argc, argv, ret, 0);
}

static int n_filter(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  (void)ud; (void)self;
  return build_from_callback(vm, argc, argv, ret, 1);
}

static int n_reduce(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  int rc;
  uint32_t i;
  snapshot s;
  bvm_value extra[3];
  (void)ud; (void)self;
  if ((rc = iter_args(vm, argc, argv, 3)) != BVM_OK) return rc;
  extra[0] = argv[0];
  extra[1] = argv[1];
  extra[2] = argv[2]; /* the accumulator */
  if ((rc = snap_take(vm, &s, extra[0], extra, 3)) != BVM_OK) return rc;
  for (i = 0; i < s.n; i++) {
    bvm_value a[3];
    bvm_value r = bvm_nil();
    a[0] = snap_key(&s, i);
    a[1] = snap_val(&s, i);
    a[2] = s.buf[2];
    rc = bvm_call(vm, s.buf[1], 3, a, &r);
    if (rc != BVM_OK) break;
    s.buf[2] = r;
  }
  *ret = rc == BVM_OK ? s.buf[2] : bvm_nil();
  snap_free(vm, &s);
  return rc;
}

/* ------------------------------------------------------------ clone */

/* Identity map original object -> copy (open addressing on the value bits). */
typedef struct {
  bvm_value *keys, *vals;
  uint32_t cap, n; /* cap: power of two */
} clone_map;

static uint32_t clone_hash(bvm_value v) {
  uint64_t x = (uint64_t)v;
  x ^= x >> 33;
  x *= 0xff51afd7ed558ccdULL;
  x ^= x >> 33;
  return (uint32_t)x;
}

static int clone_map_grow(bvm_vm *vm, clone_map *m) {
  uint32_t ncap = m->cap ? m->cap * 2 : 16;
  uint32_t i;
  bvm_value *nk, *nv;
  if (ncap == 0 || ncap > (UINT32_MAX / 2)) return bvm_raise(vm, BVM_ERR_MEMORY, "clone too large");
  nk = (bvm_value *)bvm_alloc(vm, NULL, 0, sizeof(bvm_value) * ncap * 2);
  if (nk == NULL) return BVM_ERR_MEMORY;
  nv = nk + ncap;
  for (i = 0; i < ncap; i++) nk[i] = bvm_nil();
  for (i = 0; i < m->cap; i++) {
    if (bvm_typeof(m->keys[i]) != BVM_TNIL) {
      uint32_t j = clone_hash(m->keys[i]) & (ncap - 1);
      while (bvm_typeof(nk[j]) != BVM_TNIL) j = (j + 1) & (ncap - 1);
      nk[j] = m->keys[i];
      nv[j] = m->vals[i];
    }
  }
  if (m->keys != NULL) bvm_alloc(vm, m->keys, sizeof(bvm_value) * m->cap * 2, 0);
  m->keys = nk;
  m->vals = nv;
  m->cap = ncap;
  return BVM_OK;
}

static int clone_map_get(const clone_map *m, bvm_value k, bvm_value *out) {
  uint32_t j;
  if (m->cap == 0) return 0;
  j = clone_hash(k) & (m->cap - 1);
  while (bvm_typeof(m->keys[j]) != BVM_TNIL) {
    if (m->keys[j] == k) {
      *out = m->vals[j];
      return 1;
    }
    j = (j + 1) & (m->cap - 1);
  }
  return 0;
}

static int clone_map_put(bvm_vm *vm, clone_map *m, bvm_value k, bvm_value v) {
  uint32_t j;
  int rc;
  if ((m->n + 1) * 2 > m->cap) {
    if ((rc = clone_map_grow(vm, m)) != BVM_OK) return rc;
  }
  j = clone_hash(k) & (m->cap - 1);
  while (bvm_typeof(m->keys[j]) != BVM_TNIL) j = (j + 1) & (m->cap - 1);
  m->keys[j] = k;
  m->vals[j] = v;
  m->n++;
  return BVM_OK;
}

/* Work list of (original, copy) table pairs still to fill. */
typedef struct {
  bvm_value *items; /* pairs */
  uint32_t n, cap;  /* in pairs */
} clone_work;

static int clone_work_push(bvm_vm *vm, clone_work *w, bvm_value orig, bvm_value copy) {
  if (w->n == w->cap) {
    uint32_t ncap = w->cap ? w->cap * 2 : 16;
    bvm_value *ni;
    if (ncap > UINT32_MAX / 4) return bvm_raise(vm, BVM_ERR_MEMORY, "clone too large");
    ni = (bvm_value *)bvm_alloc(vm, w->items, sizeof(bvm_value) * 2 * w->cap,
                                sizeof(bvm_value) * 2 * ncap);
    if (ni == NULL) return BVM_ERR_MEMORY;
    w->items = ni;
    w->cap = ncap;
  }
  w->items[2 * w->n] = orig;
  w->items[2 * w->n + 1] = copy;
  w->n++;
  return BVM_OK;
}

/* Copy of a value: tables and closures are copied once each (sharing and
 * cycles are preserved); other values are returned as they are. */
static int clone_value(bvm_vm *vm, clone_map *m, clone_work *w, bvm_value v, bvm_value *out) {
  int rc;
  bvm_value c;
  switch (bvm_typeof(v)) {
    case BVM_TTABLE:
      if (clone_map_get(m, v, out)) return BVM_OK;
      c = bvm_table_new(vm);
      if (bvm_typeof(c) != BVM_TTABLE) return BVM_ERR_MEMORY;
      if ((rc = clone_map_put(vm, m, v, c)) != BVM_OK) return rc;
      if ((rc = clone_work_push(vm, w, v, c)) != BVM_OK) return rc;
      *out = c;
      return BVM_OK;
    case BVM_TCLOSURE:
      if (clone_map_get(m, v, out)) return BVM_OK;
      c = bvm_closure_clone(vm, v);
      if (bvm_typeof(c) != BVM_TCLOSURE) return BVM_ERR_MEMORY;
      if ((rc = clone_map_put(vm, m, v, c)) != BVM_OK) return rc;
      *out = c;
      return BVM_OK;
    default:
      *out = v;
      return BVM_OK;
  }
}

/* No script code runs during a clone, so the collector cannot run and the
 * new objects need no rooting. */
static int clone_deep(bvm_vm *vm, bvm_value v, bvm_value *out) {
  clone_map m = {NULL, NULL, 0, 0};
  clone_work w = {NULL, 0, 0};
  bvm_value *keys = NULL;
  uint32_t kcap = 0;
  int rc = clone_value(vm, &m, &w, v, out);
  while (rc == BVM_OK && w.n > 0) {
    bvm_value orig, copy;
    uint32_t n, i;
    w.n--;
    orig = w.items[2 * w.n];
    copy = w.items[2 * w.n + 1];
    n = bvm_table_size(orig);
    if (n > kcap) {
      bvm_value *nk;
      if (n > UINT32_MAX / (2 * sizeof(bvm_value))) {
        rc = bvm_raise(vm, BVM_ERR_MEMORY, "table too large");
        break;
      }
      nk = (bvm_value *)bvm_alloc(vm, keys, sizeof(bvm_value) * 2 * kcap,
                                  sizeof(bvm_value) * 2 * n);
      if (nk == NULL) {
        rc = BVM_ERR_MEMORY;
        break;
      }
      keys = nk;
      kcap = n;
    }
    if (n > 0) n = bvm_table_entries(orig, keys, keys + kcap, n);
    for (i = 0; i < n && rc == BVM_OK; i++) {
      bvm_value cv;
      /* keys are numbers or strings: values, nothing to copy */
      rc = clone_value(vm, &m, &w, keys[kcap + i], &cv);
      if (rc == BVM_OK) rc = bvm_table_put_raw(vm, copy, keys[i], cv);
    }
  }
  if (keys != NULL) bvm_alloc(vm, keys, sizeof(bvm_value) * 2 * kcap, 0);
  if (w.items != NULL) bvm_alloc(vm, w.items, sizeof(bvm_value) * 2 * w.cap, 0);
  if (m.keys != NULL) bvm_alloc(vm, m.keys, sizeof(bvm_value) * 2 * m.cap, 0);
  return rc;
}

static int n_clone(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  int rc;
  bvm_value out = bvm_nil();
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = clone_deep(vm, argv[0], &out)) != BVM_OK) return rc;
  *ret = out;
  return BVM_OK;
}

/* ------------------------------------------------------------- open */

typedef struct {
  const char *name;
  bvm_native_fn fn;
} core_reg;

int lib_open_core(bvm_vm *vm) {
  static const core_reg regs[] = {
      {"type", n_type},       {"int", n_int},           {"float", n_float},
      {"clone", n_clone},     {"size", n_size},         {"foreach", n_foreach},
      {"map", n_map},         {"reduce", n_reduce},     {"filter", n_filter},
      {"isnil", n_isnil},     {"isint", n_isint},       {"isfloat", n_isfloat},
      {"isstring", n_isstring}, {"istable", n_istable}, {"isclosure", n_isclosure},
      {"isuserdata", n_isuserdata}, {NULL, NULL}};
  const core_reg *r;
  int rc;
  for (r = regs; r->name != NULL; r++) {
    if (bvm_typeof(lib_name(vm, r->name)) != BVM_TSTRING) return BVM_ERR_MEMORY;
  }
  for (r = regs; r->name != NULL; r++) {
    if ((rc = bvm_register(vm, r->name, r->fn, NULL)) != BVM_OK) return rc;
  }
  return BVM_OK;
}
