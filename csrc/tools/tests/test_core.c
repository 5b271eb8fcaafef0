/*
 * test_core.c -- C API tests of the VM core (tables, strings, compare,
 * natives, refs, GC, limits, errors, allocation failure).
 *   test_core DIR    DIR holds api_funcs.bo (compiled by run.sh)
 */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm_int.h"

static int failures = 0, checks = 0;
#define CHECK(c)                                                      \
  do {                                                                \
    checks++;                                                         \
    if (!(c)) {                                                       \
      failures++;                                                     \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c); \
    }                                                                 \
  } while (0)
#define CHECK_STR(a, b)                                                          \
  do {                                                                           \
    checks++;                                                                    \
    if (strcmp((a), (b)) != 0) {                                                 \
      failures++;                                                                \
      fprintf(stderr, "%s:%d: got \"%s\", want \"%s\"\n", __FILE__, __LINE__, (a), (b)); \
    }                                                                            \
  } while (0)

static char *fmt(bvm_vm *vm, bvm_value v) {
  static char buf[256];
  bvm_format_value(vm, v, buf, sizeof buf);
  return buf;
}

/* keys of t in iteration order, formatted "type:value " */
static const char *order(bvm_vm *vm, bvm_value t) {
  static char out[1024];
  bvm_value k[64], v[64];
  uint32_t n = bvm_table_entries(t, k, v, 64), i;
  out[0] = '\0';
  for (i = 0; i < n; i++) {
    char one[128];
    snprintf(one, sizeof one, "%s%s=", i ? " " : "", fmt(vm, k[i]));
    strcat(out, one);
    strcat(out, fmt(vm, v[i]));
  }
  return out;
}

static void test_tables(void) {
  bvm_vm *vm = bvm_new(1);
  bvm_value t = bvm_table_new(vm), out, nan;
  CHECK(bvm_table_put(vm, t, bvm_int(2), bvm_cstring(vm, "two")) == 0);
  CHECK(bvm_table_put(vm, t, bvm_float(2.0f), bvm_cstring(vm, "float two")) == 0);
  CHECK(bvm_table_put(vm, t, bvm_int(12), bvm_cstring(vm, "twelve")) == 0);
  CHECK(bvm_table_put(vm, t, bvm_int(-3), bvm_cstring(vm, "minus three")) == 0);
  CHECK(bvm_table_put(vm, t, bvm_float(7.9f), bvm_cstring(vm, "seven point nine")) == 0);
  CHECK(bvm_table_size(t) == 4);
  CHECK_STR(order(vm, t),
            "2.000000=float two 12=twelve -3=minus three 7.900000=seven point nine");
  bvm_table_put(vm, t, bvm_int(12), bvm_nil());
  CHECK(bvm_table_size(t) == 3);
  /* overwrite moves to the end of the bucket */
  t = bvm_table_new(vm);
  bvm_table_put(vm, t, bvm_int(1), bvm_int(10));
  bvm_table_put(vm, t, bvm_int(11), bvm_int(110));
  bvm_table_put(vm, t, bvm_int(1), bvm_int(11));
  bvm_table_put(vm, t, bvm_int(-1), bvm_int(-1));  /* bucket 5 */
  bvm_table_put(vm, t, bvm_int(-10), bvm_int(-10)); /* bucket 0 */
  bvm_table_put(vm, t, bvm_float(1e10f), bvm_int(8)); /* bucket 8 */
  bvm_table_put(vm, t, bvm_float(-1.5f), bvm_int(5)); /* bucket 5 like -1 */
  CHECK_STR(order(vm, t), "-10=-10 11=110 1=11 -1=-1 -1.500000=5 10000000000.000000=8");
  /* strings and numbers are distinct keys (KEY-TYPES) */
  t = bvm_table_new(vm);
  bvm_table_put(vm, t, bvm_cstring(vm, "5"), bvm_int(1));
  bvm_table_put(vm, t, bvm_int(5), bvm_int(2));
  CHECK(bvm_table_size(t) == 2);
  /* NaN key: the first numeric key of bucket 0, else its own entry */
  nan = bvm_float(NAN);
  t = bvm_table_new(vm);
  bvm_table_put(vm, t, bvm_int(10), bvm_int(1));
  bvm_table_put(vm, t, nan, bvm_int(2));
  CHECK(bvm_table_size(t) == 1);
  bvm_table_get(vm, t, bvm_int(10), &out);
  CHECK(bvm_int_of(out) == 2);
  t = bvm_table_new(vm);
  bvm_table_put(vm, t, nan, bvm_int(3));
  bvm_table_get(vm, t, bvm_int(0), &out);
  CHECK(bvm_int_of(out) == 3);
  bvm_table_put(vm, t, bvm_int(0), bvm_int(4));
  CHECK(bvm_table_size(t) == 1);
  CHECK_STR(order(vm, t), "0=4");
  bvm_table_get(vm, t, bvm_int(0), &out);
  CHECK(bvm_int_of(out) == 4);
  /* invalid keys */
  CHECK(bvm_table_put(vm, t, bvm_nil(), bvm_int(1)) == BVM_ERR_TYPE);
  CHECK_STR(bvm_error_message(vm), "type mismatch: a nil value can't be used as table key");
  bvm_clear_error(vm);
  CHECK(bvm_table_get(vm, t, t, &out) == BVM_ERR_TYPE);
  CHECK_STR(bvm_error_message(vm), "type mismatch: a table value can't be used as table key");
  bvm_clear_error(vm);
  CHECK(bvm_table_put(vm, bvm_int(3), bvm_int(1), bvm_int(1)) == BVM_ERR_TYPE);
  CHECK_STR(bvm_error_message(vm), "type mismatch: expected table, got integer");
  bvm_clear_error(vm);
  /* many int keys: O(1) lookups, all found */
  {
    int i, ok = 1;
    t = bvm_table_new(vm);
    for (i = 0; i < 200000; i++) bvm_table_put(vm, t, bvm_int(i), bvm_int(i * 2));
    for (i = 0; i < 200000; i++) {
      bvm_table_get(vm, t, bvm_int(i), &out);
      if (bvm_int_of(out) != i * 2) ok = 0;
    }
    for (i = 0; i < 200000; i += 2) bvm_table_put(vm, t, bvm_int(i), bvm_nil());
    CHECK(bvm_table_size(t) == 100000);
    bvm_table_get(vm, t, bvm_float(3.0f), &out);
    CHECK(bvm_int_of(out) == 6);
    CHECK(ok);
  }
  bvm_free(vm);
}

/* Randomised comparison of tables with a direct model of upstream's table order:
 * ten bucket lists scanned linearly, overwrite = remove + append. */
typedef struct {
  bvm_value k, v;
} kv;
static uint64_t rs = 88172645463325252ull;
static uint32_t rnd(void) {
  rs ^= rs << 13;
  rs ^= rs >> 7;
  rs ^= rs << 17;
  return (uint32_t)(rs >> 11);
}
static int model_eq(bvm_value a, bvm_value b) {
  if (bvm_typeof(a) == BVM_TSTRING || bvm_typeof(b) == BVM_TSTRING) return a == b;
  if (bvm_typeof(a) == BVM_TINT && bvm_typeof(b) == BVM_TINT) return bvm_int_of(a) == bvm_int_of(b);
  {
    float x = bvm_typeof(a) == BVM_TINT ? (float)bvm_int_of(a) : bvm_float_of(a);
    float y = bvm_typeof(b) == BVM_TINT ? (float)bvm_int_of(b) : bvm_float_of(b);
    return x == y;
  }
}
/* Random stores and deletes against a model of the reference's buckets.
 * small != 0: a new table (random size hint) every 11 rounds, checked
 * every round, so that small tables, their growth into large ones and
 * every size hint are exercised. */
static void table_model_run(int small) {
  bvm_vm *vm = bvm_new(1);
  static kv model[10][800];
  int mn[10] = {0}, round, ok = 1;
  bvm_value t = bvm_table_new(vm), strs[20];
  int32_t ref = bvm_ref(vm, t);
  int i;
  char name[16];
  for (i = 0; i < 20; i++) {
    snprintf(name, sizeof name, "s%d", i);
    strs[i] = bvm_cstring(vm, name);
    bvm_ref(vm, strs[i]);
  }
  for (round = 0; round < 20000 && ok; round++) {
    uint32_t r = rnd() % 100, b;
    bvm_value k, v;
    int j, found = -1;
    if (small && round % 11 == 0) {
      bvm_unref(vm, ref);
      t = bvm_table_new_sized(vm, rnd() % 12);
      ref = bvm_ref(vm, t);
      for (b = 0; b < 10; b++) mn[b] = 0;
    }
    if (r < 35)
      k = bvm_int((int32_t)(rnd() % 61) - 30);
    else if (r < 40) /* large ints: several round to one float32 */
      k = (rnd() & 1) ? bvm_int(268435456 + (int32_t)(rnd() % 300))
                      : bvm_float(268435456.0f + (float)(rnd() % 3) * 32.0f);
    else if (r < 60)
      k = bvm_float((float)((int)(rnd() % 61) - 30) / ((rnd() & 1) ? 1.0f : 4.0f));
    else
      k = strs[rnd() % 20];
    v = (rnd() % 4 == 0) ? bvm_nil() : bvm_int((int32_t)round);
    b = bvm_typeof(k) == BVM_TSTRING ? bvm_string_id(k) % 10
        : bvm_typeof(k) == BVM_TINT  ? ((uint32_t)(bvm_int_of(k) % 10)) % 10
                                     : ((uint32_t)(int64_t)bvm_float_of(k)) % 10;
    /* the reference: scan the key's bucket, the first cmp-equal entry */
    for (j = 0; j < mn[b] && found < 0; j++)
      if (model_eq(model[b][j].k, k)) found = j;
    if (found >= 0) {
      memmove(&model[b][found], &model[b][found + 1], sizeof(kv) * (size_t)(mn[b] - found - 1));
      mn[b]--;
    }
    if (v != bvm_nil()) {
      model[b][mn[b]].k = k;
      model[b][mn[b]].v = v;
      mn[b]++;
    }
    if (bvm_table_put(vm, t, k, v) != 0) ok = 0;
    if (small || round % 97 == 0 || round == 19999) {
      bvm_value ks[800], vs[800];
      uint32_t n = bvm_table_entries(t, ks, vs, 800), p = 0;
      for (b = 0; b < 10; b++)
        for (j = 0; j < mn[b]; j++, p++)
          if (p >= n || ks[p] != model[b][j].k || vs[p] != model[b][j].v) ok = 0;
      if (p != n || n != bvm_table_size(t)) ok = 0;
      if (!ok && getenv("TEST_VERBOSE")) {
        fprintf(stderr, "round %d: table n=%u model p=%u\n", round, n, p);
        fprintf(stderr, " table: %s\n", order(vm, t));
        for (b = 0; b < 10; b++)
          for (j = 0; j < mn[b]; j++) {
            fprintf(stderr, " %s=", fmt(vm, model[b][j].k));
            fprintf(stderr, "%s", fmt(vm, model[b][j].v));
          }
        fprintf(stderr, "\n");
      }
      for (b = 0; b < 10 && ok; b++)
        for (j = 0; j < mn[b]; j++) {
          bvm_value got;
          bvm_table_get(vm, t, model[b][j].k, &got);
          if (got != model[b][j].v) ok = 0;
        }
      if (round % 970 == 0) bvm_gc(vm);
    }
  }
  CHECK(ok);
  bvm_unref(vm, ref);
  bvm_free(vm);
}

static void test_table_model(void) {
  table_model_run(0);
  table_model_run(1);
}

/* bvm_table_get_hint: the same answers as bvm_table_get, whatever the hint. */
static void test_table_hint(void) {
  bvm_vm *vm = bvm_new(1);
  bvm_value t = bvm_table_new(vm), k[12], got, want;
  uint32_t hint = 0, wild = 1000;
  int i, ok = 1;
  char name[16];
  bvm_ref(vm, t);
  for (i = 0; i < 12; i++) {
    snprintf(name, sizeof name, "h%d", i);
    k[i] = bvm_cstring(vm, name);
    bvm_ref(vm, k[i]);
  }
  for (i = 0; i < 400 && ok; i++) {
    int a = (int)(rnd() % 12), b = (int)(rnd() % 12);
    bvm_table_put(vm, t, k[a], (rnd() % 3) ? bvm_int(i) : bvm_nil()); /* grows, deletes */
    if (i % 50 == 0) bvm_table_put(vm, t, bvm_float(1.5f), bvm_int(i));
    CHECK(bvm_table_get_hint(vm, t, k[b], &hint, &got) == 0);
    bvm_table_get(vm, t, k[b], &want);
    if (got != want) ok = 0;
    wild = rnd() % 20; /* any hint, valid or not */
    CHECK(bvm_table_get_hint(vm, t, k[b], &wild, &got) == 0);
    if (got != want) ok = 0;
    CHECK(bvm_table_get_hint(vm, t, bvm_int(1), &wild, &got) == 0);
    bvm_table_get(vm, t, bvm_int(1), &want);
    if (got != want) ok = 0;
  }
  CHECK(ok);
  CHECK(bvm_table_get_hint(vm, t, bvm_nil(), &hint, &got) != 0); /* invalid key */
  /* bvm_table_put_hint: the same contents and iteration order as bvm_table_put */
  {
    bvm_value a = bvm_table_new(vm), b = bvm_table_new(vm), ka[32], va[32], kb[32], vb[32];
    uint32_t na, nb, j;
    bvm_ref(vm, a);
    bvm_ref(vm, b);
    for (i = 0; i < 600 && ok; i++) {
      int x = (int)(rnd() % 12);
      bvm_value v = (rnd() % 4) ? bvm_int(i) : (rnd() % 2) ? bvm_nil() : bvm_table_new(vm);
      uint32_t *h = (rnd() % 5) ? &hint : &wild;
      wild = rnd() % 40;
      bvm_table_put(vm, a, k[x], v);
      CHECK(bvm_table_put_hint(vm, b, k[x], v, h) == 0);
      if (i % 7 == 0) { /* int keys too (the hint is not used for them) */
        bvm_table_put(vm, a, bvm_int(x), v);
        bvm_table_put_hint(vm, b, bvm_int(x), v, h);
      }
      na = bvm_table_entries(a, ka, va, 32);
      nb = bvm_table_entries(b, kb, vb, 32);
      if (na != nb) ok = 0;
      for (j = 0; j < na && j < nb; j++)
        if (ka[j] != kb[j] || va[j] != vb[j]) ok = 0;
      if (i % 100 == 0) bvm_gc(vm);
    }
    CHECK(ok);
    CHECK(bvm_table_put_hint(vm, b, bvm_nil(), bvm_int(1), &hint) != 0); /* invalid key */
  }
  bvm_free(vm);
}

static void test_strings(void) {
  bvm_vm *vm = bvm_new(1);
  bvm_value a = bvm_cstring(vm, "a"), b = bvm_cstring(vm, "b");
  CHECK(bvm_string_id(a) == 0);
  CHECK(bvm_string_id(b) == 1);
  CHECK(bvm_string_id(bvm_cstring(vm, "a")) == 0);
  CHECK(bvm_cstring(vm, "a") == a);
  CHECK(bvm_string(vm, "x\0y", 3) == bvm_nil());
  CHECK(bvm_error_code(vm) == BVM_ERR_TYPE);
  bvm_clear_error(vm);
  /* collectable strings die, later text gets a fresh id */
  bvm_gc(vm);
  CHECK(bvm_string_id(bvm_cstring(vm, "a")) == 2);
  bvm_free(vm);
}

static void test_compare(void) {
  bvm_vm *vm = bvm_new(1);
  CHECK(bvm_compare(vm, bvm_nil(), bvm_int(0)) == -1);
  CHECK(bvm_compare(vm, bvm_cstring(vm, "7"), bvm_int(7)) == 0);
  CHECK(bvm_compare(vm, bvm_cstring(vm, "7.000000"), bvm_float(7)) == 0);
  CHECK(bvm_compare(vm, bvm_cstring(vm, "10"), bvm_int(9)) == -1);
  CHECK(bvm_compare(vm, bvm_int(9), bvm_cstring(vm, "10")) == 1);
  CHECK(bvm_compare(vm, bvm_float(NAN), bvm_int(5)) == 0);
  CHECK(bvm_compare(vm, bvm_table_new(vm), bvm_int(5)) == 1);
  CHECK(bvm_compare(vm, bvm_cstring(vm, "Z"), bvm_cstring(vm, "a")) == -1);
  CHECK(bvm_compare(vm, bvm_cstring(vm, "ab"), bvm_cstring(vm, "abc")) == -1);
  CHECK(bvm_equal(vm, bvm_int(2), bvm_float(2.0f)));
  CHECK(bvm_truthy(bvm_float(0.0f)) && !bvm_truthy(bvm_int(0)) && !bvm_truthy(bvm_nil()));
  bvm_free(vm);
}

static int n_twice(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  (void)ud;
  (void)self;
  if (argc != 1) return bvm_raise(vm, BVM_ERR_LNUM, "expected 1 parameters, got %d", argc);
  if (bvm_typeof(argv[0]) != BVM_TINT)
    return bvm_raise(vm, BVM_ERR_TYPE, "expected integer, got %s",
                     bvm_type_name(bvm_typeof(argv[0])));
  *ret = bvm_int(2 * bvm_int_of(argv[0]));
  return 0;
}

static int n_silent(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  (void)vm; (void)ud; (void)self; (void)argc; (void)argv; (void)ret;
  return 0;
}

static bvm_vm *load(const char *dir, const char *name, bvm_alloc_fn f, void *ud, int *rc) {
  char path[1024];
  FILE *fp;
  static unsigned char buf[1 << 20];
  size_t len;
  char err[256];
  bvm_module *m;
  bvm_vm *vm;
  snprintf(path, sizeof path, "%s/%s", dir, name);
  fp = fopen(path, "rb");
  if (fp == NULL) {
    fprintf(stderr, "cannot open %s\n", path);
    exit(1);
  }
  len = fread(buf, 1, sizeof buf, fp);
  fclose(fp);
  m = bvm_module_new(buf, len, err, sizeof err);
  if (m == NULL) {
    fprintf(stderr, "%s: %s\n", path, err);
    exit(1);
  }
  vm = f ? bvm_new_alloc(1, f, ud) : bvm_new(1);
  if (vm == NULL) {
    bvm_module_release(m);
    *rc = BVM_ERR_MEMORY;
    return NULL;
  }
  *rc = bvm_load(vm, m);
  bvm_module_release(m);
  if (*rc == 0) *rc = bvm_register(vm, "log", n_silent, NULL); /* silence log */
  if (*rc == 0) *rc = bvm_execute(vm);
  return vm;
}

static void test_calls(const char *dir) {
  int rc;
  bvm_vm *vm = load(dir, "api_funcs.bo", NULL, NULL, &rc);
  bvm_value args[3], r, f;
  size_t before;
  CHECK(rc == 0);
  args[0] = bvm_int(1);
  args[1] = bvm_int(2);
  args[2] = bvm_int(3);
  CHECK(bvm_call_name(vm, "combine", 3, args, &r) == 0);
  CHECK(bvm_int_of(r) == 123);
  args[0] = bvm_int(4);
  args[1] = bvm_int(5);
  args[2] = bvm_int(6);
  CHECK(bvm_call_name(vm, "combine", 3, args, &r) == 0);
  CHECK(bvm_int_of(r) == 456);
  CHECK(vm->top == 0 && vm->nframes == 0 && vm->depth == 0);
  /* missing functions */
  CHECK(bvm_call_name(vm, "nosuch", 0, NULL, &r) == BVM_ERR_TYPE);
  CHECK_STR(bvm_error_message(vm), "type mismatch: cannot find function 'nosuch()'");
  CHECK(bvm_get_state(vm) == BVM_STATE_ERROR);
  CHECK(bvm_call_name(vm, "combine", 3, args, &r) == BVM_ERR_TYPE); /* still pending */
  bvm_clear_error(vm);
  CHECK(bvm_get_state(vm) == BVM_STATE_READY);
  CHECK(bvm_call_name(vm, "notfn", 0, NULL, &r) == BVM_ERR_TYPE);
  CHECK_STR(bvm_error_message(vm), "type mismatch: function 'notfn()': expected closure, got integer");
  bvm_clear_error(vm);
  /* budget */
  bvm_set_budget(vm, 100000);
  CHECK(bvm_call_name(vm, "spin", 0, NULL, &r) == BVM_ERR_BUDGET);
  CHECK_STR(bvm_error_message(vm), "instruction budget exceeded");
  CHECK(bvm_instructions_executed(vm) >= 100000 && bvm_instructions_executed(vm) < 100010);
  CHECK(bvm_error_offset(vm) >= 0);
  bvm_clear_error(vm);
  CHECK(bvm_call_name(vm, "combine", 3, args, &r) == 0 && bvm_int_of(r) == 456);
  CHECK(bvm_instructions_executed(vm) == 10);
  bvm_set_budget(vm, 0);
  /* call depth */
  args[0] = bvm_int(0);
  CHECK(bvm_call_name(vm, "deep", 1, args, &r) == BVM_ERR_STACK);
  CHECK_STR(bvm_error_message(vm), "stack error: call depth exceeded");
  bvm_clear_error(vm);
  bvm_set_max_depth(vm, 50);
  CHECK(bvm_call_name(vm, "deep", 1, args, &r) == BVM_ERR_STACK);
  bvm_clear_error(vm);
  bvm_set_max_depth(vm, 1000);
  /* natives: dedup (NATIVE-DEDUP), self, callbacks, errors at the CALL */
  f = bvm_native(vm, "twice", n_twice, NULL);
  bvm_ref(vm, f); /* held by C across script calls */
  CHECK(bvm_closure_address(f) == bvm_closure_address(bvm_native(vm, "twice", n_twice, NULL)));
  CHECK(bvm_closure_is_native(f));
  args[0] = f;
  args[1] = bvm_int(20);
  CHECK(bvm_call_name(vm, "callback", 2, args, &r) == 0 && bvm_int_of(r) == 41);
  args[1] = bvm_cstring(vm, "x");
  CHECK(bvm_call_name(vm, "callback", 2, args, &r) == BVM_ERR_TYPE);
  CHECK_STR(bvm_error_message(vm), "type mismatch: expected integer, got string");
  {
    const char *file;
    uint32_t line, col;
    CHECK(bvm_error_position(vm, &file, &line, &col) == 1 && line == 15);
    if (getenv("TEST_VERBOSE")) fprintf(stderr, "pos %s:%u:%u off %lld\n", file, line, col, (long long)bvm_error_offset(vm));
  }
  bvm_clear_error(vm);
  /* garbage: memory stays flat */
  args[0] = bvm_int(1000);
  CHECK(bvm_call_name(vm, "churn", 1, args, &r) == 0);
  before = bvm_memory_used(vm);
  args[0] = bvm_int(300000);
  CHECK(bvm_call_name(vm, "churn", 1, args, &r) == 0 && bvm_int_of(r) == 300000);
  CHECK(bvm_memory_used(vm) < before + 512 * 1024);
  /* bvm_prefetch is a hint only: no allocation, no state change */
  bvm_prefetch(NULL);
  before = bvm_memory_used(vm);
  bvm_prefetch(vm);
  {
    unsigned part, nparts;
    for (nparts = 0; nparts <= 5; nparts++)
      for (part = 0; part <= nparts; part++) bvm_prefetch_part(vm, part, nparts);
    bvm_prefetch_part(NULL, 0, 4);
  }
  CHECK(bvm_memory_used(vm) == before && bvm_get_state(vm) != BVM_STATE_ERROR);
  args[0] = bvm_int(10);
  CHECK(bvm_call_name(vm, "churn", 1, args, &r) == 0 && bvm_int_of(r) == 10);
  /* refs keep values alive across collections */
  {
    bvm_value t = bvm_table_new(vm);
    int32_t ref = bvm_ref(vm, t);
    bvm_table_put_field(vm, t, "k", bvm_cstring(vm, "kept"));
    bvm_gc(vm);
    CHECK(bvm_ref_get(vm, ref) == t);
    CHECK_STR(fmt(vm, bvm_table_get_field(vm, t, "k")), "kept");
    bvm_unref(vm, ref);
    bvm_unref(vm, ref); /* double unref is ignored */
    CHECK(bvm_ref_get(vm, ref) == bvm_nil());
    {
      int32_t r1 = bvm_ref(vm, bvm_int(1)), r2 = bvm_ref(vm, bvm_int(2));
      CHECK(r1 != r2 && bvm_int_of(bvm_ref_get(vm, r1)) == 1 && bvm_int_of(bvm_ref_get(vm, r2)) == 2);
      bvm_unref(vm, r1);
      bvm_unref(vm, r2);
    }
  }
  /* memory limit: garbage never hits it, live data does */
  bvm_gc(vm);
  bvm_set_memory_limit(vm, bvm_memory_used(vm) + 100 * 1024);
  args[0] = bvm_int(200000);
  CHECK(bvm_call_name(vm, "churn", 1, args, &r) == 0 && bvm_int_of(r) == 200000);
  bvm_set_memory_limit(vm, bvm_memory_used(vm) + 2 * 1024 * 1024);
  args[0] = bvm_int(1000000);
  CHECK(bvm_call_name(vm, "big", 1, args, &r) == BVM_ERR_MEMORY);
  bvm_clear_error(vm);
  bvm_gc(vm);
  args[0] = bvm_int(1000);
  CHECK(bvm_call_name(vm, "big", 1, args, &r) == 0 && bvm_table_size(r) == 1000);
  bvm_set_memory_limit(vm, 0);
  /* printing */
  CHECK_STR(fmt(vm, bvm_float(-0.0f)), "-0.000000");
  CHECK_STR(fmt(vm, bvm_float(INFINITY)), "inf");
  CHECK_STR(fmt(vm, bvm_nil()), "[nil]");
  CHECK(strncmp(fmt(vm, bvm_get_global(vm, "combine")), "[n-closure @", 12) == 0);
  CHECK(strncmp(fmt(vm, f), "[c-closure @", 12) == 0);
  bvm_free(vm);
}

/* allocator that counts its calls and the bytes it holds, and fails
 * after a countdown */
typedef struct {
  long left;
  long calls;
  size_t used;
} failing;
static void *fail_alloc(void *ud, void *p, size_t os, size_t ns) {
  failing *fa = (failing *)ud;
  fa->calls++;
  if (ns == 0) {
    free(p);
    fa->used -= os;
    return NULL;
  }
  if (fa->left-- <= 0) return NULL;
  p = realloc(p, ns);
  if (p) fa->used = fa->used - os + ns;
  return p;
}

/* The home area: a VM's first small blocks come from the block of its
 * record, are reused through the free lists, and never reach the
 * allocator's free (bvm_gc and bvm_free trim the caches). */
static void test_home(void) {
  failing ca = {LONG_MAX, 0, 0};
  bvm_vm *vm = bvm_new_alloc(7, fail_alloc, &ca);
  long calls;
  size_t held;
  int i;
  CHECK(vm != NULL);
  bvm_set_global(vm, "t", bvm_nil()); /* the intern set and the name */
  calls = ca.calls;
  held = ca.used;
  CHECK(bvm_memory_used(vm) <= held);
  for (i = 0; i < 20; i++) { /* small tables: carved from the home area */
    bvm_value t = bvm_table_new(vm);
    CHECK(bvm_typeof(t) == BVM_TTABLE);
    bvm_set_global(vm, "t", t);
  }
  CHECK(ca.calls == calls && ca.used == held);
  CHECK(bvm_memory_used(vm) <= held);
  bvm_gc(vm); /* frees 19 of them: they stay cached, not freed */
  CHECK(ca.used == held && bvm_memory_used(vm) <= held);
  for (i = 0; i < 19; i++) CHECK(bvm_typeof(bvm_table_new(vm)) == BVM_TTABLE);
  CHECK(ca.used == held);
  /* past the home area, blocks come from the allocator */
  for (i = 0; i < 2000; i++) {
    bvm_value t = bvm_table_new(vm);
    bvm_table_put(vm, t, bvm_int(0), bvm_get_global(vm, "t"));
    bvm_set_global(vm, "t", t);
  }
  CHECK(ca.used > held && bvm_memory_used(vm) <= ca.used);
  bvm_set_global(vm, "t", bvm_nil());
  bvm_gc(vm);
  CHECK(ca.used < held + 64 * 1024);
  bvm_prefetch(vm);
  bvm_free(vm);
  CHECK(ca.used == 0);
}

static void test_alloc_failure(const char *dir) {
  long n;
  int survived = 0;
  for (n = 0; n < 1500; n += 5) {
    failing fa = {n, 0, 0};
    int rc;
    bvm_vm *vm = load(dir, "api_funcs.bo", fail_alloc, &fa, &rc);
    if (vm != NULL) {
      bvm_value args[1], r;
      args[0] = bvm_int(20);
      if (rc == 0) rc = bvm_call_name(vm, "churn", 1, args, &r);
      if (getenv("TEST_VERBOSE")) fprintf(stderr, "n=%ld rc=%d %s\n", n, rc, bvm_error_message(vm));
      if (rc == 0)
        survived++;
      else
        CHECK(bvm_error_code(vm) == BVM_ERR_MEMORY);
      bvm_free(vm);
    }
    CHECK(fa.used == 0);
  }
  CHECK(survived > 0);
}

int main(int argc, char **argv) {
  const char *dir = argc > 1 ? argv[1] : ".";
  test_tables();
  test_table_model();
  test_table_hint();
  test_strings();
  test_compare();
  test_calls(dir);
  test_home();
  test_alloc_failure(dir);
  printf("test_core: %d/%d checks passed\n", checks - failures, checks);
  return failures != 0;
}
