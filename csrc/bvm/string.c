/*
 * string.c -- the per-VM string intern set.
 *
 * Every distinct text has one bvm_string object and a 32-bit identifier
 * assigned monotonically in registration order (reference 5.8), never
 * reused (B43 fixed by width).  Permanent strings (module strings, names
 * registered by the runtime or the host) are never collected; the others
 * are freed by the collector when unreachable, and a later string with the
 * same text gets a fresh identifier (3.6).
 */
#include <string.h>

#include "bvm_int.h"

uint32_t bvmS_hash(const char *s, size_t len) {
  /* FNV-1a over all bytes of short strings; long strings (built by repeated
   * concatenation, read from files) hash their length and 32 sampled bytes
   * plus the last 16, so interning them stays cheap; equality is checked on
   * the bytes anyway. */
  uint32_t h = 2166136261u ^ (uint32_t)len;
  size_t i, step = 1;
  if (len > 64) step = len / 32;
  for (i = 0; i < len; i += step) {
    h ^= (uint8_t)s[i];
    h *= 16777619u;
  }
  if (step > 1)
    for (i = len - 16; i < len; i++) {
      h ^= (uint8_t)s[i];
      h *= 16777619u;
    }
  return h;
}

static int strtab_grow(bvm_vm *vm) {
  uint32_t osize = vm->strtab == NULL ? 0 : vm->strtab_mask + 1;
  uint32_t nsize = osize == 0 ? 64 : osize * 2;
  uint32_t i;
  bvm_str **nt;
  if (nsize < osize) return bvmE_raise(vm, BVM_ERR_MEMORY, "string table too large");
  nt = (bvm_str **)bvmA_new(vm, sizeof(bvm_str *) * nsize);
  if (nt == NULL) return BVM_ERR_MEMORY;
  for (i = 0; i < nsize; i++) nt[i] = NULL;
  for (i = 0; i < osize; i++) {
    bvm_str *s = vm->strtab[i];
    while (s != NULL) {
      bvm_str *nx = s->hnext;
      uint32_t b = s->hash & (nsize - 1);
      s->hnext = nt[b];
      nt[b] = s;
      s = nx;
    }
  }
  if (vm->strtab != NULL) bvmA_free(vm, vm->strtab, sizeof(bvm_str *) * osize);
  vm->strtab = nt;
  vm->strtab_mask = nsize - 1;
  return BVM_OK;
}

bvm_str *bvmS_find(const bvm_vm *vm, const char *s, size_t len) {
  uint32_t h;
  bvm_str *p;
  if (vm->strtab == NULL || len > UINT32_MAX) return NULL;
  h = bvmS_hash(s, len);
  for (p = vm->strtab[h & vm->strtab_mask]; p != NULL; p = p->hnext) {
    if (p->hash == h && p->len == len && memcmp(p->data, s, len) == 0) return p;
  }
  return NULL;
}

bvm_str *bvmS_intern(bvm_vm *vm, const char *s, size_t len, int perm) {
  uint32_t h, b;
  bvm_str *p;
  if (len > 0x7FFFFFF0u) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "string too long");
    return NULL;
  }
  if (len > 0 && memchr(s, 0, len) != NULL) {
    bvmE_raise(vm, BVM_ERR_TYPE, "strings cannot contain a NUL byte");
    return NULL;
  }
  h = bvmS_hash(s, len);
  if (vm->strtab != NULL) {
    for (p = vm->strtab[h & vm->strtab_mask]; p != NULL; p = p->hnext) {
      if (p->hash == h && p->len == len && memcmp(p->data, s, len) == 0) {
        if (perm) p->hdr.flags |= BVMO_PERM;
        return p;
      }
    }
  }
  if (vm->strtab == NULL || vm->nstrings >= vm->strtab_mask + 1) {
    if (strtab_grow(vm) != BVM_OK) return NULL;
  }
  p = (bvm_str *)bvmA_new(vm, sizeof(bvm_str) + len + 1);
  if (p == NULL) return NULL;
  p->hdr.gcnext = NULL;
  p->hdr.tt = BVMV_TSTRING;
  p->hdr.flags = perm ? BVMO_PERM : 0;
  p->hdr.pad16 = 0;
  p->hdr.pad32 = 0;
  p->id = vm->next_str_id++;
  p->hash = h;
  p->len = (uint32_t)len;
  if (len > 0) memcpy(p->data, s, len);
  p->data[len] = '\0';
  b = h & vm->strtab_mask;
  p->hnext = vm->strtab[b];
  vm->strtab[b] = p;
  vm->nstrings++;
  return p;
}

int bvmS_cmp(const bvm_str *a, const bvm_str *b) {
  uint32_t n = a->len < b->len ? a->len : b->len;
  int r;
  if (a == b) return 0;
  r = memcmp(a->data, b->data, n);
  if (r != 0) return r < 0 ? -1 : 1;
  if (a->len == b->len) return 0;
  return a->len < b->len ? -1 : 1;
}

void bvmS_sweep(bvm_vm *vm) {
  uint32_t i, size;
  if (vm->strtab == NULL) return;
  size = vm->strtab_mask + 1;
  for (i = 0; i < size; i++) {
    bvm_str **pp = &vm->strtab[i];
    while (*pp != NULL) {
      bvm_str *s = *pp;
      if ((s->hdr.flags & (BVMO_MARK | BVMO_PERM)) == 0) {
        *pp = s->hnext;
        vm->nstrings--;
        bvmA_free(vm, s, sizeof(bvm_str) + s->len + 1);
      } else {
        s->hdr.flags &= (uint8_t)~BVMO_MARK;
        pp = &s->hnext;
      }
    }
  }
}

void bvmS_freeall(bvm_vm *vm) {
  uint32_t i, size;
  if (vm->strtab == NULL) return;
  size = vm->strtab_mask + 1;
  for (i = 0; i < size; i++) {
    bvm_str *s = vm->strtab[i];
    while (s != NULL) {
      bvm_str *nx = s->hnext;
      bvmA_free(vm, s, sizeof(bvm_str) + s->len + 1);
      s = nx;
    }
  }
  bvmA_free(vm, vm->strtab, sizeof(bvm_str *) * size);
  vm->strtab = NULL;
  vm->nstrings = 0;
}

/* ------------------------------------------------------------ public */
bvm_value bvm_string(bvm_vm *vm, const char *s, size_t len) {
  bvm_str *p = bvmS_intern(vm, s == NULL ? "" : s, s == NULL ? 0 : len, 0);
  return p == NULL ? BVMV_NIL : bvmS_val(p);
}

bvm_value bvm_cstring(bvm_vm *vm, const char *s) {
  return bvm_string(vm, s, s == NULL ? 0 : strlen(s));
}

const char *bvm_string_data(bvm_value s, size_t *len) {
  if (!bvmV_isstring(s)) {
    if (len != NULL) *len = 0;
    return NULL;
  }
  if (len != NULL) *len = bvmS_of(s)->len;
  return bvmS_of(s)->data;
}

uint32_t bvm_string_id(bvm_value s) {
  return bvmV_isstring(s) ? bvmS_of(s)->id : UINT32_MAX;
}
