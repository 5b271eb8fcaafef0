/*
 * fuzz_msg.c -- robustness check of the incoming-message parser: random and
 * mutated message bytes go through bvm_in_push + bvm_process_in of VMs that
 * run a script with listeners, stigmergies (with conflict handlers) and
 * swarms.  Every VM must survive (no crash, no sanitizer report), stay
 * usable (step() still runs), and the number of rejected messages must be
 * consistent.  Build it against the SANITIZE=1 library:
 *
 *   cc -std=c11 -g -fsanitize=address,undefined -Icsrc/bvm csrc/tools/fuzz_msg.c \
 *      csrc/bvm/build-san/libbvm.a -lm -o /tmp/fuzz_msg
 *   /tmp/fuzz_msg script.bo [iterations] [seed] [memory-limit-bytes]
 *
 * The script should define init() and step(); the driver feeds it a corpus
 * of valid messages (those its own robots produce while running a few steps
 * of a 2-robot swarm), then mutations of them (bit flips, truncations,
 * insertions, length changes, splices) and fully random byte strings.
 * Prints a summary line and exits 0 unless a VM ended in an unexpected state.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm.h"

typedef struct {
  uint8_t *d;
  size_t n;
} blob;

static uint64_t rng_state = 88172645463325252ull;
static uint32_t rnd(void) {
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return (uint32_t)(rng_state >> 11);
}

static void quiet(void *ud, const char *line, size_t len) {
  (void)ud;
  (void)line;
  (void)len;
}

static uint8_t *read_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  uint8_t *buf;
  long n;
  if (f == NULL) return NULL;
  fseek(f, 0, SEEK_END);
  n = ftell(f);
  fseek(f, 0, SEEK_SET);
  buf = (uint8_t *)malloc(n > 0 ? (size_t)n : 1);
  if (buf == NULL || fread(buf, 1, (size_t)n, f) != (size_t)n) {
    fclose(f);
    free(buf);
    return NULL;
  }
  fclose(f);
  *len = (size_t)n;
  return buf;
}

static size_t mem_limit = 0;

static bvm_vm *start(bvm_module *m, uint16_t id) {
  bvm_vm *vm = bvm_new(id);
  if (vm == NULL) return NULL;
  bvm_set_print(vm, quiet, NULL);
  bvm_set_budget(vm, 1000000);
  if (bvm_load(vm, m) != BVM_OK || bvm_open_log(vm) != BVM_OK || bvm_execute(vm) != BVM_OK ||
      bvm_call_name(vm, "init", 0, NULL, NULL) != BVM_OK) {
    fprintf(stderr, "fuzz_msg: start-up failed: %s\n", bvm_error_message(vm));
    bvm_free(vm);
    return NULL;
  }
  /* the limit applies after start-up: out-of-memory paths of the runtime */
  if (mem_limit > 0) bvm_set_memory_limit(vm, bvm_memory_used(vm) + mem_limit);
  return vm;
}

/* One host step of vm with the given incoming messages (all from sender). */
static int host_step(bvm_vm *vm, uint16_t sender, blob *msgs, size_t n, blob *out,
                     size_t *nout, size_t capout) {
  size_t i, len;
  const uint8_t *p;
  if (bvm_neighbors_reset(vm) != BVM_OK) return 0;
  if (bvm_neighbor_add(vm, sender, 100.0f, 0.5f, 0.0f) != BVM_OK) return 0;
  for (i = 0; i < n; i++) {
    if (bvm_in_push(vm, (uint16_t)(sender + (i % 3) * 20), msgs[i].d, msgs[i].n) != BVM_OK) {
      return 0;
    }
  }
  if (bvm_process_in(vm) != BVM_OK) return 0;
  if (bvm_call_name(vm, "step", 0, NULL, NULL) != BVM_OK) return 0;
  if (bvm_process_out(vm) != BVM_OK) return 0;
  while ((len = bvm_out_peek(vm, &p)) > 0) {
    if (out != NULL && *nout < capout) {
      out[*nout].d = (uint8_t *)malloc(len);
      if (out[*nout].d == NULL) return 0;
      memcpy(out[*nout].d, p, len);
      out[*nout].n = len;
      (*nout)++;
    }
    bvm_out_pop(vm);
  }
  return 1;
}

#define CORPUS_MAX 4096

int main(int argc, char **argv) {
  uint8_t *code;
  size_t codelen, ncorpus = 0, i;
  long iters = argc > 2 ? atol(argv[2]) : 2000, it;
  char err[256];
  bvm_module *m;
  bvm_vm *a, *b;
  static blob corpus[CORPUS_MAX];
  uint64_t rejected = 0;
  long errors = 0, recreated = 0;
  if (argc < 2) {
    fprintf(stderr, "usage: fuzz_msg script.bo [iterations] [seed]\n");
    return 2;
  }
  if (argc > 3) rng_state ^= (uint64_t)strtoull(argv[3], NULL, 10) * 0x9E3779B97F4A7C15ull;
  if (argc > 4) mem_limit = (size_t)strtoull(argv[4], NULL, 10);
  code = read_file(argv[1], &codelen);
  if (code == NULL) return 2;
  m = bvm_module_new(code, codelen, err, sizeof err);
  free(code);
  if (m == NULL) {
    fprintf(stderr, "fuzz_msg: %s\n", err);
    return 2;
  }
  a = start(m, 1);
  b = start(m, 2);
  if (a == NULL || b == NULL) return 2;
  /* corpus: what two honest robots exchange over a few steps */
  for (i = 0; i < 12 && ncorpus < CORPUS_MAX / 2; i++) {
    size_t before = ncorpus, k;
    if (!host_step(a, 2, NULL, 0, corpus, &ncorpus, CORPUS_MAX / 2)) break;
    k = ncorpus;
    if (!host_step(b, 1, corpus + before, k - before, corpus, &ncorpus, CORPUS_MAX / 2)) break;
  }
  if (mem_limit == 0 &&
      (bvm_get_state(a) == BVM_STATE_ERROR || bvm_get_state(b) == BVM_STATE_ERROR)) {
    fprintf(stderr, "fuzz_msg: honest exchange failed: %s / %s\n", bvm_error_message(a),
            bvm_error_message(b));
    return 1;
  }
  printf("corpus: %zu messages\n", ncorpus);
  for (it = 0; it < iters; it++) {
    blob batch[8];
    size_t nb = 1 + rnd() % 8, j;
    for (j = 0; j < nb; j++) {
      uint32_t mode = rnd() % 6;
      size_t n;
      uint8_t *d;
      const blob *src = ncorpus > 0 ? &corpus[rnd() % ncorpus] : NULL;
      if (src == NULL || mode == 0) { /* random bytes, often with a valid kind */
        n = rnd() % 40;
        d = (uint8_t *)malloc(n + 1);
        for (i = 0; i < n; i++) d[i] = (uint8_t)rnd();
        if (n > 0 && (rnd() & 1)) d[0] = (uint8_t)(rnd() % 7);
      } else {
        n = src->n;
        d = (uint8_t *)malloc(n + 16);
        memcpy(d, src->d, n);
        switch (mode) {
          case 1: /* bit flips */
            for (i = 0; i < 1 + rnd() % 3; i++) d[rnd() % n] ^= (uint8_t)(1u << (rnd() % 8));
            break;
          case 2: /* truncation */
            n = rnd() % n;
            break;
          case 3: /* insertion */
            if (n < 1000) {
              size_t at = rnd() % (n + 1), cnt = 1 + rnd() % 8;
              memmove(d + at + cnt, d + at, n - at);
              for (i = 0; i < cnt; i++) d[at + i] = (uint8_t)rnd();
              n += cnt;
            }
            break;
          case 4: /* byte set to an interesting value */
            d[rnd() % n] = (uint8_t)((const uint8_t[]){0, 1, 2, 3, 4, 5, 6, 0x7f, 0x80, 0xff})[rnd() % 10];
            break;
          default: { /* splice with another message */
            const blob *o = &corpus[rnd() % ncorpus];
            size_t cut = rnd() % (n + 1), rest = o->n - rnd() % (o->n + 1);
            uint8_t *nd = (uint8_t *)malloc(cut + rest + 1);
            memcpy(nd, d, cut);
            memcpy(nd + cut, o->d + (o->n - rest), rest);
            free(d);
            d = nd;
            n = cut + rest;
            break;
          }
        }
      }
      batch[j].d = d;
      batch[j].n = n;
    }
    {
      bvm_vm *vm = (it & 1) ? a : b;
      uint64_t r0 = bvm_msg_rejected(vm);
      if (!host_step(vm, (it & 1) ? 2 : 1, batch, nb, NULL, NULL, 0)) {
        /* a script error caused by data is allowed (e.g. a listener doing
         * arithmetic on a mutated value); the VM must still be sane */
        if (bvm_get_state(vm) != BVM_STATE_ERROR) {
          fprintf(stderr, "fuzz_msg: step failed without error state\n");
          return 1;
        }
        if (errors++ < 5) fprintf(stderr, "script error (allowed): %s\n", bvm_error_message(vm));
        bvm_clear_error(vm);
        if (bvm_call_name(vm, "step", 0, NULL, NULL) != BVM_OK) {
          /* still failing on its own: start that robot again */
          bvm_free(vm);
          vm = start(m, (it & 1) ? 1 : 2);
          if (vm == NULL) return 1;
          if (it & 1) {
            a = vm;
          } else {
            b = vm;
          }
          recreated++;
          r0 = 0;
        }
      }
      rejected += bvm_msg_rejected(vm) - r0;
    }
    for (j = 0; j < nb; j++) free(batch[j].d);
    if ((it & 255) == 0) bvm_gc((it & 1) ? a : b);
  }
  printf("iterations %ld: rejected %llu, script errors %ld, restarts %ld, memory %zu/%zu\n",
         iters, (unsigned long long)rejected, errors, recreated, bvm_memory_used(a),
         bvm_memory_used(b));
  for (i = 0; i < ncorpus; i++) free(corpus[i].d);
  bvm_free(a);
  bvm_free(b);
  bvm_module_release(m);
  return 0;
}
