/*
 * bvmrun.c -- run a compiled Buzz module like the reference runner:
 *
 *   bvmrun [-q] [-b BUDGET] [-m MEMLIMIT] [-d DEPTH] [-c FUNC [-n TIMES]] file.bo
 *
 * Robot id 1; registers `log`; runs the top level (then FUNC TIMES times if
 * -c is given).  On success prints "file.bo: execution terminated correctly"
 * and an empty line (unless -q); on a runtime error prints
 * "file.bo: execution terminated abnormally at FILE:LINE:COL : MESSAGE" and
 * an empty line on stderr and exits 1.  -v prints instruction and memory
 * counts on stderr.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm.h"

static unsigned char *read_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  unsigned char *buf = NULL;
  size_t cap = 0, n = 0;
  if (f == NULL) return NULL;
  for (;;) {
    size_t r;
    if (n == cap) {
      unsigned char *nb;
      cap = cap ? cap * 2 : 65536;
      nb = (unsigned char *)realloc(buf, cap);
      if (nb == NULL) {
        free(buf);
        fclose(f);
        return NULL;
      }
      buf = nb;
    }
    r = fread(buf + n, 1, cap - n, f);
    n += r;
    if (r == 0) break;
  }
  fclose(f);
  *len = n;
  return buf;
}

static void report(bvm_vm *vm, const char *name) {
  const char *file;
  uint32_t line, col;
  if (bvm_error_position(vm, &file, &line, &col))
    fprintf(stderr, "%s: execution terminated abnormally at %s:%u:%u : %s\n\n", name, file,
            (unsigned)line, (unsigned)col, bvm_error_message(vm));
  else
    fprintf(stderr, "%s: execution terminated abnormally at bytecode offset %lld: %s\n\n", name,
            (long long)bvm_error_offset(vm), bvm_error_message(vm));
}

int main(int argc, char **argv) {
  int i, quiet = 0, verbose = 0;
  unsigned long long budget = 0, memlimit = 0, depth = 0;
  long times = 1;
  const char *func = NULL, *path = NULL;
  unsigned char *buf;
  size_t len;
  char err[512];
  bvm_module *m;
  bvm_vm *vm;
  int rc;
  for (i = 1; i < argc; i++) {
    if (strcmp(argv[i], "-q") == 0)
      quiet = 1;
    else if (strcmp(argv[i], "-v") == 0)
      verbose = 1;
    else if (strcmp(argv[i], "-b") == 0 && i + 1 < argc)
      budget = strtoull(argv[++i], NULL, 10);
    else if (strcmp(argv[i], "-m") == 0 && i + 1 < argc)
      memlimit = strtoull(argv[++i], NULL, 10);
    else if (strcmp(argv[i], "-d") == 0 && i + 1 < argc)
      depth = strtoull(argv[++i], NULL, 10);
    else if (strcmp(argv[i], "-c") == 0 && i + 1 < argc)
      func = argv[++i];
    else if (strcmp(argv[i], "-n") == 0 && i + 1 < argc)
      times = strtol(argv[++i], NULL, 10);
    else if (path == NULL && argv[i][0] != '-')
      path = argv[i];
    else {
      fprintf(stderr, "usage: bvmrun [-q] [-v] [-b budget] [-m memlimit] [-d depth] [-c func [-n times]] file.bo\n");
      return 2;
    }
  }
  if (path == NULL) {
    fprintf(stderr, "usage: bvmrun [-q] [-v] [-b budget] [-m memlimit] [-d depth] [-c func [-n times]] file.bo\n");
    return 2;
  }
  buf = read_file(path, &len);
  if (buf == NULL) {
    fprintf(stderr, "%s: cannot read file\n", path);
    return 2;
  }
  m = bvm_module_new(buf, len, err, sizeof err);
  free(buf);
  if (m == NULL) {
    fprintf(stderr, "%s: invalid bytecode: %s\n", path, err);
    return 1;
  }
  vm = bvm_new(1);
  if (vm == NULL) {
    bvm_module_release(m);
    fprintf(stderr, "%s: out of memory\n", path);
    return 1;
  }
  if (budget) bvm_set_budget(vm, budget);
  if (memlimit) bvm_set_memory_limit(vm, (size_t)memlimit);
  if (depth) bvm_set_max_depth(vm, (uint32_t)depth);
  rc = bvm_load(vm, m);
  bvm_module_release(m);
  if (rc == BVM_OK) rc = bvm_open_log(vm);
  if (rc == BVM_OK) rc = bvm_execute(vm);
  if (rc == BVM_OK && func != NULL) {
    long k;
    for (k = 0; k < times && rc == BVM_OK; k++) rc = bvm_call_name(vm, func, 0, NULL, NULL);
  }
  if (verbose)
    fprintf(stderr, "instructions: %llu, memory: %zu bytes\n",
            (unsigned long long)bvm_instructions_executed(vm), bvm_memory_used(vm));
  if (rc != BVM_OK) {
    report(vm, path);
    bvm_free(vm);
    return 1;
  }
  if (!quiet) printf("%s: execution terminated correctly\n\n", path);
  bvm_free(vm);
  return 0;
}
