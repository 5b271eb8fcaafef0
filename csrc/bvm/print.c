/*
 * print.c -- values as the reference runner's log prints them.
 */
#include <stdio.h>
#include <string.h>

#include "bvm_int.h"
#include "lib.h"

static const char digits2[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

int bvmP_itoa(int32_t v, char *out) {
  uint32_t u = v < 0 ? 0u - (uint32_t)v : (uint32_t)v;
  int n = v < 0, len;
  char *p;
  /* number of digits */
  if (u < 10u) n += 1;
  else if (u < 100u) n += 2;
  else if (u < 1000u) n += 3;
  else if (u < 10000u) n += 4;
  else if (u < 100000u) n += 5;
  else if (u < 1000000u) n += 6;
  else if (u < 10000000u) n += 7;
  else if (u < 100000000u) n += 8;
  else if (u < 1000000000u) n += 9;
  else n += 10;
  len = n;
  out[n] = '\0';
  p = out + n;
  while (u >= 100u) {
    uint32_t r = u % 100u;
    u /= 100u;
    p -= 2;
    memcpy(p, digits2 + 2 * r, 2);
  }
  if (u >= 10u) {
    p -= 2;
    memcpy(p, digits2 + 2 * u, 2);
  } else {
    *--p = (char)('0' + u);
  }
  if (v < 0) out[0] = '-';
  return len;
}

const char *bvm_type_name(bvm_type t) {
  switch (t) {
    case BVM_TNIL: return "nil";
    case BVM_TINT: return "integer";
    case BVM_TFLOAT: return "float";
    case BVM_TSTRING: return "string";
    case BVM_TTABLE: return "table";
    case BVM_TCLOSURE: return "closure";
    case BVM_TUSERDATA: return "userdata";
  }
  return "unknown";
}

int bvmP_format(bvm_value v, const bvm_module *m, char *buf, size_t n) {
  (void)m;
  switch (bvmV_tag(v)) {
    case BVMV_TINT: { /* as snprintf "%d": truncated to n - 1 characters */
      char tmp[BVMP_INTBUF];
      int len;
      if (n >= BVMP_INTBUF) return bvmP_itoa(bvmV_toint(v), buf);
      len = bvmP_itoa(bvmV_toint(v), tmp);
      if (n > 0) {
        size_t c = (size_t)len < n - 1 ? (size_t)len : n - 1;
        memcpy(buf, tmp, c);
        buf[c] = '\0';
      }
      return len;
    }
    case BVMV_TFLOAT:
      return snprintf(buf, n, "%f", (double)bvmV_tofloat(v));
    case BVMV_TSTRING: {
      const bvm_str *s = bvmS_of(v);
      if (n > 0) {
        size_t c = s->len < n - 1 ? s->len : n - 1;
        memcpy(buf, s->data, c);
        buf[c] = '\0';
      }
      return (int)s->len;
    }
    case BVMV_TTABLE:
      return snprintf(buf, n, "[table with %u elems]", (unsigned)bvmH_of(v)->count);
    case BVMV_TCLOSURE: {
      const bvm_closure *c = bvmF_of(v);
      return snprintf(buf, n, c->native ? "[c-closure @%u]" : "[n-closure @%u]",
                      (unsigned)(c->native ? c->idx : c->addr));
    }
    case BVMV_TUSERDATA:
      return snprintf(buf, n, "[userdata @%p]", bvmU_of(v)->p);
    default:
      return snprintf(buf, n, "[nil]");
  }
}

int bvm_format_value(bvm_vm *vm, bvm_value v, char *buf, size_t n) {
  return bvmP_format(v, vm == NULL ? NULL : vm->mod, buf, n);
}
