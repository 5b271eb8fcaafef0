/*
 * test_api.c -- checks of the swarm-runtime host API (bvm.h) that a trace
 * cannot show: errors inside bvm_process_in leave the remaining messages
 * queued, bvm_out_* on empty queues, rejection counting, calls on a VM in
 * the error / no-code state, message processing in state DONE.
 *   test_api api/api.bo      (compiled from api/api.bzz; see run.py)
 * Prints "ok N" per passed check or "FAIL ..." and exits 1 on failure.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm.h"

static int failures = 0, checks = 0;
static char logbuf[4096];

static void on_log(void *ud, const char *line, size_t len) {
  size_t n = strlen(logbuf);
  (void)ud;
  if (n + len + 2 < sizeof logbuf) {
    memcpy(logbuf + n, line, len);
    logbuf[n + len] = '|';
    logbuf[n + len + 1] = '\0';
  }
}

static void expect(int cond, const char *what) {
  checks++;
  if (cond) {
    printf("ok %d %s\n", checks, what);
  } else {
    printf("FAIL %d %s (log: %s)\n", checks, what, logbuf);
    failures++;
  }
}

static const uint8_t *bcast(uint8_t v) {
  static uint8_t m[10] = {0x00, 0x03, 0x00, 0x01, 'x', 0x01, 0, 0, 0, 0};
  m[9] = v;
  return m;
}

int main(int argc, char **argv) {
  FILE *f;
  static uint8_t code[1 << 16];
  size_t n;
  char err[256];
  bvm_module *mod;
  bvm_vm *vm, *empty;
  const uint8_t *p;
  if (argc < 2 || (f = fopen(argv[1], "rb")) == NULL) return 2;
  n = fread(code, 1, sizeof code, f);
  fclose(f);
  mod = bvm_module_new(code, n, err, sizeof err);
  if (mod == NULL) return 2;

  /* a VM without code */
  empty = bvm_new(9);
  expect(bvm_out_peek(empty, &p) == 0 && p == NULL, "peek on a fresh VM is empty");
  bvm_out_pop(empty);
  expect(bvm_out_count(empty) == 0 && bvm_msg_rejected(empty) == 0, "fresh VM counts are 0");
  expect(bvm_in_push(empty, 1, bcast(1), 10) == BVM_OK, "push before load is accepted");
  expect(bvm_process_in(empty) == BVM_ERR_STATE, "process_in without code: BVM_ERR_STATE");
  bvm_clear_error(empty);
  expect(bvm_neighbors_reset(empty) == BVM_ERR_STATE, "neighbors_reset without code: BVM_ERR_STATE");
  bvm_free(empty);

  vm = bvm_new(3);
  bvm_set_print(vm, on_log, NULL);
  expect(bvm_load(vm, mod) == BVM_OK && bvm_open_log(vm) == BVM_OK && bvm_execute(vm) == BVM_OK,
         "load and top level");
  expect(bvm_get_state(vm) == BVM_STATE_DONE, "state DONE after the top level");
  /* processing in state DONE works (no listener yet: dropped) */
  bvm_in_push(vm, 5, bcast(7), 10);
  expect(bvm_process_in(vm) == BVM_OK && logbuf[0] == '\0', "DONE VM processes messages");
  expect(bvm_call_name(vm, "init", 0, NULL, NULL) == BVM_OK, "init");
  /* 1 2 3 from sender 5: handled 3, 2 (fails); 1 stays queued */
  bvm_in_push(vm, 5, bcast(1), 10);
  bvm_in_push(vm, 5, bcast(2), 10);
  bvm_in_push(vm, 5, bcast(3), 10);
  bvm_in_push(vm, 5, bcast(3), 9); /* truncated: rejected when reached */
  expect(bvm_process_in(vm) != BVM_OK && bvm_get_state(vm) == BVM_STATE_ERROR,
         "listener error stops processing");
  expect(strcmp(logbuf, "x=3 from 5|x=2 from 5|") == 0, "newest first, stopped after the failure");
  expect(bvm_msg_rejected(vm) == 1, "the truncated message was rejected first");
  expect(strcmp(bvm_error_message(vm), "type mismatch: expected closure, got nil ('nothing' is not defined)") == 0,
         "listener error message");
  expect(bvm_process_in(vm) != BVM_OK, "process_in on an errored VM fails");
  expect(bvm_process_out(vm) != BVM_OK, "process_out on an errored VM fails");
  bvm_clear_error(vm);
  logbuf[0] = '\0';
  expect(bvm_process_in(vm) == BVM_OK && strcmp(logbuf, "x=1 from 5|") == 0,
         "the remaining message is handled after clearing the error");
  logbuf[0] = '\0';
  expect(bvm_process_in(vm) == BVM_OK && logbuf[0] == '\0', "queue is empty afterwards");
  /* outgoing: the JOIN/LEAVE of init? g was never joined: nothing queued */
  expect(bvm_out_count(vm) == 0, "nothing queued");
  {
    int k;
    for (k = 0; k < 9; k++) bvm_process_out(vm);
    expect(bvm_out_count(vm) == 0, "no LIST before the 10th process_out");
    bvm_process_out(vm);
    expect(bvm_out_count(vm) == 1 && bvm_out_peek(vm, &p) == 3 && p[0] == 1 && p[1] == 0 &&
               p[2] == 0,
           "10th process_out queues an empty LIST (a swarm is known)");
    bvm_out_pop(vm);
    expect(bvm_out_count(vm) == 0 && bvm_out_peek(vm, &p) == 0, "popped");
  }
  /* garbage of every length is rejected */
  {
    uint8_t junk[64];
    size_t k;
    uint64_t before = bvm_msg_rejected(vm);
    for (k = 0; k < sizeof junk; k++) junk[k] = (uint8_t)(0xA5 ^ k);
    for (k = 0; k < sizeof junk; k++) bvm_in_push(vm, (uint16_t)k, junk, k);
    expect(bvm_process_in(vm) == BVM_OK, "garbage processed without error");
    expect(bvm_msg_rejected(vm) - before == sizeof junk, "every garbage message rejected");
  }
  bvm_free(vm);
  bvm_module_release(mod);
  printf("%d/%d checks passed\n", checks - failures, checks);
  return failures ? 1 : 0;
}
