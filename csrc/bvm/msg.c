/*
 * msg.c -- messages of the swarm runtime (upstream's wire format): object encoding,
 * the outgoing priority queues with their merge rules, the incoming queue
 * and its processing order, and the host entry points of bvm.h
 * (bvm_in_push, bvm_process_in, bvm_process_out, bvm_out_*,
 * bvm_msg_rejected).  Also the small helpers shared by swarm.c,
 * neighbors.c and stigmergy.c (msg.h).
 *
 * Incoming messages are untrusted: every read is bounds-checked, nesting is
 * limited, strings with NUL bytes, unknown type bytes, invalid table keys,
 * closures that do not name a function of the loaded module, trailing bytes
 * and unknown kinds make the message "malformed": it is skipped and counted
 * (bvm_msg_rejected), nothing is raised and the VM is not modified beyond
 * possibly interning strings.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "msg.h"

/* --------------------------------------------------------------- state */

typedef struct {
  uint8_t *data;
  uint32_t len;
  uint16_t sid; /* swarm id (JOIN/LEAVE) or stigmergy id (PUT/QUERY) */
  uint16_t ts;  /* PUT/QUERY timestamp */
  uint32_t vh;  /* PUT/QUERY: hash of (sid, key) */
  bvm_value key; /* PUT/QUERY key (marked) */
} sw_out;

typedef struct {
  sw_out *v;
  uint32_t head, n, cap;
} sw_queue;

/* A received message.  Processing order (upstream's): senders by (id mod 20),
 * ties by their oldest pending message; one sender's messages newest first.
 * Sorting by (rid % 20, first, -seq) reproduces it, where first is the
 * sequence number of the sender's oldest pending message. */
typedef struct {
  uint32_t off; /* bytes inbuf[off .. off + len) */
  uint32_t len;
  uint16_t rid;
  uint64_t seq;   /* push order */
  uint64_t first; /* filled when sorting */
} sw_in;

typedef struct {
  sw_queue q[SW_MSG__COUNT]; /* q[SW_MSG_LIST] unused: the LIST is below */
  int list_pending;
  uint16_t *list;
  uint32_t nlist, caplist;
  uint8_t *listbuf;
  size_t listcap;
  sw_in *in;
  uint32_t nin, capin;
  uint64_t inseq;
  uint8_t *inbuf; /* the bytes of the pending messages, back to back */
  uint32_t inlen, incap;
  int processing;
  uint64_t rejected;
  /* counting filter over the (sid, key) hashes of pending PUT/QUERY
   * messages: a zero counter proves there is no duplicate to look for */
  uint32_t *vcnt;
  uint32_t vmask, vpending;
  sw_roots *roots;
  bvm_value *names;
  uint32_t nnames, capnames;
} sw_msgstate;

static void msg_mark(bvm_vm *vm, void *p) {
  sw_msgstate *st = (sw_msgstate *)p;
  const sw_roots *r;
  uint32_t i, k;
  for (k = SW_MSG_PUT; k <= SW_MSG_QUERY; k++) {
    const sw_queue *q = &st->q[k];
    for (i = 0; i < q->n; i++) bvm_mark(vm, q->v[q->head + i].key);
  }
  for (r = st->roots; r != NULL; r = r->prev) {
    for (i = 0; i < r->n; i++) bvm_mark(vm, r->vals[i]);
  }
  for (i = 0; i < st->nnames; i++) bvm_mark(vm, st->names[i]);
}

static void queue_clear(bvm_vm *vm, sw_queue *q) {
  uint32_t i;
  for (i = 0; i < q->n; i++) {
    sw_out *m = &q->v[q->head + i];
    if (m->data != NULL) bvm_alloc(vm, m->data, m->len, 0);
  }
  q->head = 0;
  q->n = 0;
}

static void msg_destroy(bvm_vm *vm, void *p) {
  sw_msgstate *st = (sw_msgstate *)p;
  uint32_t i;
  for (i = 0; i < SW_MSG__COUNT; i++) {
    queue_clear(vm, &st->q[i]);
    if (st->q[i].v != NULL) bvm_alloc(vm, st->q[i].v, sizeof(sw_out) * st->q[i].cap, 0);
  }
  if (st->list != NULL) bvm_alloc(vm, st->list, sizeof(uint16_t) * st->caplist, 0);
  if (st->listbuf != NULL) bvm_alloc(vm, st->listbuf, st->listcap, 0);
  if (st->inbuf != NULL) bvm_alloc(vm, st->inbuf, st->incap, 0);
  if (st->in != NULL) bvm_alloc(vm, st->in, sizeof(sw_in) * st->capin, 0);
  if (st->names != NULL) bvm_alloc(vm, st->names, sizeof(bvm_value) * st->capnames, 0);
  if (st->vcnt != NULL) bvm_alloc(vm, st->vcnt, sizeof(uint32_t) * ((size_t)st->vmask + 1), 0);
  bvm_alloc(vm, st, sizeof(sw_msgstate), 0);
}

static const bvm_ext_ops msg_ops = {msg_mark, msg_destroy};

static sw_msgstate *msg_state(bvm_vm *vm) {
  sw_msgstate *st = (sw_msgstate *)bvm_ext_get(vm, BVM_EXT_MESSAGES);
  if (st != NULL) return st;
  st = (sw_msgstate *)bvm_alloc(vm, NULL, 0, sizeof(sw_msgstate));
  if (st == NULL) return NULL;
  memset(st, 0, sizeof(*st));
  if (bvm_ext_set(vm, BVM_EXT_MESSAGES, st, &msg_ops) != BVM_OK) {
    bvm_alloc(vm, st, sizeof(sw_msgstate), 0);
    return NULL;
  }
  return st;
}

static const sw_msgstate *msg_state_c(const bvm_vm *vm) {
  return (const sw_msgstate *)bvm_ext_get(vm, BVM_EXT_MESSAGES);
}

void *sw_grow(bvm_vm *vm, void *arr, uint32_t *cap, uint32_t need, size_t esz) {
  uint32_t ncap;
  void *nv;
  if (need <= *cap && arr != NULL) return arr;
  ncap = *cap ? *cap : 4;
  while (ncap < need) {
    if (ncap > UINT32_MAX / 2) {
      bvm_raise(vm, BVM_ERR_MEMORY, "queue too long");
      return NULL;
    }
    ncap *= 2;
  }
  nv = bvm_alloc(vm, arr, esz * *cap, esz * ncap);
  if (nv == NULL) return NULL;
  *cap = ncap;
  return nv;
}

/* -------------------------------------------------------------- helpers */

int sw_fail(bvm_vm *vm) {
  bvm_error e = bvm_error_code(vm);
  return e != BVM_OK ? (int)e : BVM_ERR_MEMORY;
}

int sw_argc(bvm_vm *vm, int argc, int n) {
  if (argc == n) return BVM_OK;
  return bvm_raise(vm, BVM_ERR_LNUM, "expected %d parameters, got %d", n, argc);
}

int sw_expect(bvm_vm *vm, bvm_value v, bvm_type t, const char *name) {
  if (bvm_typeof(v) == t) return BVM_OK;
  return bvm_raise(vm, BVM_ERR_TYPE, "expected %s, got %s", name, bvm_type_name(bvm_typeof(v)));
}

bvm_value sw_name(bvm_vm *vm, const char *name) {
  sw_msgstate *st = msg_state(vm);
  bvm_value s;
  uint32_t i;
  if (st == NULL) return bvm_nil();
  s = bvm_cstring(vm, name);
  if (bvm_typeof(s) != BVM_TSTRING) return bvm_nil();
  for (i = 0; i < st->nnames; i++) {
    if (st->names[i] == s) return s;
  }
  {
    bvm_value *nv = (bvm_value *)sw_grow(vm, st->names, &st->capnames, st->nnames + 1, sizeof(bvm_value));
    if (nv == NULL) return bvm_nil();
    st->names = nv;
  }
  st->names[st->nnames++] = s;
  return s;
}

int sw_put_native(bvm_vm *vm, bvm_value t, bvm_value field, bvm_native_fn fn) {
  const char *name = bvm_string_data(field, NULL);
  bvm_value c = bvm_native(vm, name, fn, NULL);
  if (bvm_typeof(c) != BVM_TCLOSURE) return sw_fail(vm);
  return bvm_table_put(vm, t, field, c);
}

int sw_roots_push(bvm_vm *vm, sw_roots *r, bvm_value *vals, uint32_t n) {
  sw_msgstate *st = msg_state(vm);
  r->vals = vals;
  r->n = n;
  r->prev = NULL;
  if (st == NULL) return sw_fail(vm);
  r->prev = st->roots;
  st->roots = r;
  return BVM_OK;
}

void sw_roots_pop(bvm_vm *vm, sw_roots *r) {
  sw_msgstate *st = (sw_msgstate *)bvm_ext_get(vm, BVM_EXT_MESSAGES);
  if (st == NULL) return;
  if (st->roots == r) {
    st->roots = r->prev;
  } else { /* not LIFO: unlink wherever it is */
    sw_roots *p = st->roots;
    while (p != NULL && p->prev != r) p = p->prev;
    if (p != NULL) p->prev = r->prev;
  }
}

int sw_snap_take(bvm_vm *vm, sw_snap *s, bvm_value t) {
  uint32_t n = bvm_typeof(t) == BVM_TTABLE ? bvm_table_size(t) : 0;
  uint32_t i;
  int rc;
  s->kv = NULL;
  s->n = 0;
  s->cap = n;
  if (n > 0) {
    s->kv = (bvm_value *)bvm_alloc(vm, NULL, 0, sizeof(bvm_value) * 2 * (size_t)n);
    if (s->kv == NULL) return BVM_ERR_MEMORY;
    for (i = 0; i < 2 * n; i++) s->kv[i] = bvm_nil();
    s->n = bvm_table_entries(t, s->kv, s->kv + n, n);
  }
  rc = sw_roots_push(vm, &s->roots, s->kv, 2 * n);
  if (rc != BVM_OK) {
    if (s->kv != NULL) bvm_alloc(vm, s->kv, sizeof(bvm_value) * 2 * (size_t)n, 0);
    s->kv = NULL;
    s->n = s->cap = 0;
  }
  return rc;
}

void sw_snap_free(bvm_vm *vm, sw_snap *s) {
  sw_roots_pop(vm, &s->roots);
  if (s->kv != NULL) bvm_alloc(vm, s->kv, sizeof(bvm_value) * 2 * (size_t)s->cap, 0);
  s->kv = NULL;
  s->n = s->cap = 0;
}

/* ------------------------------------------------------------- encoding */

void sw_buf_init(sw_buf *b, bvm_vm *vm) {
  b->vm = vm;
  b->data = NULL;
  b->len = 0;
  b->cap = 0;
}

void sw_buf_free(sw_buf *b) {
  if (b->data != NULL) bvm_alloc(b->vm, b->data, b->cap, 0);
  b->data = NULL;
  b->len = b->cap = 0;
}

static int buf_reserve(sw_buf *b, size_t extra) {
  size_t ncap;
  uint8_t *nd;
  if (b->len + extra <= b->cap) return BVM_OK;
  if (extra > ((size_t)UINT32_MAX) - b->len) {
    return bvm_raise(b->vm, BVM_ERR_TYPE, "message too long");
  }
  ncap = b->cap ? b->cap : 32;
  while (ncap < b->len + extra) ncap *= 2;
  nd = (uint8_t *)bvm_alloc(b->vm, b->data, b->cap, ncap);
  if (nd == NULL) return BVM_ERR_MEMORY;
  b->data = nd;
  b->cap = ncap;
  return BVM_OK;
}

static int buf_add(sw_buf *b, const void *p, size_t n) {
  int rc = buf_reserve(b, n);
  if (rc != BVM_OK) return rc;
  if (n > 0) memcpy(b->data + b->len, p, n);
  b->len += n;
  return BVM_OK;
}

int sw_buf_u8(sw_buf *b, uint8_t x) { return buf_add(b, &x, 1); }

int sw_buf_u16(sw_buf *b, uint16_t x) {
  uint8_t d[2];
  d[0] = (uint8_t)(x >> 8);
  d[1] = (uint8_t)x;
  return buf_add(b, d, 2);
}

int sw_buf_u32(sw_buf *b, uint32_t x) {
  uint8_t d[4];
  d[0] = (uint8_t)(x >> 24);
  d[1] = (uint8_t)(x >> 16);
  d[2] = (uint8_t)(x >> 8);
  d[3] = (uint8_t)x;
  return buf_add(b, d, 4);
}

#define SW_MAX_MANTISSA 2147483646.0f

void sw_float_encode(float x, int32_t *mant, int32_t *exp) {
  int e = 0;
  float f = frexpf(x, &e);
  int32_t m;
  if (x == 0.0f) {
    *mant = 0;
    *exp = 0;
    return;
  }
  {
    float t = (fabsf(f) - 0.5f) * 2.0f * SW_MAX_MANTISSA;
    /* x86 converts NaN and out-of-range values to INT32_MIN; do the same
     * without undefined behaviour (inf and NaN only) */
    if (t >= -2147483648.0f && t < 2147483648.0f) {
      m = (int32_t)t;
    } else {
      m = INT32_MIN;
    }
  }
  m = m + 1;
  if (x < 0.0f) m = -m;
  if (!isfinite(x)) e = 0;
  *mant = m;
  *exp = (int32_t)e;
}

float sw_float_decode(int32_t mant, int32_t exp) {
  int64_t a;
  float y, r;
  if (mant == 0) return 0.0f;
  a = mant < 0 ? -(int64_t)mant : (int64_t)mant;
  y = (float)(a - 1) / (2.0f * SW_MAX_MANTISSA) + 0.5f;
  r = ldexpf(y, (int)exp);
  return mant < 0 ? -r : r;
}

static int unserialisable(bvm_vm *vm, const char *what) {
  return bvm_raise(vm, BVM_ERR_TYPE, "%s can't be sent in a message", what);
}

static int encode(sw_buf *b, bvm_value v, int depth) {
  int rc;
  switch (bvm_typeof(v)) {
    case BVM_TNIL:
      return sw_buf_u8(b, 0);
    case BVM_TINT:
      if ((rc = sw_buf_u8(b, 1)) != BVM_OK) return rc;
      return sw_buf_u32(b, (uint32_t)bvm_int_of(v));
    case BVM_TFLOAT: {
      int32_t m, e;
      sw_float_encode(bvm_float_of(v), &m, &e);
      if ((rc = sw_buf_u8(b, 2)) != BVM_OK) return rc;
      if ((rc = sw_buf_u32(b, (uint32_t)m)) != BVM_OK) return rc;
      return sw_buf_u32(b, (uint32_t)e);
    }
    case BVM_TSTRING: {
      size_t len;
      const char *s = bvm_string_data(v, &len);
      if (len > 65535) return unserialisable(b->vm, "a string longer than 65535 bytes");
      if ((rc = sw_buf_u8(b, 3)) != BVM_OK) return rc;
      if ((rc = sw_buf_u16(b, (uint16_t)len)) != BVM_OK) return rc;
      return buf_add(b, s, len);
    }
    case BVM_TTABLE: {
      uint32_t cap = bvm_table_size(v), n, i;
      bvm_value *kv;
      if (cap > 255) return unserialisable(b->vm, "a table with more than 255 entries");
      if (depth >= SW_MAX_DEPTH) {
        return unserialisable(b->vm, "a table nested too deeply (or containing itself)");
      }
      if ((rc = sw_buf_u8(b, 4)) != BVM_OK) return rc;
      if ((rc = sw_buf_u8(b, (uint8_t)cap)) != BVM_OK) return rc;
      if (cap == 0) return BVM_OK;
      kv = (bvm_value *)bvm_alloc(b->vm, NULL, 0, sizeof(bvm_value) * 2 * cap);
      if (kv == NULL) return BVM_ERR_MEMORY;
      n = bvm_table_entries(v, kv, kv + cap, cap);
      rc = BVM_OK;
      for (i = 0; i < n && rc == BVM_OK; i++) {
        rc = encode(b, kv[i], depth + 1);
        if (rc == BVM_OK) rc = encode(b, kv[cap + i], depth + 1);
      }
      bvm_alloc(b->vm, kv, sizeof(bvm_value) * 2 * cap, 0);
      return rc;
    }
    case BVM_TCLOSURE: {
      uint8_t kind;
      uint32_t addr;
      switch (sw_closure_wire(b->vm, v, &kind, &addr)) {
        case 1:
          break;
        case 0:
          return unserialisable(b->vm, "a closure with captured locals");
        default:
          return unserialisable(b->vm, "a closure of an unknown function");
      }
      if ((rc = sw_buf_u8(b, 5)) != BVM_OK) return rc;
      if ((rc = sw_buf_u8(b, kind)) != BVM_OK) return rc;
      return sw_buf_u32(b, addr);
    }
    case BVM_TUSERDATA:
    default:
      return unserialisable(b->vm, "a userdata value");
  }
}

int sw_encode(sw_buf *b, bvm_value v) { return encode(b, v, 0); }

/* ------------------------------------------------------------- decoding */

static int decode(bvm_vm *vm, sw_reader *r, bvm_value *out, int depth) {
  uint8_t t;
  *out = bvm_nil();
  if (!sw_read_u8(r, &t)) return 0;
  switch (t) {
    case 0:
      return 1;
    case 1: {
      uint32_t x;
      if (!sw_read_u32(r, &x)) return 0;
      *out = bvm_int((int32_t)x);
      return 1;
    }
    case 2: {
      uint32_t m, e;
      if (!sw_read_u32(r, &m) || !sw_read_u32(r, &e)) return 0;
      *out = bvm_float(sw_float_decode((int32_t)m, (int32_t)e));
      return 1;
    }
    case 3: {
      uint16_t len;
      bvm_value s;
      const char *p;
      if (!sw_read_u16(r, &len)) return 0;
      if (r->len - r->pos < len) return 0;
      p = (const char *)(r->p + r->pos);
      if (len > 0 && memchr(p, 0, len) != NULL) return 0;
      s = sw_string_wire(vm, p, len);
      if (bvm_typeof(s) != BVM_TSTRING) return -1;
      r->pos += len;
      *out = s;
      return 1;
    }
    case 4: {
      uint8_t n, i;
      bvm_value tab;
      if (depth >= SW_MAX_DEPTH) return 0;
      if (!sw_read_u8(r, &n)) return 0;
      /* each entry needs at least two bytes */
      if ((size_t)n * 2 > r->len - r->pos) return 0;
      tab = bvm_table_new_sized(vm, n);
      if (bvm_typeof(tab) != BVM_TTABLE) return -1;
      for (i = 0; i < n; i++) {
        bvm_value k, v;
        bvm_type kt;
        int ok = decode(vm, r, &k, depth + 1);
        if (ok <= 0) return ok;
        kt = bvm_typeof(k);
        if (kt != BVM_TINT && kt != BVM_TFLOAT && kt != BVM_TSTRING) return 0;
        ok = decode(vm, r, &v, depth + 1);
        if (ok <= 0) return ok;
        if (sw_table_put_wire(vm, tab, k, v) != BVM_OK) return -1;
      }
      *out = tab;
      return 1;
    }
    case 5: {
      uint8_t kind;
      uint32_t addr;
      if (!sw_read_u8(r, &kind) || !sw_read_u32(r, &addr)) return 0;
      return sw_closure_from_wire(vm, kind, addr, out);
    }
    default:
      return 0;
  }
}

int sw_decode(bvm_vm *vm, sw_reader *r, bvm_value *out) { return decode(vm, r, out, 0); }

uint32_t sw_key_hash(bvm_value k) {
  uint32_t h;
  switch (bvm_typeof(k)) {
    case BVM_TINT:
    case BVM_TFLOAT: {
      float f = bvm_typeof(k) == BVM_TINT ? (float)bvm_int_of(k) : bvm_float_of(k);
      if (f == 0.0f) return 0; /* 0 and -0.0 */
      memcpy(&h, &f, sizeof h);
      break;
    }
    case BVM_TSTRING:
      h = bvm_string_id(k);
      break;
    case BVM_TNIL:
      return 0;
    default: /* tables, userdata: identity */
      h = (uint32_t)(k >> 3) ^ (uint32_t)(k >> 35);
      break;
  }
  /* murmur3 finaliser: float bits of small integers have zero low bits */
  h ^= h >> 16;
  h *= 0x85ebca6bu;
  h ^= h >> 13;
  h *= 0xc2b2ae35u;
  h ^= h >> 16;
  return h;
}

int sw_key_equal(bvm_value a, bvm_value b) {
  bvm_type ta = bvm_typeof(a), tb = bvm_typeof(b);
  if ((ta == BVM_TINT || ta == BVM_TFLOAT) && (tb == BVM_TINT || tb == BVM_TFLOAT)) {
    if (ta == BVM_TINT && tb == BVM_TINT) return bvm_int_of(a) == bvm_int_of(b);
    return (ta == BVM_TINT ? (float)bvm_int_of(a) : bvm_float_of(a)) ==
           (tb == BVM_TINT ? (float)bvm_int_of(b) : bvm_float_of(b));
  }
  if (ta != tb) return 0;
  return a == b; /* nil; interned strings; tables and userdata by identity */
}

/* ------------------------------------------------------- outgoing queue */

static int queue_push(bvm_vm *vm, sw_queue *q, const sw_out *m) {
  if (q->head + q->n == q->cap) {
    if (q->head > 0) { /* compact */
      memmove(q->v, q->v + q->head, sizeof(sw_out) * q->n);
      q->head = 0;
    } else {
      sw_out *nv = (sw_out *)sw_grow(vm, q->v, &q->cap, q->n + 1, sizeof(sw_out));
      if (nv == NULL) return sw_fail(vm);
      q->v = nv;
    }
  }
  q->v[q->head + q->n] = *m;
  q->n++;
  return BVM_OK;
}

/* Remove the i-th pending message (0 = oldest) of kind k. */
static void queue_remove(bvm_vm *vm, sw_msgstate *st, int k, uint32_t i) {
  sw_queue *q = &st->q[k];
  sw_out *m = &q->v[q->head + i];
  if ((k == SW_MSG_PUT || k == SW_MSG_QUERY) && st->vcnt != NULL) {
    if (st->vcnt[m->vh & st->vmask] > 0) st->vcnt[m->vh & st->vmask]--;
    st->vpending--;
  }
  if (m->data != NULL) bvm_alloc(vm, m->data, m->len, 0);
  if (i == 0) {
    q->head++;
  } else {
    memmove(m, m + 1, sizeof(sw_out) * (q->n - i - 1));
  }
  q->n--;
  if (q->n == 0) q->head = 0;
}

/* Take ownership of the buffer's bytes as a message. */
static int out_queue(bvm_vm *vm, int kind, sw_buf *b, uint16_t sid, uint16_t ts, bvm_value key,
                     uint32_t vh) {
  sw_msgstate *st = msg_state(vm);
  sw_out m;
  int rc;
  if (st == NULL) {
    sw_buf_free(b);
    return sw_fail(vm);
  }
  /* shrink to the exact size so that the length is the allocation size */
  if (b->cap != b->len) {
    uint8_t *nd = (uint8_t *)bvm_alloc(vm, b->data, b->cap, b->len > 0 ? b->len : 1);
    if (nd == NULL) {
      sw_buf_free(b);
      return BVM_ERR_MEMORY;
    }
    b->data = nd;
    b->cap = b->len > 0 ? b->len : 1;
  }
  m.data = b->data;
  m.len = (uint32_t)b->cap;
  m.sid = sid;
  m.ts = ts;
  m.vh = vh;
  m.key = key;
  rc = queue_push(vm, &st->q[kind], &m);
  if (rc != BVM_OK) {
    sw_buf_free(b);
    return rc;
  }
  st->q[kind].v[st->q[kind].head + st->q[kind].n - 1].len = (uint32_t)b->len;
  b->data = NULL; /* owned by the queue now */
  b->len = b->cap = 0;
  return BVM_OK;
}

int sw_out_broadcast(bvm_vm *vm, bvm_value topic, bvm_value value) {
  sw_buf b;
  int rc;
  sw_buf_init(&b, vm);
  rc = sw_buf_u8(&b, SW_MSG_BROADCAST);
  if (rc == BVM_OK) rc = sw_encode(&b, topic);
  if (rc == BVM_OK) rc = sw_encode(&b, value);
  if (rc != BVM_OK) {
    sw_buf_free(&b);
    return rc;
  }
  return out_queue(vm, SW_MSG_BROADCAST, &b, 0, 0, bvm_nil(), 0);
}

/* Room in the counting filter for one more pending PUT/QUERY (load <= 1/2);
 * rebuilt from the queues when it grows. */
static int vfilter_reserve(bvm_vm *vm, sw_msgstate *st) {
  uint32_t size = st->vcnt == NULL ? 0 : st->vmask + 1, nsize, i, k;
  uint32_t *nc;
  if (st->vcnt != NULL && (st->vpending + 1) * 2 <= size) return BVM_OK;
  nsize = size ? size * 2 : 64;
  if (nsize < size) return bvm_raise(vm, BVM_ERR_MEMORY, "queue too long");
  nc = (uint32_t *)bvm_alloc(vm, NULL, 0, sizeof(uint32_t) * nsize);
  if (nc == NULL) return BVM_ERR_MEMORY;
  if (st->vcnt != NULL) bvm_alloc(vm, st->vcnt, sizeof(uint32_t) * size, 0);
  st->vcnt = nc;
  st->vmask = nsize - 1;
  st->vpending = 0;
  for (i = 0; i < nsize; i++) nc[i] = 0;
  for (k = SW_MSG_PUT; k <= SW_MSG_QUERY; k++) {
    const sw_queue *q = &st->q[k];
    for (i = 0; i < q->n; i++) {
      nc[q->v[q->head + i].vh & st->vmask]++;
      st->vpending++;
    }
  }
  return BVM_OK;
}

int sw_out_vstig(bvm_vm *vm, int kind, uint16_t sid, bvm_value key, bvm_value value,
                 uint16_t ts, uint16_t robot, int force) {
  sw_msgstate *st = msg_state(vm);
  sw_buf b;
  int rc, k;
  uint32_t i, vh;
  if (st == NULL) return sw_fail(vm);
  /* encode first: an unserialisable value is an error even when the
   * message would have been dropped */
  sw_buf_init(&b, vm);
  rc = sw_buf_u8(&b, (uint8_t)kind);
  if (rc == BVM_OK) rc = sw_buf_u16(&b, sid);
  if (rc == BVM_OK) rc = sw_encode(&b, key);
  if (rc == BVM_OK) rc = sw_encode(&b, value);
  if (rc == BVM_OK) rc = sw_buf_u16(&b, ts);
  if (rc == BVM_OK) rc = sw_buf_u16(&b, robot);
  if (rc != BVM_OK) {
    sw_buf_free(&b);
    return rc;
  }
  vh = sw_key_hash(key) ^ ((uint32_t)sid * 0x9E3779B9u);
  if ((rc = vfilter_reserve(vm, st)) != BVM_OK) {
    sw_buf_free(&b);
    return rc;
  }
  /* at most one pending message per (sid, key), in PUT or QUERY */
  for (k = SW_MSG_PUT; k <= SW_MSG_QUERY && st->vcnt[vh & st->vmask] > 0; k++) {
    sw_queue *q = &st->q[k];
    for (i = 0; i < q->n; i++) {
      const sw_out *m = &q->v[q->head + i];
      if (m->sid == sid && sw_key_equal(m->key, key)) {
        if (ts > m->ts || (force && ts == m->ts)) {
          queue_remove(vm, st, k, i);
          goto append;
        }
        sw_buf_free(&b);
        return BVM_OK;
      }
    }
  }
append:
  if ((rc = out_queue(vm, kind, &b, sid, ts, key, vh)) != BVM_OK) return rc;
  st->vcnt[vh & st->vmask]++;
  st->vpending++;
  return BVM_OK;
}

static int list_add(bvm_vm *vm, sw_msgstate *st, uint16_t id) {
  uint32_t i;
  uint16_t *nl;
  for (i = 0; i < st->nlist; i++) {
    if (st->list[i] == id) return BVM_OK;
  }
  nl = (uint16_t *)sw_grow(vm, st->list, &st->caplist, st->nlist + 1, sizeof(uint16_t));
  if (nl == NULL) return sw_fail(vm);
  st->list = nl;
  st->list[st->nlist++] = id;
  return BVM_OK;
}

int sw_out_joinleave(bvm_vm *vm, int kind, uint16_t swarm) {
  sw_msgstate *st = msg_state(vm);
  sw_queue *q, *other;
  sw_buf b;
  uint32_t i;
  int rc;
  if (st == NULL) return sw_fail(vm);
  if (st->list_pending) { /* edit the pending LIST instead */
    if (kind == SW_MSG_JOIN) return list_add(vm, st, swarm);
    for (i = 0; i < st->nlist; i++) {
      if (st->list[i] == swarm) {
        memmove(st->list + i, st->list + i + 1, sizeof(uint16_t) * (st->nlist - i - 1));
        st->nlist--;
        break;
      }
    }
    return BVM_OK;
  }
  q = &st->q[kind];
  other = &st->q[kind == SW_MSG_JOIN ? SW_MSG_LEAVE : SW_MSG_JOIN];
  for (i = 0; i < q->n; i++) {
    if (q->v[q->head + i].sid == swarm) return BVM_OK; /* already pending */
  }
  for (i = 0; i < other->n; i++) {
    if (other->v[other->head + i].sid == swarm) {
      queue_remove(vm, st, kind == SW_MSG_JOIN ? SW_MSG_LEAVE : SW_MSG_JOIN, i);
      break;
    }
  }
  sw_buf_init(&b, vm);
  rc = sw_buf_u8(&b, (uint8_t)kind);
  if (rc == BVM_OK) rc = sw_buf_u16(&b, swarm);
  if (rc != BVM_OK) {
    sw_buf_free(&b);
    return rc;
  }
  return out_queue(vm, kind, &b, swarm, 0, bvm_nil(), 0);
}

int sw_out_list(bvm_vm *vm, const uint16_t *ids, uint32_t n) {
  sw_msgstate *st = msg_state(vm);
  uint16_t *nl;
  if (st == NULL) return sw_fail(vm);
  if (n > 65535) n = 65535;
  nl = (uint16_t *)sw_grow(vm, st->list, &st->caplist, n > 0 ? n : 1, sizeof(uint16_t));
  if (nl == NULL) return sw_fail(vm);
  st->list = nl;
  queue_clear(vm, &st->q[SW_MSG_JOIN]);
  queue_clear(vm, &st->q[SW_MSG_LEAVE]);
  if (n > 0) memcpy(st->list, ids, sizeof(uint16_t) * n);
  st->nlist = n;
  st->list_pending = 1;
  return BVM_OK;
}

/* Kind of the highest-priority pending message, -1 if none. */
static int out_first(const sw_msgstate *st) {
  int k;
  if (st == NULL) return -1;
  for (k = 0; k < SW_MSG__COUNT; k++) {
    if (k == SW_MSG_LIST) {
      if (st->list_pending) return k;
    } else if (st->q[k].n > 0) {
      return k;
    }
  }
  return -1;
}

size_t bvm_out_peek(bvm_vm *vm, const uint8_t **msg) {
  sw_msgstate *st = (sw_msgstate *)bvm_ext_get(vm, BVM_EXT_MESSAGES);
  int k = out_first(st);
  if (msg != NULL) *msg = NULL;
  if (k < 0) return 0;
  if (k == SW_MSG_LIST) {
    size_t need = 3 + 2 * (size_t)st->nlist, i;
    if (st->listcap < need) {
      uint8_t *nb = (uint8_t *)bvm_alloc(vm, st->listbuf, st->listcap, need);
      if (nb == NULL) return 0;
      st->listbuf = nb;
      st->listcap = need;
    }
    st->listbuf[0] = SW_MSG_LIST;
    st->listbuf[1] = (uint8_t)(st->nlist >> 8);
    st->listbuf[2] = (uint8_t)st->nlist;
    for (i = 0; i < st->nlist; i++) {
      st->listbuf[3 + 2 * i] = (uint8_t)(st->list[i] >> 8);
      st->listbuf[4 + 2 * i] = (uint8_t)st->list[i];
    }
    if (msg != NULL) *msg = st->listbuf;
    return need;
  }
  {
    const sw_out *m = &st->q[k].v[st->q[k].head];
    if (msg != NULL) *msg = m->data;
    return m->len;
  }
}

void bvm_out_pop(bvm_vm *vm) {
  sw_msgstate *st = (sw_msgstate *)bvm_ext_get(vm, BVM_EXT_MESSAGES);
  int k = out_first(st);
  if (k < 0) return;
  if (k == SW_MSG_LIST) {
    st->list_pending = 0;
    st->nlist = 0;
  } else {
    queue_remove(vm, st, k, 0);
  }
}

uint32_t bvm_out_count(const bvm_vm *vm) {
  const sw_msgstate *st = msg_state_c(vm);
  uint32_t n = 0;
  int k;
  if (st == NULL) return 0;
  for (k = 0; k < SW_MSG__COUNT; k++) n += st->q[k].n;
  return n + (st->list_pending ? 1u : 0u);
}

uint64_t bvm_msg_rejected(const bvm_vm *vm) {
  const sw_msgstate *st = msg_state_c(vm);
  return st == NULL ? 0 : st->rejected;
}

/* ------------------------------------------------------- incoming queue */

/* Append a message's bytes to the pending ones; its offset in *off. */
static int inbuf_add(bvm_vm *vm, sw_msgstate *st, const uint8_t *msg, uint32_t len, uint32_t *off) {
  if (len > st->incap - st->inlen) {
    uint8_t *nb;
    if (len > UINT32_MAX / 2 - st->inlen) return bvm_raise(vm, BVM_ERR_MEMORY, "queue too long");
    nb = (uint8_t *)sw_grow(vm, st->inbuf, &st->incap, st->inlen + len, 1);
    if (nb == NULL) return sw_fail(vm);
    st->inbuf = nb;
  }
  if (len > 0) memcpy(st->inbuf + st->inlen, msg, len);
  *off = st->inlen;
  st->inlen += len;
  return BVM_OK;
}

int bvm_in_push(bvm_vm *vm, uint16_t sender, const uint8_t *msg, size_t len) {
  sw_msgstate *st = msg_state(vm);
  sw_in *m;
  uint32_t off;
  int rc;
  if (st == NULL) return sw_fail(vm);
  if (len > UINT32_MAX / 2 || (msg == NULL && len > 0)) {
    st->rejected++;
    return BVM_OK;
  }
  m = (sw_in *)sw_grow(vm, st->in, &st->capin, st->nin + 1, sizeof(sw_in));
  if (m == NULL) return sw_fail(vm);
  st->in = m;
  if ((rc = inbuf_add(vm, st, msg, (uint32_t)len, &off)) != BVM_OK) return rc;
  m = &st->in[st->nin++];
  m->off = off;
  m->len = (uint32_t)len;
  m->rid = sender;
  m->seq = st->inseq++;
  m->first = 0;
  return BVM_OK;
}

static int cmp_rid_seq(const void *pa, const void *pb) {
  const sw_in *a = (const sw_in *)pa, *b = (const sw_in *)pb;
  if (a->rid != b->rid) return a->rid < b->rid ? -1 : 1;
  return a->seq < b->seq ? -1 : (a->seq > b->seq ? 1 : 0);
}

static int cmp_order(const void *pa, const void *pb) {
  const sw_in *a = (const sw_in *)pa, *b = (const sw_in *)pb;
  unsigned ka = a->rid % 20u, kb = b->rid % 20u;
  if (ka != kb) return ka < kb ? -1 : 1;
  if (a->first != b->first) return a->first < b->first ? -1 : 1;
  return a->seq > b->seq ? -1 : (a->seq < b->seq ? 1 : 0); /* newest first */
}

/* Sort by cmp (a total order: sequence numbers are unique, so every
 * algorithm gives the same result): insertion sort for the usual handful
 * of messages, qsort beyond. */
static void sort_in(sw_in *v, uint32_t n, int (*cmp)(const void *, const void *)) {
  uint32_t i, j;
  if (n > 24) {
    qsort(v, n, sizeof(sw_in), cmp);
    return;
  }
  for (i = 1; i < n; i++) {
    sw_in x = v[i];
    for (j = i; j > 0 && cmp(&v[j - 1], &x) > 0; j--) v[j] = v[j - 1];
    v[j] = x;
  }
}

/* Sort the pending messages into processing order. */
static void sort_incoming(sw_msgstate *st) {
  uint32_t i, j;
  if (st->nin < 2) return;
  sort_in(st->in, st->nin, cmp_rid_seq);
  for (i = 0; i < st->nin; i = j) {
    for (j = i; j < st->nin && st->in[j].rid == st->in[i].rid; j++) st->in[j].first = st->in[i].seq;
  }
  sort_in(st->in, st->nin, cmp_order);
}

/* Handle one message; BVM_OK when handled or rejected, else the error. */
static int handle(bvm_vm *vm, uint16_t rid, const uint8_t *p, size_t len) {
  sw_reader r;
  uint8_t kind;
  int ok;
  r.p = p;
  r.len = len;
  r.pos = 0;
  if (!sw_read_u8(&r, &kind)) goto bad;
  switch (kind) {
    case SW_MSG_BROADCAST: {
      bvm_value topic, value;
      ok = sw_decode(vm, &r, &topic);
      if (ok < 0) return sw_fail(vm);
      if (ok == 0 || bvm_typeof(topic) != BVM_TSTRING) goto bad;
      ok = sw_decode(vm, &r, &value);
      if (ok < 0) return sw_fail(vm);
      if (ok == 0 || r.pos != r.len) goto bad;
      return sw_listener_dispatch(vm, topic, value, rid);
    }
    case SW_MSG_LIST: {
      uint16_t n, i;
      uint16_t *ids;
      int rc;
      if (!sw_read_u16(&r, &n)) goto bad;
      if (r.len - r.pos != 2 * (size_t)n) goto bad;
      if (n == 0) return BVM_OK; /* ignored entirely, as upstream */
      ids = (uint16_t *)bvm_alloc(vm, NULL, 0, sizeof(uint16_t) * n);
      if (ids == NULL) return BVM_ERR_MEMORY;
      for (i = 0; i < n; i++) (void)sw_read_u16(&r, &ids[i]);
      rc = sw_members_list(vm, rid, ids, n);
      bvm_alloc(vm, ids, sizeof(uint16_t) * n, 0);
      return rc;
    }
    case SW_MSG_PUT:
    case SW_MSG_QUERY: {
      uint16_t sid, ts, robot;
      bvm_value key, value;
      bvm_type kt;
      if (!sw_read_u16(&r, &sid)) goto bad;
      ok = sw_decode(vm, &r, &key);
      if (ok < 0) return sw_fail(vm);
      if (ok == 0) goto bad;
      kt = bvm_typeof(key);
      if (kt == BVM_TCLOSURE || kt == BVM_TUSERDATA) goto bad;
      ok = sw_decode(vm, &r, &value);
      if (ok < 0) return sw_fail(vm);
      if (ok == 0) goto bad;
      if (!sw_read_u16(&r, &ts) || !sw_read_u16(&r, &robot) || r.pos != r.len) goto bad;
      return sw_stig_receive(vm, kind, sid, key, value, ts, robot);
    }
    case SW_MSG_JOIN:
    case SW_MSG_LEAVE: {
      uint16_t swarm;
      if (!sw_read_u16(&r, &swarm) || r.pos != r.len) goto bad;
      return kind == SW_MSG_JOIN ? sw_members_join(vm, rid, swarm)
                                 : sw_members_leave(vm, rid, swarm);
    }
    default:
      break;
  }
bad : {
  sw_msgstate *st = msg_state(vm);
  if (st != NULL) st->rejected++;
  return BVM_OK;
}
}

static int check_runnable(bvm_vm *vm) {
  bvm_state s = bvm_get_state(vm);
  if (s == BVM_STATE_ERROR) return sw_fail(vm);
  if (s == BVM_STATE_NOCODE) return bvm_raise(vm, BVM_ERR_STATE, "no code loaded");
  return BVM_OK;
}

int bvm_process_in(bvm_vm *vm) {
  sw_msgstate *st;
  uint32_t i, n, k, cap;
  uint8_t *buf;
  int rc2 = BVM_OK, rc = check_runnable(vm);
  if (rc != BVM_OK) return rc;
  st = msg_state(vm);
  if (st == NULL) return sw_fail(vm);
  if (st->processing) {
    return bvm_raise(vm, BVM_ERR_STATE, "incoming messages are already being processed");
  }
  sw_gc_check(vm);
  sort_incoming(st);
  n = st->nin;
  /* the bytes are taken: messages pushed by handlers meanwhile go to a
   * new buffer, so the ones being decoded never move */
  buf = st->inbuf;
  cap = st->incap;
  st->inbuf = NULL;
  st->inlen = st->incap = 0;
  st->processing = 1;
  for (i = 0; i < n; i++) {
    if (bvm_get_state(vm) == BVM_STATE_ERROR) {
      rc = sw_fail(vm);
      break;
    }
    rc = handle(vm, st->in[i].rid, buf != NULL ? buf + st->in[i].off : (const uint8_t *)"",
                st->in[i].len);
    if (rc != BVM_OK) {
      i++;
      break;
    }
  }
  st->processing = 0;
  /* unhandled messages (after an error) keep their bytes, after those
   * pushed meanwhile in the buffer but before them in the queue */
  for (k = i; k < n && rc2 == BVM_OK; k++)
    rc2 = inbuf_add(vm, st, buf != NULL ? buf + st->in[k].off : (const uint8_t *)"",
                    st->in[k].len, &st->in[k].off);
  if (rc2 != BVM_OK) { /* out of memory: every pending message is lost */
    i = st->nin;
    st->inlen = 0;
  }
  if (st->inbuf == NULL) { /* the usual case: keep the buffer for the next step */
    st->inbuf = buf;
    st->incap = cap;
  } else if (buf != NULL) {
    bvm_alloc(vm, buf, cap, 0);
  }
  /* drop the handled messages; the rest (and any pushed meanwhile) stay */
  if (i > 0 && i < st->nin) memmove(st->in, st->in + i, sizeof(sw_in) * (st->nin - i));
  st->nin -= i;
  if (rc != BVM_OK) return rc;
  if (rc2 != BVM_OK) return rc2;
  sw_members_age(vm);
  return BVM_OK;
}

int bvm_process_out(bvm_vm *vm) {
  int rc = check_runnable(vm);
  if (rc != BVM_OK) return rc;
  return sw_swarm_tick(vm);
}
