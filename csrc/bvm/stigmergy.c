/*
 * stigmergy.c -- virtual stigmergy: the global `stigmergy`
 * (create), stigmergy tables (id __stigmergy foreach reduce map size put
 * get onconflict onconflictlost), the replicated stores with their own
 * djb2-based bucket order and Lamport timestamps, and the PUT/QUERY receive
 * rules with conflict resolution.
 *
 * Choices: values (and keys) that cannot be sent in a message are a runtime
 * error at put/get time (SERIALISE-LIMITS); stigmergy.map skips keys of type nil, table
 * and userdata (STIGMERGY-MAP-KEYS); a conflict winner replaces a pending message of equal
 * timestamp for the same key (STALE-RELAY improvement); closures cannot be keys
 * ("type mismatch: a closure value can't be used as table key").
 * Iterations run over a snapshot (ITER-SNAPSHOT).
 *
 * Per-VM state: extension slot BVM_EXT_STIGMERGY.  Stores are never freed
 * before the VM (create() clears an existing one in place), so the
 * `__stigmergy` userdata always points to a live store.
 */
#include <string.h>

#include "msg.h"
#include "swarm.h"

#define ST_NBUCKETS 10

/* An entry of a store (also used as a plain version record). */
typedef struct {
  bvm_value key, value;
  uint16_t ts, robot;
  uint32_t hash;
  int32_t hnext;        /* hash chain, or free list; -1 ends */
  int32_t onext, oprev; /* insertion-order list of its bucket */
  uint8_t bucket;
  uint8_t used;
} st_entry;

/* A store: entries in a pool with stable indices, threaded on ten
 * insertion-order lists (the reference's iteration order) and indexed by a
 * chained hash table for O(1) lookup. */
typedef struct st_store {
  uint16_t id;
  uint32_t count;
  st_entry *e;
  uint32_t ncap, nused;
  int32_t freelist;
  int32_t *hidx; /* hmask + 1 heads, NULL when empty */
  uint32_t hmask;
  int32_t bhead[ST_NBUCKETS], btail[ST_NBUCKETS];
  bvm_value onconflict, onconflictlost;
} st_store;

enum {
  SN_ID,
  SN_STIG,
  SN_FOREACH,
  SN_REDUCE,
  SN_MAP,
  SN_SIZE,
  SN_PUT,
  SN_GET,
  SN_ONCONFLICT,
  SN_ONCONFLICTLOST,
  SN__N
};

static const char *const st_names[SN__N] = {"id",  "__stigmergy", "foreach", "reduce",
                                           "map", "size",        "put",     "get",
                                           "onconflict", "onconflictlost"};

typedef struct {
  st_store **s;
  uint32_t n, cap;
  bvm_value names[SN__N];
  bvm_value n_robot, n_data, n_timestamp;
} st_state;

static void st_mark(bvm_vm *vm, void *p) {
  st_state *st = (st_state *)p;
  uint32_t i, j;
  for (i = 0; i < st->n; i++) {
    const st_store *s = st->s[i];
    for (j = 0; j < s->nused; j++) {
      if (!s->e[j].used) continue;
      bvm_mark(vm, s->e[j].key);
      bvm_mark(vm, s->e[j].value);
    }
    bvm_mark(vm, s->onconflict);
    bvm_mark(vm, s->onconflictlost);
  }
  for (i = 0; i < SN__N; i++) bvm_mark(vm, st->names[i]);
  bvm_mark(vm, st->n_robot);
  bvm_mark(vm, st->n_data);
  bvm_mark(vm, st->n_timestamp);
}

static void store_clear(bvm_vm *vm, st_store *s) {
  int b;
  if (s->e != NULL) bvm_alloc(vm, s->e, sizeof(st_entry) * s->ncap, 0);
  if (s->hidx != NULL) bvm_alloc(vm, s->hidx, sizeof(int32_t) * ((size_t)s->hmask + 1), 0);
  s->e = NULL;
  s->hidx = NULL;
  s->ncap = s->nused = s->hmask = 0;
  s->freelist = -1;
  for (b = 0; b < ST_NBUCKETS; b++) s->bhead[b] = s->btail[b] = -1;
  s->count = 0;
  s->onconflict = s->onconflictlost = bvm_nil();
}

static void st_destroy(bvm_vm *vm, void *p) {
  st_state *st = (st_state *)p;
  uint32_t i;
  for (i = 0; i < st->n; i++) {
    store_clear(vm, st->s[i]);
    bvm_alloc(vm, st->s[i], sizeof(st_store), 0);
  }
  if (st->s != NULL) bvm_alloc(vm, st->s, sizeof(st_store *) * st->cap, 0);
  bvm_alloc(vm, st, sizeof(st_state), 0);
}

static const bvm_ext_ops st_ops = {st_mark, st_destroy};

static st_state *st_get_state(bvm_vm *vm) {
  st_state *st = (st_state *)bvm_ext_get(vm, BVM_EXT_STIGMERGY);
  int i;
  if (st != NULL) return st;
  st = (st_state *)bvm_alloc(vm, NULL, 0, sizeof(st_state));
  if (st == NULL) return NULL;
  st->s = NULL;
  st->n = st->cap = 0;
  for (i = 0; i < SN__N; i++) st->names[i] = bvm_nil();
  st->n_robot = st->n_data = st->n_timestamp = bvm_nil();
  if (bvm_ext_set(vm, BVM_EXT_STIGMERGY, st, &st_ops) != BVM_OK) {
    bvm_alloc(vm, st, sizeof(st_state), 0);
    return NULL;
  }
  return st;
}

#define ST_STATE(st)                 \
  st_state *st = st_get_state(vm);   \
  if (st == NULL) return sw_fail(vm)

static st_store *find_store(const st_state *st, uint16_t id) {
  uint32_t i;
  for (i = 0; i < st->n; i++) {
    if (st->s[i]->id == id) return st->s[i];
  }
  return NULL;
}

/* The store named by the `id` field of stigmergy table self (NULL: none). */
static st_store *store_of(bvm_vm *vm, st_state *st, bvm_value self) {
  bvm_value id = bvm_nil();
  if (bvm_typeof(self) != BVM_TTABLE || bvm_typeof(st->names[SN_ID]) != BVM_TSTRING) return NULL;
  if (bvm_table_get(vm, self, st->names[SN_ID], &id) != BVM_OK) {
    return NULL; /* cannot fail with a string key */
  }
  if (bvm_typeof(id) != BVM_TINT) return NULL;
  return find_store(st, (uint16_t)bvm_int_of(id));
}

/* ------------------------------------------------------------- store */

static uint32_t djb2(const char *s, size_t len) {
  uint32_t h = 5381;
  size_t i;
  for (i = 0; i < len; i++) h = h * 33u + (uint8_t)s[i];
  return h;
}

static uint32_t key_bucket(bvm_value k) {
  switch (bvm_typeof(k)) {
    case BVM_TINT:
      return (uint32_t)bvm_int_of(k) % ST_NBUCKETS;
    case BVM_TFLOAT: {
      float f = bvm_float_of(k);
      int32_t i = (f > -2147483649.0f && f < 2147483648.0f) ? (int32_t)f : INT32_MIN;
      return (uint32_t)i % ST_NBUCKETS;
    }
    case BVM_TSTRING: {
      size_t len;
      const char *s = bvm_string_data(k, &len);
      return djb2(s, len) % ST_NBUCKETS;
    }
    case BVM_TNIL:
      return 0;
    default: /* tables, userdata: by address */
      return (uint32_t)((k >> 3) % ST_NBUCKETS);
  }
}

static int check_key(bvm_vm *vm, bvm_value k) {
  if (bvm_typeof(k) != BVM_TCLOSURE) return BVM_OK;
  return bvm_raise(vm, BVM_ERR_TYPE, "a closure value can't be used as table key");
}

#define key_hash(k) sw_key_hash(k)

/* Index of the entry with key k, -1 if none. */
static int32_t store_find(const st_store *s, bvm_value k) {
  int32_t i;
  if (s->hidx == NULL) return -1;
  for (i = s->hidx[key_hash(k) & s->hmask]; i >= 0; i = s->e[i].hnext) {
    if (sw_key_equal(s->e[i].key, k)) return i;
  }
  return -1;
}

static void store_remove(st_store *s, int32_t i) {
  st_entry *e = &s->e[i];
  int32_t *pp = &s->hidx[e->hash & s->hmask];
  while (*pp != i) pp = &s->e[*pp].hnext;
  *pp = e->hnext;
  if (e->oprev >= 0) {
    s->e[e->oprev].onext = e->onext;
  } else {
    s->bhead[e->bucket] = e->onext;
  }
  if (e->onext >= 0) {
    s->e[e->onext].oprev = e->oprev;
  } else {
    s->btail[e->bucket] = e->oprev;
  }
  e->used = 0;
  e->key = e->value = bvm_nil();
  e->hnext = s->freelist;
  s->freelist = i;
  s->count--;
}

static int store_rehash(bvm_vm *vm, st_store *s, uint32_t nheads) {
  int32_t *h = (int32_t *)bvm_alloc(vm, NULL, 0, sizeof(int32_t) * nheads);
  uint32_t j;
  if (h == NULL) return BVM_ERR_MEMORY;
  if (s->hidx != NULL) bvm_alloc(vm, s->hidx, sizeof(int32_t) * ((size_t)s->hmask + 1), 0);
  s->hidx = h;
  s->hmask = nheads - 1;
  for (j = 0; j < nheads; j++) h[j] = -1;
  for (j = 0; j < s->nused; j++) {
    st_entry *e = &s->e[j];
    if (!e->used) continue;
    e->hnext = h[e->hash & s->hmask];
    h[e->hash & s->hmask] = (int32_t)j;
  }
  return BVM_OK;
}

/* Append a new entry for v->key (which must not be present) at the end of
 * its bucket.  Entry indices stay valid; st_entry pointers may not. */
static int store_append(bvm_vm *vm, st_store *s, const st_entry *v) {
  int32_t i;
  st_entry *e;
  uint32_t b = key_bucket(v->key);
  if (s->hidx == NULL || s->count + 1 > s->hmask + 1) {
    uint32_t nh = s->hidx == NULL ? 8 : (s->hmask + 1) * 2;
    if (nh == 0) return bvm_raise(vm, BVM_ERR_MEMORY, "stigmergy too large");
    if (store_rehash(vm, s, nh) != BVM_OK) return BVM_ERR_MEMORY;
  }
  if (s->freelist >= 0) {
    i = s->freelist;
    s->freelist = s->e[i].hnext;
  } else {
    if (s->nused == s->ncap) {
      uint32_t nc = s->ncap ? s->ncap * 2 : 8;
      st_entry *ne;
      if (nc < s->ncap) return bvm_raise(vm, BVM_ERR_MEMORY, "stigmergy too large");
      ne = (st_entry *)bvm_alloc(vm, s->e, sizeof(st_entry) * s->ncap, sizeof(st_entry) * nc);
      if (ne == NULL) return BVM_ERR_MEMORY;
      s->e = ne;
      s->ncap = nc;
    }
    i = (int32_t)s->nused++;
  }
  e = &s->e[i];
  e->key = v->key;
  e->value = v->value;
  e->ts = v->ts;
  e->robot = v->robot;
  e->hash = key_hash(v->key);
  e->bucket = (uint8_t)b;
  e->used = 1;
  e->hnext = s->hidx[e->hash & s->hmask];
  s->hidx[e->hash & s->hmask] = i;
  e->onext = -1;
  e->oprev = s->btail[b];
  if (s->btail[b] >= 0) {
    s->e[s->btail[b]].onext = i;
  } else {
    s->bhead[b] = i;
  }
  s->btail[b] = i;
  s->count++;
  return BVM_OK;
}

/* Store a version from elsewhere (remote or conflict winner): removes the
 * old entry and appends the new one at the end of its bucket. */
static int store_version(bvm_vm *vm, st_store *s, const st_entry *v) {
  int32_t i = store_find(s, v->key);
  if (i >= 0) store_remove(s, i);
  return store_append(vm, s, v);
}

/* Snapshot of a store: 3 values (key, value, writer) per entry, rooted. */
typedef struct {
  sw_roots roots;
  bvm_value *v;
  uint32_t n;
} st_snap;

static int snap_take(bvm_vm *vm, st_snap *sn, const st_store *s) {
  uint32_t b, k = 0;
  int32_t j;
  int rc;
  sn->n = s->count;
  sn->v = NULL;
  if (sn->n > 0) {
    sn->v = (bvm_value *)bvm_alloc(vm, NULL, 0, sizeof(bvm_value) * 3 * (size_t)sn->n);
    if (sn->v == NULL) return BVM_ERR_MEMORY;
    for (b = 0; b < ST_NBUCKETS; b++) {
      for (j = s->bhead[b]; j >= 0 && k < sn->n; j = s->e[j].onext, k++) {
        sn->v[3 * k] = s->e[j].key;
        sn->v[3 * k + 1] = s->e[j].value;
        sn->v[3 * k + 2] = bvm_int(s->e[j].robot);
      }
    }
  }
  rc = sw_roots_push(vm, &sn->roots, sn->v, 3 * sn->n);
  if (rc != BVM_OK && sn->v != NULL) {
    bvm_alloc(vm, sn->v, sizeof(bvm_value) * 3 * (size_t)sn->n, 0);
    sn->v = NULL;
  }
  return rc;
}

static void snap_free(bvm_vm *vm, st_snap *sn) {
  sw_roots_pop(vm, &sn->roots);
  if (sn->v != NULL) bvm_alloc(vm, sn->v, sizeof(bvm_value) * 3 * (size_t)sn->n, 0);
  sn->v = NULL;
}

/* ------------------------------------------------------------ methods */

static int st_foreach(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                      bvm_value *ret) {
  st_store *s;
  st_snap sn;
  uint32_t i;
  int rc;
  ST_STATE(st);
  (void)ud;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((s = store_of(vm, st, self)) == NULL) return BVM_OK;
  if ((rc = snap_take(vm, &sn, s)) != BVM_OK) return rc;
  for (i = 0; i < sn.n && rc == BVM_OK; i++) rc = bvm_call(vm, argv[0], 3, sn.v + 3 * i, NULL);
  snap_free(vm, &sn);
  return rc;
}

static int st_reduce(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  st_store *s;
  st_snap sn;
  bvm_value acc;
  uint32_t i;
  int rc;
  ST_STATE(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((s = store_of(vm, st, self)) == NULL) return BVM_OK;
  if ((rc = snap_take(vm, &sn, s)) != BVM_OK) return rc;
  acc = argv[1];
  for (i = 0; i < sn.n && rc == BVM_OK; i++) {
    bvm_value a[4];
    a[0] = sn.v[3 * i];
    a[1] = sn.v[3 * i + 1];
    a[2] = sn.v[3 * i + 2];
    a[3] = acc;
    rc = bvm_call(vm, argv[0], 4, a, &acc);
  }
  snap_free(vm, &sn);
  if (rc == BVM_OK) *ret = acc;
  return rc;
}

static int st_map(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  st_store *s;
  st_snap sn;
  sw_roots r;
  bvm_value res;
  uint32_t i;
  int rc;
  ST_STATE(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((s = store_of(vm, st, self)) == NULL) return BVM_OK;
  res = bvm_table_new(vm);
  if (bvm_typeof(res) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = sw_roots_push(vm, &r, &res, 1)) != BVM_OK) return rc;
  if ((rc = snap_take(vm, &sn, s)) != BVM_OK) {
    sw_roots_pop(vm, &r);
    return rc;
  }
  for (i = 0; i < sn.n && rc == BVM_OK; i++) {
    bvm_value out = bvm_nil();
    bvm_type kt = bvm_typeof(sn.v[3 * i]);
    rc = bvm_call(vm, argv[0], 3, sn.v + 3 * i, &out);
    if (rc != BVM_OK) break;
    /* STIGMERGY-MAP-KEYS: keys that cannot be table keys are skipped */
    if (kt != BVM_TINT && kt != BVM_TFLOAT && kt != BVM_TSTRING) continue;
    if (bvm_typeof(out) == BVM_TNIL) continue;
    rc = bvm_table_put_raw(vm, res, sn.v[3 * i], out);
  }
  snap_free(vm, &sn);
  sw_roots_pop(vm, &r);
  if (rc == BVM_OK) *ret = res;
  return rc;
}

static int st_size(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  st_store *s;
  int rc;
  ST_STATE(st);
  (void)ud;
  (void)argv;
  if ((rc = sw_argc(vm, argc, 0)) != BVM_OK) return rc;
  s = store_of(vm, st, self);
  *ret = bvm_int(s == NULL ? 0 : (int32_t)s->count);
  return BVM_OK;
}

static int st_put(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  st_store *s;
  st_entry e;
  int32_t i;
  uint16_t me = bvm_robot_id(vm);
  int rc;
  ST_STATE(st);
  (void)ud;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = check_key(vm, argv[0])) != BVM_OK) return rc;
  if ((s = store_of(vm, st, self)) == NULL) return BVM_OK;
  i = store_find(s, argv[0]);
  if (i >= 0) {
    uint16_t ts = (uint16_t)(s->e[i].ts + 1);
    /* queue first: an unserialisable value leaves the store unchanged */
    rc = sw_out_vstig(vm, SW_MSG_PUT, s->id, argv[0], argv[1], ts, me, 0);
    if (rc != BVM_OK) return rc;
    if (bvm_typeof(argv[1]) == BVM_TNIL) {
      store_remove(s, i);
    } else { /* in place: the position is kept */
      s->e[i].value = argv[1];
      s->e[i].ts = ts;
      s->e[i].robot = me;
    }
    return BVM_OK;
  }
  if (bvm_typeof(argv[1]) == BVM_TNIL) return BVM_OK;
  rc = sw_out_vstig(vm, SW_MSG_PUT, s->id, argv[0], argv[1], 1, me, 0);
  if (rc != BVM_OK) return rc;
  e.key = argv[0];
  e.value = argv[1];
  e.ts = 1;
  e.robot = me;
  return store_append(vm, s, &e);
}

static int st_get(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  st_store *s;
  const st_entry *l;
  int32_t i;
  int rc;
  ST_STATE(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = check_key(vm, argv[0])) != BVM_OK) return rc;
  if ((s = store_of(vm, st, self)) == NULL) return BVM_OK;
  i = store_find(s, argv[0]);
  if (i >= 0) {
    l = &s->e[i];
    bvm_value v = l->value;
    rc = sw_out_vstig(vm, SW_MSG_QUERY, s->id, argv[0], v, l->ts, l->robot, 0);
    if (rc != BVM_OK) return rc;
    *ret = v;
    return BVM_OK;
  }
  return sw_out_vstig(vm, SW_MSG_QUERY, s->id, argv[0], bvm_nil(), 0, bvm_robot_id(vm), 0);
}

static int set_handler(bvm_vm *vm, bvm_value self, int argc, const bvm_value *argv, int lost) {
  st_store *s;
  int rc;
  ST_STATE(st);
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((s = store_of(vm, st, self)) == NULL) return BVM_OK;
  if (lost) {
    s->onconflictlost = argv[0];
  } else {
    s->onconflict = argv[0];
  }
  return BVM_OK;
}

static int st_onconflict(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                         bvm_value *ret) {
  (void)ud;
  (void)ret;
  return set_handler(vm, self, argc, argv, 0);
}

static int st_onconflictlost(bvm_vm *vm, void *ud, bvm_value self, int argc,
                             const bvm_value *argv, bvm_value *ret) {
  (void)ud;
  (void)ret;
  return set_handler(vm, self, argc, argv, 1);
}

static int st_create(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  static const bvm_native_fn fns[SN__N] = {NULL,   NULL,   st_foreach, st_reduce,
                                           st_map, st_size, st_put,    st_get,
                                           st_onconflict, st_onconflictlost};
  st_store *s;
  bvm_value t, u;
  uint16_t id;
  int rc, i;
  ST_STATE(st);
  (void)ud;
  (void)self;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
  id = (uint16_t)bvm_int_of(argv[0]);
  for (i = 0; i < SN__N; i++) {
    if (bvm_typeof(st->names[i]) != BVM_TSTRING) {
      st->names[i] = sw_name(vm, st_names[i]);
      if (bvm_typeof(st->names[i]) != BVM_TSTRING) return sw_fail(vm);
    }
  }
  s = find_store(st, id);
  if (s != NULL) {
    store_clear(vm, s); /* afresh */
  } else {
    if (st->n == st->cap) {
      uint32_t ncap = st->cap ? st->cap * 2 : 4;
      st_store **ns = (st_store **)bvm_alloc(vm, st->s, sizeof(st_store *) * st->cap,
                                             sizeof(st_store *) * ncap);
      if (ns == NULL) return BVM_ERR_MEMORY;
      st->s = ns;
      st->cap = ncap;
    }
    s = (st_store *)bvm_alloc(vm, NULL, 0, sizeof(st_store));
    if (s == NULL) return BVM_ERR_MEMORY;
    memset(s, 0, sizeof(*s));
    s->e = NULL;
    s->hidx = NULL;
    store_clear(vm, s); /* empty lists, no handlers */
    s->id = id;
    st->s[st->n++] = s;
  }
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, t, st->names[SN_ID], bvm_int(id))) != BVM_OK) return rc;
  u = bvm_userdata(vm, s);
  if (bvm_typeof(u) != BVM_TUSERDATA) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, t, st->names[SN_STIG], u)) != BVM_OK) return rc;
  for (i = SN_FOREACH; i < SN__N; i++) {
    if ((rc = sw_put_native(vm, t, st->names[i], fns[i])) != BVM_OK) return rc;
  }
  *ret = t;
  return BVM_OK;
}

int bvm_lib_open_stigmergy(bvm_vm *vm) {
  bvm_value t, c;
  int rc;
  ST_STATE(st);
  (void)st;
  if (bvm_typeof(sw_name(vm, "stigmergy")) != BVM_TSTRING) return sw_fail(vm);
  c = sw_name(vm, "create");
  if (bvm_typeof(c) != BVM_TSTRING) return sw_fail(vm);
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = sw_put_native(vm, t, c, st_create)) != BVM_OK) return rc;
  return bvm_set_global(vm, "stigmergy", t);
}

/* ------------------------------------------------------------ receive */

/* {robot = writer, data = value, timestamp = ts} */
static int entry_table(bvm_vm *vm, st_state *st, const st_entry *e, bvm_value *out) {
  bvm_value t = bvm_table_new(vm);
  int rc;
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, t, st->n_robot, bvm_int(e->robot))) != BVM_OK) return rc;
  if ((rc = bvm_table_put(vm, t, st->n_data, e->value)) != BVM_OK) return rc;
  if ((rc = bvm_table_put(vm, t, st->n_timestamp, bvm_int(e->ts))) != BVM_OK) return rc;
  *out = t;
  return BVM_OK;
}

/* Conflict between local l and remote r (equal timestamps, different
 * writers) for key k of store s. */
static int conflict(bvm_vm *vm, st_state *st, st_store *s, const st_entry *l0,
                    const st_entry *r0) {
  st_entry l = *l0, r = *r0, c;
  bvm_value keep[6];
  sw_roots roots;
  uint16_t me = bvm_robot_id(vm), sid = s->id;
  int have = 0, rc;
  if (bvm_typeof(st->n_timestamp) != BVM_TSTRING) { /* names made on the first conflict */
    if (bvm_typeof(st->n_robot = sw_name(vm, "robot")) != BVM_TSTRING) return sw_fail(vm);
    if (bvm_typeof(st->n_data = sw_name(vm, "data")) != BVM_TSTRING) return sw_fail(vm);
    if (bvm_typeof(st->n_timestamp = sw_name(vm, "timestamp")) != BVM_TSTRING) {
      return sw_fail(vm);
    }
  }
  keep[0] = l.key;
  keep[1] = l.value;
  keep[2] = r.value;
  keep[3] = bvm_nil(); /* winner's value */
  keep[4] = s->onconflict;
  keep[5] = s->onconflictlost;
  if ((rc = sw_roots_push(vm, &roots, keep, 6)) != BVM_OK) return rc;
  c.key = l.key;
  if (bvm_typeof(keep[4]) == BVM_TCLOSURE) {
    bvm_value a[3], res = bvm_nil();
    a[0] = l.key;
    rc = entry_table(vm, st, &l, &a[1]);
    if (rc == BVM_OK) rc = entry_table(vm, st, &r, &a[2]);
    if (rc == BVM_OK) rc = bvm_call(vm, keep[4], 3, a, &res);
    if (rc != BVM_OK) goto done;
    if (bvm_typeof(res) == BVM_TTABLE) {
      bvm_value robot = bvm_nil(), data = bvm_nil();
      if ((rc = bvm_table_get(vm, res, st->n_robot, &robot)) != BVM_OK) goto done;
      if (bvm_typeof(robot) == BVM_TINT) {
        if ((rc = bvm_table_get(vm, res, st->n_data, &data)) != BVM_OK) goto done;
        c.value = data;
        c.robot = (uint16_t)bvm_int_of(robot);
        c.ts = l.ts;
        have = 1;
      }
    }
  } else {
    int ln = bvm_typeof(l.value) == BVM_TNIL, rn = bvm_typeof(r.value) == BVM_TNIL;
    const st_entry *w = (ln == rn) ? (l.robot > r.robot ? &l : &r) : (ln ? &r : &l);
    c = *w;
    c.key = l.key; /* the rooted local key object */
    have = 1;
  }
  if (!have) goto done; /* no winner: keep the local version */
  keep[3] = c.value;
  if ((rc = store_version(vm, s, &c)) != BVM_OK) goto done;
  if (c.robot != me && l.robot == me && bvm_typeof(keep[5]) == BVM_TCLOSURE) {
    bvm_value a[2];
    a[0] = l.key;
    rc = entry_table(vm, st, &l, &a[1]);
    if (rc == BVM_OK) rc = bvm_call(vm, keep[5], 2, a, NULL);
    if (rc != BVM_OK) goto done;
  }
  rc = sw_out_vstig(vm, SW_MSG_PUT, sid, c.key, c.value, c.ts, c.robot, 1);
done:
  sw_roots_pop(vm, &roots);
  return rc;
}

int sw_stig_receive(bvm_vm *vm, int kind, uint16_t sid, bvm_value key, bvm_value value,
                    uint16_t ts, uint16_t robot) {
  st_state *st = (st_state *)bvm_ext_get(vm, BVM_EXT_STIGMERGY);
  st_store *s = st == NULL ? NULL : find_store(st, sid);
  st_entry r, l;
  int32_t i;
  int rc;
  memset(&r, 0, sizeof r);
  r.key = key;
  r.value = value;
  r.ts = ts;
  r.robot = robot;
  if (s == NULL) { /* unknown stigmergy: PUT ignored, QUERY relayed */
    if (kind == SW_MSG_QUERY) return sw_out_vstig(vm, SW_MSG_QUERY, sid, key, value, ts, robot, 0);
    return BVM_OK;
  }
  i = store_find(s, key);
  if (i < 0) {
    if (kind == SW_MSG_QUERY && bvm_typeof(value) == BVM_TNIL) {
      return sw_out_vstig(vm, SW_MSG_QUERY, sid, key, value, ts, robot, 0);
    }
    if ((rc = store_version(vm, s, &r)) != BVM_OK) return rc;
    return sw_out_vstig(vm, SW_MSG_PUT, sid, key, value, ts, robot, 0);
  }
  l = s->e[i]; /* a copy: the pool may move below */
  if (l.ts < ts) {
    if ((rc = store_version(vm, s, &r)) != BVM_OK) return rc;
    return sw_out_vstig(vm, SW_MSG_PUT, sid, key, value, ts, robot, 0);
  }
  if (l.ts > ts) {
    if (kind == SW_MSG_QUERY) return sw_out_vstig(vm, SW_MSG_PUT, sid, l.key, l.value, l.ts, l.robot, 0);
    return BVM_OK;
  }
  if (l.robot != robot) return conflict(vm, st, s, &l, &r);
  return BVM_OK;
}
