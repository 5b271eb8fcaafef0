/*
 * lib_log.c -- the host-provided `log` of upstream's runner, registered by
 * bvm_open_log(): its arguments formatted by bvm_format_value,
 * concatenated without separator, handed as one line to the print callback
 * of bvm_set_print (default: the line and "\n" to stdout).
 */
#include <stdio.h>

#include "bvm_int.h"
#include "lib.h"

static int n_log(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  int rc = BVM_OK;
  int i;
  lib_buf b;
  (void)ud; (void)self;
  lib_buf_init(&b, vm);
  for (i = 0; i < argc && rc == BVM_OK; i++) rc = lib_buf_add_value(&b, argv[i]);
  if (rc == BVM_OK) {
    if (vm->print != NULL) {
      vm->print(vm->print_ud, b.data, b.len);
    } else {
      fwrite(b.data, 1, b.len, stdout);
      fputc('\n', stdout);
    }
  }
  lib_buf_free(&b);
  *ret = bvm_nil();
  return rc;
}

int bvm_open_log(bvm_vm *vm) { return bvm_register(vm, "log", n_log, NULL); }
