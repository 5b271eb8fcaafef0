/*
 * swarm.c -- swarms: the global `swarm` (create union
 * intersection difference id), swarm tables (id others join leave in select
 * exec), this robot's membership table, the neighbour membership table fed
 * by SWARM_LIST/JOIN/LEAVE messages (with ages), the swarm stack of running
 * `exec`s and the every-10th-process_out SWARM_LIST timer.
 *
 * Per-VM state: extension slot BVM_EXT_SWARM (no script values held).
 */
#include <string.h>

#include "msg.h"
#include "swarm.h"

#define SW_LIST_PERIOD 10   /* process_out calls between SWARM_LISTs */
#define SW_MEMBER_TIMEOUT 50 /* neighbour entries older than this expire */

typedef struct {
  uint16_t id;
  uint8_t member; /* 0 = not member, else the value that made it one */
} sw_swarm;

typedef struct {
  uint16_t robot;
  uint16_t age;
  uint16_t *ids;
  uint32_t n, cap;
} sw_member;

typedef struct {
  sw_swarm *sw; /* in creation order */
  uint32_t nsw, capsw;
  sw_member *mem;
  uint32_t nmem, capmem;
  uint16_t *stack;
  uint32_t nstack, capstack;
  uint32_t timer;
  /* runtime names (kept alive by sw_name) */
  bvm_value n_id, n_others, n_join, n_leave, n_in, n_select, n_exec;
} sw_state;

static void swarm_mark(bvm_vm *vm, void *p) {
  (void)vm;
  (void)p; /* names are kept alive by msg.c; nothing else is a value */
}

static void member_free(bvm_vm *vm, sw_member *m) {
  if (m->ids != NULL) bvm_alloc(vm, m->ids, sizeof(uint16_t) * m->cap, 0);
  m->ids = NULL;
  m->n = m->cap = 0;
}

static void swarm_destroy(bvm_vm *vm, void *p) {
  sw_state *st = (sw_state *)p;
  uint32_t i;
  if (st->sw != NULL) bvm_alloc(vm, st->sw, sizeof(sw_swarm) * st->capsw, 0);
  for (i = 0; i < st->nmem; i++) member_free(vm, &st->mem[i]);
  if (st->mem != NULL) bvm_alloc(vm, st->mem, sizeof(sw_member) * st->capmem, 0);
  if (st->stack != NULL) bvm_alloc(vm, st->stack, sizeof(uint16_t) * st->capstack, 0);
  bvm_alloc(vm, st, sizeof(sw_state), 0);
}

static const bvm_ext_ops swarm_ops = {swarm_mark, swarm_destroy};

static sw_state *swarm_state(bvm_vm *vm) {
  sw_state *st = (sw_state *)bvm_ext_get(vm, BVM_EXT_SWARM);
  if (st != NULL) return st;
  st = (sw_state *)bvm_alloc(vm, NULL, 0, sizeof(sw_state));
  if (st == NULL) return NULL;
  memset(st, 0, sizeof(*st));
  st->timer = SW_LIST_PERIOD;
  st->n_id = st->n_others = st->n_join = st->n_leave = bvm_nil();
  st->n_in = st->n_select = st->n_exec = bvm_nil();
  if (bvm_ext_set(vm, BVM_EXT_SWARM, st, &swarm_ops) != BVM_OK) {
    bvm_alloc(vm, st, sizeof(sw_state), 0);
    return NULL;
  }
  return st;
}

static sw_swarm *find_swarm(sw_state *st, uint16_t id) {
  uint32_t i;
  for (i = 0; i < st->nsw; i++) {
    if (st->sw[i].id == id) return &st->sw[i];
  }
  return NULL;
}

/* Set the membership of swarm id (creating the entry). */
static int set_member(bvm_vm *vm, sw_state *st, uint16_t id, uint8_t v) {
  sw_swarm *s = find_swarm(st, id);
  if (s == NULL) {
    sw_swarm *nv = (sw_swarm *)sw_grow(vm, st->sw, &st->capsw, st->nsw + 1, sizeof(sw_swarm));
    if (nv == NULL) return sw_fail(vm);
    st->sw = nv;
    s = &st->sw[st->nsw++];
    s->id = id;
  }
  s->member = v;
  return BVM_OK;
}

static int unknown_swarm(bvm_vm *vm) { return bvm_raise(vm, BVM_ERR_SWARM, "%s", ""); }

/* The swarm entry named by the `id` field of table t; NULL if t is not a
 * table, its id is not an integer or names no swarm of this VM. */
static sw_swarm *swarm_of(bvm_vm *vm, sw_state *st, bvm_value t) {
  bvm_value id;
  if (bvm_typeof(t) != BVM_TTABLE) return NULL;
  if (bvm_table_get(vm, t, st->n_id, &id) != BVM_OK) return NULL;
  if (bvm_typeof(id) != BVM_TINT) return NULL;
  return find_swarm(st, (uint16_t)bvm_int_of(id));
}

/* ------------------------------------------------------ swarm tables */

static int sw_others(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int sw_join(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int sw_leave(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int sw_in(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int sw_select(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);
static int sw_exec(bvm_vm *, void *, bvm_value, int, const bvm_value *, bvm_value *);

/* Intern the swarm table field names (as upstream: on the first swarm.create
 * or set operation). */
static int swarm_names(bvm_vm *vm, sw_state *st) {
  if (bvm_typeof(st->n_exec) == BVM_TSTRING) return BVM_OK;
  if (bvm_typeof(st->n_id = sw_name(vm, "id")) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_typeof(st->n_others = sw_name(vm, "others")) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_typeof(st->n_join = sw_name(vm, "join")) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_typeof(st->n_leave = sw_name(vm, "leave")) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_typeof(st->n_in = sw_name(vm, "in")) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_typeof(st->n_select = sw_name(vm, "select")) != BVM_TSTRING) return sw_fail(vm);
  if (bvm_typeof(st->n_exec = sw_name(vm, "exec")) != BVM_TSTRING) return sw_fail(vm);
  return BVM_OK;
}

/* New swarm table {others, join, leave, in, select, exec, id}, filled in
 * upstream's order so that iterating it gives upstream's order
 * (docs/compatibility.md BUILTIN-ORDER): upstream stores `others` a second
 * time after `exec` (which moves it to the end of its bucket) and `id` last. */
static int make_swarm_table(bvm_vm *vm, sw_state *st, uint16_t id, bvm_value *out) {
  bvm_value t;
  int rc;
  if ((rc = swarm_names(vm, st)) != BVM_OK) return rc;
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  if ((rc = sw_put_native(vm, t, st->n_others, sw_others)) != BVM_OK) return rc;
  if ((rc = sw_put_native(vm, t, st->n_join, sw_join)) != BVM_OK) return rc;
  if ((rc = sw_put_native(vm, t, st->n_leave, sw_leave)) != BVM_OK) return rc;
  if ((rc = sw_put_native(vm, t, st->n_in, sw_in)) != BVM_OK) return rc;
  if ((rc = sw_put_native(vm, t, st->n_select, sw_select)) != BVM_OK) return rc;
  if ((rc = sw_put_native(vm, t, st->n_exec, sw_exec)) != BVM_OK) return rc;
  if ((rc = sw_put_native(vm, t, st->n_others, sw_others)) != BVM_OK) return rc;
  if ((rc = bvm_table_put(vm, t, st->n_id, bvm_int(id))) != BVM_OK) return rc;
  *out = t;
  return BVM_OK;
}

#define SW_STATE_OR_FAIL(st)                 \
  sw_state *st = swarm_state(vm);            \
  if (st == NULL) return sw_fail(vm);        \
  if ((rc = swarm_names(vm, st)) != BVM_OK) return rc

static int sw_others(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  sw_swarm *s;
  uint16_t id2;
  uint8_t v;
  SW_STATE_OR_FAIL(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((s = swarm_of(vm, st, self)) == NULL) return unknown_swarm(vm);
  if ((rc = sw_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
  id2 = (uint16_t)bvm_int_of(argv[0]);
  v = s->member ? 0 : 1;
  if ((rc = set_member(vm, st, id2, v)) != BVM_OK) return rc;
  if (v && (rc = sw_out_joinleave(vm, SW_MSG_JOIN, id2)) != BVM_OK) return rc;
  return make_swarm_table(vm, st, id2, ret);
}

/* s.join() / s.leave(): membership := member, then queue JOIN or LEAVE. */
static int join_or_leave(bvm_vm *vm, bvm_value self, int argc, uint8_t member) {
  int rc;
  sw_swarm *s;
  SW_STATE_OR_FAIL(st);
  if ((rc = sw_argc(vm, argc, 0)) != BVM_OK) return rc;
  if ((s = swarm_of(vm, st, self)) == NULL) return unknown_swarm(vm);
  s->member = member;
  return sw_out_joinleave(vm, member ? SW_MSG_JOIN : SW_MSG_LEAVE, s->id);
}

static int sw_join(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  (void)ud;
  (void)argv;
  (void)ret;
  return join_or_leave(vm, self, argc, 1);
}

static int sw_leave(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  (void)ud;
  (void)argv;
  (void)ret;
  return join_or_leave(vm, self, argc, 0);
}

static int sw_in(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  int rc;
  sw_swarm *s;
  SW_STATE_OR_FAIL(st);
  (void)ud;
  (void)argv;
  if ((rc = sw_argc(vm, argc, 0)) != BVM_OK) return rc;
  if ((s = swarm_of(vm, st, self)) == NULL) return unknown_swarm(vm);
  *ret = bvm_int(s->member);
  return BVM_OK;
}

static int sw_select(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  sw_swarm *s;
  uint8_t v;
  SW_STATE_OR_FAIL(st);
  (void)ud;
  (void)ret;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((s = swarm_of(vm, st, self)) == NULL) return unknown_swarm(vm);
  if ((rc = sw_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
  v = (uint8_t)bvm_int_of(argv[0]);
  s->member = v;
  return sw_out_joinleave(vm, v ? SW_MSG_JOIN : SW_MSG_LEAVE, s->id);
}

static int sw_exec(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                   bvm_value *ret) {
  int rc;
  sw_swarm *s;
  uint16_t id;
  SW_STATE_OR_FAIL(st);
  (void)ud;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((s = swarm_of(vm, st, self)) == NULL) return unknown_swarm(vm);
  if (!s->member) return BVM_OK; /* nil */
  if ((rc = sw_expect(vm, argv[0], BVM_TCLOSURE, "closure")) != BVM_OK) return rc;
  id = s->id;
  {
    uint16_t *nv = (uint16_t *)sw_grow(vm, st->stack, &st->capstack, st->nstack + 1, sizeof(uint16_t));
    if (nv == NULL) return sw_fail(vm);
    st->stack = nv;
  }
  st->stack[st->nstack++] = id;
  rc = bvm_call(vm, argv[0], 0, NULL, ret);
  if (st->nstack > 0) st->nstack--;
  return rc;
}

/* ------------------------------------------------------ global swarm */

static int sw_create(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                     bvm_value *ret) {
  int rc;
  uint16_t id;
  SW_STATE_OR_FAIL(st);
  (void)ud;
  (void)self;
  if ((rc = sw_argc(vm, argc, 1)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
  id = (uint16_t)bvm_int_of(argv[0]);
  if (find_swarm(st, id) == NULL && (rc = set_member(vm, st, id, 0)) != BVM_OK) return rc;
  return make_swarm_table(vm, st, id, ret);
}

/* Membership (0/1) of the swarm described by table t for set operations. */
static int operand(bvm_vm *vm, sw_state *st, bvm_value t, int *member) {
  bvm_value id;
  sw_swarm *s;
  int rc;
  if ((rc = sw_expect(vm, t, BVM_TTABLE, "table")) != BVM_OK) return rc;
  if ((rc = bvm_table_get(vm, t, st->n_id, &id)) != BVM_OK) return rc;
  if (bvm_typeof(id) != BVM_TINT) return unknown_swarm(vm);
  s = find_swarm(st, (uint16_t)bvm_int_of(id));
  *member = s != NULL && s->member != 0;
  return BVM_OK;
}

enum { SET_UNION, SET_INTERSECTION, SET_DIFFERENCE };

static int set_op(bvm_vm *vm, int op, int argc, const bvm_value *argv, bvm_value *ret) {
  int rc, a, b;
  uint16_t id;
  uint8_t v;
  SW_STATE_OR_FAIL(st);
  if ((rc = sw_argc(vm, argc, 3)) != BVM_OK) return rc;
  if ((rc = sw_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
  id = (uint16_t)bvm_int_of(argv[0]);
  if ((rc = operand(vm, st, argv[1], &a)) != BVM_OK) return rc;
  if ((rc = operand(vm, st, argv[2], &b)) != BVM_OK) return rc;
  switch (op) {
    case SET_UNION:
      v = (uint8_t)(a || b);
      break;
    case SET_INTERSECTION:
      v = (uint8_t)(a && b);
      break;
    default:
      v = (uint8_t)(a && !b);
      break;
  }
  if ((rc = set_member(vm, st, id, v)) != BVM_OK) return rc;
  if (v && (rc = sw_out_joinleave(vm, SW_MSG_JOIN, id)) != BVM_OK) return rc;
  return make_swarm_table(vm, st, id, ret);
}

static int sw_union(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                    bvm_value *ret) {
  (void)ud;
  (void)self;
  return set_op(vm, SET_UNION, argc, argv, ret);
}

static int sw_intersection(bvm_vm *vm, void *ud, bvm_value self, int argc,
                           const bvm_value *argv, bvm_value *ret) {
  (void)ud;
  (void)self;
  return set_op(vm, SET_INTERSECTION, argc, argv, ret);
}

static int sw_difference(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                         bvm_value *ret) {
  (void)ud;
  (void)self;
  return set_op(vm, SET_DIFFERENCE, argc, argv, ret);
}

/* swarm.id(): innermost running swarm; swarm.id(n): n levels from the top
 * (1 = innermost), clamped to the outermost (SWARM-ID-ARG fixed: one argument is
 * enough).  n <= 0 counts as 1. nil outside any exec. */
static int sw_id(bvm_vm *vm, void *ud, bvm_value self, int argc, const bvm_value *argv,
                 bvm_value *ret) {
  sw_state *st = swarm_state(vm);
  uint32_t pos = 1;
  int rc;
  (void)ud;
  (void)self;
  if (st == NULL) return sw_fail(vm);
  if (argc >= 1) {
    int32_t n;
    if ((rc = sw_expect(vm, argv[0], BVM_TINT, "integer")) != BVM_OK) return rc;
    n = bvm_int_of(argv[0]);
    pos = n < 1 ? 1u : (uint32_t)n;
  }
  if (st->nstack == 0) return BVM_OK;
  if (pos > st->nstack) pos = st->nstack;
  *ret = bvm_int(st->stack[st->nstack - pos]);
  return BVM_OK;
}

int bvm_lib_open_swarm(bvm_vm *vm) {
  static const char *const names[] = {"create", "union", "intersection", "difference", "id"};
  static const bvm_native_fn fns[] = {sw_create, sw_union, sw_intersection, sw_difference,
                                      sw_id};
  sw_state *st = swarm_state(vm);
  bvm_value t, name;
  size_t i;
  int rc;
  if (st == NULL) return sw_fail(vm);
  if (bvm_typeof(name = sw_name(vm, "swarm")) != BVM_TSTRING) return sw_fail(vm);
  t = bvm_table_new(vm);
  if (bvm_typeof(t) != BVM_TTABLE) return sw_fail(vm);
  for (i = 0; i < sizeof(names) / sizeof(names[0]); i++) {
    bvm_value f = sw_name(vm, names[i]);
    if (bvm_typeof(f) != BVM_TSTRING) return sw_fail(vm);
    if ((rc = sw_put_native(vm, t, f, fns[i])) != BVM_OK) return rc;
  }
  return bvm_set_global(vm, "swarm", t);
}

/* ------------------------------------------------ hooks for msg.c etc. */

int sw_swarm_tick(bvm_vm *vm) {
  sw_state *st = (sw_state *)bvm_ext_get(vm, BVM_EXT_SWARM);
  uint16_t *ids;
  uint32_t n = 0, i, b;
  int rc;
  if (st == NULL) return BVM_OK;
  if (st->timer > 0) st->timer--;
  if (st->timer > 0 || st->nsw == 0) return BVM_OK;
  st->timer = SW_LIST_PERIOD;
  ids = (uint16_t *)bvm_alloc(vm, NULL, 0, sizeof(uint16_t) * st->nsw);
  if (ids == NULL) return BVM_ERR_MEMORY;
  /* the reference lists its swarm dictionary: buckets id mod 10, then
   * creation order */
  for (b = 0; b < 10; b++) {
    for (i = 0; i < st->nsw; i++) {
      if (st->sw[i].id % 10 == b && st->sw[i].member) ids[n++] = st->sw[i].id;
    }
  }
  rc = sw_out_list(vm, ids, n);
  bvm_alloc(vm, ids, sizeof(uint16_t) * st->nsw, 0);
  return rc;
}

/* The neighbour membership table is sorted by robot id (binary search). */
static uint32_t member_pos(const sw_state *st, uint16_t robot) {
  uint32_t lo = 0, hi = st->nmem;
  while (lo < hi) {
    uint32_t mid = lo + (hi - lo) / 2;
    if (st->mem[mid].robot < robot) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  return lo;
}

static sw_member *find_member(sw_state *st, uint16_t robot, uint32_t *idx) {
  uint32_t i = member_pos(st, robot);
  if (i >= st->nmem || st->mem[i].robot != robot) return NULL;
  if (idx != NULL) *idx = i;
  return &st->mem[i];
}

static sw_member *new_member(bvm_vm *vm, sw_state *st, uint16_t robot) {
  sw_member *m;
  uint32_t i;
  m = (sw_member *)sw_grow(vm, st->mem, &st->capmem, st->nmem + 1, sizeof(sw_member));
  if (m == NULL) return NULL;
  st->mem = m;
  i = member_pos(st, robot);
  if (i < st->nmem) memmove(st->mem + i + 1, st->mem + i, sizeof(sw_member) * (st->nmem - i));
  st->nmem++;
  m = &st->mem[i];
  m->robot = robot;
  m->age = 0;
  m->ids = NULL;
  m->n = m->cap = 0;
  return m;
}

static void remove_member(bvm_vm *vm, sw_state *st, uint32_t i) {
  member_free(vm, &st->mem[i]);
  memmove(st->mem + i, st->mem + i + 1, sizeof(sw_member) * (st->nmem - i - 1));
  st->nmem--;
}

int sw_members_list(bvm_vm *vm, uint16_t robot, const uint16_t *ids, uint32_t n) {
  sw_state *st = swarm_state(vm);
  sw_member *m;
  uint32_t i, j;
  if (st == NULL) return sw_fail(vm);
  m = find_member(st, robot, NULL);
  if (m == NULL && (m = new_member(vm, st, robot)) == NULL) return BVM_ERR_MEMORY;
  {
    uint16_t *nv = (uint16_t *)sw_grow(vm, m->ids, &m->cap, n > 0 ? n : 1, sizeof(uint16_t));
    if (nv == NULL) return sw_fail(vm);
    m->ids = nv;
  }
  m->n = 0;
  for (i = 0; i < n; i++) { /* keep each id once */
    for (j = 0; j < m->n && m->ids[j] != ids[i]; j++) {
    }
    if (j == m->n) m->ids[m->n++] = ids[i];
  }
  m->age = 0;
  return BVM_OK;
}

int sw_members_join(bvm_vm *vm, uint16_t robot, uint16_t swarm) {
  sw_state *st = swarm_state(vm);
  sw_member *m;
  uint32_t j;
  if (st == NULL) return sw_fail(vm);
  m = find_member(st, robot, NULL);
  if (m == NULL && (m = new_member(vm, st, robot)) == NULL) return BVM_ERR_MEMORY;
  m->age = 0;
  for (j = 0; j < m->n; j++) {
    if (m->ids[j] == swarm) return BVM_OK;
  }
  {
    uint16_t *nv = (uint16_t *)sw_grow(vm, m->ids, &m->cap, m->n + 1, sizeof(uint16_t));
    if (nv == NULL) return sw_fail(vm);
    m->ids = nv;
  }
  m->ids[m->n++] = swarm;
  return BVM_OK;
}

int sw_members_leave(bvm_vm *vm, uint16_t robot, uint16_t swarm) {
  sw_state *st = swarm_state(vm);
  sw_member *m;
  uint32_t i, j;
  if (st == NULL) return sw_fail(vm);
  m = find_member(st, robot, &i);
  if (m == NULL) return BVM_OK; /* unknown sender: ignored */
  m->age = 0;
  for (j = 0; j < m->n; j++) {
    if (m->ids[j] == swarm) {
      memmove(m->ids + j, m->ids + j + 1, sizeof(uint16_t) * (m->n - j - 1));
      m->n--;
      break;
    }
  }
  if (m->n == 0) remove_member(vm, st, i);
  return BVM_OK;
}

void sw_members_age(bvm_vm *vm) {
  sw_state *st = (sw_state *)bvm_ext_get(vm, BVM_EXT_SWARM);
  uint32_t i, j = 0;
  if (st == NULL) return;
  for (i = 0; i < st->nmem; i++) { /* age and compact in one pass */
    sw_member *m = &st->mem[i];
    if (m->age < UINT16_MAX) m->age++;
    if (m->age > SW_MEMBER_TIMEOUT) {
      member_free(vm, m);
    } else {
      if (j != i) st->mem[j] = *m;
      j++;
    }
  }
  st->nmem = j;
}

int sw_swarm_top(bvm_vm *vm, uint16_t *swarm) {
  const sw_state *st = (const sw_state *)bvm_ext_get(vm, BVM_EXT_SWARM);
  if (st == NULL || st->nstack == 0) return 0;
  *swarm = st->stack[st->nstack - 1];
  return 1;
}

int sw_robot_in_swarm(bvm_vm *vm, uint16_t robot, uint16_t swarm) {
  sw_state *st = (sw_state *)bvm_ext_get(vm, BVM_EXT_SWARM);
  const sw_member *m;
  uint32_t j;
  if (st == NULL) return 0;
  m = find_member(st, robot, NULL);
  if (m == NULL) return 0;
  for (j = 0; j < m->n; j++) {
    if (m->ids[j] == swarm) return 1;
  }
  return 0;
}
