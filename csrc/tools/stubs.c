/*
 * stubs.c -- weak fallbacks for parts of the VM written separately (the
 * standard library, the swarm runtime), so the core's tools link while
 * those parts are missing.  Linked with --whole-archive libbvm.a: a strong
 * definition in the library always wins.
 */
#include "bvm_int.h"

#if defined(__GNUC__)
#define WEAK __attribute__((weak))
#else
#define WEAK
#endif

WEAK int bvm_lib_open(bvm_vm *vm) {
  (void)vm;
  return BVM_OK;
}
WEAK int bvm_lib_open_neighbors(bvm_vm *vm);
WEAK int bvm_lib_open_neighbors(bvm_vm *vm) {
  (void)vm;
  return BVM_OK;
}
WEAK int bvm_lib_open_stigmergy(bvm_vm *vm);
WEAK int bvm_lib_open_stigmergy(bvm_vm *vm) {
  (void)vm;
  return BVM_OK;
}
WEAK int bvm_lib_open_swarm(bvm_vm *vm);
WEAK int bvm_lib_open_swarm(bvm_vm *vm) {
  (void)vm;
  return BVM_OK;
}
