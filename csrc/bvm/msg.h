/*
 * msg.h -- internal header of the swarm runtime (swarm.c, neighbors.c,
 * stigmergy.c, msg.c, swarm_core.c): message encoding (upstream's), the outgoing
 * priority queues, GC root frames, runtime names and argument
 * checks, plus the hooks each module offers to the incoming-message
 * dispatcher of msg.c.
 *
 * Per-VM state lives in the extension slots BVM_EXT_SWARM (swarm.c),
 * BVM_EXT_NEIGHBORS (neighbors.c), BVM_EXT_STIGMERGY (stigmergy.c) and
 * BVM_EXT_MESSAGES (msg.c); every state is created lazily, allocated with
 * bvm_alloc() and marks every value it holds.
 */
#ifndef BVM_MSG_H
#define BVM_MSG_H

#include <stddef.h>
#include <stdint.h>

#include "bvm.h"

/* Message kinds = first byte = queue priority. */
enum {
  SW_MSG_BROADCAST = 0,
  SW_MSG_LIST = 1,
  SW_MSG_PUT = 2,
  SW_MSG_QUERY = 3,
  SW_MSG_JOIN = 4,
  SW_MSG_LEAVE = 5,
  SW_MSG__COUNT = 6
};

/* Nesting limit of tables in messages (encoding: error; decoding: reject). */
#define SW_MAX_DEPTH 64

/* ------------------------------------------------------------ helpers */
/* Argument count check: "wrong number of local variables: expected N
 * parameters, got M". */
int sw_argc(bvm_vm *vm, int argc, int n);
/* Type check: "type mismatch: expected <name>, got <type>". */
int sw_expect(bvm_vm *vm, bvm_value v, bvm_type t, const char *name);
/* Intern a runtime name and keep it alive for the VM's lifetime (so its
 * identifier, which decides table iteration order, is permanent). Returns
 * nil (error raised) on failure. */
bvm_value sw_name(bvm_vm *vm, const char *name);
/* Store a native (bound to t) into t under `field` (native named `field`). */
int sw_put_native(bvm_vm *vm, bvm_value t, bvm_value field, bvm_native_fn fn);
/* Grow arr (elements of esz bytes, capacity *cap) to hold need >= 1
 * elements: returns the (possibly moved) array, NULL with BVM_ERR_MEMORY
 * raised on failure (arr is then unchanged). */
void *sw_grow(bvm_vm *vm, void *arr, uint32_t *cap, uint32_t need, size_t esz);
/* Error code to return after an API call that failed without saying why. */
int sw_fail(bvm_vm *vm);

/* GC root frames: values kept alive while a native calls back into script
 * code.  Push/pop in LIFO order (frames live on the C stack). */
typedef struct sw_roots {
  struct sw_roots *prev;
  bvm_value *vals;
  uint32_t n;
} sw_roots;
int sw_roots_push(bvm_vm *vm, sw_roots *r, bvm_value *vals, uint32_t n);
void sw_roots_pop(bvm_vm *vm, sw_roots *r);

/* Snapshot of a table's entries (keys/vals arrays, rooted).  Returns BVM_OK
 * or an error; on success release with sw_snap_free. */
typedef struct {
  sw_roots roots;
  bvm_value *kv; /* keys kv[0 .. n-1], values kv[cap .. cap+n-1] */
  uint32_t n, cap;
} sw_snap;
#define SW_SNAP_KEY(s, i) ((s)->kv[(i)])
#define SW_SNAP_VAL(s, i) ((s)->kv[(s)->cap + (i)])
int sw_snap_take(bvm_vm *vm, sw_snap *s, bvm_value t);
void sw_snap_free(bvm_vm *vm, sw_snap *s);

/* ------------------------------------------------------------ encoding */
typedef struct {
  bvm_vm *vm;
  uint8_t *data;
  size_t len, cap;
} sw_buf;
void sw_buf_init(sw_buf *b, bvm_vm *vm);
void sw_buf_free(sw_buf *b);
int sw_buf_u8(sw_buf *b, uint8_t x);
int sw_buf_u16(sw_buf *b, uint16_t x);
int sw_buf_u32(sw_buf *b, uint32_t x);
/* Encode an object (upstream's encoding).  Unserialisable values (userdata, closures
 * with captured locals, tables with more than 255 entries or nested more
 * than SW_MAX_DEPTH levels, strings longer than 65535 bytes) raise a
 * "type mismatch" runtime error (SERIALISE-LIMITS fixed). */
int sw_encode(sw_buf *b, bvm_value v);

/* Float wire format (exposed for tests). */
void sw_float_encode(float x, int32_t *mant, int32_t *exp);
float sw_float_decode(int32_t mant, int32_t exp);

typedef struct {
  const uint8_t *p;
  size_t len, pos;
} sw_reader;
/* Decoders: 1 = ok, 0 = malformed (nothing raised), -1 = VM error (raised,
 * e.g. out of memory). */
static inline int sw_read_u8(sw_reader *r, uint8_t *x) {
  if (r->len - r->pos < 1) return 0;
  *x = r->p[r->pos++];
  return 1;
}
static inline int sw_read_u16(sw_reader *r, uint16_t *x) {
  if (r->len - r->pos < 2) return 0;
  *x = (uint16_t)(((unsigned)r->p[r->pos] << 8) | r->p[r->pos + 1]);
  r->pos += 2;
  return 1;
}
static inline int sw_read_u32(sw_reader *r, uint32_t *x) {
  const uint8_t *p;
  if (r->len - r->pos < 4) return 0;
  p = r->p + r->pos;
  *x = ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | (uint32_t)p[3];
  r->pos += 4;
  return 1;
}
int sw_decode(bvm_vm *vm, sw_reader *r, bvm_value *out);

/* ------------------------------------------------------- outgoing queue */
/* Queue a BROADCAST of value under topic (a string), encoded now. */
int sw_out_broadcast(bvm_vm *vm, bvm_value topic, bvm_value value);
/* Queue a stigmergy PUT or QUERY with de-duplication per (sid, key):
 * the new message replaces a pending one only if its timestamp is greater
 * (or, with force != 0, greater or equal: STALE-RELAY improvement used for
 * conflict winners); otherwise it is dropped. */
int sw_out_vstig(bvm_vm *vm, int kind, uint16_t sid, bvm_value key, bvm_value value,
                 uint16_t ts, uint16_t robot, int force);
/* Queue a SWARM_JOIN / SWARM_LEAVE with upstream's rules. */
int sw_out_joinleave(bvm_vm *vm, int kind, uint16_t swarm);
/* Queue a SWARM_LIST (discards pending JOIN/LEAVE/LIST). */
int sw_out_list(bvm_vm *vm, const uint16_t *ids, uint32_t n);

/* t[k] = v, except that a nil v creates (or keeps) an entry holding nil
 * instead of deleting (swarm_core.c; neighbors.map, NEIGHBORS-MAP-NIL). */
int sw_table_put_keepnil(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v);

/* Decoding (swarm_core.c): a received string (the decoder has checked it
 * holds no NUL byte), and t[k] = v for a decoded entry (k a valid key;
 * a closure is bound to t as by bvm_table_put). */
bvm_value sw_string_wire(bvm_vm *vm, const char *p, size_t len);
int sw_table_put_wire(bvm_vm *vm, bvm_value t, bvm_value k, bvm_value v);

/* Collect if the allocation debt says so and the call comes from the host
 * (no script frame or native active): every live value is rooted then
 * (swarm_core.c; bvm_process_in). */
void sw_gc_check(bvm_vm *vm);
/* poses[ids[i]] = {distance = dist[i], azimuth = azi[i], elevation = ele[i]}
 * for i = 0 .. n-1, fields under the names nd, na, ne (swarm_core.c;
 * bvm_neighbors_set). */
int sw_poses_fill(bvm_vm *vm, bvm_value poses, uint32_t n, const uint16_t *ids,
                  const float *dist, const float *azi, const float *ele, bvm_value nd,
                  bvm_value na, bvm_value ne);

/* Closures on the wire (swarm_core.c, the only user of bvm_int.h):
 * sw_closure_wire: 1 = encodable (*kind 1 script / 0 native, *addr code
 * address of the function or native index), 0 = has captured locals,
 * -1 = not a function of the loaded module.
 * sw_closure_from_wire: 1 = *out is a new closure with empty self, 0 = the
 * address names no function without captures (malformed), -1 = VM error. */
int sw_closure_wire(bvm_vm *vm, bvm_value c, uint8_t *kind, uint32_t *addr);
int sw_closure_from_wire(bvm_vm *vm, uint8_t kind, uint32_t addr, bvm_value *out);

/* Key equality of stigmergy keys / message de-duplication, and a hash
 * consistent with it (numbers by value, strings by identifier, tables and
 * userdata by identity). */
int sw_key_equal(bvm_value a, bvm_value b);
uint32_t sw_key_hash(bvm_value k);

/* ------------------------------------------- module hooks (msg.c calls) */
/* swarm.c */
int sw_swarm_tick(bvm_vm *vm);                /* process_out: LIST timer */
int sw_members_list(bvm_vm *vm, uint16_t robot, const uint16_t *ids, uint32_t n);
int sw_members_join(bvm_vm *vm, uint16_t robot, uint16_t swarm);
int sw_members_leave(bvm_vm *vm, uint16_t robot, uint16_t swarm);
void sw_members_age(bvm_vm *vm);
/* Top of the swarm stack: 1 and *swarm set, 0 when empty. */
int sw_swarm_top(bvm_vm *vm, uint16_t *swarm);
int sw_robot_in_swarm(bvm_vm *vm, uint16_t robot, uint16_t swarm);
/* neighbors.c: call the listener of topic (if any). */
int sw_listener_dispatch(bvm_vm *vm, bvm_value topic, bvm_value value, uint16_t sender);
/* stigmergy.c: a received PUT or QUERY. */
int sw_stig_receive(bvm_vm *vm, int kind, uint16_t sid, bvm_value key, bvm_value value,
                    uint16_t ts, uint16_t robot);

#endif /* BVM_MSG_H */
