/*
 * swarm_core.c -- the only part of the swarm runtime that needs the core's
 * internals (bvm_int.h):
 *  - closures in messages (type byte 5): the captured
 *    record size of a closure, making a closure from a code address or a
 *    native index;
 *  - a table entry holding nil, for neighbors.map (NEIGHBORS-MAP-NIL reproduced: nil
 *    results are entries, counted by count());
 *  - the collection check at the host entry bvm_process_in;
 *  - filling neighbors.poses in one go (bvm_neighbors_set);
 *  - the decoder's strings and table stores, without the public API's
 *    checks it has already made.
 */
#include "bvm_int.h"
#include "lib.h"
#include "msg.h"

int sw_closure_wire(bvm_vm *vm, bvm_value c, uint8_t *kind, uint32_t *addr) {
  const bvm_closure *cl = bvmF_of(c);
  if (cl->native) {
    *kind = 0;
    *addr = cl->idx;
    return 1;
  }
  if (cl->nenv != 0) return 0;
  if (vm->mod == NULL || cl->idx >= vm->mod->nfuncs) return -1;
  *kind = 1;
  *addr = vm->mod->funcs[cl->idx].start;
  return 1;
}

int sw_closure_from_wire(bvm_vm *vm, uint8_t kind, uint32_t addr, bvm_value *out) {
  bvm_closure *c;
  if (kind == 0) {
    if (addr >= vm->nnatives) return 0;
    c = bvmF_new(vm, 1, addr, BVMV_NIL, 0);
  } else if (kind == 1) {
    const bvm_module *m = vm->mod;
    uint32_t f;
    if (m == NULL) return 0;
    /* function 0 (the top level) is never a closure value */
    for (f = 1; f < m->nfuncs; f++) {
      if (m->funcs[f].start == addr) break;
    }
    if (f >= m->nfuncs || m->funcs[f].ncaptured != 1) return 0;
    c = bvmF_new(vm, 0, f, BVMV_NIL, 0);
  } else {
    return 0;
  }
  if (c == NULL) return -1;
  *out = bvmF_val(c);
  return 1;
}

int sw_table_put_keepnil(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v) {
  bvm_table *h;
  int32_t idx = -1;
  int rc;
  if (!bvmV_isnil(v) || !bvmV_istable(t)) return bvm_table_put(vm, t, k, v);
  h = bvmH_of(t);
  if (!bvmH_checkkey(vm, k)) return sw_fail(vm);
  /* store a placeholder to create (or move) the entry, then make it nil */
  rc = bvmH_set_idx(vm, h, k, bvmV_mkint(0), &idx);
  if (rc != BVM_OK) return rc;
  if (idx >= 0) h->node[idx].val = BVMV_NIL;
  return BVM_OK;
}

void sw_gc_check(bvm_vm *vm) { bvmG_hostcheck(vm); }

int sw_poses_fill(bvm_vm *vm, bvm_value poses, uint32_t n, const uint16_t *ids,
                  const float *dist, const float *azi, const float *ele, bvm_value nd,
                  bvm_value na, bvm_value ne) {
  bvm_table *p = bvmH_of(poses);
  uint32_t i;
  for (i = 0; i < n; i++) {
    bvm_table *e = bvmH_new_cap(vm, 3);
    if (e == NULL) return sw_fail(vm);
    if (bvmH_set(vm, p, bvmV_mkint((int32_t)ids[i]), bvmH_val(e)) != BVM_OK ||
        bvmH_set(vm, e, nd, bvmV_mkfloat(dist[i])) != BVM_OK ||
        bvmH_set(vm, e, na, bvmV_mkfloat(azi[i])) != BVM_OK ||
        bvmH_set(vm, e, ne, bvmV_mkfloat(ele[i])) != BVM_OK)
      return sw_fail(vm);
  }
  return BVM_OK;
}

bvm_value sw_string_wire(bvm_vm *vm, const char *p, size_t len) {
  return bvmS_intern_nonul(vm, p, len);
}

int sw_table_put_wire(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v) {
  if (bvmV_isclosure(v)) return bvm_table_put(vm, t, k, v);
  return bvmH_set(vm, bvmH_of(t), k, v);
}
