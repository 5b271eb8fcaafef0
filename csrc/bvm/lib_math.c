/*
 * lib_math.c -- the math table of upstream Buzz (float32 arithmetic,
 * integer-returning floor/ceil/round, two-argument atan, min/max with the
 * three-way comparison and nil ignored).  math.rng is in lib_rng.c.
 */
#include <math.h>

#include "lib.h"

#define NUM_EXPECTED "float or integer"

/* Numeric argument as float32; raises the math type error otherwise.
 * argno > 0 adds " for argument N" to the message. */
static int num_arg(bvm_vm *vm, bvm_value v, int argno, float *out) {
  switch (bvm_typeof(v)) {
    case BVM_TINT: *out = (float)bvm_int_of(v); return BVM_OK;
    case BVM_TFLOAT: *out = bvm_float_of(v); return BVM_OK;
    default:
      if (argno > 0) {
        return bvm_raise(vm, BVM_ERR_TYPE, "expected " NUM_EXPECTED " for argument %d, got %s",
                         argno, bvm_type_name(bvm_typeof(v)));
      }
      return lib_type_err(vm, NUM_EXPECTED, v);
  }
}

static int32_t float_to_int(float f) {
  if (f >= -2147483648.0f && f < 2147483648.0f) return (int32_t)f;
  return INT32_MIN; /* out of range or NaN */
}

static int n_abs(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  int rc;
  float f;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if (bvm_typeof(argv[0]) == BVM_TINT) {
    int32_t i = bvm_int_of(argv[0]);
    /* abs(INT32_MIN) stays negative: two's complement negation */
    *ret = i < 0 ? bvm_int((int32_t)(0u - (uint32_t)i)) : argv[0];
    return BVM_OK;
  }
  if ((rc = num_arg(vm, argv[0], 0, &f)) != BVM_OK) return rc;
  *ret = bvm_float(fabsf(f));
  return BVM_OK;
}

/* floor, ceil, round: integer results; an integer is returned unchanged. */
static int to_int_fn(bvm_vm *vm, int argc, const bvm_value *argv, bvm_value *ret,
                     float (*fn)(float)) {
  int rc;
  float f;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if (bvm_typeof(argv[0]) == BVM_TINT) {
    *ret = argv[0];
    return BVM_OK;
  }
  if ((rc = num_arg(vm, argv[0], 0, &f)) != BVM_OK) return rc;
  *ret = bvm_int(float_to_int(fn(f)));
  return BVM_OK;
}

static float do_floor(float f) { return floorf(f); }
static float do_ceil(float f) { return ceilf(f); }
static float do_round(float f) { return roundf(f); } /* halves away from zero */

#define TO_INT_NATIVE(NAME, FN)                                                       \
  static int NAME(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv, \
                  bvm_value *ret) {                                                   \
    (void)ud; (void)self;                                                             \
    return to_int_fn(vm, argc, argv, ret, FN);                                        \
  }
TO_INT_NATIVE(n_floor, do_floor)
TO_INT_NATIVE(n_ceil, do_ceil)
TO_INT_NATIVE(n_round, do_round)
#undef TO_INT_NATIVE

static int float_fn(bvm_vm *vm, int argc, const bvm_value *argv, bvm_value *ret,
                    float (*fn)(float)) {
  int rc;
  float f;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = num_arg(vm, argv[0], 0, &f)) != BVM_OK) return rc;
  *ret = bvm_float(fn(f));
  return BVM_OK;
}

static float do_log(float f) { return logf(f); }
static float do_log2(float f) { return log2f(f); }
static float do_log10(float f) { return log10f(f); }
static float do_exp(float f) { return expf(f); }
static float do_sqrt(float f) { return sqrtf(f); }
static float do_sin(float f) { return sinf(f); }
static float do_cos(float f) { return cosf(f); }
static float do_tan(float f) { return tanf(f); }
static float do_asin(float f) { return asinf(f); }
static float do_acos(float f) { return acosf(f); }

#define FLOAT_NATIVE(NAME, FN)                                                        \
  static int NAME(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv, \
                  bvm_value *ret) {                                                   \
    (void)ud; (void)self;                                                             \
    return float_fn(vm, argc, argv, ret, FN);                                         \
  }
FLOAT_NATIVE(n_log, do_log)
FLOAT_NATIVE(n_log2, do_log2)
FLOAT_NATIVE(n_log10, do_log10)
FLOAT_NATIVE(n_exp, do_exp)
FLOAT_NATIVE(n_sqrt, do_sqrt)
FLOAT_NATIVE(n_sin, do_sin)
FLOAT_NATIVE(n_cos, do_cos)
FLOAT_NATIVE(n_tan, do_tan)
FLOAT_NATIVE(n_asin, do_asin)
FLOAT_NATIVE(n_acos, do_acos)
#undef FLOAT_NATIVE

static int n_atan(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  int rc;
  float y, x;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = num_arg(vm, argv[0], 1, &y)) != BVM_OK) return rc;
  if ((rc = num_arg(vm, argv[1], 2, &x)) != BVM_OK) return rc;
  *ret = bvm_float(atan2f(y, x));
  return BVM_OK;
}

/* math.min (sign 1) and math.max (sign -1): one of the two argument values,
 * chosen with the three-way comparison, ties going to the first; a nil
 * argument is ignored (nil only when both are nil). */
static int min_max(bvm_vm *vm, int argc, const bvm_value *argv, bvm_value *ret, int sign) {
  int rc;
  if ((rc = lib_argc_exact(vm, argc, 2)) != BVM_OK) return rc;
  if (bvm_typeof(argv[0]) == BVM_TNIL) *ret = argv[1];
  else if (bvm_typeof(argv[1]) == BVM_TNIL) *ret = argv[0];
  else *ret = sign * bvm_compare(vm, argv[0], argv[1]) <= 0 ? argv[0] : argv[1];
  return BVM_OK;
}

static int n_min(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  (void)ud; (void)self;
  return min_max(vm, argc, argv, ret, 1);
}

static int n_max(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  (void)ud; (void)self;
  return min_max(vm, argc, argv, ret, -1);
}

typedef struct {
  const char *name;
  bvm_native_fn fn;
} math_reg;

int lib_open_math(bvm_vm *vm) {
  static const math_reg regs[] = {
      {"abs", n_abs},   {"floor", n_floor}, {"ceil", n_ceil}, {"round", n_round},
      {"log", n_log},   {"log2", n_log2},   {"log10", n_log10}, {"exp", n_exp},
      {"sqrt", n_sqrt}, {"sin", n_sin},     {"cos", n_cos},   {"tan", n_tan},
      {"asin", n_asin}, {"acos", n_acos},   {"atan", n_atan}, {"min", n_min},
      {"max", n_max},   {NULL, NULL}};
  const math_reg *r;
  bvm_value math;
  int rc;
  /* names: math abs ... max pi (rng and its functions: lib_open_rng) */
  if (bvm_typeof(lib_name(vm, "math")) != BVM_TSTRING) return BVM_ERR_MEMORY;
  for (r = regs; r->name != NULL; r++) {
    if (bvm_typeof(lib_name(vm, r->name)) != BVM_TSTRING) return BVM_ERR_MEMORY;
  }
  if (bvm_typeof(lib_name(vm, "pi")) != BVM_TSTRING) return BVM_ERR_MEMORY;
  math = bvm_table_new(vm);
  if (bvm_typeof(math) != BVM_TTABLE) return BVM_ERR_MEMORY;
  for (r = regs; r->name != NULL; r++) {
    if ((rc = lib_put_native(vm, math, r->name, r->fn)) != BVM_OK) return rc;
  }
  if ((rc = bvm_table_put_field(vm, math, "pi", bvm_float(3.14159274f))) != BVM_OK) return rc;
  if ((rc = lib_open_rng(vm, math)) != BVM_OK) return rc;
  return bvm_set_global(vm, "math", math);
}
