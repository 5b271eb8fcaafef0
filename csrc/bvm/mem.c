/*
 * mem.c -- the accounted allocator of a VM.
 *
 * Blocks of up to BVMA_MAX bytes come from per-VM free lists, one per size
 * class (multiples of BVMA_GRAN bytes): the collector's sweep and the
 * runtime's temporary buffers free many small blocks that the next step
 * allocates again, and a list pop is much cheaper than the system
 * allocator.  A class's blocks are allocated from vm->alloc with the class
 * size, so the allocator sees matching (pointer, size) pairs.
 *
 * Accounting: vm->mem_used counts the bytes of the live blocks as
 * requested (the collector's debt and the memory limit use it, as before);
 * vm->mem_free the cached free blocks.  bvm_memory_used() reports both.
 * The cache is returned to the allocator by bvm_gc(), by bvm_free(), when
 * an automatic collection leaves more cached than live bytes (with a floor),
 * and before a system allocation would bring the held total over the
 * memory limit.
 *
 * Home area: the VM record is allocated with BVM_VM_BLOCK bytes, and new
 * small blocks are carved from the rest of that block (bump allocation)
 * until it is used up.  What a VM allocates first -- the closures and
 * tables of its libraries, globals and functions, read by every step --
 * thus lies in one range next to its record, which bvm_prefetch() fetches
 * without following a pointer.  Small blocks freed there go to the free
 * lists like any other, so later steps reuse them, and stay there: trimming
 * never hands them to the allocator.  bvm_memory_used() counts the whole
 * block.
 */
#include <stdlib.h>
#include <string.h>

#include "bvm_int.h"

#if defined(__SANITIZE_ADDRESS__)
#include <sanitizer/asan_interface.h>
#define POISON(p, n) ASAN_POISON_MEMORY_REGION((p), (n))
#define UNPOISON(p, n) ASAN_UNPOISON_MEMORY_REGION((p), (n))
#else
#define POISON(p, n) ((void)(p), (void)(n))
#define UNPOISON(p, n) ((void)(p), (void)(n))
#endif

/* Size class of a small block (1..BVMA_NCLASS), 0 for large or empty. */
static inline unsigned size_class(size_t n) {
  return (n != 0 && n <= BVMA_MAX) ? (unsigned)((n + BVMA_GRAN - 1) / BVMA_GRAN) : 0u;
}

static inline void *fl_pop(bvm_vm *vm, unsigned c) {
  void *b = vm->freelist[c];
  if (b != NULL) {
    UNPOISON(b, (size_t)c * BVMA_GRAN);
    memcpy(&vm->freelist[c], b, sizeof(void *));
    vm->mem_free -= (size_t)c * BVMA_GRAN;
    /* the next pop reads the next block's link: fetch it now */
    if (vm->freelist[c] != NULL) __builtin_prefetch(vm->freelist[c], 1);
  }
  return b;
}

static inline void fl_push(bvm_vm *vm, unsigned c, void *b) {
  memcpy(b, &vm->freelist[c], sizeof(void *));
  vm->freelist[c] = b;
  vm->mem_free += (size_t)c * BVMA_GRAN;
  POISON(b, (size_t)c * BVMA_GRAN);
}

void bvmA_home_init(bvm_vm *vm) {
  size_t rec = (sizeof(bvm_vm) + BVMA_GRAN - 1) & ~(size_t)(BVMA_GRAN - 1);
  vm->home_top = (char *)vm + rec;
  vm->home_end = (char *)vm + BVM_VM_BLOCK;
  POISON(vm->home_top, (size_t)(vm->home_end - vm->home_top));
}

/* A small block of n bytes from the home area, or NULL when it has no
 * room left. */
static inline void *home_alloc(bvm_vm *vm, size_t n) {
  void *b;
  n = (n + BVMA_GRAN - 1) & ~(size_t)(BVMA_GRAN - 1);
  if ((size_t)(vm->home_end - vm->home_top) < n) return NULL;
  b = vm->home_top;
  vm->home_top += n;
  UNPOISON(b, n);
  return b;
}

void bvmA_trim(bvm_vm *vm, size_t keep) {
  unsigned c;
  if (vm->mem_free <= keep && keep != 0) return;
  /* largest classes first, until at most `keep` bytes stay cached; home
   * blocks stay on their list (set aside meanwhile, still counted) */
  for (c = BVMA_NCLASS; c >= 1 && (keep == 0 || vm->mem_free > keep); c--) {
    void *b, *home = NULL;
    size_t aside = 0;
    while ((keep == 0 || vm->mem_free + aside > keep) && (b = fl_pop(vm, c)) != NULL) {
      if (bvmA_inhome(vm, b)) {
        memcpy(b, &home, sizeof home);
        home = b;
        aside += (size_t)c * BVMA_GRAN;
      } else {
        vm->alloc(vm->alloc_ud, b, (size_t)c * BVMA_GRAN, 0);
      }
    }
    while (home != NULL) {
      b = home;
      memcpy(&home, b, sizeof home);
      fl_push(vm, c, b);
    }
  }
}

/* Over the memory limit if the live bytes grew by `grow`. */
static inline int over_limit(const bvm_vm *vm, size_t grow) {
  return vm->mem_limit != 0 && (grow > vm->mem_limit || vm->mem_used > vm->mem_limit - grow);
}

/* A fresh block of n bytes from the system allocator (cache returned first
 * when the held total would pass the memory limit). */
static void *sys_alloc(bvm_vm *vm, void *p, size_t osize, size_t n) {
  void *np;
  if (p == NULL && n <= BVMA_MAX && (np = home_alloc(vm, n)) != NULL) return np;
  if (vm->mem_limit != 0 && vm->mem_free != 0 &&
      vm->mem_used + vm->mem_free + n > vm->mem_limit)
    bvmA_trim(vm, 0);
  np = vm->alloc(vm->alloc_ud, p, osize, n);
  if (np == NULL) {
    if (vm->mem_free != 0) { /* retry with the cache returned */
      bvmA_trim(vm, 0);
      np = vm->alloc(vm->alloc_ud, p, osize, n);
    }
    if (np == NULL) bvmE_raise(vm, BVM_ERR_MEMORY, "allocation of %zu bytes failed", n);
  }
  return np;
}

void *bvmA_realloc(bvm_vm *vm, void *p, size_t osize, size_t nsize) {
  unsigned oc, nc;
  void *np;
  /* fast paths: a new small block from its list, a small block freed */
  if (p == NULL) {
    nc = size_class(nsize);
    if (BVM_LIKELY(nc != 0) && vm->freelist[nc] != NULL && !over_limit(vm, nsize)) {
      vm->mem_used += nsize;
      return fl_pop(vm, nc);
    }
    osize = 0;
  } else if (nsize == 0 && (oc = size_class(osize)) != 0) {
    fl_push(vm, oc, p);
    vm->mem_used -= osize;
    return NULL;
  }
  oc = size_class(osize);
  if (nsize == 0) {
    if (p != NULL) {
      if (oc != 0)
        fl_push(vm, oc, p);
      else
        vm->alloc(vm->alloc_ud, p, osize, 0);
      vm->mem_used -= osize;
    }
    return NULL;
  }
  if (nsize > osize && over_limit(vm, nsize - osize)) {
    bvmE_raise(vm, BVM_ERR_MEMORY, "memory limit of %zu bytes exceeded", vm->mem_limit);
    return NULL;
  }
  nc = size_class(nsize);
  if (nc != 0 && nc == oc) { /* same class: the block fits */
    vm->mem_used = vm->mem_used - osize + nsize;
    return p;
  }
  if (oc == 0 && nc == 0) { /* large to large: the allocator's realloc */
    np = sys_alloc(vm, p, osize, nsize);
    if (np == NULL) return NULL;
    vm->mem_used = vm->mem_used - osize + nsize;
    return np;
  }
  /* a new block (small from its list or the allocator, or large) */
  if (nc != 0) {
    np = fl_pop(vm, nc);
    if (np == NULL) np = sys_alloc(vm, NULL, 0, (size_t)nc * BVMA_GRAN);
  } else {
    np = sys_alloc(vm, NULL, 0, nsize);
  }
  if (np == NULL) return NULL;
  vm->mem_used += nsize;
  if (p != NULL) {
    memcpy(np, p, osize < nsize ? osize : nsize);
    bvmA_realloc(vm, p, osize, 0);
  }
  return np;
}

int bvmA_growptrs(bvm_vm *vm, void *arrp, uint32_t *cap, uint32_t first, const char *what) {
  uint32_t ncap = *cap ? 2 * *cap : first;
  void *a, *na;
  if (ncap < *cap) return bvmE_raise(vm, BVM_ERR_MEMORY, "too many %s", what);
  memcpy(&a, arrp, sizeof a);
  na = bvmA_realloc(vm, a, sizeof(void *) * *cap, sizeof(void *) * ncap);
  if (na == NULL) return BVM_ERR_MEMORY;
  memcpy(arrp, &na, sizeof na);
  *cap = ncap;
  return BVM_OK;
}

bvm_gcobj *bvmA_newobj(bvm_vm *vm, unsigned tt, size_t size) {
  bvm_gcobj *o;
  /* the object list grows first */
  if (BVM_UNLIKELY(vm->nobjs == vm->capobjs) &&
      bvmA_growptrs(vm, &vm->objs, &vm->capobjs, 64, "objects") != BVM_OK)
    return NULL;
  o = (bvm_gcobj *)bvmA_realloc(vm, NULL, 0, size);
  if (o == NULL) return NULL;
  o->tt = (uint8_t)tt;
  o->flags = 0;
  o->aux = 0;
  o->pad32 = 0;
  vm->objs[vm->nobjs++] = o;
  return o;
}

void *bvm_alloc(bvm_vm *vm, void *ptr, size_t osize, size_t nsize) {
  return bvmA_realloc(vm, ptr, osize, nsize);
}
