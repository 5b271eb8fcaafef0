/*
 * neighbors.c -- neighbours: the global `neighbors`
 * structure (get filter kin nonkin foreach map reduce count broadcast listen
 * ignore, + `poses` once the host reports neighbours), the structures
 * returned by filter/map/kin/nonkin, the host entry points
 * bvm_neighbors_reset / bvm_neighbor_add, and the topic listeners called by
 * the incoming-message dispatcher.
 *
 * Choices: neighbors.map() keeps entries whose callback result is nil, as
 * the reference does (NEIGHBORS-MAP-NIL): they are counted by count() and visited by
 * foreach() with a nil value.  Iterations run over a snapshot of `poses`
 * (ITER-SNAPSHOT).
 *
 * Per-VM state: extension slot BVM_EXT_NEIGHBORS (the listener table and the
 * cached field names, all marked).
 */
#include <string.h>

#include "msg.h"
#include "swarm.h"

enum {
  NB_GET,
  NB_FILTER,
  NB_KIN,
  NB_NONKIN,
  NB_FOREACH,
  NB_MAP,
  NB_REDUCE,
  NB_COUNT,
  NB_BROADCAST,
  NB_LISTEN,
  NB_IGNORE,
  NB__N
};

static const char *const nb_names[NB__N] = {"get",    "filter", "kin",       "nonkin",
                                           "foreach", "map",    "reduce",    "count",
                                           "broadcast", "listen", "ignore"};

typedef struct {
  bvm_value listeners; /* topic string -> closure (stored raw), nil until used */
  bvm_value names[NB__N];
  bvm_value n_neighbors, n_poses, n_distance, n_azimuth, n_elevation;
  /* where the last lookups found `neighbors` (globals), `poses` (the
   * neighbour structure) and a topic's listener (bvm_table_get_hint) */
  uint32_t h_neighbors, h_poses, h_listener;
} nb_state;

static void nb_mark(bvm_vm *vm, void *p) {
  nb_state *st = (nb_state *)p;
  int i;
  bvm_mark(vm, st->listeners);
  for (i = 0; i < NB__N; i++) bvm_mark(vm, st->names[i]);
  bvm_mark(vm, st->n_neighbors);
  bvm_mark(vm, st->n_poses);
  bvm_mark(vm, st->n_distance);
  bvm_mark(vm, st->n_azimuth);
  bvm_mark(vm, st->n_elevation);
}

static void nb_destroy(bvm_vm *vm, void *p) { bvm_alloc(vm, p, sizeof(nb_state), 0); }

static const bvm_ext_ops nb_ops = {nb_mark, nb_destroy};

static nb_state *nb_get_state(bvm_vm *vm) {
  nb_state *st = (nb_state *)bvm_ext_get(vm, BVM_EXT_NEIGHBORS);
  int i;
  if (st != NULL) return st;
  st = (nb_state *)bvm_alloc(vm, NULL, 0, sizeof(nb_state));
  if (st == NULL) return NULL;
  st->listeners = bvm_nil();
  for (i = 0; i < NB__N; i++) st->names[i] = bvm_nil();
  st->n_neighbors = st->n_poses = bvm_nil();
  st->n_distance = st->n_azimuth = st->n_elevation = bvm_nil();
  st->h_neighbors = st->h_poses = st->h_listener = 0;
  if (bvm_ext_set(vm, BVM_EXT_NEIGHBORS, st, &nb_ops) != BVM_OK) {
    bvm_alloc(vm, st, sizeof(nb_state), 0);
    return NULL;
  }
  return st;
}

/* A name, interned on first use. */
static bvm_value nb_name(bvm_vm *vm, bvm_value *slot, const char *text) {
  if (bvm_typeof(*slot) != BVM_TSTRING) *slot = sw_name(vm, text);
  return *slot;
}

#define NB_STATE(st)                    \
  nb_state *st = nb_get_state(vm);      \
  if (st == NULL) return sw_fail(vm)

/* poses table of neighbour structure self (nil if none). */
static bvm_value poses_of(bvm_vm *vm, nb_state *st, bvm_value self) {
  bvm_value n, p = bvm_nil();
  if (bvm_typeof(self) != BVM_TTABLE) return p;
  n = nb_name(vm, &st->n_poses, "poses");
  if (bvm_typeof(n) != BVM_TSTRING) return p;
  if (bvm_table_get_hint(vm, self, n, &st->h_poses, &p) != BVM_OK) return bvm_nil();
  return bvm_typeof(p) == BVM_TTABLE ? p : bvm_nil();
}

static int nb_get(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_filter(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_kin(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_nonkin(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_foreach(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_map(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_reduce(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_count(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_broadcast(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_listen(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int nb_ignore(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);

static const bvm_native_fn nb_fns[NB__N] = {nb_get,    nb_filter, nb_kin,       nb_nonkin,
                                            nb_foreach, nb_map,   nb_reduce,    nb_count,
                                            nb_broadcast, nb_listen, nb_ignore};

/* Put the methods first..last (bound) into t. */
static int put_methods(bvm_vm *vm, nb_state *st, bvm_value t, int last) {
  int i, rc;
  for (i = 0; i <= last; i++) {
    bvm_value n = nb_name(vm, &st->names[i], nb_names[i]);
    if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
    if ((rc = sw_put_native(vm, t, n, nb_fns[i])) != BVM_OK) return rc;
  }
  return BVM_OK;
}

/* New neighbour structure {get filter kin nonkin foreach map reduce count,
 * poses = {}}; *poses receives the (empty) poses table. */
static int make_struct(bvm_vm *vm, nb_state *st, bvm_value *out, bvm_value *poses) {
  bvm_value t = bvm_table_new(vm), p, n;
  int rc;
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = put_methods(vm, st, t, NB_COUNT)) != BVM_OK) return rc;
  p = bvm_table_new(vm);
  if (bvm_typeof(p) != BVM_TTABLE) return sw_fail(vm);
  n = nb_name(vm, &st->n_poses, "poses");
  if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, t, n, p)) != BVM_OK) return rc;
  *out = t;
  *poses = p;
  return BVM_OK;
}

int bvm_lib_open_neighbors(bvm_vm *vm) {
  bvm_value t;
  int rc;
  NB_STATE(st);
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = put_methods(vm, st, t, NB_IGNORE)) != BVM_OK) return rc;
  if (bvm_typeof(nb_name(vm, &st->n_neighbors, "neighbors")) != BVM_TSTRING) return sw_fail(vm);
  return bvm_set_global(vm, "neighbors", t);
}

/* ------------------------------------------------------------ methods */

static int nb_count(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  bvm_value p;
  int rc;
  NB_STATE(st);
  (void)ud;
  (void)argv;
  if ((rc = sw_argc(vm, argc, 0)) != BVM_OK) return rc;
  p = poses_of(vm, st, self);
  *ret = bvm_int(bvm_typeof(p) == BVM_TTABLE ? (int32_t)bvm_table_size(p) : 0);
  return BVM_OK;
}

static int nb_get(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  bvm_value p;
  int rc;
  NB_STATE(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  p = poses_of(vm, st, self);
  if (bvm_typeof(p) != BVM_TTABLE) return BVM_OK;
  return bvm_table_get(vm, p, argv[0], ret);
}

static int nb_foreach(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                      bvm_value *ret) {
  sw_snap s;
  uint32_t i;
  int rc;
  NB_STATE(st);
  (void)ud;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((rc = sw_snap_take(vm, &s, poses_of(vm, st, self))) != BVM_OK) return rc;
  for (i = 0; i < s.n && rc == BVM_OK; i++) {
    bvm_value a[2];
    a[0] = SW_SNAP_KEY(&s, i);
    a[1] = SW_SNAP_VAL(&s, i);
    rc = bvm_call(vm, argv[0], 2, a, NULL);
  }
  sw_snap_free(vm, &s);
  return rc;
}

static int nb_reduce(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  sw_snap s;
  bvm_value acc;
  uint32_t i;
  int rc;
  NB_STATE(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((rc = sw_snap_take(vm, &s, poses_of(vm, st, self))) != BVM_OK) return rc;
  acc = argv[1];
  for (i = 0; i < s.n && rc == BVM_OK; i++) {
    bvm_value a[3];
    a[0] = SW_SNAP_KEY(&s, i);
    a[1] = SW_SNAP_VAL(&s, i);
    a[2] = acc;
    rc = bvm_call(vm, argv[0], 3, a, &acc);
  }
  sw_snap_free(vm, &s);
  if (rc == BVM_OK) *ret = acc;
  return rc;
}

enum { MODE_MAP, MODE_FILTER };

static int map_filter(bvm_vm *vm, nb_state *st, bvm_value self, int mode, int argc,
                      const bvm_value *argv, bvm_value *ret) {
  sw_snap s;
  sw_roots r;
  bvm_value keep[2];
  uint32_t i;
  int rc;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if ((rc = make_struct(vm, st, &keep[0], &keep[1])) != BVM_OK) return rc;
  if ((rc = sw_roots_push(vm, &r, keep, 2)) != BVM_OK) return rc;
  if ((rc = sw_snap_take(vm, &s, poses_of(vm, st, self))) != BVM_OK) {
    sw_roots_pop(vm, &r);
    return rc;
  }
  for (i = 0; i < s.n && rc == BVM_OK; i++) {
    bvm_value a[2], res = bvm_nil();
    a[0] = SW_SNAP_KEY(&s, i);
    a[1] = SW_SNAP_VAL(&s, i);
    rc = bvm_call(vm, argv[0], 2, a, &res);
    if (rc != BVM_OK) break;
    if (mode == MODE_MAP) {
      rc = sw_table_put_keepnil(vm, keep[1], a[0], res);
    } else if (bvm_truthy(res)) {
      rc = bvm_table_put(vm, keep[1], a[0], a[1]);
    }
  }
  sw_snap_free(vm, &s);
  sw_roots_pop(vm, &r);
  if (rc == BVM_OK) *ret = keep[0];
  return rc;
}

static int nb_map(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  NB_STATE(st);
  (void)ud;
  return map_filter(vm, st, self, MODE_MAP, argc, argv, ret);
}

static int nb_filter(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  NB_STATE(st);
  (void)ud;
  return map_filter(vm, st, self, MODE_FILTER, argc, argv, ret);
}

/* kin (want = 1) / nonkin (want = 0): relative to the swarm being executed. */
static int kin_nonkin(bvm_vm *vm, nb_state *st, bvm_value self, int want, int argc,
                      bvm_value *ret) {
  sw_snap s;
  bvm_value t, p;
  uint16_t swarm = 0;
  int inexec, rc;
  uint32_t i;
  if ((rc = sw_argc(vm, argc, 0)) != BVM_OK) return rc;
  if ((rc = make_struct(vm, st, &t, &p)) != BVM_OK) return rc;
  inexec = sw_swarm_top(vm, &swarm);
  if (!inexec && !want) { /* nonkin outside exec: empty */
    *ret = t;
    return BVM_OK;
  }
  /* no script code runs below: the snapshot needs no rooting, but the
   * helper roots it anyway */
  if ((rc = sw_snap_take(vm, &s, poses_of(vm, st, self))) != BVM_OK) return rc;
  for (i = 0; i < s.n && rc == BVM_OK; i++) {
    bvm_value k = SW_SNAP_KEY(&s, i);
    int in = 1;
    if (inexec) {
      in = bvm_typeof(k) == BVM_TINT && bvm_int_of(k) >= 0 && bvm_int_of(k) <= 65535 &&
           sw_robot_in_swarm(vm, (uint16_t)bvm_int_of(k), swarm);
    }
    if (in == want) rc = bvm_table_put(vm, p, k, SW_SNAP_VAL(&s, i));
  }
  sw_snap_free(vm, &s);
  if (rc == BVM_OK) *ret = t;
  return rc;
}

static int nb_kin(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                  bvm_value *ret) {
  NB_STATE(st);
  (void)ud;
  (void)argv;
  return kin_nonkin(vm, st, self, 1, argc, ret);
}

static int nb_nonkin(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  NB_STATE(st);
  (void)ud;
  (void)argv;
  return kin_nonkin(vm, st, self, 0, argc, ret);
}

static int nb_broadcast(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                        bvm_value *ret) {
  int rc;
  (void)ud;
  (void)self;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  return sw_out_broadcast(vm, argv[0], argv[1]);
}

static int nb_listen(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  NB_STATE(st);
  (void)ud;
  (void)self;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 2)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[1], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  if (bvm_typeof(st->listeners) != BVM_TTABLE) {
    st->listeners = bvm_table_new(vm);
    if (bvm_typeof(st->listeners) != BVM_TTABLE) return sw_fail(vm);
  }
  return bvm_table_put_raw(vm, st->listeners, argv[0], argv[1]);
}

static int nb_ignore(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  NB_STATE(st);
  (void)ud;
  (void)self;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TSTRING, "string")) != BVM_OK) return rc;
  if (bvm_typeof(st->listeners) != BVM_TTABLE) return BVM_OK;
  return bvm_table_put_raw(vm, st->listeners, argv[0], bvm_nil());
}

int sw_listener_dispatch(bvm_vm *vm, bvm_value topic, bvm_value value, uint16_t sender) {
  nb_state *st = (nb_state *)bvm_ext_get(vm, BVM_EXT_NEIGHBORS);
  bvm_value f = bvm_nil(), a[3];
  int rc;
  if (st == NULL || bvm_typeof(st->listeners) != BVM_TTABLE) return BVM_OK;
  if ((rc = bvm_table_get_hint(vm, st->listeners, topic, &st->h_listener, &f)) != BVM_OK)
    return rc;
  if (bvm_typeof(f) != BVM_TCLOSURE) return BVM_OK; /* no listener: dropped */
  a[0] = topic;
  a[1] = value;
  a[2] = bvm_int(sender);
  return bvm_call(vm, f, 3, a, NULL);
}

/* ------------------------------------------------------- host entry */

static int global_neighbors(bvm_vm *vm, nb_state *st, bvm_value *out) {
  bvm_value t;
  bvm_state s = bvm_get_state(vm);
  if (s == BVM_STATE_ERROR) return sw_fail(vm);
  if (s == BVM_STATE_NOCODE) return bvm_raise(vm, BVM_ERR_STATE, "no code loaded");
  t = nb_name(vm, &st->n_neighbors, "neighbors");
  if (bvm_typeof(t) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_table_get_hint(vm, bvm_globals_table(vm), t, &st->h_neighbors, &t) != BVM_OK)
    return sw_fail(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return sw_expect(vm, t, BVM_TTABLE, "table");
  *out = t;
  return BVM_OK;
}

int bvm_neighbors_reset(bvm_vm *vm) {
  bvm_value t = bvm_nil(), p, n;
  int rc;
  NB_STATE(st);
  if ((rc = global_neighbors(vm, st, &t)) != BVM_OK) return rc;
  n = nb_name(vm, &st->n_poses, "poses");
  if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
  p = bvm_table_new(vm);
  if (bvm_typeof(p) != BVM_TTABLE) return sw_fail(vm);
  return bvm_table_put_hint(vm, t, n, p, &st->h_poses);
}

int bvm_neighbor_add(bvm_vm *vm, uint16_t robot, float distance, float azimuth,
                     float elevation) {
  bvm_value t = bvm_nil(), p = bvm_nil(), e, n;
  int rc;
  NB_STATE(st);
  if ((rc = global_neighbors(vm, st, &t)) != BVM_OK) return rc;
  n = nb_name(vm, &st->n_poses, "poses");
  if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
  if ((rc = bvm_table_get(vm, t, n, &p)) != BVM_OK) return rc;
  if (bvm_typeof(p) != BVM_TTABLE) {
    p = bvm_table_new(vm);
    if (bvm_typeof(p) != BVM_TTABLE) return sw_fail(vm);
    if ((rc = bvm_table_put(vm, t, n, p)) != BVM_OK) return rc;
  }
  e = bvm_table_new(vm);
  if (bvm_typeof(e) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, p, bvm_int(robot), e)) != BVM_OK) return rc;
  n = nb_name(vm, &st->n_distance, "distance");
  if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, e, n, bvm_float(distance))) != BVM_OK) return rc;
  n = nb_name(vm, &st->n_azimuth, "azimuth");
  if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
  if ((rc = bvm_table_put(vm, e, n, bvm_float(azimuth))) != BVM_OK) return rc;
  n = nb_name(vm, &st->n_elevation, "elevation");
  if (bvm_typeof(n) != BVM_TSTRING) return sw_fail(vm);
  return bvm_table_put(vm, e, n, bvm_float(elevation));
}

int bvm_neighbors_set(bvm_vm *vm, uint32_t n, const uint16_t *ids, const float *dist,
                      const float *azi, const float *ele) {
  bvm_value t = bvm_nil(), p, np, nd, na, ne;
  int rc;
  NB_STATE(st);
  if ((rc = global_neighbors(vm, st, &t)) != BVM_OK) return rc;
  if (n > 0 && (ids == NULL || dist == NULL || azi == NULL || ele == NULL))
    return bvm_raise(vm, BVM_ERR_STATE, "neighbour arrays missing");
  np = nb_name(vm, &st->n_poses, "poses");
  if (bvm_typeof(np) != BVM_TSTRING) return sw_fail(vm);
  p = bvm_table_new_sized(vm, n);
  if (bvm_typeof(p) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = bvm_table_put_hint(vm, t, np, p, &st->h_poses)) != BVM_OK) return rc;
  if (n == 0) return BVM_OK;
  /* interned in the order the first bvm_neighbor_add interns them */
  nd = nb_name(vm, &st->n_distance, "distance");
  if (bvm_typeof(nd) != BVM_TSTRING) return sw_fail(vm);
  na = nb_name(vm, &st->n_azimuth, "azimuth");
  if (bvm_typeof(na) != BVM_TSTRING) return sw_fail(vm);
  ne = nb_name(vm, &st->n_elevation, "elevation");
  if (bvm_typeof(ne) != BVM_TSTRING) return sw_fail(vm);
  return sw_poses_fill(vm, p, n, ids, dist, azi, ele, nd, na, ne);
}
