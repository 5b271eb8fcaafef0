/*
 * object.h -- heap objects of the Buzz VM (internal): strings, tables,
 * closures, userdata.  Every object starts with a bvm_gcobj header.
 */
#ifndef BVM_OBJECT_H
#define BVM_OBJECT_H

#include <stddef.h>
#include <stdint.h>

#include "value.h"

/* Object flags */
#define BVMO_MARK 1u  /* reached in the current collection */
#define BVMO_PERM 2u  /* strings: permanent (module / runtime / host names) */
#define BVMO_OLD 4u   /* survived a collection: only a full collection frees it */
#define BVMO_TOUCHED 8u /* old table given a collectable value since the last
                         * collection: on vm->touched, traversed by the next one */

typedef struct bvm_gcobj {
  uint8_t tt; /* BVMV_T* tag of the object */
  uint8_t flags;
  uint16_t aux; /* tables: inline capacity */
  uint32_t pad32;
} bvm_gcobj;

/* ---------------------------------------------------------- strings */
typedef struct bvm_str {
  bvm_gcobj hdr;
  struct bvm_str *hnext; /* intern-set chain */
  uint32_t id;              /* registration order identifier          */
  uint32_t hash;            /* hash of the bytes */
  uint32_t len;
  char data[];              /* len bytes + NUL */
} bvm_str;

#define bvmS_val(s) bvmV_mkptr((s), BVMV_TSTRING)
#define bvmS_of(v) ((bvm_str *)bvmV_ptr(v))

/* ----------------------------------------------------------- tables */
/* An entry.  Free entries have key == BVMV_ABSENT.  In a large table each
 * live entry is in one hash chain (hnext) and in the insertion-order list
 * of its iteration bucket (onext/oprev, upstream's iteration order).  A small table
 * (see bvm_table) uses only key, val and bucket. */
typedef struct bvm_tnode {
  bvm_value key;
  bvm_value val;
  int32_t hnext; /* next entry of the hash chain / of the free list; -1 ends */
  int32_t onext; /* next entry of the same iteration bucket; -1 ends */
  int32_t oprev;
  uint32_t bucket; /* iteration bucket 0..9 */
} bvm_tnode;

#define BVMH_NBUCKETS 10
/* Inline entries of a small table: at least BVMH_MINCAP (their room holds
 * the bucket lists once the table is large), at most BVMH_MAXCAP, 4 unless
 * the creator knows better. */
#define BVMH_MINCAP 3
#define BVMH_MAXCAP 8
#define BVMH_DEFCAP 4

/* A table is small (hidx == NULL) while its entries fit inline: they live
 * in inl[0 .. icap), packed in iteration order (bucket, then insertion),
 * and are found by a linear scan -- one allocation, no index, no lists.
 * One more entry makes it large for good: a separate entry array with a
 * chained hash index (hidx), and the ten bucket lists in the inline room
 * (bvmH_bhead/bvmH_btail; the inline entries are no longer used). */
/* The fields the sweep and bvmH_free read (the header with the inline
 * capacity in hdr.aux, hidx) come first: blocks are 16-byte aligned, so they
 * share the first cache line of the object. */
typedef struct bvm_table {
  bvm_gcobj hdr;        /* hdr.aux: inline entries allocated with the table (bvmH_icap) */
  int32_t *hidx;        /* hmask+1 chain heads, -1 empty; NULL: small table */
  bvm_tnode *node;      /* ncap entries (inl when small) */
  bvm_gcobj *gclist;    /* gray list / touched list */
  uint32_t count;       /* live entries */
  uint32_t ncap;        /* allocated entries (icap when small, else a power of 2) */
  uint32_t nused;       /* entries handed out from the top (high-water mark; count when small) */
  uint32_t hmask;
  int32_t freelist;     /* chain of free entries through hnext (large) */
  int32_t nannode;      /* the entry whose key is NaN, -1 if none (large) */
  uint32_t hasfloat;    /* a float key was ever stored (int lookups must compare numerically) */
  bvm_tnode inl[];      /* icap entries */
} bvm_table;

#define bvmH_icap(t) ((t)->hdr.aux)

#define bvmH_bhead(t) ((int32_t *)(void *)(t)->inl)
#define bvmH_btail(t) ((int32_t *)(void *)(t)->inl + BVMH_NBUCKETS)
#define bvmH_issmall(t) ((t)->hidx == NULL)

#define bvmH_val(t) bvmV_mkptr((t), BVMV_TTABLE)
#define bvmH_of(v) ((bvm_table *)bvmV_ptr(v))

/* --------------------------------------------------------- closures */
typedef struct bvm_closure {
  bvm_gcobj hdr;
  uint16_t nenv;   /* captured slots 1..nenv (script: ncaptured - 1); first: the sweep reads it */
  uint8_t native;  /* 1 for native closures */
  uint8_t pad;
  uint32_t idx;    /* script: function index; native: native-list index */
  union {
    uint32_t addr;     /* script: first code word */
    bvm_native_fn fn;  /* native: the function (a copy of its native-list entry) */
  };
  bvm_value self;  /* slot 0 of a call */
  bvm_gcobj *gclist;
  bvm_value env[]; /* script: captured values of slots 1..nenv; native: the
                    * function's user data (bvmF_ud) */
} bvm_closure;

/* A native closure carries its function and user data, so a call reads the
 * closure only, not the VM's native list. */
static inline void *bvmF_ud(const bvm_closure *c) {
  void *u;
  memcpy(&u, c->env, sizeof u);
  return u;
}

#define bvmF_val(c) bvmV_mkptr((c), BVMV_TCLOSURE)
#define bvmF_of(v) ((bvm_closure *)bvmV_ptr(v))

/* One entry of the per-VM native list (deduplicated by (fn, ud), NATIVE-DEDUP). */
typedef struct bvm_native_entry {
  bvm_native_fn fn;
  void *ud;
  bvm_str *name; /* permanent */
} bvm_native_entry;

/* --------------------------------------------------------- userdata */
typedef struct bvm_udata {
  bvm_gcobj hdr;
  void *p;
} bvm_udata;

#define bvmU_val(u) bvmV_mkptr((u), BVMV_TUSERDATA)
#define bvmU_of(v) ((bvm_udata *)bvmV_ptr(v))

#endif /* BVM_OBJECT_H */
