/*
 * print.c -- values as the reference runner's log prints them (3.10).
 */
#include <stdio.h>
#include <string.h>

#include "bvm_int.h"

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
    case BVMV_TINT:
      return snprintf(buf, n, "%d", (int)bvmV_toint(v));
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
      return snprintf(buf, n, c->native ? "[c-closure @%u]" : "[n-closure @%u]", (unsigned)c->addr);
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
