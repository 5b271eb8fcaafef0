/*
 * mem.c -- the accounted allocator of a VM.
 */
#include <stdlib.h>

#include "bvm_int.h"

void *bvmA_realloc(bvm_vm *vm, void *p, size_t osize, size_t nsize) {
  void *np;
  if (nsize == 0) {
    if (p != NULL) {
      vm->alloc(vm->alloc_ud, p, osize, 0);
      vm->mem_used -= osize;
    }
    return NULL;
  }
  if (nsize > osize && vm->mem_limit != 0 &&
      (nsize - osize > vm->mem_limit || vm->mem_used > vm->mem_limit - (nsize - osize))) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "memory limit of %zu bytes exceeded", vm->mem_limit);
    return NULL;
  }
  np = vm->alloc(vm->alloc_ud, p, osize, nsize);
  if (np == NULL) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "allocation of %zu bytes failed", nsize);
    return NULL;
  }
  vm->mem_used = vm->mem_used - osize + nsize;
  return np;
}

bvm_gcobj *bvmA_newobj(bvm_vm *vm, unsigned tt, size_t size) {
  bvm_gcobj *o = (bvm_gcobj *)bvmA_realloc(vm, NULL, 0, size);
  if (o == NULL) return NULL;
  o->tt = (uint8_t)tt;
  o->flags = 0;
  o->pad16 = 0;
  o->pad32 = 0;
  o->gcnext = vm->allgc;
  vm->allgc = o;
  return o;
}

void *bvm_alloc(bvm_vm *vm, void *ptr, size_t osize, size_t nsize) {
  return bvmA_realloc(vm, ptr, osize, nsize);
}
