/*
 * lib_io.c -- the io table of upstream Buzz: fopen fclose fsize fforeach
 * fwrite errno error_message.  ERRNO-RESET fixed: errno/error_message are reset to
 * 0/"No error" by every successful operation.
 *
 * A file is the table {.handle = <userdata>, .name = <path>}.  The userdata
 * does not hold the FILE* itself but a per-VM file number, looked up in the
 * library state: a closed, foreign or forged handle is a runtime error, never
 * a dangling pointer.  Files still open when the VM is freed are closed.
 */
#if !defined(_POSIX_C_SOURCE) && !defined(_GNU_SOURCE)
#define _POSIX_C_SOURCE 200809L /* strerror_r */
#endif
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "lib.h"

/* --------------------------------------------------------- errno */

static void io_strerror(int e, char *buf, size_t n) {
#if defined(__GLIBC__) && defined(_GNU_SOURCE)
  const char *s = strerror_r(e, buf, n);
  if (s != buf) {
    strncpy(buf, s, n - 1);
    buf[n - 1] = '\0';
  }
#elif defined(_POSIX_C_SOURCE) || defined(__unix__) || defined(__APPLE__)
  if (strerror_r(e, buf, n) != 0) snprintf(buf, n, "Unknown error %d", e);
#else
  strncpy(buf, strerror(e), n - 1);
  buf[n - 1] = '\0';
#endif
}

/* io.errno = e, io.error_message = its text ("No error" for 0). */
static int io_set_errno(bvm_vm *vm, int e) {
  lib_state *st = lib_get(vm);
  char msg[256];
  bvm_value s;
  int rc;
  if (st == NULL || bvm_typeof(st->io_table) != BVM_TTABLE) return BVM_OK;
  if (e == 0) {
    strcpy(msg, "No error");
  } else {
    io_strerror(e, msg, sizeof(msg));
  }
  s = bvm_cstring(vm, msg);
  if (bvm_typeof(s) != BVM_TSTRING) return BVM_ERR_MEMORY;
  if ((rc = bvm_table_put_field(vm, st->io_table, "errno", bvm_int((int32_t)e))) != BVM_OK) return rc;
  return bvm_table_put_field(vm, st->io_table, "error_message", s);
}

/* ---------------------------------------------------------- files */

static lib_file *io_find(lib_state *st, uintptr_t id) {
  uint32_t i;
  if (st == NULL || id == 0) return NULL;
  for (i = 0; i < st->nfiles; i++) {
    if (st->files[i].id == id) return &st->files[i];
  }
  return NULL;
}

static int io_add(bvm_vm *vm, lib_state *st, FILE *fp, uintptr_t *id) {
  if (st->nfiles == st->capfiles) {
    uint32_t ncap = st->capfiles ? st->capfiles * 2 : 4;
    lib_file *nf = (lib_file *)bvm_alloc(vm, st->files, sizeof(lib_file) * st->capfiles,
                                         sizeof(lib_file) * ncap);
    if (nf == NULL) return BVM_ERR_MEMORY;
    st->files = nf;
    st->capfiles = ncap;
  }
  *id = st->next_file_id++;
  if (st->next_file_id == 0) st->next_file_id = 1;
  st->files[st->nfiles].fp = fp;
  st->files[st->nfiles].id = *id;
  st->nfiles++;
  return BVM_OK;
}

static void io_remove(lib_state *st, lib_file *f) {
  uint32_t i = (uint32_t)(f - st->files);
  st->files[i] = st->files[st->nfiles - 1];
  st->nfiles--;
}

void lib_io_destroy(bvm_vm *vm, lib_state *st) {
  uint32_t i;
  for (i = 0; i < st->nfiles; i++) fclose((FILE *)st->files[i].fp);
  if (st->files != NULL) bvm_alloc(vm, st->files, sizeof(lib_file) * st->capfiles, 0);
  st->files = NULL;
  st->nfiles = st->capfiles = 0;
}

/* The open file of a file table argument; *id receives its number. */
static int io_arg(bvm_vm *vm, bvm_value t, lib_file **out, uintptr_t *id) {
  int rc;
  bvm_value h;
  lib_file *f;
  if ((rc = lib_expect(vm, t, BVM_TTABLE, "table")) != BVM_OK) return rc;
  h = bvm_table_get_field(vm, t, "handle");
  if (bvm_typeof(h) != BVM_TUSERDATA) {
    return bvm_raise(vm, BVM_ERR_TYPE, "expected file handle, got %s",
                     bvm_type_name(bvm_typeof(h)));
  }
  *id = (uintptr_t)bvm_userdata_ptr(h);
  f = io_find(lib_get(vm), *id);
  if (f == NULL) return bvm_raise(vm, BVM_ERR_TYPE, "expected open file, got closed file");
  *out = f;
  return BVM_OK;
}

/* -------------------------------------------------------- natives */

static int n_fopen(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  int rc;
  size_t len;
  const char *path, *mode;
  FILE *fp;
  uintptr_t id;
  bvm_value t, h;
  lib_state *st = lib_get(vm);
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[1], BVM_TSTRING, "string")) != BVM_OK) return rc;
  if (st == NULL) return bvm_raise(vm, BVM_ERR_STATE, "io is not initialised");
  path = bvm_string_data(argv[0], &len);
  mode = bvm_string_data(argv[1], &len);
  *ret = bvm_nil();
  errno = 0;
  fp = fopen(path, mode);
  if (fp == NULL) return io_set_errno(vm, errno != 0 ? errno : EINVAL);
  if ((rc = io_add(vm, st, fp, &id)) != BVM_OK) {
    fclose(fp);
    return rc;
  }
  t = bvm_table_new(vm);
  h = bvm_userdata(vm, (void *)id);
  if (bvm_typeof(t) != BVM_TTABLE || bvm_typeof(h) != BVM_TUSERDATA) {
    lib_file *f = io_find(st, id);
    if (f != NULL) io_remove(st, f);
    fclose(fp);
    return BVM_ERR_MEMORY;
  }
  if ((rc = bvm_table_put_field(vm, t, "handle", h)) != BVM_OK) return rc;
  if ((rc = bvm_table_put_field(vm, t, "name", argv[0])) != BVM_OK) return rc;
  if ((rc = io_set_errno(vm, 0)) != BVM_OK) return rc;
  *ret = t;
  return BVM_OK;
}

static int n_fclose(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  int rc, e = 0;
  lib_file *f;
  uintptr_t id;
  FILE *fp;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = io_arg(vm, argv[0], &f, &id)) != BVM_OK) return rc;
  fp = (FILE *)f->fp;
  io_remove(lib_get(vm), f);
  errno = 0;
  if (fclose(fp) != 0) e = errno != 0 ? errno : EIO;
  *ret = bvm_nil();
  return io_set_errno(vm, e);
}

static int n_fsize(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  int rc, e = 0;
  lib_file *f;
  uintptr_t id;
  FILE *fp;
  long pos, size = -1;
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = io_arg(vm, argv[0], &f, &id)) != BVM_OK) return rc;
  fp = (FILE *)f->fp;
  errno = 0;
  pos = ftell(fp);
  if (pos < 0 || fseek(fp, 0, SEEK_END) != 0) {
    e = errno != 0 ? errno : EIO;
  } else {
    size = ftell(fp);
    if (size < 0) e = errno != 0 ? errno : EIO;
    if (fseek(fp, pos, SEEK_SET) != 0 && e == 0) e = errno != 0 ? errno : EIO;
  }
  *ret = size < 0 ? bvm_nil() : bvm_int((int32_t)(uint32_t)(unsigned long)size);
  return io_set_errno(vm, e);
}

static int n_fforeach(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                      bvm_value *ret) {
  int rc, e = 0;
  lib_file *f;
  uintptr_t id;
  lib_buf line;
  lib_roots roots;
  bvm_value keep[2];
  (void)ud; (void)self;
  if ((rc = lib_argc_exact(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = io_arg(vm, argv[0], &f, &id)) != BVM_OK) return rc;
  if ((rc = lib_expect(vm, argv[1], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  *ret = bvm_nil();
  keep[0] = argv[0];
  keep[1] = argv[1];
  lib_roots_push(vm, &roots, keep, 2);
  lib_buf_init(&line, vm);
  for (;;) {
    FILE *fp;
    int c;
    bvm_value s;
    f = io_find(lib_get(vm), id); /* the callback may have closed it */
    if (f == NULL) break;
    fp = (FILE *)f->fp;
    line.len = 0;
    errno = 0;
    while ((c = getc(fp)) != EOF && c != '\n') {
      char ch = (char)c;
      if ((rc = lib_buf_add(&line, &ch, 1)) != BVM_OK) break;
    }
    if (rc != BVM_OK) break;
    if (c == EOF && ferror(fp)) {
      e = errno != 0 ? errno : EIO;
      clearerr(fp);
      break;
    }
    if (c == EOF && line.len == 0) break;
    /* a NUL byte ends the line's text, as for a C string */
    s = bvm_string(vm, line.data, line.len == 0 ? 0 : strlen(line.data));
    if (bvm_typeof(s) != BVM_TSTRING) {
      rc = BVM_ERR_MEMORY;
      break;
    }
    if ((rc = bvm_call(vm, keep[1], 1, &s, NULL)) != BVM_OK) break;
    if (c == EOF) break;
  }
  lib_buf_free(&line);
  lib_roots_pop(vm, &roots);
  if (rc != BVM_OK) return rc;
  return io_set_errno(vm, e);
}

static int n_fwrite(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  int rc = BVM_OK, e = 0, i;
  lib_file *f;
  uintptr_t id;
  lib_buf b;
  (void)ud; (void)self;
  if (argc < 2) {
    return bvm_raise(vm, BVM_ERR_LNUM, "expected at least 2 parameters, got %d", argc);
  }
  if ((rc = io_arg(vm, argv[0], &f, &id)) != BVM_OK) return rc;
  lib_buf_init(&b, vm);
  for (i = 1; i < argc && rc == BVM_OK; i++) rc = lib_buf_add_value(&b, argv[i]);
  if (rc == BVM_OK) rc = lib_buf_add(&b, "\n", 1);
  if (rc == BVM_OK) {
    FILE *fp = (FILE *)f->fp;
    errno = 0;
    if (fwrite(b.data, 1, b.len, fp) != b.len) e = errno != 0 ? errno : EIO;
  }
  lib_buf_free(&b);
  if (rc != BVM_OK) return rc;
  *ret = bvm_nil();
  return io_set_errno(vm, e);
}

int lib_open_io(bvm_vm *vm) {
  static const char *const names[] = {"fopen", "fclose", "fsize", "fforeach", "fwrite", "io",
                                      "errno", "error_message", NULL};
  lib_state *st = lib_get(vm);
  bvm_value t, noerr;
  int rc;
  if ((rc = lib_names(vm, names)) != BVM_OK) return rc;
  /* "No error" is a collectable string: not kept in the permanent names */
  noerr = bvm_cstring(vm, "No error");
  if (bvm_typeof(noerr) != BVM_TSTRING) return BVM_ERR_MEMORY;
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return BVM_ERR_MEMORY;
  if ((rc = lib_put_native(vm, t, "fopen", n_fopen)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "fclose", n_fclose)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "fsize", n_fsize)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "fforeach", n_fforeach)) != BVM_OK) return rc;
  if ((rc = lib_put_native(vm, t, "fwrite", n_fwrite)) != BVM_OK) return rc;
  if ((rc = bvm_table_put_field(vm, t, "errno", bvm_int(0))) != BVM_OK) return rc;
  if ((rc = bvm_table_put_field(vm, t, "error_message", noerr)) != BVM_OK) return rc;
  if (st != NULL) st->io_table = t;
  return bvm_set_global(vm, "io", t);
}
