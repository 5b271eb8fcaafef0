/*
 * lib_string.c -- the string table of upstream Buzz: length sub concat
 * tostring toint tofloat.  SUB-NEGATIVE (negative start of sub -> nil) and TOSTRING-NONNUM
 * (tostring of a non-number -> nil; a string is returned as it is) fixed.
 */
#include <stdio.h>
#include <stdlib.h>

#include "bvm_int.h"
#include "lib.h"

static int n_length(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  (void)ud; (void)self;
  if (argc != 1) return lib_argc_exact(vm, argc, 1);
  if (!bvmV_isstring(argv[0])) return lib_type_err(vm, "string", argv[0]);
  *ret = bvmV_mkint((int32_t)bvmS_of(argv[0])->len);
  return BVM_OK;
}

static int n_sub(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  int rc;
  size_t len;
  const char *s;
  int64_t n, m;
  bvm_value r;
  (void)ud; (void)self;
  if (argc != 2 && argc != 3) {
    return bvm_raise(vm, BVM_ERR_LNUM, "expected 2 or 3 parameters, got %d", argc);
  }
  if ((rc = lib_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[1], BVM_TINT, "integer")) != BVM_OK) return rc;
  if (argc == 3 && (rc = lib_expect(vm, argv[2], BVM_TINT, "integer")) != BVM_OK) return rc;
  s = bvm_string_data(argv[0], &len);
  n = bvm_int_of(argv[1]);
  m = argc == 3 ? (int64_t)bvm_int_of(argv[2]) : (int64_t)len;
  *ret = bvm_nil();
  if (n < 0 || n >= (int64_t)len || m < n) return BVM_OK; /* SUB-NEGATIVE: negative start -> nil */
  if (m > (int64_t)len) m = (int64_t)len;
  if (n == 0 && m == (int64_t)len) {
    *ret = argv[0];
    return BVM_OK;
  }
  r = bvm_string(vm, s + n, (size_t)(m - n));
  if (bvm_typeof(r) != BVM_TSTRING) return BVM_ERR_MEMORY;
  *ret = r;
  return BVM_OK;
}

static int n_concat(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  int i;
  bvm_value r;
  (void)ud; (void)self;
  if (argc < 2) {
    return bvm_raise(vm, BVM_ERR_LNUM, "expected at least 2 parameters, got %d", argc);
  }
  for (i = 0; i < argc; i++) {
    if (!bvmV_isstring(argv[i])) return lib_type_err(vm, "string", argv[i]);
  }
  r = bvmS_concat(vm, argv, argc);
  if (!bvmV_isstring(r)) return BVM_ERR_MEMORY;
  *ret = r;
  return BVM_OK;
}

static int n_tostring(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                      bvm_value *ret) {
  char buf[64];
  int n;
  bvm_value r;
  (void)ud; (void)self;
  if (argc != 1) return lib_argc_exact(vm, argc, 1);
  if (bvmV_isint(argv[0])) {
    n = bvmP_itoa(bvmV_toint(argv[0]), buf);
    r = bvmS_intern_nonul(vm, buf, (size_t)n);
    if (!bvmV_isstring(r)) return BVM_ERR_MEMORY;
    *ret = r;
    return BVM_OK;
  }
  switch (bvm_typeof(argv[0])) {
    case BVM_TFLOAT:
      n = snprintf(buf, sizeof(buf), "%f", (double)bvm_float_of(argv[0]));
      break;
    case BVM_TSTRING:
      *ret = argv[0];
      return BVM_OK;
    default: /* TOSTRING-NONNUM fixed: nil for non-numbers */
      *ret = bvm_nil();
      return BVM_OK;
  }
  if (n < 0 || (size_t)n >= sizeof(buf)) return bvm_raise(vm, BVM_ERR_HOST, "cannot format number");
  r = bvm_string(vm, buf, (size_t)n);
  if (bvm_typeof(r) != BVM_TSTRING) return BVM_ERR_MEMORY;
  *ret = r;
  return BVM_OK;
}

static int n_toint(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  int rc;
  const char *s;
  char *end;
  size_t len;
  long long v;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  s = bvm_string_data(argv[0], &len);
  /* strtol semantics on a 64-bit long (saturating), then the low 32 bits */
  v = strtoll(s, &end, 10);
  if (end == s) {
    *ret = bvm_nil();
    return BVM_OK;
  }
  *ret = bvm_int((int32_t)(uint32_t)(unsigned long long)v);
  return BVM_OK;
}

static int n_tofloat(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  const char *s;
  char *end;
  size_t len;
  float f;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  s = bvm_string_data(argv[0], &len);
  f = strtof(s, &end);
  *ret = end == s ? bvm_nil() : bvm_float(f);
  return BVM_OK;
}

int lib_open_string(bvm_vm *vm) {
  static const char *const names[] = {"length", "sub",   "concat", "tostring",
                                      "toint",  "tofloat", "string", NULL};
  bvm_value t;
  int rc;
  if ((rc = lib_names(vm, names)) != BVM_OK) return rc;
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return BVM_ERR_MEMORY;
  if ((rc = lib_put_native(vm, t, "length", n_length)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "sub", n_sub)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "concat", n_concat)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "tostring", n_tostring)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "toint", n_toint)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "tofloat", n_tofloat)) != BVM_OK) return rc;
  return bvm_set_global(vm, "string", t);
}
