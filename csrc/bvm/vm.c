/*
 * vm.c -- the interpreter loop, calls and comparisons.
 *
 * One growable value stack holds every frame: a script frame's slots start
 * at its base (slot 0 = self, where the callee value was), its operands
 * follow.  One frame array records (saved pc, base, function).  The loop
 * keeps pc/sp/base in locals and re-derives them after anything that can
 * move the stack (script calls growing it, natives calling back).
 *
 * The verifier (module.c) guarantees opcodes, argument ranges, jump targets
 * and stack depths, so the loop only checks value types.
 *
 * Instruction counting is exact without a per-instruction counter: straight
 * code between two control transfers is counted as a segment when the
 * transfer happens (jumps, calls, returns).  The budget and the collector
 * are checked at backward jumps, calls and allocating instructions.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "bvm_int.h"

/* ------------------------------------------------------- comparison */

static int sgn(int r) { return r < 0 ? -1 : (r > 0); }

static int cmp_bytes(const char *a, size_t la, const char *b, size_t lb) {
  size_t n = la < lb ? la : lb;
  int r = memcmp(a, b, n);
  if (r != 0) return sgn(r);
  return la == lb ? 0 : (la < lb ? -1 : 1);
}

/* string vs number: compared with the number's text (%d / %f) */
static int cmp_str_num(bvm_value s, bvm_value n) {
  char buf[80];
  int len;
  if (bvmV_isint(n))
    len = snprintf(buf, sizeof buf, "%d", (int)bvmV_toint(n));
  else
    len = snprintf(buf, sizeof buf, "%f", (double)bvmV_tofloat(n));
  if (len < 0) len = 0;
  if ((size_t)len >= sizeof buf) len = (int)sizeof buf - 1;
  return cmp_bytes(bvmS_of(s)->data, bvmS_of(s)->len, buf, (size_t)len);
}

static int closure_eq(const bvm_closure *a, const bvm_closure *b) {
  if (a == b) return 1;
  if (a->native != b->native || a->idx != b->idx || a->self != b->self || a->nenv != b->nenv)
    return 0;
  return a->nenv == 0 || memcmp(a->env, b->env, (size_t)a->nenv * sizeof(bvm_value)) == 0;
}

/*
 * cmp of upstream Buzz.  docs/compatibility.md CLOSURE-CMP (upstream aborts):
 * two closures are equal when they are the same object or have the same
 * code, the same self and the same captured values; userdata compare by
 * their pointer (ordered by address, as in the reference); any other pair
 * among closure-closure, closure-number/string/userdata and
 * userdata-number/string is unequal and unordered (BVMV_UNORDERED): ==
 * gives 0, != gives 1, and < <= > >= give 0.
 */
int bvmV_compare(bvm_value a, bvm_value b) {
  unsigned ta = bvmV_tag(a), tb = bvmV_tag(b);
  if (ta == BVMV_TABSENT) ta = BVMV_TNIL;
  if (tb == BVMV_TABSENT) tb = BVMV_TNIL;
  if (ta == BVMV_TNIL) return tb == BVMV_TNIL ? 0 : -1;
  if (tb == BVMV_TNIL) return 1;
  if (bvmV_isnum(a) && bvmV_isnum(b)) {
    float x, y;
    if (ta == BVMV_TINT && tb == BVMV_TINT) {
      int32_t i = bvmV_toint(a), j = bvmV_toint(b);
      return i < j ? -1 : (i > j);
    }
    x = bvmV_numf(a);
    y = bvmV_numf(b);
    if (x < y) return -1;
    if (x > y) return 1;
    return 0; /* equal or NaN: "neither smaller nor greater" */
  }
  if (ta == BVMV_TSTRING) {
    if (tb == BVMV_TSTRING) return bvmS_cmp(bvmS_of(a), bvmS_of(b));
    if (bvmV_isnum(b)) return cmp_str_num(a, b);
  }
  if (tb == BVMV_TSTRING && bvmV_isnum(a)) return -cmp_str_num(b, a);
  if (ta == BVMV_TTABLE) {
    if (tb == BVMV_TTABLE) return a == b ? 0 : (a < b ? -1 : 1);
    return 1;
  }
  if (tb == BVMV_TTABLE) return -1;
  if (ta == BVMV_TUSERDATA && tb == BVMV_TUSERDATA) {
    uintptr_t p = (uintptr_t)bvmU_of(a)->p, q = (uintptr_t)bvmU_of(b)->p;
    return p == q ? 0 : (p < q ? -1 : 1);
  }
  if (ta == BVMV_TCLOSURE && tb == BVMV_TCLOSURE && closure_eq(bvmF_of(a), bvmF_of(b))) return 0;
  return BVMV_UNORDERED;
}

int bvm_compare(bvm_vm *vm, bvm_value a, bvm_value b) {
  int r = bvmV_compare(a, b);
  (void)vm;
  if (r != BVMV_UNORDERED) return r;
  if (bvmV_isheap(a) && bvmV_isheap(b)) return (a & ~(bvm_value)7) < (b & ~(bvm_value)7) ? -1 : 1;
  return bvmV_tag(a) < bvmV_tag(b) ? -1 : 1;
}

int bvm_equal(bvm_vm *vm, bvm_value a, bvm_value b) {
  (void)vm;
  return bvmV_compare(a, b) == 0;
}

/* ------------------------------------------------------ stack/frames */

static int grow_stack(bvm_vm *vm, uint64_t need) {
  uint64_t nsize = vm->stack_size ? (uint64_t)vm->stack_size * 2 : 256;
  bvm_value *ns;
  while (nsize < need) nsize *= 2;
  if (nsize > 0x10000000u) return bvmE_raise(vm, BVM_ERR_STACK, "value stack overflow");
  ns = (bvm_value *)bvmA_realloc(vm, vm->stack, sizeof(bvm_value) * vm->stack_size,
                                 sizeof(bvm_value) * (size_t)nsize);
  if (ns == NULL) return BVM_ERR_MEMORY;
  vm->stack = ns;
  vm->stack_size = (uint32_t)nsize;
  return BVM_OK;
}

int bvmV_reserve(bvm_vm *vm, uint32_t n) {
  uint64_t need = (uint64_t)vm->top + n;
  if (need <= vm->stack_size) return BVM_OK;
  return grow_stack(vm, need);
}

static int grow_frames(bvm_vm *vm) {
  uint32_t nc = vm->capframes ? vm->capframes * 2 : 16;
  bvm_frame *nf = (bvm_frame *)bvmA_realloc(vm, vm->frames, sizeof(bvm_frame) * vm->capframes,
                                            sizeof(bvm_frame) * nc);
  if (nf == NULL) return BVM_ERR_MEMORY;
  vm->frames = nf;
  vm->capframes = nc;
  return BVM_OK;
}

/* Sizes kept by bvmV_trim: small enough not to matter, large enough that
 * ordinary scripts never reallocate. */
#define TRIM_STACK 4096u
#define TRIM_FRAMES 256u

void bvmV_trim(bvm_vm *vm) {
  size_t freed = 0;
  if (vm->nframes != 0 || vm->err_code != BVM_OK) return;
  if (vm->stack_size > TRIM_STACK && vm->top <= TRIM_STACK / 2) {
    bvm_value *ns = (bvm_value *)bvmA_realloc(vm, vm->stack, sizeof(bvm_value) * vm->stack_size,
                                              sizeof(bvm_value) * TRIM_STACK);
    if (ns != NULL) {
      freed += sizeof(bvm_value) * (vm->stack_size - TRIM_STACK);
      vm->stack = ns;
      vm->stack_size = TRIM_STACK;
    } else {
      bvmE_forget(vm); /* keeping the larger block is fine */
    }
  }
  if (vm->capframes > TRIM_FRAMES) {
    bvm_frame *nf = (bvm_frame *)bvmA_realloc(vm, vm->frames, sizeof(bvm_frame) * vm->capframes,
                                              sizeof(bvm_frame) * TRIM_FRAMES);
    if (nf != NULL) {
      freed += sizeof(bvm_frame) * (vm->capframes - TRIM_FRAMES);
      vm->frames = nf;
      vm->capframes = TRIM_FRAMES;
    } else {
      bvmE_forget(vm);
    }
  }
  if (freed) bvmG_released(vm, freed);
}

int64_t bvmV_pushroots(bvm_vm *vm, const bvm_value *vals, uint32_t n) {
  int64_t idx;
  uint32_t i;
  if (bvmV_reserve(vm, n) != BVM_OK) return -1;
  idx = vm->top;
  for (i = 0; i < n; i++) vm->stack[vm->top + i] = vals ? vals[i] : BVMV_NIL;
  vm->top += n;
  return idx;
}

void bvmV_poproots(bvm_vm *vm, int64_t idx) {
  if (idx >= 0 && (uint64_t)idx <= vm->top) vm->top = (uint32_t)idx;
}

/* Entry of field kstr[a] in table h (GETF/GGETF), -1 if none.  In a large
 * table the entry where this field was last found is tried first: a hit
 * reads neither the hash index nor the key string (both are cold lines when
 * a robot's step starts). */
static BVM_FORCEINLINE int32_t find_field(bvm_vm *vm, const bvm_table *h, uint32_t a) {
  bvm_value k = vm->kstr[a];
  uint32_t c;
  int32_t i;
  if (bvmH_issmall(h)) return bvmH_find(h, k);
  c = vm->fcache[a];
  if (c != 0 && c - 1 < h->nused && h->node[c - 1].key == k) return (int32_t)c - 1;
  i = bvmH_find(h, k);
  if (i >= 0) vm->fcache[a] = (uint32_t)i + 1;
  return i;
}

/* Call a native closure: callee at stack[fidx], argc args above it. */
static int call_native(bvm_vm *vm, const bvm_closure *cl, uint32_t fidx, int argc) {
  /* copy the entry: the native list may grow while the native runs */
  uint32_t nidx = cl->idx;
  bvm_native_fn fn = cl->fn;
  void *ud = bvmF_ud(cl);
  bvm_value self = cl->self;
  bvm_value small[16], *argv = small, ret = BVMV_NIL;
  size_t big = 0;
  int rc;
  small[0] = BVMV_NIL;
  if (argc > 16) {
    big = sizeof(bvm_value) * (size_t)argc;
    argv = (bvm_value *)bvmA_new(vm, big);
    if (argv == NULL) return BVM_ERR_MEMORY;
  }
  if (argc > 0) memcpy(argv, vm->stack + fidx + 1, sizeof(bvm_value) * (size_t)argc);
  vm->top = fidx + 1 + (uint32_t)argc;
  vm->depth++;
  rc = fn(vm, ud, self, argc, argv, &ret);
  vm->depth--;
  if (big) bvmA_free(vm, argv, big);
  if (rc != BVM_OK || vm->err_code != BVM_OK) {
    if (vm->err_code == BVM_OK)
      bvmE_raise(vm, BVM_ERR_HOST, "native function '%s' failed (code %d)",
                 vm->natives[nidx].name->data, rc);
    vm->top = fidx;
    return (int)vm->err_code;
  }
  if (ret == BVMV_ABSENT) ret = BVMV_NIL;
  vm->stack[fidx] = ret;
  vm->top = fidx + 1;
  return BVM_OK;
}

/* Lay out a script frame for closure cl at stack[fidx] with argc args;
 * pushes the frame (its pc = function start). */
static int push_frame(bvm_vm *vm, const bvm_closure *cl, uint32_t fidx, uint32_t argc) {
  const bvm_funcdesc *fd = &vm->mod->funcs[cl->idx];
  uint64_t need = (uint64_t)fidx + fd->nslots + fd->maxstack + 1;
  uint32_t nc = fd->ncaptured, np = fd->nparams, passed = argc < np ? argc : np, i;
  bvm_value *f;
  bvm_frame *fr;
  if (need > vm->stack_size && grow_stack(vm, need) != BVM_OK) return BVM_ERR_MEMORY;
  if (vm->nframes == vm->capframes && grow_frames(vm) != BVM_OK) return BVM_ERR_MEMORY;
  f = vm->stack + fidx;
  f[0] = cl->self;
  if (nc > 1) {
    for (i = passed; i-- > 0;) f[nc + i] = f[1 + i]; /* args up, past the captured slots */
    for (i = 1; i < nc; i++) f[i] = cl->env[i - 1];
  }
  for (i = passed; i < np; i++) f[nc + i] = BVMV_ABSENT;
  for (i = nc + np; i < fd->nslots; i++) f[i] = BVMV_NIL;
  fr = &vm->frames[vm->nframes++];
  fr->pc = vm->code + fd->start;
  fr->base = fidx;
  fr->func = cl->idx;
  vm->depth++;
  vm->top = fidx + fd->nslots;
  return BVM_OK;
}

int bvmV_call(bvm_vm *vm, uint32_t fidx, int argc) {
  bvm_value fv = vm->stack[fidx];
  const bvm_closure *cl;
  uint32_t nframes = vm->nframes, depth = vm->depth;
  int rc;
  if (!bvmV_isclosure(fv)) {
    vm->top = fidx;
    return bvmE_type(vm, "closure", fv);
  }
  cl = bvmF_of(fv);
  if (vm->depth >= vm->max_depth) {
    vm->top = fidx;
    return bvmE_raise(vm, BVM_ERR_STACK, "call depth exceeded");
  }
  if (cl->native) return call_native(vm, cl, fidx, argc);
  rc = push_frame(vm, cl, fidx, (uint32_t)argc);
  if (rc == BVM_OK) rc = bvmV_run(vm, nframes);
  if (rc != BVM_OK) {
    vm->nframes = nframes;
    vm->depth = depth;
    vm->top = fidx;
  }
  return rc;
}

/* ------------------------------------------------------------- loop */

/* Fast arithmetic for superinstructions: 1 and *r on success, 0 when the
 * original instruction must run (non-numbers, integer division by zero). */
static BVM_FORCEINLINE int arith_fast(uint32_t op, bvm_value a, bvm_value b, bvm_value *r) {
  if (BVM_LIKELY(bvmV_isint(a) && bvmV_isint(b))) {
    int32_t i = bvmV_toint(a), j = bvmV_toint(b), q;
    switch (op) {
      case BVM_OP_ADD: *r = a + b - BVMV_TINT; return 1;
      case BVM_OP_SUB: *r = a - b + BVMV_TINT; return 1;
      case BVM_OP_MUL: *r = bvmV_mkint((int32_t)((uint32_t)i * (uint32_t)j)); return 1;
      case BVM_OP_DIV:
        if (j == 0) return 0;
        *r = bvmV_mkint((i == (-2147483647 - 1) && j == -1) ? i : i / j);
        return 1;
      default: /* MOD */
        if (j == 0) return 0;
        if (j == -1)
          q = 0;
        else {
          q = i % j;
          if (q < 0) q = (int32_t)((uint32_t)q + (uint32_t)j);
        }
        *r = bvmV_mkint(q);
        return 1;
    }
  }
  if (bvmV_isnum(a) && bvmV_isnum(b)) {
    float x = bvmV_numf(a), y = bvmV_numf(b), q;
    switch (op) {
      case BVM_OP_ADD: q = x + y; break;
      case BVM_OP_SUB: q = x - y; break;
      case BVM_OP_MUL: q = x * y; break;
      case BVM_OP_DIV: q = x / y; break;
      default:
        q = fmodf(x, y);
        if (q < 0) q += y;
        break;
    }
    *r = bvmV_mkfloat(q);
    return 1;
  }
  return 0;
}

/* Result (0/1) of comparison op on a and b (never fails). */
static BVM_FORCEINLINE int cmp_res(uint32_t op, bvm_value a, bvm_value b) {
  int r;
  if (BVM_LIKELY(bvmV_isint(a) && bvmV_isint(b))) {
    int32_t i = bvmV_toint(a), j = bvmV_toint(b);
    r = i < j ? -1 : (i > j);
  } else {
    r = bvmV_compare(a, b);
  }
  switch (op) {
    case BVM_OP_EQ: return r == 0;
    case BVM_OP_NEQ: return r != 0;
    case BVM_OP_LT: return r == -1;
    case BVM_OP_LTE: return r == -1 || r == 0;
    case BVM_OP_GT: return r == 1;
    default: return r == 0 || r == 1; /* GTE */
  }
}

#define BVM_INT_MIN (-2147483647 - 1)

/* ---- naming the culprit of a runtime error ------------------------------
 * Index (into m->code) of the instruction that pushed the value `depth`
 * slots below the top just before instruction `at` of the function starting
 * at `start`: a linear walk back, exact inside one expression (Buzz
 * expressions have no jumps); -1 when a jump or a return comes first. */
static int64_t producer_of(const bvm_module *m, uint32_t start, uint32_t at, uint32_t depth) {
#define BVM_OP_POPS(name, arg, pop, push) pop,
#define BVM_OP_PUSHES(name, arg, pop, push) push,
  static const signed char pops[] = {BVM_OPCODES(BVM_OP_POPS)};
  static const unsigned char pushes[] = {BVM_OPCODES(BVM_OP_PUSHES)};
#undef BVM_OP_POPS
#undef BVM_OP_PUSHES
  uint32_t slot = depth;
  int64_t i = (int64_t)at - 1;
  while (i >= (int64_t)start) {
    uint32_t w = m->code[i], op = w & 0xFFu, pop, push;
    if (op >= BVM_OP__COUNT || op == BVM_OP_JUMP || op == BVM_OP_JUMPZ ||
        op == BVM_OP_JUMPNZ || op == BVM_OP_RET0 || op == BVM_OP_RET1 || op == BVM_OP_DONE)
      return -1;
    pop = pops[op] == BVM_POP_ARGC1 ? (w >> 8) + 1u : (uint32_t)pops[op];
    push = pushes[op];
    if (slot < push) {
      if (op != BVM_OP_DUP) return push == 1 ? i : -1;
      slot = 0; /* both copies are the value below */
    } else {
      slot += pop - push;
    }
    i--;
  }
  return -1;
}

/* The source name of the value pushed by instruction i ("velocity",
 * "pose.position", "?.x" when the table has no name) into buf; 0 if it
 * has none (a local, a call result, ...). */
static int name_of(const bvm_module *m, uint32_t start, int64_t i, char *buf, size_t n, int nest) {
  uint32_t w;
  if (i < 0 || n < 2) return 0;
  w = m->code[i];
  if ((w & 0xFFu) == BVM_OP_GLOAD) {
    snprintf(buf, n, "%s", m->str[w >> 8]);
    return 1;
  }
  if ((w & 0xFFu) == BVM_OP_TGET && nest < 4) {
    int64_t k = producer_of(m, start, (uint32_t)i, 0);
    char tb[128];
    if (k < 0 || (m->code[k] & 0xFFu) != BVM_OP_PUSHS) return 0;
    if (!name_of(m, start, producer_of(m, start, (uint32_t)i, 1), tb, sizeof tb, nest + 1))
      snprintf(tb, sizeof tb, "?");
    snprintf(buf, n, "%s.%s", tb, m->str[m->code[k] >> 8]);
    return 1;
  }
  return 0;
}

/* " 'k'" / " 3" for a table key value, "" for others */
static void key_text(bvm_value k, char *buf, size_t n) {
  if (bvmV_isstring(k))
    snprintf(buf, n, "'%.100s'", bvmS_of(k)->data);
  else if (bvmV_isint(k))
    snprintf(buf, n, "%ld", (long)bvmV_toint(k));
  else if (bvmV_isfloat(k))
    snprintf(buf, n, "%g", (double)bvmV_tofloat(k));
  else
    buf[0] = '\0';
}

#if defined(__GNUC__) && !defined(BVM_NO_COMPUTED_GOTO)
#define BVM_USE_CGOTO 1
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpedantic"
#endif

void bvmV_limit_reset(bvm_vm *vm) {
  uint64_t lim = vm->budget ? vm->budget : UINT64_MAX;
  if (vm->check != NULL && vm->icount + vm->check_every < lim) lim = vm->icount + vm->check_every;
  vm->ilimit = lim;
}

int bvmV_limit(bvm_vm *vm) {
  int rc;
  if (vm->budget != 0 && vm->icount >= vm->budget) return bvmE_raise(vm, BVM_ERR_BUDGET, "%s", "");
  if (vm->check != NULL) {
    rc = vm->check(vm, vm->check_ud);
    if (rc != BVM_OK) {
      if (vm->err_code == BVM_OK) bvmE_raise(vm, (bvm_error)rc, "host check failed");
      return (int)vm->err_code;
    }
  }
  bvmV_limit_reset(vm);
  return BVM_OK;
}

int bvmV_run(bvm_vm *vm, uint32_t stop) {
  const bvm_module *m = vm->mod;
  const uint32_t *code = vm->code;
  const bvm_value *kstr = vm->kstr;
  const bvm_value *consts = m->consts;
  bvm_frame *fr = &vm->frames[vm->nframes - 1];
  const uint32_t *pc = fr->pc;
  const uint32_t *seg = pc;
  bvm_value *base = vm->stack + fr->base;
  bvm_value *sp = vm->stack + vm->top;
  /* original words of the verified code, for superinstruction operands */
  const ptrdiff_t odelta = m->code - code;
  uint32_t w;
  int rc = BVM_OK;

#define SAVE() (vm->top = (uint32_t)(sp - vm->stack), fr->pc = pc)
#define COUNT() (vm->icount += (uint64_t)(pc - seg))
#ifdef BVM_GC_STRESS /* collect at every safe point (testing) */
#define GC_DUE() 1
#else
#define GC_DUE() BVM_UNLIKELY(vm->mem_used >= vm->gc_threshold)
#endif
#define GCCHECK()                                        \
  do {                                                   \
    if (GC_DUE()) {                                      \
      SAVE();                                            \
      bvmG_collect(vm);                                  \
    }                                                    \
  } while (0)
/* After an allocation failed on the memory limit at a safe point: drop the
 * error, collect, and let the caller retry once (the cap applies "after a full
 * collection could not free enough"). */
#define LIMIT_RETRY() \
  (vm->err_code == BVM_ERR_MEMORY && vm->mem_limit != 0 && !vm->in_gc && \
   (SAVE(), bvmE_forget(vm), bvmG_fullcollect(vm), 1))
/* t[k] = v for TPUT/TLIT (t a table, k a valid key, v on top of the stack): a
 * closure is stored bound to t; an allocation refused by the memory cap
 * is retried once after a full collection. */
#define TABLE_STORE(t, k, v)                                                          \
  do {                                                                                \
    if (bvmV_isclosure(v)) {                                                          \
      rc = bvmF_bind_for_table(vm, v, bvmH_of(t), &v);                                \
      if (rc != BVM_OK && LIMIT_RETRY()) rc = bvmF_bind_for_table(vm, v, bvmH_of(t), &v); \
      if (rc != BVM_OK) goto error;                                                   \
      sp[-1] = v;                                                                     \
    }                                                                                 \
    rc = bvmH_set(vm, bvmH_of(t), k, v);                                              \
    if (rc != BVM_OK && LIMIT_RETRY()) rc = bvmH_set(vm, bvmH_of(t), k, v);           \
    if (rc != BVM_OK) goto error;                                                     \
  } while (0)
#define RAISE(...)                    \
  do {                                \
    rc = bvmE_raise(vm, __VA_ARGS__); \
    goto error;                       \
  } while (0)
#define ARG() (w >> 8)
/* taken jump to word index A (counts the segment; budget and GC at back jumps) */
#define DO_JUMP(A)                                                            \
  do {                                                                        \
    const uint32_t *t_ = code + (A);                                          \
    COUNT();                                                                  \
    seg = t_;                                                                 \
    if (t_ < pc) {                                                            \
      if (BVM_UNLIKELY(vm->icount >= vm->ilimit) && (rc = bvmV_limit(vm)) != BVM_OK) \
        goto error;                                                           \
      GCCHECK();                                                              \
    }                                                                         \
    pc = t_;                                                                  \
  } while (0)

#ifdef BVM_USE_CGOTO
  static const void *const labels[BVM_XOP__END] = {
#define BVM_OP_LABEL(name, arg, pop, push) &&L_##name,
      BVM_OPCODES(BVM_OP_LABEL)
#undef BVM_OP_LABEL
      &&L_XOP_LLOAD2, &&L_XOP_OPST, &&L_XOP_OP_L, &&L_XOP_OP_I, &&L_XOP_OP_K, &&L_XOP_OPST_L,
      &&L_XOP_OPST_I, &&L_XOP_OPST_K, &&L_XOP_CJ_L, &&L_XOP_CJ_I, &&L_XOP_CJ_K, &&L_XOP_LS,
      &&L_XOP_GETF, &&L_XOP_GGETF,
  };
#define CASE(name) L_##name:
#define XCASE(name) L_XOP_##name:
#define NEXT              \
  do {                    \
    w = *pc++;            \
    goto *labels[w & 0xFFu]; \
  } while (0)
/* run the original instruction of the current word instead */
#define ORIGINAL()           \
  do {                       \
    w = pc[odelta - 1];      \
    goto *labels[w & 0xFFu]; \
  } while (0)
  NEXT;
#else
#define CASE(name) case BVM_OP_##name:
#define XCASE(name) case BVM_XOP_##name:
#define NEXT goto dispatch
#define ORIGINAL()      \
  do {                  \
    w = pc[odelta - 1]; \
    goto redispatch;    \
  } while (0)
dispatch:
  w = *pc++;
redispatch:
  switch (w & 0xFFu) {
#endif

  CASE(NOP) { NEXT; }
  CASE(DONE) {
    COUNT();
    vm->nframes--;
    vm->depth--;
    vm->top = fr->base;
    vm->state = BVM_STATE_DONE;
    return BVM_OK;
  }
  CASE(PUSHNIL) {
    *sp++ = BVMV_NIL;
    NEXT;
  }
  CASE(PUSHI) {
    *sp++ = bvmV_mkint((int32_t)w >> 8);
    NEXT;
  }
  CASE(PUSHK) {
    *sp++ = consts[ARG()];
    NEXT;
  }
  CASE(PUSHS) {
    *sp++ = kstr[ARG()];
    NEXT;
  }
  CASE(POP) {
    sp--;
    NEXT;
  }
  CASE(DUP) {
    sp[0] = sp[-1];
    sp++;
    NEXT;
  }

#define ARITH(INTCODE, FEXPR)                                   \
  {                                                             \
    bvm_value a = sp[-2], b = sp[-1];                           \
    if (BVM_LIKELY(bvmV_isint(a) && bvmV_isint(b))) {           \
      INTCODE;                                                  \
    } else if (BVM_LIKELY(bvmV_isnum(a) && bvmV_isnum(b))) {    \
      float x = bvmV_numf(a), y = bvmV_numf(b);                 \
      sp[-2] = bvmV_mkfloat(FEXPR);                             \
    } else                                                      \
      goto err_arith2;                                          \
    sp--;                                                       \
    NEXT;                                                       \
  }

  CASE(ADD) ARITH(sp[-2] = a + b - BVMV_TINT, x + y)
  CASE(SUB) ARITH(sp[-2] = a - b + BVMV_TINT, x - y)
  CASE(MUL)
  ARITH(sp[-2] = bvmV_mkint((int32_t)((uint32_t)bvmV_toint(a) * (uint32_t)bvmV_toint(b))), x * y)
  CASE(DIV) {
    bvm_value a = sp[-2], b = sp[-1];
    if (BVM_LIKELY(bvmV_isint(a) && bvmV_isint(b))) {
      int32_t i = bvmV_toint(a), j = bvmV_toint(b);
      if (BVM_UNLIKELY(j == 0)) goto err_div;
      sp[-2] = bvmV_mkint((i == BVM_INT_MIN && j == -1) ? BVM_INT_MIN : i / j);
    } else if (BVM_LIKELY(bvmV_isnum(a) && bvmV_isnum(b))) {
      sp[-2] = bvmV_mkfloat(bvmV_numf(a) / bvmV_numf(b));
    } else
      goto err_arith2;
    sp--;
    NEXT;
  }
  CASE(MOD) {
    bvm_value a = sp[-2], b = sp[-1];
    if (BVM_LIKELY(bvmV_isint(a) && bvmV_isint(b))) {
      int32_t i = bvmV_toint(a), j = bvmV_toint(b), r;
      if (BVM_UNLIKELY(j == 0)) goto err_div;
      if (j == -1)
        r = 0;
      else {
        r = i % j;
        if (r < 0) r = (int32_t)((uint32_t)r + (uint32_t)j);
      }
      sp[-2] = bvmV_mkint(r);
    } else if (BVM_LIKELY(bvmV_isnum(a) && bvmV_isnum(b))) {
      /* float rule for float%float and (MIXED-MOD fixed) mixed operands */
      float x = bvmV_numf(a), y = bvmV_numf(b), r = fmodf(x, y);
      if (r < 0) r += y;
      sp[-2] = bvmV_mkfloat(r);
    } else
      goto err_arith2;
    sp--;
    NEXT;
  }
  CASE(POW) {
    bvm_value a = sp[-2], b = sp[-1];
    if (BVM_LIKELY(bvmV_isnum(a) && bvmV_isnum(b))) {
      sp[-2] = bvmV_mkfloat(powf(bvmV_numf(a), bvmV_numf(b)));
    } else
      goto err_arith2;
    sp--;
    NEXT;
  }
  CASE(UNM) {
    bvm_value a = sp[-1];
    if (bvmV_isint(a))
      sp[-1] = bvmV_mkint((int32_t)(0u - (uint32_t)bvmV_toint(a)));
    else if (bvmV_isfloat(a))
      sp[-1] = bvmV_mkfloat(-bvmV_tofloat(a));
    else
      RAISE(BVM_ERR_TYPE, "expected integer or float, got %s", bvm_type_name(bvmV_type(a)));
    NEXT;
  }
  CASE(LAND) {
    sp[-2] = bvmV_mkint(bvmV_truthy(sp[-2]) && bvmV_truthy(sp[-1]));
    sp--;
    NEXT;
  }
  CASE(LOR) {
    sp[-2] = bvmV_mkint(bvmV_truthy(sp[-2]) || bvmV_truthy(sp[-1]));
    sp--;
    NEXT;
  }
  CASE(LNOT) {
    sp[-1] = bvmV_mkint(!bvmV_truthy(sp[-1]));
    NEXT;
  }

#define BITOP(CODE)                                      \
  {                                                      \
    bvm_value a = sp[-2], b = sp[-1];                    \
    if (BVM_UNLIKELY(!bvmV_isint(a) || !bvmV_isint(b))) \
      goto err_bit2;                                     \
    CODE;                                                \
    sp--;                                                \
    NEXT;                                                \
  }
  CASE(BAND) BITOP(sp[-2] = a & b)
  CASE(BOR) BITOP(sp[-2] = a | b)
  CASE(BNOT) {
    bvm_value a = sp[-1];
    if (BVM_UNLIKELY(!bvmV_isint(a)))
      RAISE(BVM_ERR_TYPE, "expected integer, got %s", bvm_type_name(bvmV_type(a)));
    sp[-1] = bvmV_mkint(~bvmV_toint(a));
    NEXT;
  }
  CASE(SHL)
  BITOP(sp[-2] = bvmV_mkint((int32_t)((uint32_t)bvmV_toint(a) << ((uint32_t)bvmV_toint(b) & 31u))))
  CASE(SHR)
  BITOP(sp[-2] = bvmV_mkint(bvmV_toint(a) >> ((uint32_t)bvmV_toint(b) & 31u)))

/* Comparisons; an int/int comparison directly followed by JUMPZ/JUMPNZ
 * (the usual loop/if test) branches at once. */
#define CMPOP(IOP, TEST)                                          \
  {                                                               \
    bvm_value a = sp[-2], b = sp[-1];                             \
    int res;                                                      \
    if (BVM_LIKELY(bvmV_isint(a) && bvmV_isint(b))) {             \
      uint32_t nx = *pc;                                          \
      res = bvmV_toint(a) IOP bvmV_toint(b);                      \
      if ((nx & 0xFFu) == BVM_OP_JUMPZ) {                         \
        sp -= 2;                                                  \
        pc++;                                                     \
        if (!res) DO_JUMP(nx >> 8);                               \
        NEXT;                                                     \
      }                                                           \
      if ((nx & 0xFFu) == BVM_OP_JUMPNZ) {                        \
        sp -= 2;                                                  \
        pc++;                                                     \
        if (res) DO_JUMP(nx >> 8);                                \
        NEXT;                                                     \
      }                                                           \
    } else {                                                      \
      int r = bvmV_compare(a, b);                                 \
      res = (TEST);                                               \
    }                                                             \
    sp[-2] = bvmV_mkint(res);                                     \
    sp--;                                                         \
    NEXT;                                                         \
  }
  CASE(EQ) CMPOP(==, r == 0)
  CASE(NEQ) CMPOP(!=, r != 0)
  CASE(LT) CMPOP(<, r == -1)
  CASE(LTE) CMPOP(<=, r == -1 || r == 0)
  CASE(GT) CMPOP(>, r == 1)
  CASE(GTE) CMPOP(>=, r == 0 || r == 1)

  CASE(GLOAD) {
    uint32_t a = ARG(), c = vm->gcache[a];
    const bvm_table *g = vm->globals;
    if (BVM_LIKELY(c != 0) && g->node[c - 1].key == kstr[a]) {
      *sp++ = g->node[c - 1].val;
    } else {
      int32_t i = bvmH_find(g, kstr[a]);
      if (i >= 0) {
        vm->gcache[a] = (uint32_t)i + 1;
        *sp++ = g->node[i].val;
      } else {
        *sp++ = BVMV_NIL;
      }
    }
    NEXT;
  }
  CASE(GSTORE) {
    uint32_t a = ARG(), c = vm->gcache[a];
    bvm_table *g = vm->globals;
    bvm_value v = *--sp;
    if (BVM_LIKELY(c != 0) && g->node[c - 1].key == kstr[a]) {
      if (v == BVMV_NIL) {
        bvmH_delnode(g, (int32_t)c - 1);
      } else {
        g->node[c - 1].val = v;
        bvmG_barrier(vm, g, BVMV_NIL, v);
        vm->gcache[a] = (uint32_t)bvmH_touch(g, (int32_t)c - 1) + 1u;
      }
    } else {
      int32_t i;
      rc = bvmH_set_idx(vm, g, kstr[a], v, &i);
      if (rc != BVM_OK) goto error;
      if (i >= 0) vm->gcache[a] = (uint32_t)i + 1;
    }
    NEXT;
  }
  CASE(LLOAD) {
    bvm_value v = base[ARG()];
    if (BVM_UNLIKELY(v == BVMV_ABSENT)) goto err_lnum;
    *sp++ = v;
    NEXT;
  }
  CASE(LSTORE) {
    base[ARG()] = *--sp;
    NEXT;
  }
  CASE(PUSHT) {
    bvm_table *t;
    GCCHECK();
    t = bvmH_new(vm);
    if (t == NULL && LIMIT_RETRY()) t = bvmH_new(vm);
    if (t == NULL) {
      rc = BVM_ERR_MEMORY;
      goto error;
    }
    *sp++ = bvmH_val(t);
    NEXT;
  }
  CASE(TPUT) {
    bvm_value t = sp[-3], k = sp[-2], v = sp[-1];
    if (BVM_LIKELY(bvmV_istable(t) && (bvmV_isstring(k) || bvmV_isint(k)) && v != BVMV_NIL &&
                   !bvmV_isclosure(v))) {
      bvm_table *h = bvmH_of(t);
      int32_t i = bvmH_find(h, k);
      if (i >= 0 && h->node[i].key == k) { /* overwrite in place, same key object */
        h->node[i].val = v;
        bvmG_barrier(vm, h, BVMV_NIL, v);
        if (!bvmH_islast(h, i)) bvmH_touch(h, i);
        sp -= 3;
        NEXT;
      }
    }
    if (BVM_UNLIKELY(!bvmV_istable(t))) goto err_table3;
    if (BVM_UNLIKELY(!bvmV_isnum(k) && !bvmV_isstring(k))) goto err_key;
    TABLE_STORE(t, k, v);
    sp -= 3;
    NEXT;
  }
  CASE(TLIT) {
    bvm_value t = sp[-3], k = sp[-2], v = sp[-1];
    if (BVM_UNLIKELY(!bvmV_istable(t))) goto err_table3;
    if (BVM_UNLIKELY(!bvmV_isnum(k) && !bvmV_isstring(k))) goto err_key;
    TABLE_STORE(t, k, v);
    sp -= 2;
    NEXT;
  }
  CASE(TGET) {
    bvm_value t = sp[-2], k = sp[-1];
    int32_t i;
    if (BVM_UNLIKELY(!bvmV_istable(t))) goto err_table2;
    if (BVM_UNLIKELY(!bvmV_isnum(k) && !bvmV_isstring(k))) goto err_key;
    i = bvmH_find(bvmH_of(t), k);
    sp[-2] = i < 0 ? BVMV_NIL : bvmH_of(t)->node[i].val;
    sp--;
    NEXT;
  }
  CASE(CLOSURE) {
    uint32_t a = ARG();
    const bvm_funcdesc *fd = &m->funcs[a];
    bvm_closure *c;
    GCCHECK();
    c = bvmF_new(vm, 0, a, base[0], (uint16_t)(fd->ncaptured - 1));
    if (c == NULL && LIMIT_RETRY()) c = bvmF_new(vm, 0, a, base[0], (uint16_t)(fd->ncaptured - 1));
    if (c == NULL) {
      rc = BVM_ERR_MEMORY;
      goto error;
    }
    if (fd->ncaptured > 1) memcpy(c->env, base + 1, sizeof(bvm_value) * (fd->ncaptured - 1u));
    *sp++ = bvmF_val(c);
    NEXT;
  }
  CASE(CALL) {
    uint32_t n = ARG();
    bvm_value *fpos = sp - n - 1;
    bvm_value fv = *fpos;
    const bvm_closure *cl;
    COUNT();
    seg = pc;
    if (BVM_UNLIKELY(!bvmV_isclosure(fv))) goto err_call;
    if (BVM_UNLIKELY(vm->icount >= vm->ilimit) && (rc = bvmV_limit(vm)) != BVM_OK) goto error;
    if (BVM_UNLIKELY(vm->depth >= vm->max_depth)) RAISE(BVM_ERR_STACK, "call depth exceeded");
    GCCHECK();
    cl = bvmF_of(fv);
    if (cl->native) {
      uint32_t fidx = (uint32_t)(fpos - vm->stack);
      fr->pc = pc;
      rc = call_native(vm, cl, fidx, (int)n);
      fr = &vm->frames[vm->nframes - 1];
      base = vm->stack + fr->base;
      sp = vm->stack + fidx + 1;
      if (rc != BVM_OK) {
        sp--;
        goto error;
      }
      NEXT;
    } else {
      const bvm_funcdesc *fd = &m->funcs[cl->idx];
      uint32_t fidx = (uint32_t)(fpos - vm->stack);
      uint32_t nc = fd->ncaptured, np = fd->nparams, passed = n < np ? n : np, i;
      uint64_t need = (uint64_t)fidx + fd->nslots + fd->maxstack + 1;
      if (BVM_UNLIKELY(need > vm->stack_size)) {
        SAVE();
        rc = grow_stack(vm, need);
        if (rc != BVM_OK) goto error;
        base = vm->stack + fr->base;
        sp = vm->stack + vm->top;
        fpos = vm->stack + fidx;
      }
      if (BVM_UNLIKELY(vm->nframes == vm->capframes)) {
        rc = grow_frames(vm);
        if (rc != BVM_OK) goto error;
      }
      vm->frames[vm->nframes - 1].pc = pc;
      fpos[0] = cl->self;
      if (nc > 1) {
        for (i = passed; i-- > 0;) fpos[nc + i] = fpos[1 + i];
        for (i = 1; i < nc; i++) fpos[i] = cl->env[i - 1];
      }
      for (i = passed; i < np; i++) fpos[nc + i] = BVMV_ABSENT;
      for (i = nc + np; i < fd->nslots; i++) fpos[i] = BVMV_NIL;
      fr = &vm->frames[vm->nframes++];
      fr->base = fidx;
      fr->func = cl->idx;
      vm->depth++;
      base = fpos;
      sp = base + fd->nslots;
      pc = code + fd->start;
      seg = pc;
      NEXT;
    }
  }
  CASE(RET0) {
    COUNT();
    vm->nframes--;
    vm->depth--;
    base[0] = BVMV_NIL;
    goto do_return;
  }
  CASE(RET1) {
    COUNT();
    vm->nframes--;
    vm->depth--;
    base[0] = sp[-1];
    goto do_return;
  }
  CASE(JUMP) {
    DO_JUMP(ARG());
    NEXT;
  }
  CASE(JUMPZ) {
    bvm_value c = *--sp;
    if (!bvmV_truthy(c)) DO_JUMP(ARG());
    NEXT;
  }
  CASE(JUMPNZ) {
    bvm_value c = *--sp;
    if (bvmV_truthy(c)) DO_JUMP(ARG());
    NEXT;
  }

  /* ------------------------------------------- superinstructions */
#define OW(i) (pc[odelta + (i)]) /* original word i after the current one */
#define XOPERAND_L() base[OW(0) >> 8]
#define XOPERAND_I() bvmV_mkint((int32_t)OW(0) >> 8)
#define XOPERAND_K() consts[OW(0) >> 8]
  XCASE(LLOAD2) {
    bvm_value a = base[ARG()], b = base[OW(0) >> 8];
    if (BVM_UNLIKELY(a == BVMV_ABSENT || b == BVMV_ABSENT)) ORIGINAL();
    sp[0] = a;
    sp[1] = b;
    sp += 2;
    pc += 1;
    NEXT;
  }
  XCASE(OPST) {
    bvm_value r;
    if (BVM_UNLIKELY(!arith_fast(OW(-1) & 0xFFu, sp[-2], sp[-1], &r))) ORIGINAL();
    base[OW(0) >> 8] = r;
    sp -= 2;
    pc += 1;
    NEXT;
  }
#define XOP(KIND)                                                              \
  {                                                                            \
    bvm_value r;                                                               \
    if (BVM_UNLIKELY(!arith_fast(OW(1) & 0xFFu, base[ARG()], XOPERAND_##KIND(), &r))) \
      ORIGINAL();                                                              \
    *sp++ = r;                                                                 \
    pc += 2;                                                                   \
    NEXT;                                                                      \
  }
  XCASE(OP_L) XOP(L)
  XCASE(OP_I) XOP(I)
  XCASE(OP_K) XOP(K)
#define XOPST(KIND)                                                            \
  {                                                                            \
    bvm_value r;                                                               \
    if (BVM_UNLIKELY(!arith_fast(OW(1) & 0xFFu, base[ARG()], XOPERAND_##KIND(), &r))) \
      ORIGINAL();                                                              \
    base[OW(2) >> 8] = r;                                                      \
    pc += 3;                                                                   \
    NEXT;                                                                      \
  }
  XCASE(OPST_L) XOPST(L)
  XCASE(OPST_I) XOPST(I)
  XCASE(OPST_K) XOPST(K)
#define XCJ(KIND)                                                              \
  {                                                                            \
    bvm_value a = base[ARG()], b = XOPERAND_##KIND();                          \
    uint32_t jw;                                                               \
    int res;                                                                   \
    if (BVM_UNLIKELY(a == BVMV_ABSENT || b == BVMV_ABSENT)) ORIGINAL();        \
    res = cmp_res(OW(1) & 0xFFu, a, b);                                        \
    jw = OW(2);                                                                \
    pc += 3;                                                                   \
    if (((jw & 0xFFu) == BVM_OP_JUMPZ) ? !res : res) DO_JUMP(jw >> 8);         \
    NEXT;                                                                      \
  }
  XCASE(LS) {
    bvm_value a = base[ARG()];
    if (BVM_UNLIKELY(a == BVMV_ABSENT)) ORIGINAL();
    sp[0] = a;
    sp[1] = kstr[OW(0) >> 8];
    sp += 2;
    pc += 1;
    NEXT;
  }
  XCASE(GETF) {
    bvm_value t = base[ARG()];
    int32_t i;
    if (BVM_UNLIKELY(!bvmV_istable(t))) ORIGINAL();
    i = find_field(vm, bvmH_of(t), OW(0) >> 8);
    *sp++ = i < 0 ? BVMV_NIL : bvmH_of(t)->node[i].val;
    pc += 2;
    NEXT;
  }
  XCASE(GGETF) {
    uint32_t a = ARG(), c = vm->gcache[a];
    const bvm_table *g = vm->globals;
    bvm_value t;
    int32_t i;
    if (BVM_UNLIKELY(c == 0) || g->node[c - 1].key != kstr[a]) ORIGINAL();
    t = g->node[c - 1].val;
    if (BVM_UNLIKELY(!bvmV_istable(t))) ORIGINAL();
    i = find_field(vm, bvmH_of(t), OW(0) >> 8);
    *sp++ = i < 0 ? BVMV_NIL : bvmH_of(t)->node[i].val;
    pc += 2;
    NEXT;
  }
  XCASE(CJ_L) XCJ(L)
  XCASE(CJ_I) XCJ(I)
  XCASE(CJ_K) XCJ(K)
#ifndef BVM_USE_CGOTO
  default:
    RAISE(BVM_ERR_INSTR, "opcode %u", w & 0xFFu);
  }
#endif

do_return:
  sp = base + 1;
  if (vm->nframes == stop) {
    vm->top = (uint32_t)(sp - vm->stack);
    return BVM_OK;
  }
  fr = &vm->frames[vm->nframes - 1];
  base = vm->stack + fr->base;
  pc = fr->pc;
  seg = pc;
  NEXT;

err_arith2: {
  bvm_value a = sp[-2], b = sp[-1];
  bvm_value bad = bvmV_isnum(a) ? b : a;
  RAISE(BVM_ERR_TYPE, "expected integer or float, got %s", bvm_type_name(bvmV_type(bad)));
}
err_bit2: {
  bvm_value a = sp[-2], b = sp[-1];
  bvm_value bad = bvmV_isint(a) ? b : a;
  RAISE(BVM_ERR_TYPE, "expected integer, got %s", bvm_type_name(bvmV_type(bad)));
}
err_div:
  RAISE(BVM_ERR_ARITH, "%s", "");
err_table3:
err_table2: {
  /* TGET [t k], TPUT/TLIT [t k v]: name the table and the key */
  uint32_t op = w & 0xFFu, at = (uint32_t)(pc - 1 - code);
  int get = op == BVM_OP_TGET;
  bvm_value t = get ? sp[-2] : sp[-3], k = get ? sp[-1] : sp[-2];
  char tname[128], ktext[128];
  key_text(k, ktext, sizeof ktext);
  if (!name_of(m, m->funcs[fr->func].start, producer_of(m, m->funcs[fr->func].start, at,
                                                         get ? 1u : 2u),
               tname, sizeof tname, 0))
    tname[0] = '\0';
  if (tname[0] && ktext[0])
    RAISE(BVM_ERR_TYPE, "expected table, got %s (%s key %s of '%s')", bvm_type_name(bvmV_type(t)),
          get ? "reading" : "writing", ktext, tname);
  if (ktext[0])
    RAISE(BVM_ERR_TYPE, "expected table, got %s (%s key %s)", bvm_type_name(bvmV_type(t)),
          get ? "reading" : "writing", ktext);
  RAISE(BVM_ERR_TYPE, "expected table, got %s", bvm_type_name(bvmV_type(t)));
}
err_call: {
  uint32_t n = ARG(), at = (uint32_t)(pc - 1 - code);
  bvm_value fv = sp[-(ptrdiff_t)n - 1];
  char fname[160];
  if (name_of(m, m->funcs[fr->func].start, producer_of(m, m->funcs[fr->func].start, at, n),
              fname, sizeof fname, 0)) {
    if (bvmV_isnil(fv)) RAISE(BVM_ERR_TYPE, "expected closure, got nil ('%s' is not defined)", fname);
    RAISE(BVM_ERR_TYPE, "expected closure, got %s ('%s' is not a function)",
          bvm_type_name(bvmV_type(fv)), fname);
  }
  RAISE(BVM_ERR_TYPE, "expected closure, got %s", bvm_type_name(bvmV_type(fv)));
}
err_key: {
  /* the key is the second operand of TGET (top) or TPUT/TLIT (below the value) */
  uint32_t op = w & 0xFFu;
  bvm_value k = op == BVM_OP_TGET ? sp[-1] : sp[-2];
  RAISE(BVM_ERR_TYPE, "a %s value can't be used as table key", bvm_type_name(bvmV_type(k)));
}
err_lnum: {
  const bvm_funcdesc *fd = &m->funcs[fr->func];
  uint32_t slot = ARG();
  if (slot >= fd->ncaptured)
    RAISE(BVM_ERR_LNUM, "not enough local symbols in stack (parameter %u of %u was not passed)",
          slot - fd->ncaptured + 1u, (unsigned)fd->nparams);
  RAISE(BVM_ERR_LNUM,
        "not enough local symbols in stack (captured slot %u holds a parameter that was not passed)",
        slot);
}
error:
  COUNT();
  if (vm->err_code == BVM_OK) { /* defensive: every path raises */
    bvmE_raise(vm, rc ? (bvm_error)rc : BVM_ERR_HOST, "internal error");
  }
  if (vm->err_offset < 0) vm->err_offset = (int64_t)(pc - 1 - code);
  vm->top = (uint32_t)(sp - vm->stack);
  return (int)vm->err_code;
}

#ifdef BVM_USE_CGOTO
#pragma GCC diagnostic pop
#endif
