/*
 * fuzz_module.c -- feed arbitrary bytes to the module loader/verifier and
 * run whatever verifies (top level, then init/step), with an instruction
 * budget, a memory cap and a small call depth.
 *
 * With clang (-DBVM_LIBFUZZER) this is a libFuzzer target.  Otherwise it is
 * a plain driver:
 *   fuzz_module FILE...                  run each file once
 *   fuzz_module -m ITERS SEED FILE...    run ITERS random mutations of each file
 * It prints a summary (how many mutants loaded / ran / failed cleanly).  With
 * FUZZ_TRACE=1 in the environment it also prints one line per module that
 * loaded (result, error offset, instruction count, hash of the log output,
 * message), to compare two builds of the VM on the same inputs.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm.h"

static uint64_t trace_hash = 1469598103934665603ull;
static int trace = 0;

static int n_log(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  char buf[64];
  int i, k;
  (void)ud;
  (void)self;
  (void)ret;
  for (i = 0; i < argc; i++) {
    int n = bvm_format_value(vm, argv[i], buf, sizeof buf);
    /* closure/userdata addresses differ between builds: hash the type only */
    if (bvm_typeof(argv[i]) == BVM_TCLOSURE || bvm_typeof(argv[i]) == BVM_TUSERDATA) n = 0;
    for (k = 0; k < n && k < (int)sizeof buf - 1; k++) trace_hash = (trace_hash ^ (uint8_t)buf[k]) * 1099511628211ull;
    trace_hash = (trace_hash ^ (uint64_t)bvm_typeof(argv[i])) * 1099511628211ull;
  }
  return 0;
}

static unsigned long loaded = 0, ran_ok = 0, ran_err = 0;

static int run_one(const uint8_t *data, size_t size) {
  char err[256];
  bvm_module *m = bvm_module_new(data, size, err, sizeof err);
  bvm_vm *vm;
  if (m == NULL) return 0;
  loaded++;
  if (getenv("FUZZ_DUMP") != NULL && strtoul(getenv("FUZZ_DUMP"), NULL, 10) == loaded) {
    FILE *f = fopen("fuzz_dump.bo", "wb");
    if (f != NULL) {
      fwrite(data, 1, size, f);
      fclose(f);
    }
  }
  vm = bvm_new(1);
  if (vm != NULL) {
    int rc;
    bvm_set_budget(vm, 20000);
    bvm_set_memory_limit(vm, 8u << 20);
    bvm_set_max_depth(vm, 100);
    rc = bvm_load(vm, m);
    if (rc == BVM_OK) rc = bvm_register(vm, "log", n_log, NULL);
    if (rc == BVM_OK) { /* deterministic random numbers (runs must be comparable) */
      bvm_value rng = bvm_table_get_field(vm, bvm_get_global(vm, "math"), "rng");
      bvm_value seed = bvm_table_get_field(vm, rng, "setseed"), one = bvm_int(1);
      if (bvm_typeof(seed) == BVM_TCLOSURE) rc = bvm_call(vm, seed, 1, &one, NULL);
    }
    if (rc == BVM_OK) rc = bvm_execute(vm);
    if (rc == BVM_OK) {
      bvm_value a[2];
      a[0] = bvm_int(1);
      a[1] = bvm_nil();
      (void)bvm_call_name(vm, "init", 0, NULL, NULL);
      bvm_clear_error(vm);
      (void)bvm_call_name(vm, "step", 2, a, NULL);
      bvm_clear_error(vm);
      bvm_gc(vm);
    }
    if (trace)
      printf("%d %lld %llu %016llx %s\n", rc, (long long)bvm_error_offset(vm),
             (unsigned long long)bvm_instructions_executed(vm), (unsigned long long)trace_hash,
             bvm_error_message(vm));
    trace_hash = 1469598103934665603ull;
    if (rc == BVM_OK)
      ran_ok++;
    else {
      const char *file;
      uint32_t line, col;
      (void)bvm_error_position(vm, &file, &line, &col);
      (void)bvm_error_message(vm);
      ran_err++;
    }
    bvm_free(vm);
  }
  bvm_module_release(m);
  return 0;
}

#ifdef BVM_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return run_one(data, size); }
#else

static uint64_t rng_state;
static uint32_t rnd(void) {
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return (uint32_t)(rng_state >> 11);
}

static uint8_t *read_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  uint8_t *buf;
  long n;
  if (f == NULL) return NULL;
  fseek(f, 0, SEEK_END);
  n = ftell(f);
  fseek(f, 0, SEEK_SET);
  if (n < 0) {
    fclose(f);
    return NULL;
  }
  buf = (uint8_t *)malloc((size_t)n + 1);
  if (buf == NULL || fread(buf, 1, (size_t)n, f) != (size_t)n) {
    free(buf);
    fclose(f);
    return NULL;
  }
  fclose(f);
  *len = (size_t)n;
  return buf;
}

/* Offset and size of the code section (to aim mutations at instructions). */
static int code_range(const uint8_t *b, size_t len, size_t *off, size_t *n) {
  size_t p = 40;
  uint32_t i, ns, nc, nf, nh, ncode;
  if (len < 40) return 0;
#define U32(q) ((uint32_t)b[q] | ((uint32_t)b[(q) + 1] << 8) | ((uint32_t)b[(q) + 2] << 16) | ((uint32_t)b[(q) + 3] << 24))
  ns = U32(8);
  nc = U32(12);
  nf = U32(16);
  nh = U32(20);
  ncode = U32(24);
  for (i = 0; i < ns; i++) {
    if (p + 4 > len) return 0;
    p += 4 + U32(p);
  }
  p += (size_t)nc * 8 + (size_t)nf * 24 + (size_t)nh * 8;
  if (p + (size_t)ncode * 4 > len) return 0;
  *off = p;
  *n = ncode;
  return 1;
#undef U32
}

static void mutate(uint8_t *b, size_t *len, size_t cap) {
  size_t coff, ncode;
  int k, times = 1 + (int)(rnd() % 4);
  for (k = 0; k < times; k++) {
    uint32_t kind = rnd() % 8;
    if (*len == 0) return;
    if (kind <= 3 && code_range(b, *len, &coff, &ncode) && ncode > 0) {
      size_t w = coff + 4 * (rnd() % ncode);
      switch (kind) {
        case 0: b[w] = (uint8_t)(rnd() % 48); break;         /* another opcode */
        case 1: b[w + 1] = (uint8_t)(b[w + 1] + (rnd() % 5) - 2); break; /* nearby arg */
        case 2: b[w + 1 + rnd() % 3] = (uint8_t)rnd(); break;
        default: { /* swap two words */
          size_t v = coff + 4 * (rnd() % ncode);
          uint8_t t[4];
          memcpy(t, b + w, 4);
          memcpy(b + w, b + v, 4);
          memcpy(b + v, t, 4);
        }
      }
    } else if (kind == 4) {
      *len = rnd() % (*len + 1); /* truncate */
    } else if (kind == 5 && *len < cap) {
      size_t at = rnd() % (*len + 1);
      memmove(b + at + 1, b + at, *len - at);
      b[at] = (uint8_t)rnd();
      (*len)++;
    } else {
      size_t at = rnd() % *len;
      b[at] ^= (uint8_t)(1u << (rnd() % 8));
    }
  }
}

int main(int argc, char **argv) {
  int i = 1;
  long iters = 0;
  trace = getenv("FUZZ_TRACE") != NULL;
  if (argc > 3 && strcmp(argv[1], "-m") == 0) {
    iters = strtol(argv[2], NULL, 10);
    rng_state = strtoull(argv[3], NULL, 10) * 2654435761u + 88172645463325252ull;
    i = 4;
  }
  for (; i < argc; i++) {
    size_t len;
    uint8_t *orig = read_file(argv[i], &len);
    long it;
    if (orig == NULL) {
      fprintf(stderr, "cannot read %s\n", argv[i]);
      return 2;
    }
    run_one(orig, len);
    for (it = 0; it < iters; it++) {
      size_t cap = len + 64, l = len;
      uint8_t *b = (uint8_t *)malloc(cap);
      if (b == NULL) break;
      memcpy(b, orig, len);
      mutate(b, &l, cap);
      run_one(b, l);
      free(b);
    }
    free(orig);
  }
  printf("fuzz_module: %lu loaded, %lu ran to the end, %lu stopped with an error\n", loaded,
         ran_ok, ran_err);
  return 0;
}
#endif
