/*
 * gc.c -- stop-the-world mark & sweep with two generations ("sticky marks").
 *
 * Triggered by allocation debt (vm->mem_used >= vm->gc_threshold) and run
 * only at safe points of the interpreter (bvmG_check), at the outermost host
 * entries (bvmG_hostcheck: bvm_execute, bvm_call*, bvm_process_in) or by
 * bvm_gc(), never inside an allocation.  Roots: the value stack up to vm->top (it holds
 * every frame's slots and operands), the globals table, host refs and the
 * extensions' mark callbacks (the module string values and the native
 * names are permanent strings, never freed).  Strings are swept through the intern set; permanent strings
 * are never freed.
 *
 * Generations: every object that survives a collection becomes old
 * (BVMO_OLD).  A young collection marks and sweeps only the young objects:
 * old ones count as reached and are neither visited nor freed, except the
 * old tables on vm->touched, which were given a collectable key or value
 * since the last collection (the write barrier, bvmG_barrier, in every table
 * store) and are traversed for the young objects they hold.  Closures never
 * change after they are built, so they need no barrier.  A full collection
 * (all objects) runs when the old generation has grown by an eighth of the
 * collection debt since the last full one, at half the memory limit, from bvm_gc() and
 * before an allocation gives up on the memory limit.  A robot's long-lived
 * data (the libraries, its functions and globals) is thus not walked every
 * few steps: only what the last steps allocated is.  objs[] keeps the old
 * objects first (objs[0 .. nold)).
 */
#include <string.h>

#include "bvm_int.h"

#define GC_MIN_DEBT ((size_t)32 * 1024)
/* a full collection when the old generation grew by debt / GC_OLD_GROWTH */
#ifndef GC_OLD_GROWTH
#define GC_OLD_GROWTH 8u
#endif
/* how many objects ahead the sweep prefetches */
#define SWEEP_AHEAD 8u

static void markobj(bvm_vm *vm, bvm_gcobj *o) {
  if (o->flags & vm->gc_skip) return; /* marked, permanent, or old (young collection) */
  o->flags |= BVMO_MARK;
  if (o->tt == BVMV_TTABLE) {
    ((bvm_table *)o)->gclist = vm->gray;
    vm->gray = o;
  } else if (o->tt == BVMV_TCLOSURE) {
    ((bvm_closure *)o)->gclist = vm->gray;
    vm->gray = o;
  }
}

void bvmG_markvalue(bvm_vm *vm, bvm_value v) {
  if (bvmV_isheap(v)) markobj(vm, (bvm_gcobj *)bvmV_ptr(v));
}

void bvm_mark(bvm_vm *vm, bvm_value v) { bvmG_markvalue(vm, v); }

static void propagate(bvm_vm *vm) {
  while (vm->gray != NULL) {
    bvm_gcobj *o = vm->gray;
    if (o->tt == BVMV_TTABLE) {
      bvm_table *t = (bvm_table *)o;
      uint32_t j;
      vm->gray = t->gclist;
      for (j = 0; j < t->nused; j++) {
        bvm_tnode *n = &t->node[j];
        if (n->key != BVMV_ABSENT) {
          bvmG_markvalue(vm, n->key);
          bvmG_markvalue(vm, n->val);
        }
      }
    } else {
      bvm_closure *c = (bvm_closure *)o;
      uint16_t j;
      vm->gray = c->gclist;
      bvmG_markvalue(vm, c->self);
      for (j = 0; j < c->nenv; j++) bvmG_markvalue(vm, c->env[j]);
    }
  }
}

static void freeobj(bvm_vm *vm, bvm_gcobj *o) {
  switch (o->tt) {
    case BVMV_TTABLE:
      bvmH_free(vm, (bvm_table *)o);
      break;
    case BVMV_TCLOSURE:
      bvmA_free(vm, o, bvmF_size(((bvm_closure *)o)->native, ((bvm_closure *)o)->nenv));
      break;
    default:
      bvmA_free(vm, o, sizeof(bvm_udata));
      break;
  }
}

/* Bytes to allocate between two collections: the live bytes after the
 * last full collection, with a floor (garbage promoted by young
 * collections does not raise it). */
static size_t gc_debt(const bvm_vm *vm) {
  return vm->gc_oldlive > GC_MIN_DEBT ? vm->gc_oldlive : GC_MIN_DEBT;
}

static void set_threshold(bvm_vm *vm) {
  size_t live = vm->mem_used;
  size_t debt = gc_debt(vm);
  vm->gc_threshold = live + debt;
  if (vm->mem_limit != 0) {
    size_t room = vm->mem_limit > live ? (vm->mem_limit - live) / 2 : 0;
    if (room < debt) vm->gc_threshold = live + room;
  }
}

void bvmG_released(bvm_vm *vm, size_t bytes) {
  vm->gc_oldlive = vm->gc_oldlive > bytes ? vm->gc_oldlive - bytes : 0;
  set_threshold(vm);
}

void bvmG_remember(bvm_vm *vm, bvm_table *t) {
  t->hdr.flags |= BVMO_TOUCHED;
  t->gclist = vm->touched;
  vm->touched = &t->hdr;
}

static void collect(bvm_vm *vm, int full) {
  uint32_t i, j;
  bvm_gcobj *o, *next;
  if (vm->in_gc) return;
  vm->in_gc = 1;
  vm->gray = NULL;
  vm->gc_skip = full ? (BVMO_MARK | BVMO_PERM) : (BVMO_MARK | BVMO_PERM | BVMO_OLD);
  /* the touched old tables: traversed by a young collection (they are old,
   * so not marked: the sweep leaves them alone anyway); a full one reaches
   * what is live of them from the roots */
  for (o = vm->touched; o != NULL; o = next) {
    bvm_table *t = (bvm_table *)o;
    next = t->gclist;
    o->flags &= (uint8_t)~BVMO_TOUCHED;
    if (!full) {
      t->gclist = vm->gray;
      vm->gray = o;
    }
  }
  vm->touched = NULL;
  /* roots */
  for (i = 0; i < vm->top; i++) bvmG_markvalue(vm, vm->stack[i]);
  if (vm->globals != NULL) markobj(vm, &vm->globals->hdr);
  for (i = 0; i < vm->nrefs; i++) bvmG_markvalue(vm, vm->refs[i]);
  /* the module's strings (vm->kstr) and the native names are permanent:
   * the sweep keeps them unmarked, so they are not visited */
  for (i = 0; i < BVM_EXT__COUNT; i++) {
    if (vm->ext_state[i] != NULL && vm->ext_ops[i].mark != NULL) {
      vm->ext_ops[i].mark(vm, vm->ext_state[i]);
      propagate(vm);
    }
  }
  propagate(vm);
  /* sweep (the young objects only, unless full): the object list is an
   * array, so the headers can be fetched ahead instead of chasing one cold
   * pointer after another.  Survivors become old. */
  for (i = j = full ? 0 : vm->nold; i < vm->nobjs; i++) {
    o = vm->objs[i];
    if (i + SWEEP_AHEAD < vm->nobjs) __builtin_prefetch(vm->objs[i + SWEEP_AHEAD], 1);
    if (o->flags & BVMO_MARK) {
      o->flags = (uint8_t)((o->flags & ~BVMO_MARK) | BVMO_OLD);
      vm->objs[j++] = o;
    } else {
      freeobj(vm, o);
    }
  }
  vm->nobjs = vm->nold = j;
  bvmS_sweep(vm, full);
  vm->gc_count++;
  if (full) vm->gc_oldlive = vm->mem_used;
  /* a full collection once the old generation grew by an eighth of the
   * debt (objects live during a collection are promoted, and most of them
   * die soon after) or reaches half the memory limit */
  vm->gc_full_next = (uint8_t)(vm->mem_used > vm->gc_oldlive + gc_debt(vm) / GC_OLD_GROWTH ||
                               (vm->mem_limit != 0 && vm->mem_used > vm->mem_limit / 2));
  set_threshold(vm);
  /* keep about two cycles' worth of garbage cached for reuse */
  bvmA_trim(vm, 2 * gc_debt(vm));
  vm->in_gc = 0;
}

void bvmG_collect(bvm_vm *vm) {
  int full = vm->gc_full_next;
#ifdef BVM_GC_STRESS /* collections at every safe point: every 8th is full */
  if ((vm->gc_count & 7u) == 7u) full = 1;
#endif
  collect(vm, full);
}

void bvmG_fullcollect(bvm_vm *vm) { collect(vm, 1); }

void bvmG_freeall(bvm_vm *vm) {
  uint32_t i;
  for (i = 0; i < vm->nobjs; i++) freeobj(vm, vm->objs[i]);
  if (vm->objs != NULL) bvmA_free(vm, vm->objs, sizeof(bvm_gcobj *) * vm->capobjs);
  vm->objs = NULL;
  vm->nobjs = vm->capobjs = vm->nold = 0;
  vm->touched = NULL;
  bvmS_freeall(vm);
}

void bvm_gc(bvm_vm *vm) {
  bvmG_fullcollect(vm);
  bvmA_trim(vm, 0); /* a full collection returns the cached blocks too */
}
