/*
 * closure.c -- script and native closures, the per-VM native list,
 * userdata.
 *
 * A script closure is (function index, self, captured slots 1..ncaptured-1)
 * copied at creation (capture by value).  Storing a closure into a
 * table stores a new closure object with self = that table.  Natives
 * are registered once per (fn, ud) pair (NATIVE-DEDUP); a native closure carries a
 * self as well.
 */
#include <string.h>

#include "bvm_int.h"

size_t bvmF_size(int native, uint16_t nenv) {
  return sizeof(bvm_closure) + (native ? sizeof(void *) : (size_t)nenv * sizeof(bvm_value));
}

bvm_closure *bvmF_new(bvm_vm *vm, int native, uint32_t idx, bvm_value self, uint16_t nenv) {
  bvm_closure *c;
  uint16_t i;
  if (native) nenv = 0;
  c = (bvm_closure *)bvmA_newobj(vm, BVMV_TCLOSURE, bvmF_size(native, nenv));
  if (c == NULL) return NULL;
  c->gclist = NULL;
  c->self = self;
  c->idx = idx;
  c->nenv = nenv;
  c->native = (uint8_t)(native != 0);
  c->pad = 0;
  if (native) {
    c->fn = vm->natives[idx].fn;
    memcpy(c->env, &vm->natives[idx].ud, sizeof(void *));
  } else {
    c->fn = NULL; /* the whole word, then its code address */
    c->addr = vm->mod != NULL && idx < vm->mod->nfuncs ? vm->mod->funcs[idx].start : 0;
    for (i = 0; i < nenv; i++) c->env[i] = BVMV_NIL;
  }
  return c;
}

bvm_closure *bvmF_rebind(bvm_vm *vm, const bvm_closure *c, bvm_value self) {
  bvm_closure *n = bvmF_new(vm, c->native, c->idx, self, c->nenv);
  if (n == NULL) return NULL;
  if (!c->native) n->addr = c->addr;
  if (c->nenv) memcpy(n->env, c->env, (size_t)c->nenv * sizeof(bvm_value));
  return n;
}

int bvmF_bind_for_table(bvm_vm *vm, bvm_value v, bvm_table *t, bvm_value *out) {
  bvm_closure *c = bvmF_of(v);
  bvm_value tv = bvmH_val(t);
  bvm_closure *n;
  if (c->self == tv) { /* already bound to t: an equal object, reuse it */
    *out = v;
    return BVM_OK;
  }
  n = bvmF_rebind(vm, c, tv);
  if (n == NULL) return BVM_ERR_MEMORY;
  *out = bvmF_val(n);
  return BVM_OK;
}

int32_t bvmF_native_index(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud) {
  uint32_t i;
  bvm_str *s;
  for (i = vm->nnatives; i-- > 0;) {
    if (vm->natives[i].fn == fn && vm->natives[i].ud == ud) return (int32_t)i;
  }
  if (vm->nnatives >= 0x7FFFFFFFu) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "too many natives");
    return -1;
  }
  s = bvmS_intern(vm, name == NULL ? "" : name, name == NULL ? 0 : strlen(name), 1);
  if (s == NULL) return -1;
  if (vm->nnatives == vm->capnatives) {
    uint32_t nc = vm->capnatives == 0 ? 64 : vm->capnatives * 2;
    bvm_native_entry *nn = (bvm_native_entry *)bvmA_realloc(
        vm, vm->natives, sizeof(bvm_native_entry) * vm->capnatives, sizeof(bvm_native_entry) * nc);
    if (nn == NULL) return -1;
    vm->natives = nn;
    vm->capnatives = nc;
  }
  vm->natives[vm->nnatives].fn = fn;
  vm->natives[vm->nnatives].ud = ud;
  vm->natives[vm->nnatives].name = s;
  return (int32_t)vm->nnatives++;
}

bvm_udata *bvmU_new(bvm_vm *vm, void *p) {
  bvm_udata *u = (bvm_udata *)bvmA_newobj(vm, BVMV_TUSERDATA, sizeof(bvm_udata));
  if (u == NULL) return NULL;
  u->p = p;
  return u;
}

/* ------------------------------------------------------------ public */
bvm_value bvm_native(bvm_vm *vm, const char *name, bvm_native_fn fn, void *ud) {
  int32_t i;
  bvm_closure *c;
  if (fn == NULL) {
    bvmE_raise(vm, BVM_ERR_HOST, "native function pointer is NULL");
    return BVMV_NIL;
  }
  i = bvmF_native_index(vm, name, fn, ud);
  if (i < 0) return BVMV_NIL;
  c = bvmF_new(vm, 1, (uint32_t)i, BVMV_NIL, 0);
  return c == NULL ? BVMV_NIL : bvmF_val(c);
}

int bvm_closure_is_native(bvm_value c) { return bvmV_isclosure(c) && bvmF_of(c)->native; }

bvm_value bvm_closure_self(bvm_value c) { return bvmV_isclosure(c) ? bvmF_of(c)->self : BVMV_NIL; }

bvm_value bvm_closure_clone(bvm_vm *vm, bvm_value c) {
  bvm_closure *n;
  if (!bvmV_isclosure(c)) {
    bvmE_type(vm, "closure", c);
    return BVMV_NIL;
  }
  n = bvmF_rebind(vm, bvmF_of(c), bvmF_of(c)->self);
  return n == NULL ? BVMV_NIL : bvmF_val(n);
}

bvm_value bvm_userdata(bvm_vm *vm, void *p) {
  bvm_udata *u = bvmU_new(vm, p);
  return u == NULL ? BVMV_NIL : bvmU_val(u);
}

void *bvm_userdata_ptr(bvm_value u) { return bvmV_isuserdata(u) ? bvmU_of(u)->p : NULL; }

uint32_t bvm_closure_address(bvm_value c) {
  if (!bvmV_isclosure(c)) return 0;
  return bvmF_of(c)->native ? bvmF_of(c)->idx : bvmF_of(c)->addr;
}
