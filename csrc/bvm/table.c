/*
 * table.c -- Buzz tables and upstream's iteration order: ten
 * buckets (key mod 10 by the rules below), insertion order inside a bucket.
 *  - small tables (up to 3..8 entries, fixed at creation) keep their
 *    entries inline, sorted in that order, and scan them: one allocation;
 *  - large tables: O(1) lookup with a chained hash index, the order kept as
 *    ten intrusive doubly linked lists threaded through the entries.
 *
 * Key rules (the reference's: two keys are one entry when they fall into
 * the same iteration bucket and cmp finds them equal), with KEY-TYPES fixed:
 *  - numbers: an int and a float are one key when they are in the same
 *    bucket and equal as float32 (t[1] and t[1.0]; also 268435466 and
 *    268435456.0), but -10 (bucket 0) and -10.0 (bucket 6) are two keys;
 *    when several entries match (large ints rounding to one float), the
 *    first in bucket order wins, as the reference's bucket scan does;
 *    overwriting replaces the key object and moves the entry to the end of
 *    its bucket;
 *  - string keys and number keys are always distinct (KEY-TYPES fixed);
 *  - a NaN key equals every number of bucket 0: it finds the first numeric
 *    key of bucket 0, or becomes its own entry, which later numbers of
 *    bucket 0 then find.
 */
#include <math.h>
#include <string.h>

#include "bvm_int.h"

uint32_t bvmH_bucket(bvm_value k) {
  switch (bvmV_tag(k)) {
    case BVMV_TINT:
      return ((uint32_t)(bvmV_toint(k) % 10)) % 10u;
    case BVMV_TFLOAT: {
      float f = bvmV_tofloat(k);
      int64_t i;
      if (isnan(f) || !(f > -9.2233715e18f && f < 9.2233715e18f)) return 0;
      i = (int64_t)f;
      return ((uint32_t)(uint64_t)i) % 10u;
    }
    case BVMV_TSTRING:
      return bvmS_of(k)->id % 10u;
    default:
      return 0;
  }
}


/* Numbers hash by their float32 value, so every pair that cmp can find
 * equal (int vs float compares as float32) shares a chain. */
static inline uint32_t keyhash(bvm_value k) {
  if (bvmV_isstring(k)) return bvmS_of(k)->hash;
  if (bvmV_isint(k)) return bvmH_inthash(bvmV_toint(k));
  return bvmH_numhash(bvmV_tofloat(k));
}

/* Numeric equality of cmp: ints exactly, otherwise as float32. */
static inline int numeq(bvm_value a, bvm_value b) {
  if (bvmV_isint(a) && bvmV_isint(b)) return a == b;
  return bvmV_numf(a) == bvmV_numf(b);
}

static inline int isnankey(bvm_value k) { return bvmV_isfloat(k) && isnan(bvmV_tofloat(k)); }

static inline size_t table_size(uint32_t icap) {
  return sizeof(bvm_table) + (size_t)icap * sizeof(bvm_tnode);
}

bvm_table *bvmH_new(bvm_vm *vm) { return bvmH_new_cap(vm, BVMH_DEFCAP); }

bvm_table *bvmH_new_cap(bvm_vm *vm, uint32_t n) {
  /* more than BVMH_MAXCAP: large from the start, the inline room only
   * holds the bucket lists */
  uint32_t icap = (n < BVMH_MINCAP || n > BVMH_MAXCAP) ? BVMH_MINCAP : n;
  bvm_table *t = (bvm_table *)bvmA_newobj(vm, BVMV_TTABLE, table_size(icap));
  if (t == NULL) return NULL;
  t->gclist = NULL;
  t->node = t->inl;
  t->hidx = NULL;
  t->count = 0;
  t->ncap = icap;
  bvmH_icap(t) = (uint16_t)icap;
  t->nused = 0;
  t->hmask = 0;
  t->freelist = -1;
  t->nannode = -1;
  t->hasfloat = 0;
  /* inline entries past count have absent keys (GLOAD/GSTORE probe cached
   * indices by key) */
  {
    uint32_t j;
    for (j = 0; j < icap; j++) t->inl[j].key = BVMV_ABSENT;
  }
  return t;
}

size_t bvmH_memsize(const bvm_table *t) {
  if (bvmH_issmall(t)) return table_size(bvmH_icap(t));
  return table_size(bvmH_icap(t)) + (size_t)t->ncap * sizeof(bvm_tnode) +
         (size_t)(t->hmask + 1) * sizeof(int32_t);
}

void bvmH_free(bvm_vm *vm, bvm_table *t) {
  if (!bvmH_issmall(t)) {
    bvmA_free(vm, t->node, (size_t)t->ncap * sizeof(bvm_tnode));
    bvmA_free(vm, t->hidx, (size_t)(t->hmask + 1) * sizeof(int32_t));
  }
  bvmA_free(vm, t, table_size(bvmH_icap(t)));
}

int bvmH_checkkey(bvm_vm *vm, bvm_value k) {
  unsigned tg = bvmV_tag(k);
  if (tg == BVMV_TINT || tg == BVMV_TFLOAT || tg == BVMV_TSTRING) return 1;
  bvmE_raise(vm, BVM_ERR_TYPE, "a %s value can't be used as table key",
             bvm_type_name(bvmV_type(k)));
  return 0;
}

static int32_t nanfind(const bvm_table *t) {
  int32_t i;
  for (i = bvmH_bhead(t)[0]; i >= 0; i = t->node[i].onext) {
    if (bvmV_isnum(t->node[i].key)) return i;
  }
  return -1;
}

/* Small table: the entries are in iteration order, so the first one that
 * matches by the key rules is the one the bucket scan finds. */
static int32_t small_find(const bvm_table *t, bvm_value k) {
  int32_t i, n = (int32_t)t->count;
  uint32_t b;
  if (bvmV_isstring(k)) {
    for (i = 0; i < n; i++)
      if (t->node[i].key == k) return i;
    return -1;
  }
  b = bvmH_bucket(k);
  if (isnankey(k)) { /* the first number of bucket 0 */
    for (i = 0; i < n; i++)
      if (t->node[i].bucket == 0 && bvmV_isnum(t->node[i].key)) return i;
    return -1;
  }
  for (i = 0; i < n; i++) {
    const bvm_tnode *e = &t->node[i];
    if (e->bucket == b && !bvmV_isstring(e->key) && (numeq(e->key, k) || isnankey(e->key)))
      return i;
  }
  return -1;
}

int32_t bvmH_find_slow(const bvm_table *t, bvm_value k) {
  int32_t i, first = -1;
  uint32_t b;
  int several = 0;
  if (t->count == 0) return -1;
  if (bvmH_issmall(t)) return small_find(t, k);
  if (bvmV_isstring(k)) {
    i = t->hidx[bvmS_of(k)->hash & t->hmask];
    while (i >= 0 && t->node[i].key != k) i = t->node[i].hnext;
    return i;
  }
  if (BVM_UNLIKELY(bvmV_isfloat(k)) && isnan(bvmV_tofloat(k))) return nanfind(t);
  b = bvmH_bucket(k);
  for (i = t->hidx[keyhash(k) & t->hmask]; i >= 0; i = t->node[i].hnext) {
    const bvm_tnode *n = &t->node[i];
    if (n->bucket == b && !bvmV_isstring(n->key) && numeq(n->key, k)) {
      if (n->key == k && !t->hasfloat) return i; /* ints only: the match is unique */
      if (first < 0)
        first = i;
      else
        several = 1;
    }
  }
  if (BVM_UNLIKELY(t->nannode >= 0) && b == 0) {
    if (first < 0)
      first = t->nannode;
    else
      several = 1;
  }
  if (!several) return first;
  /* rare: several entries compare equal; the first in bucket order wins */
  for (i = bvmH_bhead(t)[b]; i >= 0; i = t->node[i].onext) {
    const bvm_tnode *n = &t->node[i];
    if (i == t->nannode || (!bvmV_isstring(n->key) && numeq(n->key, k))) return i;
  }
  return first;
}

static void chain_insert(bvm_table *t, int32_t i) {
  uint32_t h = keyhash(t->node[i].key) & t->hmask;
  t->node[i].hnext = t->hidx[h];
  t->hidx[h] = i;
}

static void chain_remove(bvm_table *t, int32_t i) {
  uint32_t h = keyhash(t->node[i].key) & t->hmask;
  int32_t *pp = &t->hidx[h];
  while (*pp >= 0) {
    if (*pp == i) {
      *pp = t->node[i].hnext;
      return;
    }
    pp = &t->node[*pp].hnext;
  }
}

static void order_unlink(bvm_table *t, int32_t i) {
  bvm_tnode *n = &t->node[i];
  if (n->oprev >= 0)
    t->node[n->oprev].onext = n->onext;
  else
    bvmH_bhead(t)[n->bucket] = n->onext;
  if (n->onext >= 0)
    t->node[n->onext].oprev = n->oprev;
  else
    bvmH_btail(t)[n->bucket] = n->oprev;
}

static void order_append(bvm_table *t, int32_t i) {
  bvm_tnode *n = &t->node[i];
  uint32_t b = n->bucket;
  n->onext = -1;
  n->oprev = bvmH_btail(t)[b];
  if (bvmH_btail(t)[b] >= 0)
    t->node[bvmH_btail(t)[b]].onext = i;
  else
    bvmH_bhead(t)[b] = i;
  bvmH_btail(t)[b] = i;
}

/* Small table: entry i goes to the end of its bucket's run; its new index. */
static int32_t small_touch(bvm_table *t, int32_t i) {
  int32_t q = i;
  bvm_tnode e;
  while ((uint32_t)q + 1u < t->count && t->node[q + 1].bucket == t->node[i].bucket) q++;
  if (q == i) return i;
  e = t->node[i];
  for (; i < q; i++) t->node[i] = t->node[i + 1]; /* a few entries: no memmove call */
  t->node[q] = e;
  return q;
}

int32_t bvmH_touch(bvm_table *t, int32_t i) {
  if (bvmH_issmall(t)) return small_touch(t, i);
  if (bvmH_btail(t)[t->node[i].bucket] != i) {
    order_unlink(t, i);
    order_append(t, i);
  }
  return i;
}

void bvmH_delnode(bvm_table *t, int32_t i) {
  bvm_tnode *n = &t->node[i];
  if (bvmH_issmall(t)) {
    t->count--;
    for (; (uint32_t)i < t->count; i++) t->node[i] = t->node[i + 1];
    t->node[t->count].key = BVMV_ABSENT;
    t->node[t->count].val = BVMV_NIL;
    t->nused = t->count;
    return;
  }
  if (i == t->nannode)
    t->nannode = -1;
  else
    chain_remove(t, i);
  order_unlink(t, i);
  n->key = BVMV_ABSENT;
  n->val = BVMV_NIL;
  n->hnext = t->freelist;
  t->freelist = i;
  t->count--;
}

/* A full small table becomes large: 8 entries or more, the entries
 * keep their indices (they were in iteration order, and are appended to
 * their buckets' lists in that order). */
static int make_large(bvm_vm *vm, bvm_table *t) {
  uint32_t ncap = 8, j;
  bvm_tnode *nn;
  int32_t *nh;
  while (ncap < 2 * t->count) ncap *= 2;
  nh = (int32_t *)bvmA_new(vm, (size_t)ncap * sizeof(int32_t));
  if (nh == NULL) return BVM_ERR_MEMORY;
  nn = (bvm_tnode *)bvmA_new(vm, (size_t)ncap * sizeof(bvm_tnode));
  if (nn == NULL) {
    bvmA_free(vm, nh, (size_t)ncap * sizeof(int32_t));
    return BVM_ERR_MEMORY;
  }
  memcpy(nn, t->inl, (size_t)t->count * sizeof(bvm_tnode));
  for (j = t->count; j < ncap; j++) {
    nn[j].key = BVMV_ABSENT;
    nn[j].val = BVMV_NIL;
  }
  for (j = 0; j < ncap; j++) nh[j] = -1;
  t->node = nn;
  t->hidx = nh;
  t->ncap = ncap;
  t->hmask = ncap - 1;
  t->nused = t->count;
  t->freelist = -1;
  t->nannode = -1;
  for (j = 0; j < BVMH_NBUCKETS; j++) {
    bvmH_bhead(t)[j] = -1;
    bvmH_btail(t)[j] = -1;
  }
  for (j = 0; j < t->count; j++) {
    if (isnankey(nn[j].key)) {
      t->nannode = (int32_t)j;
      nn[j].hnext = -1;
    } else {
      chain_insert(t, (int32_t)j);
    }
    order_append(t, (int32_t)j);
  }
  return BVM_OK;
}

static int grow(bvm_vm *vm, bvm_table *t) {
  uint32_t ncap = t->ncap * 2;
  bvm_tnode *nn;
  int32_t *nh;
  uint32_t j;
  if (ncap > 0x40000000u) return bvmE_raise(vm, BVM_ERR_MEMORY, "table too large");
  nh = (int32_t *)bvmA_new(vm, (size_t)ncap * sizeof(int32_t));
  if (nh == NULL) return BVM_ERR_MEMORY;
  nn = (bvm_tnode *)bvmA_realloc(vm, t->node, (size_t)t->ncap * sizeof(bvm_tnode),
                                 (size_t)ncap * sizeof(bvm_tnode));
  if (nn == NULL) {
    bvmA_free(vm, nh, (size_t)ncap * sizeof(int32_t));
    return BVM_ERR_MEMORY;
  }
  bvmA_free(vm, t->hidx, (size_t)(t->hmask + 1) * sizeof(int32_t));
  t->node = nn;
  t->hidx = nh;
  t->ncap = ncap;
  t->hmask = ncap - 1;
  for (j = 0; j < ncap; j++) nh[j] = -1;
  for (j = 0; j < t->nused; j++) {
    if (nn[j].key != BVMV_ABSENT && (int32_t)j != t->nannode) chain_insert(t, (int32_t)j);
  }
  return BVM_OK;
}

/* Overwrite entry i (found for key k) with v: the key object may change
 * (as upstream), and the entry moves to the end of its bucket. */
static void overwrite(bvm_table *t, int32_t i, bvm_value k, bvm_value v) {
  bvm_tnode *n = &t->node[i];
  if (bvmH_issmall(t)) {
    if (!isnankey(k) && n->key != k) {
      n->key = k;
      if (bvmV_isfloat(k)) t->hasfloat = 1;
    }
  } else if (i == t->nannode) {
    if (!isnankey(k)) {
      /* a number replaces the NaN key: the entry becomes an ordinary one */
      t->nannode = -1;
      n->key = k;
      chain_insert(t, i);
    }
  } else if (!isnankey(k) && n->key != k) {
    /* the new key object replaces the old one, as upstream; same bucket and same
     * float32 value, hence same chain */
    n->key = k;
    if (bvmV_isfloat(k)) t->hasfloat = 1;
  }
  n->val = v;
}

/* Small table with room: a new entry at the end of its bucket's run. */
static int32_t small_insert(bvm_table *t, bvm_value k, bvm_value v, uint32_t b) {
  int32_t p = (int32_t)t->count, j;
  while (p > 0 && t->node[p - 1].bucket > b) p--;
  for (j = (int32_t)t->count; j > p; j--) t->node[j] = t->node[j - 1];
  t->node[p].key = k;
  t->node[p].val = v;
  t->node[p].bucket = b; /* hnext/onext/oprev: set if the table becomes large */
  t->count++;
  t->nused = t->count;
  return p;
}

int bvmH_set_idx(bvm_vm *vm, bvm_table *t, bvm_value k, bvm_value v, int32_t *idx) {
  int32_t i;
  bvm_tnode *n;
  uint32_t b;
  i = bvmH_find(t, k);
  if (v == BVMV_NIL || v == BVMV_ABSENT) {
    if (i >= 0) bvmH_delnode(t, i);
    if (idx) *idx = -1;
    return BVM_OK;
  }
  bvmG_barrier(vm, t, k, v);
  if (i >= 0) {
    overwrite(t, i, k, v);
    i = bvmH_touch(t, i);
    if (idx) *idx = i;
    return BVM_OK;
  }
  b = bvmV_isstring(k) ? bvmS_of(k)->id % 10u : bvmH_bucket(k);
  if (bvmV_isfloat(k)) t->hasfloat = 1;
  if (bvmH_issmall(t)) {
    if (t->count < t->ncap) {
      i = small_insert(t, k, v, b);
      if (idx) *idx = i;
      return BVM_OK;
    }
    {
      int rc = make_large(vm, t);
      if (rc != BVM_OK) return rc;
    }
  }
  if (t->freelist >= 0) {
    i = t->freelist;
    t->freelist = t->node[i].hnext;
  } else {
    if (t->nused == t->ncap) {
      int rc = grow(vm, t);
      if (rc != BVM_OK) return rc;
    }
    i = (int32_t)t->nused++;
  }
  n = &t->node[i];
  n->key = k;
  n->val = v;
  n->bucket = b;
  if (isnankey(k)) {
    t->nannode = i;
    n->hnext = -1;
  } else {
    chain_insert(t, i);
  }
  order_append(t, i);
  t->count++;
  if (idx) *idx = i;
  return BVM_OK;
}

int bvmH_set(bvm_vm *vm, bvm_table *t, bvm_value k, bvm_value v) {
  return bvmH_set_idx(vm, t, k, v, NULL);
}

int32_t bvmH_first(const bvm_table *t) {
  int b;
  if (t->count == 0) return -1;
  if (bvmH_issmall(t)) return 0;
  for (b = 0; b < BVMH_NBUCKETS; b++)
    if (bvmH_bhead(t)[b] >= 0) return bvmH_bhead(t)[b];
  return -1;
}

int32_t bvmH_next(const bvm_table *t, int32_t i) {
  uint32_t b;
  if (bvmH_issmall(t)) return (uint32_t)i + 1u < t->count ? i + 1 : -1;
  if (t->node[i].onext >= 0) return t->node[i].onext;
  for (b = t->node[i].bucket + 1; b < BVMH_NBUCKETS; b++)
    if (bvmH_bhead(t)[b] >= 0) return bvmH_bhead(t)[b];
  return -1;
}

/* ------------------------------------------------------------ public */
bvm_value bvm_table_new(bvm_vm *vm) {
  bvm_table *t = bvmH_new(vm);
  return t == NULL ? BVMV_NIL : bvmH_val(t);
}

bvm_value bvm_table_new_sized(bvm_vm *vm, uint32_t n) {
  bvm_table *t = bvmH_new_cap(vm, n);
  return t == NULL ? BVMV_NIL : bvmH_val(t);
}

static int put(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v, int bind) {
  if (!bvmV_istable(t)) return bvmE_type(vm, "table", t);
  if (v == BVMV_ABSENT) v = BVMV_NIL;
  if (!bvmH_checkkey(vm, k)) return BVM_ERR_TYPE;
  if (bind && bvmV_isclosure(v)) {
    int rc = bvmF_bind_for_table(vm, v, bvmH_of(t), &v);
    if (rc != BVM_OK) return rc;
  }
  return bvmH_set(vm, bvmH_of(t), k, v);
}

int bvm_table_put(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v) {
  return put(vm, t, k, v, 1);
}

int bvm_table_put_raw(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v) {
  return put(vm, t, k, v, 0);
}

int bvm_table_put_hint(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v, uint32_t *hint) {
  bvm_table *h;
  int32_t i;
  int rc;
  if (!bvmV_istable(t) || hint == NULL || !bvmV_isstring(k) || bvmV_isclosure(v) ||
      v == BVMV_NIL || v == BVMV_ABSENT)
    return bvm_table_put(vm, t, k, v);
  h = bvmH_of(t);
  if (*hint < h->nused && h->node[*hint].key == k) { /* the same key object: overwrite */
    h->node[*hint].val = v;
    bvmG_barrier(vm, h, BVMV_NIL, v);
    *hint = (uint32_t)bvmH_touch(h, (int32_t)*hint);
    return BVM_OK;
  }
  rc = bvmH_set_idx(vm, h, k, v, &i);
  if (rc == BVM_OK && i >= 0) *hint = (uint32_t)i;
  return rc;
}

int bvm_table_get(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value *out) {
  if (out) *out = BVMV_NIL;
  if (!bvmV_istable(t)) return bvmE_type(vm, "table", t);
  if (!bvmH_checkkey(vm, k)) return BVM_ERR_TYPE;
  if (out) *out = bvmH_get(bvmH_of(t), k);
  return BVM_OK;
}

int bvm_table_get_hint(bvm_vm *vm, bvm_value t, bvm_value k, uint32_t *hint, bvm_value *out) {
  const bvm_table *h;
  int32_t i;
  if (!bvmV_istable(t) || hint == NULL) return bvm_table_get(vm, t, k, out);
  h = bvmH_of(t);
  if (*hint < h->nused && h->node[*hint].key == k && bvmV_isstring(k)) {
    /* a string key is its entry's only match (identity) */
    if (out) *out = h->node[*hint].val;
    return BVM_OK;
  }
  if (out) *out = BVMV_NIL;
  if (!bvmH_checkkey(vm, k)) return BVM_ERR_TYPE;
  i = bvmH_find(h, k);
  if (i >= 0) {
    *hint = (uint32_t)i;
    if (out) *out = h->node[i].val;
  }
  return BVM_OK;
}

int bvm_table_put_field(bvm_vm *vm, bvm_value t, const char *field, bvm_value v) {
  bvm_str *s;
  if (!bvmV_istable(t)) return bvmE_type(vm, "table", t);
  if (field == NULL) field = "";
  s = bvmS_intern(vm, field, strlen(field), 1);
  if (s == NULL) return vm->err_code ? (int)vm->err_code : BVM_ERR_MEMORY;
  return put(vm, t, bvmS_val(s), v, 1);
}

bvm_value bvm_table_get_field(bvm_vm *vm, bvm_value t, const char *field) {
  bvm_str *s;
  if (!bvmV_istable(t) || field == NULL) return BVMV_NIL;
  s = bvmS_find(vm, field, strlen(field));
  if (s == NULL) return BVMV_NIL;
  return bvmH_get(bvmH_of(t), bvmS_val(s));
}

uint32_t bvm_table_size(bvm_value t) { return bvmV_istable(t) ? bvmH_of(t)->count : 0; }

uint32_t bvm_table_entries(bvm_value t, bvm_value *keys, bvm_value *vals, uint32_t cap) {
  const bvm_table *h;
  int32_t i;
  uint32_t n = 0;
  if (!bvmV_istable(t)) return 0;
  h = bvmH_of(t);
  for (i = bvmH_first(h); i >= 0 && n < cap; i = bvmH_next(h, i)) {
    if (keys) keys[n] = h->node[i].key;
    if (vals) vals[n] = h->node[i].val;
    n++;
  }
  return n;
}
