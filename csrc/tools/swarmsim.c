/*
 * swarmsim.c -- a minimal multi-robot host for the Buzz VM: N robots run the
 * same bytecode, all in mutual communication range, lossless and
 * synchronous, following the per-step life cycle upstream's hosts follow.
 *
 *   swarmsim [-n N] [-s STEPS] [-P] [-v] file.bo
 *     -n N      number of robots, ids 1..N (default 3)
 *     -s STEPS  control steps (default 5); 0 = only run the top level (no
 *               init/step: the reference runner's behaviour)
 *     -P        do not prefix log lines with "[R<id>] "
 *     -v        print "--- step K" markers and message counts to stderr
 *     -m FILE   inject messages: each line "STEP ROBOT SENDER HEX..." pushes
 *               the bytes (hex pairs, possibly none) into robot ROBOT's
 *               incoming queue as sent by SENDER at step STEP, before the
 *               messages of the other robots; '#' lines are comments.  At
 *               the end "[R<id>] rejected <n>" is printed for every robot
 *     -x        print every collected outgoing message as
 *               "[R<id>] send <hex bytes>"; with -s 0 the queue is drained
 *               and printed after the top level
 *
 * Robots are placed on a line 100 units apart: robot j seen from robot i is
 * at distance 100*|i-j|, azimuth 0 (j > i) or pi (j < i), elevation 0.
 * Messages a robot queues during step t (or the top level / init) are
 * collected at the end of step t and delivered to every other robot at the
 * start of step t+1, senders in increasing id order.  A robot whose VM is in
 * the error state prints "[R<id>] error: <message> (<file>:<line>:<col>)" once
 * and is skipped from then on.  Exit status: 0, or 1 if any robot failed.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvm.h"

typedef struct {
  uint8_t *data;
  size_t len;
} msgbuf;

typedef struct {
  int step;
  uint16_t robot, sender;
  msgbuf m;
} injection;

typedef struct {
  bvm_vm *vm;
  uint16_t id;
  int prefix;
  int failed;
  msgbuf *out; /* collected at the end of the last step */
  size_t nout, capout;
  msgbuf *next;
  size_t nnext, capnext;
} robot;

static void print_line(void *ud, const char *line, size_t len) {
  const robot *r = (const robot *)ud;
  if (r->prefix) printf("[R%u] ", (unsigned)r->id);
  fwrite(line, 1, len, stdout);
  fputc('\n', stdout);
}

static void report(robot *r) {
  const char *file = NULL;
  uint32_t line = 0, col = 0;
  if (r->failed) return;
  r->failed = 1;
  if (bvm_error_position(r->vm, &file, &line, &col)) {
    printf("[R%u] error: %s (%s:%u:%u)\n", (unsigned)r->id, bvm_error_message(r->vm), file,
           (unsigned)line, (unsigned)col);
  } else {
    printf("[R%u] error: %s\n", (unsigned)r->id, bvm_error_message(r->vm));
  }
}

static void dump_msg(const robot *r, const uint8_t *m, size_t len) {
  size_t i;
  printf("[R%u] send", (unsigned)r->id);
  for (i = 0; i < len; i++) printf(" %02x", m[i]);
  printf("\n");
}

/* Parse an injection file; returns the count or -1. */
static long read_injections(const char *path, injection **out) {
  FILE *f = fopen(path, "r");
  char line[8192];
  injection *v = NULL;
  long n = 0, cap = 0;
  if (f == NULL) return -1;
  while (fgets(line, sizeof line, f) != NULL) {
    char *p = line, *end;
    injection in;
    size_t cnt = 0;
    uint8_t buf[4096];
    while (*p == ' ' || *p == '\t') p++;
    if (*p == '#' || *p == '\n' || *p == '\0') continue;
    in.step = (int)strtol(p, &end, 10);
    p = end;
    in.robot = (uint16_t)strtoul(p, &end, 10);
    p = end;
    in.sender = (uint16_t)strtoul(p, &end, 10);
    p = end;
    for (;;) {
      unsigned long b = strtoul(p, &end, 16);
      if (end == p || cnt == sizeof buf) break;
      buf[cnt++] = (uint8_t)b;
      p = end;
    }
    in.m.data = (uint8_t *)malloc(cnt > 0 ? cnt : 1);
    if (in.m.data == NULL) break;
    memcpy(in.m.data, buf, cnt);
    in.m.len = cnt;
    if (n == cap) {
      injection *nv;
      cap = cap ? cap * 2 : 16;
      nv = (injection *)realloc(v, (size_t)cap * sizeof(injection));
      if (nv == NULL) break;
      v = nv;
    }
    v[n++] = in;
  }
  fclose(f);
  *out = v;
  return n;
}

static int check(robot *r, int rc) {
  if (rc != BVM_OK || bvm_get_state(r->vm) == BVM_STATE_ERROR) {
    report(r);
    return 0;
  }
  return 1;
}

static uint8_t *read_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  uint8_t *buf = NULL;
  size_t cap = 0, n = 0, k;
  if (f == NULL) return NULL;
  for (;;) {
    if (n == cap) {
      uint8_t *nb;
      cap = cap ? cap * 2 : 4096;
      nb = (uint8_t *)realloc(buf, cap);
      if (nb == NULL) {
        free(buf);
        fclose(f);
        return NULL;
      }
      buf = nb;
    }
    k = fread(buf + n, 1, cap - n, f);
    if (k == 0) break;
    n += k;
  }
  fclose(f);
  *len = n;
  return buf;
}

static int push_msg(msgbuf **arr, size_t *n, size_t *cap, const uint8_t *p, size_t len) {
  msgbuf *m;
  if (*n == *cap) {
    size_t nc = *cap ? *cap * 2 : 16;
    msgbuf *na = (msgbuf *)realloc(*arr, nc * sizeof(msgbuf));
    if (na == NULL) return 0;
    *arr = na;
    *cap = nc;
  }
  m = &(*arr)[(*n)++];
  m->data = (uint8_t *)malloc(len > 0 ? len : 1);
  if (m->data == NULL) return 0;
  memcpy(m->data, p, len);
  m->len = len;
  return 1;
}

static void clear_msgs(msgbuf *arr, size_t *n) {
  size_t i;
  for (i = 0; i < *n; i++) free(arr[i].data);
  *n = 0;
}

int main(int argc, char **argv) {
  int nrob = 3, steps = 5, prefix = 1, verbose = 0, dump = 0, i, j, t, status = 0;
  const char *path = NULL, *inject = NULL;
  injection *inj = NULL;
  long ninj = 0, q;
  uint8_t *code;
  size_t codelen;
  char err[256];
  bvm_module *mod;
  robot *rob;
  for (i = 1; i < argc; i++) {
    if (strcmp(argv[i], "-n") == 0 && i + 1 < argc) {
      nrob = atoi(argv[++i]);
    } else if (strcmp(argv[i], "-s") == 0 && i + 1 < argc) {
      steps = atoi(argv[++i]);
    } else if (strcmp(argv[i], "-P") == 0) {
      prefix = 0;
    } else if (strcmp(argv[i], "-v") == 0) {
      verbose = 1;
    } else if (strcmp(argv[i], "-m") == 0 && i + 1 < argc) {
      inject = argv[++i];
    } else if (strcmp(argv[i], "-x") == 0) {
      dump = 1;
    } else if (argv[i][0] != '-' && path == NULL) {
      path = argv[i];
    } else {
      path = NULL;
      break;
    }
  }
  if (path == NULL || nrob < 1 || nrob > 65535 || steps < 0) {
    fprintf(stderr, "usage: swarmsim [-n N] [-s STEPS] [-P] [-v] [-x] [-m FILE] file.bo\n");
    return 2;
  }
  if (inject != NULL && (ninj = read_injections(inject, &inj)) < 0) {
    fprintf(stderr, "swarmsim: cannot read %s\n", inject);
    return 2;
  }
  code = read_file(path, &codelen);
  if (code == NULL) {
    fprintf(stderr, "swarmsim: cannot read %s\n", path);
    return 2;
  }
  mod = bvm_module_new(code, codelen, err, sizeof err);
  free(code);
  if (mod == NULL) {
    fprintf(stderr, "swarmsim: %s: %s\n", path, err);
    return 2;
  }
  rob = (robot *)calloc((size_t)nrob, sizeof(robot));
  if (rob == NULL) return 2;
  /* start-up: create, load, register log, top level, init */
  for (i = 0; i < nrob; i++) {
    robot *r = &rob[i];
    r->id = (uint16_t)(i + 1);
    r->prefix = prefix;
    r->vm = bvm_new(r->id);
    if (r->vm == NULL) return 2;
    bvm_set_print(r->vm, print_line, r);
    if (!check(r, bvm_load(r->vm, mod))) continue;
    if (!check(r, bvm_open_log(r->vm))) continue;
    if (!check(r, bvm_execute(r->vm))) continue;
    if (steps > 0) {
      (void)check(r, bvm_call_name(r->vm, "init", 0, NULL, NULL));
    } else if (dump) {
      const uint8_t *m;
      size_t len;
      while ((len = bvm_out_peek(r->vm, &m)) > 0) {
        dump_msg(r, m, len);
        bvm_out_pop(r->vm);
      }
    }
  }
  for (t = 1; t <= steps; t++) {
    if (verbose) fprintf(stderr, "--- step %d\n", t);
    for (i = 0; i < nrob; i++) {
      robot *r = &rob[i];
      const uint8_t *m;
      size_t len;
      if (r->failed) continue;
      /* 1-2. neighbours and messages */
      if (!check(r, bvm_neighbors_reset(r->vm))) continue;
      for (j = 0; j < nrob; j++) {
        if (j == i) continue;
        if (!check(r, bvm_neighbor_add(r->vm, rob[j].id, 100.0f * (float)abs(i - j),
                                       j > i ? 0.0f : 3.14159265f, 0.0f))) {
          break;
        }
      }
      if (r->failed) continue;
      for (q = 0; q < ninj; q++) {
        if (inj[q].step == t && inj[q].robot == r->id) {
          (void)bvm_in_push(r->vm, inj[q].sender, inj[q].m.data, inj[q].m.len);
        }
      }
      for (j = 0; j < nrob; j++) {
        size_t k;
        if (j == i) continue;
        for (k = 0; k < rob[j].nout; k++) {
          (void)bvm_in_push(r->vm, rob[j].id, rob[j].out[k].data, rob[j].out[k].len);
        }
      }
      /* 3. incoming messages; 5. step(); 6. outgoing */
      if (!check(r, bvm_process_in(r->vm))) continue;
      if (!check(r, bvm_call_name(r->vm, "step", 0, NULL, NULL))) continue;
      if (!check(r, bvm_process_out(r->vm))) continue;
      /* 7. collect everything */
      while ((len = bvm_out_peek(r->vm, &m)) > 0) {
        if (!push_msg(&r->next, &r->nnext, &r->capnext, m, len)) return 2;
        if (dump) dump_msg(r, m, len);
        bvm_out_pop(r->vm);
      }
      if (verbose) fprintf(stderr, "R%u sends %zu\n", (unsigned)r->id, r->nnext);
    }
    /* deliver at the next step */
    for (i = 0; i < nrob; i++) {
      robot *r = &rob[i];
      msgbuf *tmp = r->out;
      size_t tcap = r->capout;
      clear_msgs(r->out, &r->nout);
      r->out = r->next;
      r->nout = r->nnext;
      r->capout = r->capnext;
      r->next = tmp;
      r->nnext = 0;
      r->capnext = tcap;
    }
  }
  for (i = 0; i < nrob; i++) {
    if (inject != NULL) {
      printf("[R%u] rejected %llu\n", (unsigned)rob[i].id,
             (unsigned long long)bvm_msg_rejected(rob[i].vm));
    }
  }
  for (q = 0; q < ninj; q++) free(inj[q].m.data);
  free(inj);
  for (i = 0; i < nrob; i++) {
    if (rob[i].failed) status = 1;
    clear_msgs(rob[i].out, &rob[i].nout);
    clear_msgs(rob[i].next, &rob[i].nnext);
    free(rob[i].out);
    free(rob[i].next);
    bvm_free(rob[i].vm);
  }
  free(rob);
  bvm_module_release(mod);
  fflush(stdout);
  return status;
}
