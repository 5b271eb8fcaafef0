/*
 * lib_open.c -- bvm_lib_open(): creates the built-in globals in the
 * registration order of upstream's runtime names; the library's per-VM state
 * (extension slot BVM_EXT_LIB) and small helpers shared by lib_*.c.
 */
#include <string.h>
#include <time.h>

#include "bvm_int.h"
#include "lib.h"

/* ------------------------------------------------------------ state */

static void lib_mark(bvm_vm *vm, void *p) {
  lib_state *st = (lib_state *)p;
  uint32_t i;
  const lib_roots *r;
  bvm_mark(vm, st->io_table);
  for (r = st->roots; r != NULL; r = r->prev) {
    for (i = 0; i < r->n; i++) bvm_mark(vm, r->vals[i]);
  }
}

static void lib_destroy(bvm_vm *vm, void *p) {
  lib_state *st = (lib_state *)p;
  lib_io_destroy(vm, st);
  if (st->mt != NULL) bvm_alloc(vm, st->mt, sizeof(uint32_t) * LIB_MT_N, 0);
  bvm_alloc(vm, st, sizeof(lib_state), 0);
}

static const bvm_ext_ops lib_ops = {lib_mark, lib_destroy};

lib_state *lib_get(bvm_vm *vm) { return (lib_state *)bvm_ext_get(vm, BVM_EXT_LIB); }

static int lib_state_new(bvm_vm *vm) {
  lib_state *st;
  int rc;
  if (lib_get(vm) != NULL) return BVM_OK;
  st = (lib_state *)bvm_alloc(vm, NULL, 0, sizeof(lib_state));
  if (st == NULL) return BVM_ERR_MEMORY;
  memset(st, 0, sizeof(*st));
  st->mt = NULL;
  st->mt_index = LIB_MT_N + 1;
  st->seed = (uint32_t)time(NULL); /* seeded from the clock, as upstream */
  st->files = NULL;
  st->next_file_id = 1;
  st->io_table = bvm_nil();
  st->roots = NULL;
  rc = bvm_ext_set(vm, BVM_EXT_LIB, st, &lib_ops);
  if (rc != BVM_OK) {
    bvm_alloc(vm, st, sizeof(lib_state), 0);
    return rc;
  }
  return BVM_OK;
}

/* ------------------------------------------------------------ roots */

void lib_roots_push(bvm_vm *vm, lib_roots *r, bvm_value *vals, uint32_t n) {
  lib_state *st = lib_get(vm);
  r->vals = vals;
  r->n = n;
  r->prev = NULL;
  if (st != NULL) {
    r->prev = st->roots;
    st->roots = r;
  }
}

void lib_roots_pop(bvm_vm *vm, lib_roots *r) {
  lib_state *st = lib_get(vm);
  if (st != NULL && st->roots == r) st->roots = r->prev;
}

/* ------------------------------------------------------------ names */

bvm_value lib_name(bvm_vm *vm, const char *name) {
  /* runtime names are permanent: their identifiers never change */
  const void *str = (const void *)bvmS_intern(vm, name, strlen(name), 1);
  return str == NULL ? bvm_nil() : bvmV_mkptr(str, BVMV_TSTRING);
}

int lib_names(bvm_vm *vm, const char *const *names) {
  for (; *names != NULL; names++) {
    if (bvm_typeof(lib_name(vm, *names)) != BVM_TSTRING) {
      return bvm_error_code(vm) != BVM_OK ? (int)bvm_error_code(vm) : BVM_ERR_MEMORY;
    }
  }
  return BVM_OK;
}

int lib_put_native(bvm_vm *vm, bvm_value t, const char *field, bvm_native_fn fn) {
  bvm_value c = bvm_native(vm, field, fn, NULL);
  if (bvm_typeof(c) != BVM_TCLOSURE) {
    return bvm_error_code(vm) != BVM_OK ? (int)bvm_error_code(vm) : BVM_ERR_MEMORY;
  }
  return bvm_table_put_field(vm, t, field, c);
}

/* ------------------------------------------------------- arg checks */

int lib_argc_exact(bvm_vm *vm, int argc, int n) {
  if (argc == n) return BVM_OK;
  return bvm_raise(vm, BVM_ERR_LNUM, "expected %d parameters, got %d", n, argc);
}

int lib_type_err(bvm_vm *vm, const char *expected, bvm_value got) {
  return bvm_raise(vm, BVM_ERR_TYPE, "expected %s, got %s", expected,
                   bvm_type_name(bvm_typeof(got)));
}

int lib_expect(bvm_vm *vm, bvm_value v, bvm_type t, const char *expected) {
  if (bvm_typeof(v) == t) return BVM_OK;
  return lib_type_err(vm, expected, v);
}

/* ----------------------------------------------------------- buffer */

void lib_buf_init(lib_buf *b, bvm_vm *vm) {
  b->vm = vm;
  b->data = b->small;
  b->len = 0;
  b->cap = sizeof(b->small);
  b->small[0] = '\0';
}

int lib_buf_reserve(lib_buf *b, size_t extra) {
  size_t need, ncap;
  char *nd;
  if (extra > (size_t)-1 - b->len - 1) return bvm_raise(b->vm, BVM_ERR_MEMORY, "string too long");
  need = b->len + extra + 1;
  if (need <= b->cap) return BVM_OK;
  ncap = b->cap;
  while (ncap < need) ncap = ncap > ((size_t)-1) / 2 ? need : ncap * 2;
  if (b->data == b->small) {
    nd = (char *)bvm_alloc(b->vm, NULL, 0, ncap);
    if (nd == NULL) return BVM_ERR_MEMORY;
    memcpy(nd, b->small, b->len);
  } else {
    nd = (char *)bvm_alloc(b->vm, b->data, b->cap, ncap);
    if (nd == NULL) return BVM_ERR_MEMORY;
  }
  b->data = nd;
  b->cap = ncap;
  return BVM_OK;
}

int lib_buf_add(lib_buf *b, const char *s, size_t n) {
  int rc = lib_buf_reserve(b, n);
  if (rc != BVM_OK) return rc;
  if (n > 0) memcpy(b->data + b->len, s, n);
  b->len += n;
  b->data[b->len] = '\0';
  return BVM_OK;
}

int lib_buf_add_value(lib_buf *b, bvm_value v) {
  int n;
  int rc;
  if (bvm_typeof(v) == BVM_TSTRING) { /* raw bytes, no size limit */
    size_t len;
    const char *s = bvm_string_data(v, &len);
    return lib_buf_add(b, s, len);
  }
  n = bvm_format_value(b->vm, v, b->data + b->len, b->cap - b->len);
  if (n < 0) return bvm_raise(b->vm, BVM_ERR_HOST, "cannot format value");
  if ((size_t)n >= b->cap - b->len) {
    rc = lib_buf_reserve(b, (size_t)n);
    if (rc != BVM_OK) return rc;
    n = bvm_format_value(b->vm, v, b->data + b->len, b->cap - b->len);
    if (n < 0) return bvm_raise(b->vm, BVM_ERR_HOST, "cannot format value");
  }
  b->len += (size_t)n;
  return BVM_OK;
}

void lib_buf_free(lib_buf *b) {
  if (b->data != b->small) bvm_alloc(b->vm, b->data, b->cap, 0);
  b->data = b->small;
  b->cap = sizeof(b->small);
  b->len = 0;
}

/* ------------------------------------------------------ bvm_lib_open */

int bvm_lib_open(bvm_vm *vm) {
  int rc;
  if ((rc = lib_state_new(vm)) != BVM_OK) return rc;
  /* 1. neighbors: get filter kin nonkin foreach map reduce count broadcast
   *    listen ignore neighbors */
  if ((rc = bvm_lib_open_neighbors(vm)) != BVM_OK) return rc;
  /* 2. id */
  if (bvm_typeof(lib_name(vm, "id")) != BVM_TSTRING) return BVM_ERR_MEMORY;
  if ((rc = bvm_set_global(vm, "id", bvm_int((int32_t)bvm_robot_id(vm)))) != BVM_OK) return rc;
  /* 3. type int float clone size foreach map reduce filter isnil ... */
  if ((rc = lib_open_core(vm)) != BVM_OK) return rc;
  /* 4. stigmergy create */
  if ((rc = bvm_lib_open_stigmergy(vm)) != BVM_OK) return rc;
  /* 5. swarm create union intersection difference id */
  if ((rc = bvm_lib_open_swarm(vm)) != BVM_OK) return rc;
  /* 6. math ... rng setseed uniform gaussian exponential */
  if ((rc = lib_open_math(vm)) != BVM_OK) return rc;
  /* 7. fopen fclose fsize fforeach fwrite io errno error_message "No error" */
  if ((rc = lib_open_io(vm)) != BVM_OK) return rc;
  /* 8. length sub concat tostring toint tofloat string */
  if ((rc = lib_open_string(vm)) != BVM_OK) return rc;
  return BVM_OK;
}
