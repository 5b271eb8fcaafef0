/*
 * string.c -- the per-VM string intern set.
 *
 * Every distinct text has one bvm_string object and a 32-bit identifier
 * assigned monotonically in registration order (upstream's identifiers), never
 * reused (STRING-IDS fixed by width).  Permanent strings (module strings, names
 * registered by the runtime or the host) are never collected; the others
 * are freed by the collector when unreachable, and a later string with the
 * same text gets a fresh identifier, as upstream.
 */
#include <string.h>

#include "bvm_int.h"
#include "lib.h"

/* longest string (the 31-bit length field, with room for the header) */
#define BVMS_MAXLEN 0x7FFFFFF0u

/* The hash.  Texts shorter than HBLOCK bytes (names, keys, numbers turned
 * into text) use FNV-1a over every byte: cheap for a few bytes, and keys
 * that differ in their last characters ("k1", "k2", ...) land in nearby
 * chains, which keeps big tables of such keys cache-friendly.  Longer texts
 * run their whole HBLOCK-byte blocks through four independent lanes of a
 * 64-bit multiply-rotate mix (one little-endian word each, so the
 * multiplications overlap), fold the lanes into a state seeded with the
 * length, mix the remaining bytes word by word (the last word padded with
 * zero bytes) and end with MurmurHash3's fmix64.  Every byte counts, so long
 * strings that differ anywhere spread over the chains, at about one
 * instruction per byte.  bvmS_hash and the streaming hashers of bvmS_concat
 * (which interns a concatenation without building it first) compute the
 * same function. */
#define HK1 0x9E3779B97F4A7C15ull
#define HK2 0xC2B2AE3D27D4EB4Full
#define HBLOCK 32u

static inline uint64_t ld64(const unsigned char *p) {
  /* a single load on little-endian targets; portable elsewhere */
  return (uint64_t)p[0] | (uint64_t)p[1] << 8 | (uint64_t)p[2] << 16 | (uint64_t)p[3] << 24 |
         (uint64_t)p[4] << 32 | (uint64_t)p[5] << 40 | (uint64_t)p[6] << 48 |
         (uint64_t)p[7] << 56;
}

static inline uint64_t ld32(const unsigned char *p) {
  return (uint64_t)p[0] | (uint64_t)p[1] << 8 | (uint64_t)p[2] << 16 | (uint64_t)p[3] << 24;
}

static inline uint64_t hseed(size_t len) { return HK2 ^ ((uint64_t)len * HK1); }

static inline uint64_t hmix(uint64_t h, uint64_t w) {
  h ^= w * HK2;
  h = (h << 31) | (h >> 33);
  return h * HK1;
}

static inline uint32_t hfinal(uint64_t h) {
  h ^= h >> 33;
  h *= 0xFF51AFD7ED558CCDull;
  h ^= h >> 33;
  h *= 0xC4CEB9FE1A85EC53ull;
  h ^= h >> 33;
  return (uint32_t)h;
}

/* The zero-padded little-endian word of p[0..k), 1 <= k <= 7, reading only
 * those bytes (two overlapping loads). */
static inline uint64_t ld_short(const unsigned char *p, size_t k) {
  if (k >= 4) return ld32(p) | ld32(p + k - 4) << (8 * (k - 4));
  return (uint64_t)p[0] | (uint64_t)p[k >> 1] << (8 * (k >> 1)) | (uint64_t)p[k - 1] << (8 * (k - 1));
}

/* Word-by-word part: n bytes at p into state h. */
static inline uint64_t hwords(uint64_t h, const unsigned char *p, size_t n) {
  const size_t n0 = n;
  while (n >= 8) {
    h = hmix(h, ld64(p));
    p += 8;
    n -= 8;
  }
  if (n > 0) /* 1..7 bytes left: the zero-padded word (re-reading hashed bytes if any) */
    h = hmix(h, n0 >= 8 ? ld64(p + n - 8) >> (8 * (8 - n)) : ld_short(p, n));
  return h;
}

/* Block lanes of a text of HBLOCK bytes or more. */
typedef struct {
  uint64_t a, b, c, d;
} hlanes;

static inline void hl_init(hlanes *l, uint64_t seed) {
  l->a = seed;
  l->b = seed ^ 0x27D4EB2F165667C5ull;
  l->c = seed ^ 0x165667B19E3779F9ull;
  l->d = seed ^ 0x85EBCA77C2B2AE63ull;
}

static inline void hl_blocks(hlanes *l, const unsigned char *p, size_t nblocks) {
  uint64_t a = l->a, b = l->b, c = l->c, d = l->d;
  while (nblocks-- > 0) {
    a = hmix(a, ld64(p));
    b = hmix(b, ld64(p + 8));
    c = hmix(c, ld64(p + 16));
    d = hmix(d, ld64(p + 24));
    p += HBLOCK;
  }
  l->a = a;
  l->b = b;
  l->c = c;
  l->d = d;
}

static inline uint64_t hl_fold(uint64_t seed, const hlanes *l) {
  return hmix(hmix(hmix(hmix(seed, l->a), l->b), l->c), l->d);
}

#define FNV_BASIS 2166136261u
#define FNV_PRIME 16777619u

uint32_t bvmS_hash(const char *str, size_t len) {
  const unsigned char *s = (const unsigned char *)str;
  uint64_t h;
  if (len < HBLOCK) {
    uint32_t f = FNV_BASIS ^ (uint32_t)len;
    size_t i;
    for (i = 0; i < len; i++) f = (f ^ s[i]) * FNV_PRIME;
    return f;
  } else {
    hlanes l;
    size_t nb = len / HBLOCK;
    h = hseed(len);
    hl_init(&l, h);
    hl_blocks(&l, s, nb);
    h = hl_fold(h, &l);
    s += nb * HBLOCK;
    len -= nb * HBLOCK;
  }
  return hfinal(hwords(h, s, len));
}

/* Long texts (>= HBLOCK bytes): whole blocks go through the lanes, the
 * bytes of an incomplete block wait in a buffer; at the end they are the
 * tail (< HBLOCK bytes) hashed word by word after the fold. */
typedef struct {
  hlanes l;
  uint64_t seed;
  size_t n; /* pending bytes in buf, 0..HBLOCK-1 */
  unsigned char buf[HBLOCK];
} lhash;

static void lh_feed(lhash *st, const unsigned char *p, size_t len) {
  size_t nb;
  if (st->n > 0) {
    size_t k = HBLOCK - st->n;
    if (len < k) {
      memcpy(st->buf + st->n, p, len);
      st->n += len;
      return;
    }
    memcpy(st->buf + st->n, p, k);
    hl_blocks(&st->l, st->buf, 1);
    p += k;
    len -= k;
    st->n = 0;
  }
  nb = len / HBLOCK;
  if (nb > 0) {
    hl_blocks(&st->l, p, nb);
    p += nb * HBLOCK;
    len -= nb * HBLOCK;
  }
  if (len > 0) memcpy(st->buf, p, len);
  st->n = len;
}

static uint32_t lh_final(const lhash *st) {
  return hfinal(hwords(hl_fold(st->seed, &st->l), st->buf, st->n));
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

/* Register a new string of `len` bytes with hash h (not yet in the set):
 * grows the set if needed, allocates and links the object; the caller fills
 * in the bytes (data[len] is already the terminating NUL).  NULL on error. */
static bvm_str *intern_new(bvm_vm *vm, uint32_t h, size_t len, int perm) {
  uint32_t b;
  bvm_str *p;
  if (vm->strtab == NULL || vm->nstrings >= vm->strtab_mask + 1) {
    if (strtab_grow(vm) != BVM_OK) return NULL;
  }
  /* room in the young list first */
  if (!perm && vm->nystr == vm->capystr &&
      bvmA_growptrs(vm, &vm->ystr, &vm->capystr, 32, "strings") != BVM_OK)
    return NULL;
  p = (bvm_str *)bvmA_new(vm, sizeof(bvm_str) + len + 1);
  if (p == NULL) return NULL;
  p->hdr.tt = BVMV_TSTRING;
  p->hdr.flags = perm ? BVMO_PERM : 0;
  p->hdr.aux = 0;
  p->hdr.pad32 = 0;
  p->id = vm->next_str_id++;
  p->hash = h;
  p->len = (uint32_t)len;
  p->data[len] = '\0';
  b = h & vm->strtab_mask;
  p->hnext = vm->strtab[b];
  vm->strtab[b] = p;
  vm->nstrings++;
  if (!perm) vm->ystr[vm->nystr++] = p;
  return p;
}

/* memcpy for the short texts that dominate string building: up to 16 bytes
 * with two overlapping moves instead of a library call. */
static inline void copy_bytes(char *d, const char *s, size_t n) {
  if (n > 16) {
    memcpy(d, s, n);
  } else if (n >= 8) {
    uint64_t a, b;
    memcpy(&a, s, 8);
    memcpy(&b, s + n - 8, 8);
    memcpy(d, &a, 8);
    memcpy(d + n - 8, &b, 8);
  } else if (n >= 4) {
    uint32_t a, b;
    memcpy(&a, s, 4);
    memcpy(&b, s + n - 4, 4);
    memcpy(d, &a, 4);
    memcpy(d + n - 4, &b, 4);
  } else if (n > 0) {
    d[0] = s[0];
    d[n >> 1] = s[n >> 1];
    d[n - 1] = s[n - 1];
  }
}

/* Intern text known to be short enough and free of NUL bytes. */
/* The interned string of the text (hash h), registered if new. */
static bvm_str *intern_find_or_new(bvm_vm *vm, uint32_t h, const char *s, size_t len, int perm) {
  bvm_str *p;
  if (vm->strtab != NULL) {
    for (p = vm->strtab[h & vm->strtab_mask]; p != NULL; p = p->hnext) {
      if (p->hash == h && p->len == len && memcmp(p->data, s, len) == 0) {
        if (perm) p->hdr.flags |= BVMO_PERM;
        return p;
      }
    }
  }
  p = intern_new(vm, h, len, perm);
  if (p != NULL) copy_bytes(p->data, s, len);
  return p;
}

/* Slot of a short text in the recent-string cache. */
static inline uint32_t scache_slot(const char *s, size_t len) {
  uint32_t x = (uint32_t)len * 0x9E3779B1u;
  if (len > 0) x ^= (uint32_t)(unsigned char)s[0] * 0x85EBCA6Bu ^ (uint32_t)(unsigned char)s[len - 1] << 7;
  return (x >> 27) & (BVMS_NCACHE - 1u);
}

static inline bvm_str *intern_clean(bvm_vm *vm, const char *s, size_t len, int perm) {
  uint32_t h, slot = 0;
  bvm_str *p;
  if (len <= BVMS_CACHE_MAXLEN) { /* messages and host calls intern the same few names */
    slot = scache_slot(s, len);
    p = vm->scache[slot];
    if (p != NULL && p->len == len && memcmp(p->data, s, len) == 0) {
      if (perm) p->hdr.flags |= BVMO_PERM;
      return p;
    }
  }
  h = bvmS_hash(s, len);
  p = intern_find_or_new(vm, h, s, len, perm);
  if (p != NULL && len <= BVMS_CACHE_MAXLEN) vm->scache[slot] = p;
  return p;
}

bvm_str *bvmS_intern(bvm_vm *vm, const char *s, size_t len, int perm) {
  if (len > BVMS_MAXLEN) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "string too long");
    return NULL;
  }
  if (len > 0 && memchr(s, 0, len) != NULL) {
    bvmE_raise(vm, BVM_ERR_TYPE, "strings cannot contain a NUL byte");
    return NULL;
  }
  return intern_clean(vm, s, len, perm);
}

bvm_value bvmS_intern_nonul(bvm_vm *vm, const char *s, size_t len) {
  bvm_str *p;
  if (len > BVMS_MAXLEN) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "string too long");
    return BVMV_NIL;
  }
  p = intern_clean(vm, s, len, 0);
  return p == NULL ? BVMV_NIL : bvmS_val(p);
}

/* Does string p hold the concatenation of parts[0..n)? (lengths match) */
static int parts_equal(const bvm_str *p, const bvm_value *parts, int n) {
  const char *d = p->data;
  int i;
  for (i = 0; i < n; i++) {
    const bvm_str *q = bvmS_of(parts[i]);
    if (q->len > 0 && memcmp(d, q->data, q->len) != 0) return 0;
    d += q->len;
  }
  return 1;
}

bvm_value bvmS_concat(bvm_vm *vm, const bvm_value *parts, int n) {
  size_t len = 0;
  int i;
  uint32_t h;
  bvm_str *p;
  char *d;
  for (i = 0; i < n; i++) {
    len += bvmS_of(parts[i])->len; /* both terms <= BVMS_MAXLEN: no overflow */
    if (len > BVMS_MAXLEN) {
      bvmE_raise(vm, BVM_ERR_MEMORY, "string too long");
      return BVMV_NIL;
    }
  }
  /* hash and look up the pieces, then build a new string in place: no
   * temporary copy */
  if (len < HBLOCK) {
    uint32_t f = FNV_BASIS ^ (uint32_t)len;
    for (i = 0; i < n; i++) {
      const bvm_str *q = bvmS_of(parts[i]);
      const unsigned char *c = (const unsigned char *)q->data, *e = c + q->len;
      while (c < e) f = (f ^ *c++) * FNV_PRIME;
    }
    h = f;
  } else {
    lhash st;
    st.seed = hseed(len);
    hl_init(&st.l, st.seed);
    st.n = 0;
    for (i = 0; i < n; i++) {
      const bvm_str *q = bvmS_of(parts[i]);
      lh_feed(&st, (const unsigned char *)q->data, q->len);
    }
    h = lh_final(&st);
  }
  if (vm->strtab != NULL) {
    for (p = vm->strtab[h & vm->strtab_mask]; p != NULL; p = p->hnext) {
      if (p->hash == h && p->len == len && parts_equal(p, parts, n)) return bvmS_val(p);
    }
  }
  p = intern_new(vm, h, len, 0);
  if (p == NULL) return BVMV_NIL;
  d = p->data;
  for (i = 0; i < n; i++) {
    const bvm_str *q = bvmS_of(parts[i]);
    copy_bytes(d, q->data, q->len);
    d += q->len;
  }
  return bvmS_val(p);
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

static void str_free(bvm_vm *vm, bvm_str *s) {
  vm->nstrings--;
  bvmA_free(vm, s, sizeof(bvm_str) + s->len + 1);
}

void bvmS_sweep(bvm_vm *vm, int full) {
  uint32_t i, size;
  memset(vm->scache, 0, sizeof vm->scache);
  if (vm->strtab == NULL) return;
  if (!full) {
    /* young collection: only the strings made since the last one, and an
     * old string is kept (the old tables holding it were not traversed) */
    for (i = 0; i < vm->nystr; i++) {
      bvm_str *s = vm->ystr[i], **pp;
      if (s->hdr.flags & (BVMO_MARK | BVMO_PERM)) {
        s->hdr.flags = (uint8_t)((s->hdr.flags & ~BVMO_MARK) | BVMO_OLD);
        continue;
      }
      pp = &vm->strtab[s->hash & vm->strtab_mask];
      while (*pp != s) pp = &(*pp)->hnext;
      *pp = s->hnext;
      str_free(vm, s);
    }
    vm->nystr = 0;
    return;
  }
  vm->nystr = 0;
  size = vm->strtab_mask + 1;
  for (i = 0; i < size; i++) {
    bvm_str **pp = &vm->strtab[i];
    while (*pp != NULL) {
      bvm_str *s = *pp;
      if ((s->hdr.flags & (BVMO_MARK | BVMO_PERM)) == 0) {
        *pp = s->hnext;
        str_free(vm, s);
      } else {
        s->hdr.flags = (uint8_t)((s->hdr.flags & ~BVMO_MARK) | BVMO_OLD);
        pp = &s->hnext;
      }
    }
  }
}

void bvmS_freeall(bvm_vm *vm) {
  uint32_t i, size;
  memset(vm->scache, 0, sizeof vm->scache);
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
  if (vm->ystr != NULL) bvmA_free(vm, vm->ystr, sizeof(bvm_str *) * vm->capystr);
  vm->ystr = NULL;
  vm->nystr = vm->capystr = 0;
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
