/*
 * module.c -- loading and verifying bytecode modules (docs/bytecode.md).
 *
 * bvm_module_new() checks everything the interpreter relies on, once:
 * section sizes, string/constant/function/slot indices, jump targets, and
 * the operand-stack depth of every reachable instruction (abstract
 * interpretation over the stack effects of bvm_opcodes.h).  The loop in
 * vm.c therefore performs no bounds or stack checks of its own.
 *
 * Modules are immutable and reference counted (atomically where C11 atomics
 * exist, so VMs of different threads may share one); they are not tied to a
 * VM and use malloc directly.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm_int.h"

enum { A_NONE, A_IMM, A_CONST, A_STR, A_SLOT, A_FUNC, A_ADDR, A_ARGC };

static const struct {
  uint8_t arg;
  int8_t pop;
  uint8_t push;
  const char *name;
} optab[BVM_OP__COUNT] = {
#define BVM_OP_ROW(name, arg, pop, push) {A_##arg, pop, push, #name},
    BVM_OPCODES(BVM_OP_ROW)
#undef BVM_OP_ROW
};

typedef struct {
  const uint8_t *buf;
  size_t len, pos;
  char *err;
  size_t errlen;
} reader;

static int fail(reader *r, const char *fmt, ...) {
  va_list ap;
  if (r->err != NULL && r->errlen > 0) {
    va_start(ap, fmt);
    vsnprintf(r->err, r->errlen, fmt, ap);
    va_end(ap);
  }
  return -1;
}

static uint32_t rd32(const uint8_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static int need(reader *r, uint64_t n, const char *what) {
  if (n > (uint64_t)(r->len - r->pos))
    return fail(r, "truncated module: %s needs %llu bytes at byte %zu, %zu left", what,
                (unsigned long long)n, r->pos, r->len - r->pos);
  return 0;
}

static void *xcalloc(bvm_module *m, size_t n, size_t size) {
  void *p;
  if (n == 0) n = 1;
  p = calloc(n, size);
  if (p != NULL) m->memory += n * size;
  return p;
}

static void module_free(bvm_module *m) {
  uint32_t i;
  if (m == NULL) return;
  if (m->str != NULL) {
    for (i = 0; i < m->nstrings; i++) free(m->str[i]);
    free(m->str);
  }
  free(m->strlen);
  free(m->consts);
  free(m->funcs);
  free(m->hoist);
  free(m->code);
  free(m->xcode);
  if (m->files != NULL) {
    for (i = 0; i < m->nfiles; i++) free(m->files[i]);
    free(m->files);
  }
  free(m->debug);
  free(m);
}

/* Read a length-prefixed string section. */
static int read_strings(reader *r, bvm_module *m, uint32_t n, char ***out, uint32_t *lens,
                        const char *what) {
  uint32_t i;
  char **arr;
  if (need(r, (uint64_t)n * 4, what) < 0) return -1;
  arr = (char **)xcalloc(m, n, sizeof(char *));
  if (arr == NULL) return fail(r, "out of memory");
  *out = arr;
  for (i = 0; i < n; i++) {
    uint32_t l;
    if (need(r, 4, what) < 0) return -1;
    l = rd32(r->buf + r->pos);
    r->pos += 4;
    if (need(r, l, what) < 0) return -1;
    if (l > 0 && memchr(r->buf + r->pos, 0, l) != NULL)
      return fail(r, "%s %u contains a NUL byte", what, i);
    arr[i] = (char *)malloc((size_t)l + 1);
    if (arr[i] == NULL) return fail(r, "out of memory");
    m->memory += (size_t)l + 1;
    if (l > 0) memcpy(arr[i], r->buf + r->pos, l);
    arr[i][l] = '\0';
    if (lens != NULL) lens[i] = l;
    r->pos += l;
  }
  return 0;
}

static int check_distinct(reader *r, bvm_module *m) {
  uint32_t size = 16, i, mask;
  int32_t *tab;
  while (size < m->nstrings * 2u && size < 0x80000000u) size *= 2;
  mask = size - 1;
  tab = (int32_t *)malloc(sizeof(int32_t) * size);
  if (tab == NULL) return fail(r, "out of memory");
  for (i = 0; i < size; i++) tab[i] = -1;
  for (i = 0; i < m->nstrings; i++) {
    uint32_t h = bvmS_hash(m->str[i], m->strlen[i]) & mask;
    while (tab[h] >= 0) {
      uint32_t j = (uint32_t)tab[h];
      if (m->strlen[j] == m->strlen[i] && memcmp(m->str[j], m->str[i], m->strlen[i]) == 0) {
        free(tab);
        return fail(r, "string %u duplicates string %u", i, j);
      }
      h = (h + 1) & mask;
    }
    tab[h] = (int32_t)i;
  }
  free(tab);
  return 0;
}

typedef struct {
  uint32_t start, idx;
} fstart;

static int cmp_fstart(const void *a, const void *b) {
  const fstart *x = (const fstart *)a, *y = (const fstart *)b;
  if (x->start != y->start) return x->start < y->start ? -1 : 1;
  return x->idx < y->idx ? -1 : (x->idx > y->idx);
}

static int verify_function(reader *r, const bvm_module *m, uint32_t fi, int32_t *depth,
                           uint32_t *work) {
  const bvm_funcdesc *f = &m->funcs[fi];
  uint32_t pc, nwork = 0;
  /* pass 1: every instruction (reachable or not) */
  for (pc = f->start; pc < f->end; pc++) {
    uint32_t w = m->code[pc];
    uint32_t op = w & 0xFFu, arg = w >> 8;
    depth[pc] = -1;
    if (op >= BVM_OP__COUNT)
      return fail(r, "function %u: unknown opcode %u at word %u", fi, op, pc);
    switch (optab[op].arg) {
      case A_NONE:
        if (arg != 0)
          return fail(r, "function %u: %s takes no argument (got %u) at word %u", fi,
                      optab[op].name, arg, pc);
        break;
      case A_CONST:
        if (arg >= m->nconsts)
          return fail(r, "function %u: constant %u out of range (%u constants) at word %u", fi,
                      arg, m->nconsts, pc);
        break;
      case A_STR:
        if (arg >= m->nstrings)
          return fail(r, "function %u: string %u out of range (%u strings) at word %u", fi, arg,
                      m->nstrings, pc);
        break;
      case A_SLOT:
        if (arg >= f->nslots)
          return fail(r, "function %u: slot %u out of range (%u slots) at word %u", fi, arg,
                      f->nslots, pc);
        break;
      case A_FUNC:
        if (arg >= m->nfuncs || arg == 0)
          return fail(r, "function %u: function %u out of range at word %u", fi, arg, pc);
        if (m->funcs[arg].ncaptured > f->nslots)
          return fail(r,
                      "function %u: closure of function %u captures %u slots, more than the %u "
                      "slots of the frame at word %u",
                      fi, arg, m->funcs[arg].ncaptured, f->nslots, pc);
        break;
      case A_ADDR:
        if (arg < f->start || arg >= f->end)
          return fail(r, "function %u: jump target %u outside function at word %u", fi, arg, pc);
        break;
      default:
        break;
    }
    if (op == BVM_OP_DONE && fi != 0)
      return fail(r, "function %u: DONE outside the top level at word %u", fi, pc);
    if ((op == BVM_OP_RET0 || op == BVM_OP_RET1) && fi == 0)
      return fail(r, "function 0: %s in the top level at word %u", optab[op].name, pc);
  }
  /* pass 2: stack depths */
  depth[f->start] = 0;
  work[nwork++] = f->start;
  while (nwork > 0) {
    uint32_t w, op, arg, succ[2], ns = 0, k;
    int64_t d, pop, nd;
    pc = work[--nwork];
    w = m->code[pc];
    op = w & 0xFFu;
    arg = w >> 8;
    d = depth[pc];
    pop = optab[op].pop == BVM_POP_ARGC1 ? (int64_t)arg + 1 : optab[op].pop;
    if (d < pop)
      return fail(r, "function %u: stack underflow (%s needs %lld values, depth %lld) at word %u",
                  fi, optab[op].name, (long long)pop, (long long)d, pc);
    nd = d - pop + optab[op].push;
    if (nd > f->maxstack)
      return fail(r, "function %u: stack depth %lld above maxstack %u at word %u", fi,
                  (long long)nd, f->maxstack, pc);
    switch (op) {
      case BVM_OP_JUMP:
        succ[ns++] = arg;
        break;
      case BVM_OP_JUMPZ:
      case BVM_OP_JUMPNZ:
        succ[ns++] = arg;
        succ[ns++] = pc + 1;
        break;
      case BVM_OP_RET0:
      case BVM_OP_RET1:
      case BVM_OP_DONE:
        break;
      default:
        succ[ns++] = pc + 1;
        break;
    }
    for (k = 0; k < ns; k++) {
      uint32_t s = succ[k];
      if (s >= f->end)
        return fail(r, "function %u: control falls off the end of the function at word %u", fi,
                    pc);
      if (depth[s] < 0) {
        depth[s] = (int32_t)nd;
        work[nwork++] = s;
      } else if (depth[s] != nd) {
        return fail(r,
                    "function %u: stack depth mismatch at word %u (%d on one path, %lld on "
                    "another from word %u)",
                    fi, s, depth[s], (long long)nd, pc);
      }
    }
  }
  return 0;
}

/* ------------------------------------------------- superinstructions */
static int is_arith(uint32_t op) {
  return op == BVM_OP_ADD || op == BVM_OP_SUB || op == BVM_OP_MUL || op == BVM_OP_DIV ||
         op == BVM_OP_MOD;
}
static int is_cmp(uint32_t op) { return op >= BVM_OP_EQ && op <= BVM_OP_GTE; }

/* Superinstruction starting at word p (before end), its length in *len; 0 if none. */
static uint32_t xmatch(const uint32_t *c, uint32_t p, uint32_t end, uint32_t *len) {
  uint32_t o0 = c[p] & 0xFFu, o1, o2, o3, bk;
  if (p + 1 >= end) return 0;
  o1 = c[p + 1] & 0xFFu;
  if (is_arith(o0) && o1 == BVM_OP_LSTORE) {
    *len = 2;
    return BVM_XOP_OPST;
  }
  if (o0 == BVM_OP_GLOAD && o1 == BVM_OP_PUSHS && p + 2 < end &&
      (c[p + 2] & 0xFFu) == BVM_OP_TGET) {
    *len = 3;
    return BVM_XOP_GGETF;
  }
  if (o0 != BVM_OP_LLOAD) return 0;
  if (o1 == BVM_OP_PUSHS) {
    if (p + 2 < end && (c[p + 2] & 0xFFu) == BVM_OP_TGET) {
      *len = 3;
      return BVM_XOP_GETF;
    }
    *len = 2;
    return BVM_XOP_LS;
  }
  if (o1 == BVM_OP_LLOAD)
    bk = 0;
  else if (o1 == BVM_OP_PUSHI)
    bk = 1;
  else if (o1 == BVM_OP_PUSHK)
    bk = 2;
  else
    return 0;
  o2 = p + 2 < end ? c[p + 2] & 0xFFu : BVM_OP__COUNT;
  o3 = p + 3 < end ? c[p + 3] & 0xFFu : BVM_OP__COUNT;
  if (is_arith(o2) && o3 == BVM_OP_LSTORE) {
    *len = 4;
    return BVM_XOP_OPST_L + bk;
  }
  if (is_cmp(o2) && (o3 == BVM_OP_JUMPZ || o3 == BVM_OP_JUMPNZ)) {
    *len = 4;
    return BVM_XOP_CJ_L + bk;
  }
  if (is_arith(o2)) {
    *len = 3;
    return BVM_XOP_OP_L + bk;
  }
  if (bk == 0) {
    *len = 2;
    return BVM_XOP_LLOAD2;
  }
  return 0;
}

/* Choose superinstructions by dynamic programming over each function's
 * straight-line code (fewest dispatches when running sequentially).
 * Returns 0 or -1 (memory). */
static int build_xcode(bvm_module *m) {
  uint32_t fi, *cost, *pick;
  m->xcode = (uint32_t *)xcalloc(m, m->ncode, sizeof(uint32_t));
  cost = (uint32_t *)malloc(sizeof(uint32_t) * ((size_t)m->ncode + 1));
  pick = (uint32_t *)malloc(sizeof(uint32_t) * ((size_t)m->ncode + 1));
  if (m->xcode == NULL || cost == NULL || pick == NULL) {
    free(cost);
    free(pick);
    return -1;
  }
  memcpy(m->xcode, m->code, sizeof(uint32_t) * m->ncode);
#ifdef BVM_NO_SUPERINSTR /* testing: run the plain instructions */
  fi = m->nfuncs;
#else
  fi = 0;
#endif
  for (; fi < m->nfuncs; fi++) {
    const bvm_funcdesc *f = &m->funcs[fi];
    uint32_t p;
    cost[f->end] = 0;
    for (p = f->end; p-- > f->start;) {
      uint32_t len = 1, xop = xmatch(m->code, p, f->end, &len);
      cost[p] = 1 + cost[p + 1];
      pick[p] = 0;
      if (xop != 0 && 1 + cost[p + len] <= cost[p]) {
        cost[p] = 1 + cost[p + len];
        pick[p] = xop;
      }
    }
    for (p = f->start; p < f->end; p++)
      if (pick[p] != 0) m->xcode[p] = (m->code[p] & ~0xFFu) | pick[p];
  }
  free(cost);
  free(pick);
  return 0;
}

/* Whether buf has the shape of an upstream Buzz module (u16 string count,
 * that many NUL-terminated printable strings, then byte code: opcodes 0..46,
 * those from 35 on with a 4-byte argument): such a module gets a message of
 * its own. */
static int looks_upstream(const uint8_t *buf, size_t len) {
  size_t pos = 2, i, n;
  int done = 0;
  if (buf == NULL || len < 3) return 0;
  n = (size_t)buf[0] | ((size_t)buf[1] << 8);
  for (i = 0; i < n; i++) {
    while (pos < len && buf[pos] != 0) {
      if (buf[pos] < 0x20 && buf[pos] != '\t' && buf[pos] != '\n') return 0;
      pos++;
    }
    if (pos >= len) return 0;
    pos++; /* the NUL */
  }
  /* then whole instructions up to the end, starting with the registration
   * prologue (pushs, or the nop ending an empty one), with a done */
  if (pos >= len || (buf[pos] != 37 && buf[pos] != 0)) return 0;
  while (pos < len) {
    uint8_t op = buf[pos];
    if (op > 46) return 0;
    if (op == 1) done = 1;
    pos += op >= 35 ? 5 : 1;
  }
  return pos == len && done;
}

bvm_module *bvm_module_new(const uint8_t *buf, size_t len, char *err, size_t errlen) {
  reader rd, *r = &rd;
  bvm_module *m;
  const uint8_t *h;
  uint32_t i, flags;
  uint16_t vmaj;
  fstart *order = NULL;
  uint32_t *work = NULL;
  int32_t *depth = NULL;
  rd.buf = buf;
  rd.len = len;
  rd.pos = 0;
  rd.err = err;
  rd.errlen = errlen;
  if (err != NULL && errlen > 0) err[0] = '\0';
  if ((buf == NULL || len < 4 || buf[0] != 0x89) && looks_upstream(buf, len)) {
    fail(r, "not a PyBuzz module: this is upstream Buzz bytecode (bzzasm/bzzc output), which "
            "PyBuzz does not load; compile the .bzz source with pybuzz "
            "(docs/compatibility.md UPSTREAM-BYTECODE)");
    return NULL;
  }
  if (buf == NULL || len < 40) {
    fail(r, "truncated module: %zu bytes, the header alone has 40", buf == NULL ? 0 : len);
    return NULL;
  }
  h = buf;
  if (memcmp(h, BVM_MAGIC, BVM_MAGIC_LEN) != 0) {
    fail(r, "not a Buzz bytecode module (bad magic)");
    return NULL;
  }
  vmaj = rd16(h + 4);
  if (vmaj != BVM_BYTECODE_MAJOR) {
    fail(r, "unsupported bytecode version %u.%u (this VM runs %d.x)", vmaj, rd16(h + 6),
         BVM_BYTECODE_MAJOR);
    return NULL;
  }
  m = (bvm_module *)calloc(1, sizeof(bvm_module));
  if (m == NULL) {
    fail(r, "out of memory");
    return NULL;
  }
  m->memory = sizeof(bvm_module);
#if !defined(__STDC_NO_ATOMICS__)
  atomic_init(&m->refcount, 1);
#else
  m->refcount = 1;
#endif
  m->nstrings = rd32(h + 8);
  m->nconsts = rd32(h + 12);
  m->nfuncs = rd32(h + 16);
  m->nhoist = rd32(h + 20);
  m->ncode = rd32(h + 24);
  m->nfiles = rd32(h + 28);
  m->ndebug = rd32(h + 32);
  flags = rd32(h + 36);
  r->pos = 40;
  /* keep the counts in the struct consistent with what is allocated */
  {
    uint32_t ns = m->nstrings, nf = m->nfiles;
    m->nstrings = 0;
    m->nfiles = 0;
    if (flags != 0) {
      fail(r, "header flags must be 0 (got %u)", flags);
      goto bad;
    }
    if (m->nfuncs < 1) {
      fail(r, "module has no function (nfuncs = 0)");
      goto bad;
    }
    if (m->ncode < 1 || m->ncode >= (1u << 24)) {
      fail(r, "code size %u out of range (1 .. 2^24-1 words)", m->ncode);
      goto bad;
    }
    /* strings */
    if (need(r, (uint64_t)ns * 4, "string table") < 0) goto bad;
    m->strlen = (uint32_t *)xcalloc(m, ns, sizeof(uint32_t));
    if (m->strlen == NULL) {
      fail(r, "out of memory");
      goto bad;
    }
    m->nstrings = ns;
    if (read_strings(r, m, ns, &m->str, m->strlen, "string") < 0) goto bad;
    if (check_distinct(r, m) < 0) goto bad;
    /* constants */
    if (need(r, (uint64_t)m->nconsts * 8, "constant pool") < 0) goto bad;
    m->consts = (bvm_value *)xcalloc(m, m->nconsts, sizeof(bvm_value));
    if (m->consts == NULL) {
      fail(r, "out of memory");
      goto bad;
    }
    for (i = 0; i < m->nconsts; i++) {
      const uint8_t *p = buf + r->pos + (size_t)i * 8;
      uint32_t bits = rd32(p + 4);
      if (p[1] != 0 || p[2] != 0 || p[3] != 0) {
        fail(r, "constant %u: padding must be 0", i);
        goto bad;
      }
      if (p[0] == 1) {
        m->consts[i] = bvmV_mkint((int32_t)bits);
      } else if (p[0] == 2) {
        m->consts[i] = ((bvm_value)bits << 32) | BVMV_TFLOAT;
      } else {
        fail(r, "constant %u: unknown type %u", i, p[0]);
        goto bad;
      }
    }
    r->pos += (size_t)m->nconsts * 8;
    /* functions */
    if (need(r, (uint64_t)m->nfuncs * 24, "function table") < 0) goto bad;
    m->funcs = (bvm_funcdesc *)xcalloc(m, m->nfuncs, sizeof(bvm_funcdesc));
    if (m->funcs == NULL) {
      fail(r, "out of memory");
      goto bad;
    }
    for (i = 0; i < m->nfuncs; i++) {
      const uint8_t *p = buf + r->pos + (size_t)i * 24;
      bvm_funcdesc *f = &m->funcs[i];
      f->start = rd32(p);
      f->end = rd32(p + 4);
      f->nparams = rd16(p + 8);
      f->ncaptured = rd16(p + 10);
      f->nslots = rd16(p + 12);
      f->maxstack = rd16(p + 14);
      f->name = rd32(p + 16);
      f->line = rd32(p + 20);
      if (!(f->start < f->end && f->end <= m->ncode)) {
        fail(r, "function %u: bad code range %u..%u (code has %u words)", i, f->start, f->end,
             m->ncode);
        goto bad;
      }
      if (f->ncaptured < 1) {
        fail(r, "function %u: ncaptured must be at least 1 (self)", i);
        goto bad;
      }
      if ((uint32_t)f->nslots < (uint32_t)f->ncaptured + f->nparams) {
        fail(r, "function %u: nslots %u < ncaptured %u + nparams %u", i, f->nslots, f->ncaptured,
             f->nparams);
        goto bad;
      }
      if (f->name != 0xFFFFFFFFu && f->name >= m->nstrings) {
        fail(r, "function %u: name string %u out of range", i, f->name);
        goto bad;
      }
    }
    if (m->funcs[0].nparams != 0 || m->funcs[0].ncaptured != 1) {
      fail(r, "function 0 (top level) must have nparams 0 and ncaptured 1");
      goto bad;
    }
    r->pos += (size_t)m->nfuncs * 24;
    /* hoist */
    if (need(r, (uint64_t)m->nhoist * 8, "hoist list") < 0) goto bad;
    m->hoist = (bvm_hoist *)xcalloc(m, m->nhoist, sizeof(bvm_hoist));
    if (m->hoist == NULL) {
      fail(r, "out of memory");
      goto bad;
    }
    for (i = 0; i < m->nhoist; i++) {
      const uint8_t *p = buf + r->pos + (size_t)i * 8;
      m->hoist[i].name = rd32(p);
      m->hoist[i].func = rd32(p + 4);
      if (m->hoist[i].name >= m->nstrings) {
        fail(r, "hoist entry %u: name string %u out of range", i, m->hoist[i].name);
        goto bad;
      }
      if (m->hoist[i].func >= m->nfuncs || m->hoist[i].func == 0) {
        fail(r, "hoist entry %u: function %u out of range", i, m->hoist[i].func);
        goto bad;
      }
    }
    r->pos += (size_t)m->nhoist * 8;
    /* code */
    if (need(r, (uint64_t)m->ncode * 4, "code") < 0) goto bad;
    m->code = (uint32_t *)xcalloc(m, m->ncode, sizeof(uint32_t));
    if (m->code == NULL) {
      fail(r, "out of memory");
      goto bad;
    }
    for (i = 0; i < m->ncode; i++) m->code[i] = rd32(buf + r->pos + (size_t)i * 4);
    r->pos += (size_t)m->ncode * 4;
    /* files */
    if (need(r, (uint64_t)nf * 4, "file table") < 0) goto bad;
    m->nfiles = nf;
    if (read_strings(r, m, nf, &m->files, NULL, "file name") < 0) goto bad;
    /* debug */
    if (need(r, (uint64_t)m->ndebug * 16, "debug table") < 0) goto bad;
    m->debug = (bvm_debugent *)xcalloc(m, m->ndebug, sizeof(bvm_debugent));
    if (m->debug == NULL) {
      fail(r, "out of memory");
      goto bad;
    }
    for (i = 0; i < m->ndebug; i++) {
      const uint8_t *p = buf + r->pos + (size_t)i * 16;
      bvm_debugent *d = &m->debug[i];
      d->offset = rd32(p);
      d->file = rd32(p + 4);
      d->line = rd32(p + 8);
      d->col = rd32(p + 12);
      if (d->offset >= m->ncode) {
        fail(r, "debug entry %u: offset %u outside the code", i, d->offset);
        goto bad;
      }
      if (i > 0 && d->offset <= m->debug[i - 1].offset) {
        fail(r, "debug entry %u: offsets not strictly increasing", i);
        goto bad;
      }
      if (d->file >= m->nfiles) {
        fail(r, "debug entry %u: file %u out of range", i, d->file);
        goto bad;
      }
    }
    r->pos += (size_t)m->ndebug * 16;
    if (r->pos != len) {
      fail(r, "%zu trailing bytes after the debug table", len - r->pos);
      goto bad;
    }
  }
  /* functions cover the code without overlap */
  order = (fstart *)calloc(m->nfuncs, sizeof(fstart));
  depth = (int32_t *)malloc(sizeof(int32_t) * m->ncode);
  work = (uint32_t *)malloc(sizeof(uint32_t) * m->ncode);
  if (order == NULL || depth == NULL || work == NULL) {
    fail(r, "out of memory");
    goto bad;
  }
  for (i = 0; i < m->nfuncs; i++) {
    order[i].start = m->funcs[i].start;
    order[i].idx = i;
  }
  qsort(order, m->nfuncs, sizeof(fstart), cmp_fstart);
  if (m->funcs[order[0].idx].start != 0) {
    fail(r, "functions do not cover the code: words 0..%u belong to no function",
         m->funcs[order[0].idx].start - 1);
    goto bad;
  }
  for (i = 0; i + 1 < m->nfuncs; i++) {
    const bvm_funcdesc *a = &m->funcs[order[i].idx], *b = &m->funcs[order[i + 1].idx];
    if (a->end > b->start) {
      fail(r, "functions %u and %u overlap", order[i].idx, order[i + 1].idx);
      goto bad;
    }
    if (a->end < b->start) {
      fail(r, "functions do not cover the code: words %u..%u belong to no function", a->end,
           b->start - 1);
      goto bad;
    }
  }
  if (m->funcs[order[m->nfuncs - 1].idx].end != m->ncode) {
    fail(r, "functions do not cover the code: words %u..%u belong to no function",
         m->funcs[order[m->nfuncs - 1].idx].end, m->ncode - 1);
    goto bad;
  }
  for (i = 0; i < m->nfuncs; i++) {
    if (verify_function(r, m, i, depth, work) < 0) goto bad;
  }
  if (build_xcode(m) < 0) {
    fail(r, "out of memory");
    goto bad;
  }
  free(order);
  free(depth);
  free(work);
  return m;
bad:
  free(order);
  free(depth);
  free(work);
  module_free(m);
  return NULL;
}

void bvm_module_retain(bvm_module *m) {
  if (m == NULL) return;
#if !defined(__STDC_NO_ATOMICS__)
  atomic_fetch_add(&m->refcount, 1);
#else
  m->refcount++;
#endif
}

void bvm_module_release(bvm_module *m) {
  if (m == NULL) return;
#if !defined(__STDC_NO_ATOMICS__)
  if (atomic_fetch_sub(&m->refcount, 1) == 1) module_free(m);
#else
  if (--m->refcount == 0) module_free(m);
#endif
}

size_t bvm_module_memory(const bvm_module *m) { return m == NULL ? 0 : m->memory; }

int bvmM_position(const bvm_module *m, uint32_t off, const char **file, uint32_t *line,
                  uint32_t *col) {
  uint32_t lo = 0, hi;
  if (m == NULL || m->ndebug == 0 || m->debug[0].offset > off) return 0;
  hi = m->ndebug; /* invariant: debug[lo].offset <= off, answer in [lo, hi) */
  while (hi - lo > 1) {
    uint32_t mid = lo + (hi - lo) / 2;
    if (m->debug[mid].offset <= off)
      lo = mid;
    else
      hi = mid;
  }
  if (file) *file = m->files[m->debug[lo].file];
  if (line) *line = m->debug[lo].line;
  if (col) *col = m->debug[lo].col;
  return 1;
}

int bvm_module_position(const bvm_module *m, uint32_t off, const char **file, uint32_t *line,
                        uint32_t *col) {
  return bvmM_position(m, off, file, line, col);
}
