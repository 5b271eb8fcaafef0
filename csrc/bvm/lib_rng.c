/*
 * lib_rng.c -- math.rng: a per-VM MT19937 with the
 * reference's signed seeding recurrence, uniform/gaussian/exponential with
 * the reference's exact formulas.  GAUSSIAN-MEAN is fixed: gaussian(sd, m) uses m as the
 * mean (type checked like sd), with the same draws.
 *
 * The 624-word state is allocated on the first draw (most scripts never draw);
 * until then only the seed is kept.
 */
#include <math.h>

#include "lib.h"

#define MT_M 397
#define MT_MATRIX 0x9908B0DFu
#define MT_UPPER 0x80000000u
#define MT_LOWER 0x7FFFFFFFu
#define RNG_MAX_U64 4294967295ull /* M of the reference formulas */

/* Arithmetic right shift of a signed 32-bit value, portably. */
static uint32_t sar32(uint32_t p, unsigned n) {
  uint32_t r = p >> n;
  if (p & 0x80000000u) r |= ~(0xFFFFFFFFu >> n);
  return r;
}

void lib_mt_seed(uint32_t *mt, uint32_t seed) {
  uint32_t i;
  mt[0] = seed;
  for (i = 1; i < LIB_MT_N; i++) {
    uint32_t p = mt[i - 1];
    uint32_t x = p ^ sar32(p, 30); /* signed state, arithmetic shift */
    mt[i] = 1812433253u * x + i;
  }
}

void lib_mt_twist(uint32_t *mt) {
  uint32_t i;
  for (i = 0; i < LIB_MT_N; i++) {
    uint32_t y = (mt[i] & MT_UPPER) | (mt[(i + 1) % LIB_MT_N] & MT_LOWER);
    mt[i] = mt[(i + MT_M) % LIB_MT_N] ^ (y >> 1) ^ ((y & 1u) ? MT_MATRIX : 0u);
  }
}

uint32_t lib_mt_temper(uint32_t y) {
  y ^= y >> 11;
  y ^= (y << 7) & 0x9D2C5680u;
  y ^= (y << 15) & 0xEFC60000u;
  y ^= y >> 18;
  return y;
}

/* Next raw 32-bit draw. */
static int rng_next(bvm_vm *vm, uint32_t *out) {
  lib_state *st = lib_get(vm);
  if (st == NULL) return bvm_raise(vm, BVM_ERR_STATE, "math.rng is not initialised");
  if (st->mt == NULL) {
    st->mt = (uint32_t *)bvm_alloc(vm, NULL, 0, sizeof(uint32_t) * LIB_MT_N);
    if (st->mt == NULL) return BVM_ERR_MEMORY;
    st->mt_index = LIB_MT_N + 1;
  }
  if (st->mt_index > LIB_MT_N) { /* seeded but not expanded yet */
    lib_mt_seed(st->mt, st->seed);
    st->mt_index = LIB_MT_N;
  }
  if (st->mt_index >= LIB_MT_N) {
    lib_mt_twist(st->mt);
    st->mt_index = 0;
  }
  *out = lib_mt_temper(st->mt[st->mt_index++]);
  return BVM_OK;
}

static int is_num(bvm_value v) {
  bvm_type t = bvm_typeof(v);
  return t == BVM_TINT || t == BVM_TFLOAT;
}

static float num_of(bvm_value v) {
  return bvm_typeof(v) == BVM_TINT ? (float)bvm_int_of(v) : bvm_float_of(v);
}

static int num_err(bvm_vm *vm, bvm_value v, int argno) {
  if (argno > 0) {
    return bvm_raise(vm, BVM_ERR_TYPE, "expected float or integer for argument %d, got %s",
                     argno, bvm_type_name(bvm_typeof(v)));
  }
  return lib_type_err(vm, "float or integer", v);
}

static int n_setseed(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  lib_state *st = lib_get(vm);
  (void)ud; (void)self; (void)ret;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
  if (st == NULL) return bvm_raise(vm, BVM_ERR_STATE, "math.rng is not initialised");
  st->seed = (uint32_t)bvm_int_of(argv[0]);
  st->mt_index = LIB_MT_N + 1; /* re-expanded at the next draw */
  return BVM_OK;
}

static int n_uniform(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  uint32_t u;
  (void)ud; (void)self;
  if (argc < 0 || argc > 2) {
    return bvm_raise(vm, BVM_ERR_LNUM, "expected 0, 1, or 2 parameters, got %d", argc);
  }
  if (argc == 1 && !is_num(argv[0])) return num_err(vm, argv[0], 0);
  if (argc == 2) {
    if (!is_num(argv[0])) return num_err(vm, argv[0], 1);
    if (!is_num(argv[1])) return num_err(vm, argv[1], 2);
  }
  if ((rc = rng_next(vm, &u)) != BVM_OK) return rc;
  if (argc == 0) {
    *ret = bvm_int((int32_t)u);
  } else if (argc == 1) {
    if (bvm_typeof(argv[0]) == BVM_TINT) {
      uint64_t n = (uint64_t)(int64_t)bvm_int_of(argv[0]);
      *ret = bvm_int((int32_t)(uint32_t)((uint64_t)u * n / RNG_MAX_U64));
    } else {
      float x = bvm_float_of(argv[0]);
      float r = (float)u * x;
      r = r / 4294967296.0f;
      *ret = bvm_float(r);
    }
  } else {
    if (bvm_typeof(argv[0]) == BVM_TINT && bvm_typeof(argv[1]) == BVM_TINT) {
      uint32_t a = (uint32_t)bvm_int_of(argv[0]);
      uint32_t d = (uint32_t)bvm_int_of(argv[1]) - a;
      uint32_t q = (uint32_t)((uint64_t)u * (uint64_t)d / RNG_MAX_U64);
      *ret = bvm_int((int32_t)(q + a));
    } else {
      float a = num_of(argv[0]);
      float b = num_of(argv[1]);
      float r = (float)u * (b - a);
      r = r / 4294967296.0f;
      r = r + a;
      *ret = bvm_float(r);
    }
  }
  return BVM_OK;
}

static int n_gaussian(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                      bvm_value *ret) {
  int rc;
  float sd = 1.0f, mean = 0.0f;
  float n1, n2, sq, t;
  double r;
  (void)ud; (void)self;
  if (argc < 0 || argc > 2) {
    return bvm_raise(vm, BVM_ERR_LNUM, "expected 0, 1, or 2 parameters, got %d", argc);
  }
  if (argc >= 1) {
    if (!is_num(argv[0])) return num_err(vm, argv[0], 1);
    sd = num_of(argv[0]);
  }
  if (argc == 2) { /* GAUSSIAN-MEAN fixed: the second argument is the mean */
    if (!is_num(argv[1])) return num_err(vm, argv[1], 2);
    mean = num_of(argv[1]);
  }
  do {
    uint32_t u1, u2;
    if ((rc = rng_next(vm, &u1)) != BVM_OK) return rc;
    if ((rc = rng_next(vm, &u2)) != BVM_OK) return rc;
    n1 = (float)u1 * 2.0f;
    n1 = n1 / 4294967296.0f - 1.0f;
    n2 = (float)u2 * 2.0f;
    n2 = n2 / 4294967296.0f - 1.0f;
    sq = n1 * n1 + n2 * n2;
  } while (sq >= 1.0f || sq == 0.0f); /* sq == 0 would give NaN */
  t = -2.0f * logf(sq);
  t = t / sq;
  r = (double)mean + (double)(sd * n1) * sqrt((double)t);
  *ret = bvm_float((float)r);
  return BVM_OK;
}

static int n_exponential(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                         bvm_value *ret) {
  int rc;
  uint32_t u;
  float mean, x;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if (!is_num(argv[0])) return num_err(vm, argv[0], 0);
  mean = num_of(argv[0]);
  if ((rc = rng_next(vm, &u)) != BVM_OK) return rc;
  x = (float)u / 4294967296.0f;
  x = -logf(x);
  *ret = bvm_float(x * mean);
  return BVM_OK;
}

int lib_open_rng(bvm_vm *vm, bvm_value math) {
  static const char *const names[] = {"rng", "setseed", "uniform", "gaussian", "exponential",
                                      NULL};
  bvm_value rng;
  int rc;
  if ((rc = lib_names(vm, names)) != BVM_OK) return rc;
  rng = bvm_table_new(vm);
  if (bvm_typeof(rng) != BVM_TTABLE) return BVM_ERR_MEMORY;
  if ((rc = lib_put_native(vm, rng, "setseed", n_setseed)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, rng, "uniform", n_uniform)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, rng, "gaussian", n_gaussian)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, rng, "exponential", n_exponential)) != BVM_OK) return rc;
  return bvm_table_put_field(vm, math, "rng", rng);
}
