/*
 * value.h -- the unboxed 8-byte value word of the Buzz VM (internal).
 *
 *   bits 0..2  tag
 *   tag 0      nil (the whole word is 0)
 *   tag 1      int32, payload in bits 32..63
 *   tag 2      float32, IEEE bits in bits 32..63
 *   tag 3      ABSENT: a parameter the caller did not pass (never escapes
 *              a frame slot; reading it is the LNUM error)
 *   tag 4..7   pointer to a heap object (8-aligned) | tag:
 *              4 string, 5 table, 6 closure, 7 userdata
 *
 * Numbers never touch the heap.  Type tests are a mask and a compare.
 */
#ifndef BVM_VALUE_H
#define BVM_VALUE_H

#include <stdint.h>
#include <string.h>

#include "bvm.h"

#define BVMV_TNIL 0u
#define BVMV_TINT 1u
#define BVMV_TFLOAT 2u
#define BVMV_TABSENT 3u
#define BVMV_TSTRING 4u
#define BVMV_TTABLE 5u
#define BVMV_TCLOSURE 6u
#define BVMV_TUSERDATA 7u

#define BVMV_NIL ((bvm_value)0)
#define BVMV_ABSENT ((bvm_value)BVMV_TABSENT)

#define bvmV_tag(v) ((unsigned)((v) & 7u))
#define bvmV_isnil(v) ((v) == 0)
#define bvmV_isint(v) (bvmV_tag(v) == BVMV_TINT)
#define bvmV_isfloat(v) (bvmV_tag(v) == BVMV_TFLOAT)
#define bvmV_isnum(v) ((unsigned)(bvmV_tag(v) - 1u) < 2u)
#define bvmV_isheap(v) (((v) & 4u) != 0)
#define bvmV_isstring(v) (bvmV_tag(v) == BVMV_TSTRING)
#define bvmV_istable(v) (bvmV_tag(v) == BVMV_TTABLE)
#define bvmV_isclosure(v) (bvmV_tag(v) == BVMV_TCLOSURE)
#define bvmV_isuserdata(v) (bvmV_tag(v) == BVMV_TUSERDATA)

static inline bvm_value bvmV_mkint(int32_t i) {
  return ((bvm_value)(uint32_t)i << 32) | BVMV_TINT;
}
static inline int32_t bvmV_toint(bvm_value v) { return (int32_t)(uint32_t)(v >> 32); }
static inline bvm_value bvmV_mkfloat(float f) {
  uint32_t u;
  memcpy(&u, &f, 4);
  return ((bvm_value)u << 32) | BVMV_TFLOAT;
}
static inline float bvmV_tofloat(bvm_value v) {
  uint32_t u = (uint32_t)(v >> 32);
  float f;
  memcpy(&f, &u, 4);
  return f;
}
/* Number (int or float) as float32, as mixed arithmetic converts. */
static inline float bvmV_numf(bvm_value v) {
  return bvmV_isint(v) ? (float)bvmV_toint(v) : bvmV_tofloat(v);
}

static inline void *bvmV_ptr(bvm_value v) { return (void *)(uintptr_t)(v & ~(bvm_value)7); }
static inline bvm_value bvmV_mkptr(const void *p, unsigned tag) {
  return (bvm_value)(uintptr_t)p | tag;
}

/* Public type of a value (ABSENT reads as nil). */
static inline bvm_type bvmV_type(bvm_value v) {
  static const unsigned char map[8] = {BVM_TNIL,    BVM_TINT,   BVM_TFLOAT,   BVM_TNIL,
                                       BVM_TSTRING, BVM_TTABLE, BVM_TCLOSURE, BVM_TUSERDATA};
  return (bvm_type)map[bvmV_tag(v)];
}

static inline int bvmV_truthy(bvm_value v) { return v != 0 && v != BVMV_ABSENT && v != BVMV_TINT; }

#endif /* BVM_VALUE_H */
