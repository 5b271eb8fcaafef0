#!/usr/bin/env python3
"""mkbo.py -- a tiny assembler for PyBuzz bytecode modules (docs/bytecode.md).

Used to build hand-written (including deliberately malformed) modules for the
C VM tests without the compiler.  Source format, one item per line, ``;``
starts a comment:

    func NAME [nparams=N] [ncaptured=N] [nslots=N] [maxstack=N] [hoist]
      label:
      OPCODE [ARG]
    end

The first ``func`` is function 0 (the top level).  Arguments: integers for
IMM/SLOT/ARGC, ``"text"`` or a bare word for STR (interned in order of first
use), a number for CONST (``1.5`` float, ``i:123`` int constant), a function
name for FUNC and a label for ADDR; ``#N`` is the raw argument N for any kind.  ``maxstack`` defaults to the computed
maximum depth.  ``hoist`` stores the function into the global of its name.
Each instruction gets a debug entry (file ``<asm>``, its source line).

    python3 mkbo.py in.s out.bo
"""
from __future__ import annotations

import re
import struct
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
_OPH = _HERE.parent / "bvm" / "bvm_opcodes.h"
_BVMH = _HERE.parent / "bvm" / "bvm.h"


def _header_constants() -> tuple[bytes, int, int]:
    """The module magic and bytecode version, as bvm.h defines them."""
    text = _BVMH.read_text()
    lit = re.search(r'#define BVM_MAGIC ((?:"[^"]*"\s*)+)', text)
    major = re.search(r"#define BVM_BYTECODE_MAJOR (\d+)", text)
    minor = re.search(r"#define BVM_BYTECODE_MINOR (\d+)", text)
    assert lit and major and minor, "bvm.h: magic or version not found"
    magic = b"".join(p.encode("latin-1").decode("unicode_escape").encode("latin-1")
                     for p in re.findall(r'"([^"]*)"', lit.group(1)))
    return magic, int(major.group(1)), int(minor.group(1))


MAGIC, VERSION_MAJOR, VERSION_MINOR = _header_constants()


def load_opcodes() -> list[tuple[str, str, int, int]]:
    """(name, argkind, pop, push) rows of bvm_opcodes.h, in opcode order."""
    rows = []
    for m in re.finditer(r"X\((\w+),\s*(\w+),\s*(BVM_POP_ARGC1|\d+),\s*(\d+)\)", _OPH.read_text()):
        pop = -1 if m.group(3) == "BVM_POP_ARGC1" else int(m.group(3))
        rows.append((m.group(1), m.group(2), pop, int(m.group(4))))
    return rows


OPS = load_opcodes()
OPINDEX = {name: i for i, (name, _, _, _) in enumerate(OPS)}


class Func:
    def __init__(self, name: str, opts: dict[str, str]) -> None:
        self.name = name
        self.nparams = int(opts.get("nparams", 0))
        self.ncaptured = int(opts.get("ncaptured", 1))
        self.nslots = int(opts.get("nslots", self.ncaptured + self.nparams))
        self.maxstack = int(opts["maxstack"]) if "maxstack" in opts else None
        self.hoist = "hoist" in opts
        self.code: list[tuple[str, str | None, int]] = []  # (op, arg, src line)
        self.labels: dict[str, int] = {}
        self.start = 0


class Assembler:
    def __init__(self) -> None:
        self.strings: list[str] = []
        self.consts: list[tuple[int, int]] = []
        self.funcs: list[Func] = []

    def s(self, text: str) -> int:
        if text not in self.strings:
            self.strings.append(text)
        return self.strings.index(text)

    def k(self, text: str) -> int:
        if text.startswith("i:"):
            c = (1, int(text[2:]) & 0xFFFFFFFF)
        else:
            c = (2, struct.unpack("<I", struct.pack("<f", float(text)))[0])
        if c not in self.consts:
            self.consts.append(c)
        return self.consts.index(c)

    def parse(self, src: str) -> None:
        cur: Func | None = None
        for lineno, raw in enumerate(src.splitlines(), 1):
            line = raw.split(";", 1)[0].strip()
            if not line:
                continue
            if line.startswith("func "):
                parts = line.split()
                opts = {}
                for p in parts[2:]:
                    k, _, v = p.partition("=")
                    opts[k] = v
                cur = Func(parts[1], opts)
                self.funcs.append(cur)
            elif line == "end":
                cur = None
            elif line.endswith(":") and cur is not None:
                cur.labels[line[:-1]] = len(cur.code)
            elif cur is not None:
                m = re.match(r'(\w+)\s*(.*)$', line)
                assert m, line
                cur.code.append((m.group(1).upper(), m.group(2) or None, lineno))
            else:
                raise SyntaxError(f"line {lineno}: instruction outside func")

    def assemble(self) -> bytes:
        # strings in order of first use: function names, then operands
        pc = 0
        for f in self.funcs:
            f.start = pc
            pc += len(f.code)
        fidx = {f.name: i for i, f in enumerate(self.funcs)}
        words: list[int] = []
        debug: list[tuple[int, int, int, int]] = []
        for fi, f in enumerate(self.funcs):
            if fi != 0:
                self.s(f.name)
            for op, arg, lineno in f.code:
                opn = OPINDEX[op]
                kind = OPS[opn][1]
                val = 0
                if arg is not None and arg.startswith("#"):  # raw argument value
                    val = int(arg[1:], 0)
                elif kind == "NONE":
                    val = int(arg) if arg else 0
                elif kind in ("IMM", "SLOT", "ARGC"):
                    val = int(arg, 0)
                elif kind == "STR":
                    val = self.s(arg[1:-1] if arg.startswith('"') else arg)
                elif kind == "CONST":
                    val = self.k(arg)
                elif kind == "FUNC":
                    val = fidx[arg] if arg in fidx else int(arg)
                elif kind == "ADDR":
                    val = f.start + f.labels[arg] if arg in f.labels else int(arg)
                words.append(opn | ((val & 0xFFFFFF) << 8))
                debug.append((len(words) - 1, 0, lineno, 0))
        out = bytearray()
        hoists = [(self.s(f.name), i) for i, f in enumerate(self.funcs) if f.hoist]
        out += MAGIC + struct.pack("<HH", VERSION_MAJOR, VERSION_MINOR)
        out += struct.pack("<8I", len(self.strings), len(self.consts), len(self.funcs),
                           len(hoists), len(words), 1, len(debug), 0)
        for s in self.strings:
            b = s.encode()
            out += struct.pack("<I", len(b)) + b
        for t, bits in self.consts:
            out += struct.pack("<BBBBI", t, 0, 0, 0, bits)
        for i, f in enumerate(self.funcs):
            ms = f.maxstack if f.maxstack is not None else self.maxdepth(f, words)
            name = 0xFFFFFFFF if i == 0 else self.s(f.name)
            out += struct.pack("<IIHHHHII", f.start, f.start + len(f.code), f.nparams,
                               f.ncaptured, f.nslots, ms, name, 0)
        for n, fi in hoists:
            out += struct.pack("<II", n, fi)
        for w in words:
            out += struct.pack("<I", w)
        fname = b"<asm>"
        out += struct.pack("<I", len(fname)) + fname
        for d in debug:
            out += struct.pack("<4I", *d)
        return bytes(out)

    @staticmethod
    def maxdepth(f: Func, words: list[int]) -> int:
        """Largest depth reached along straight-line + jump paths (best effort)."""
        depth: dict[int, int] = {f.start: 0}
        work = [f.start]
        best = 0
        end = f.start + len(f.code)
        while work:
            pc = work.pop()
            w = words[pc]
            name, _, pop, push = OPS[w & 0xFF]
            arg = w >> 8
            d = depth[pc] - (arg + 1 if pop == -1 else pop) + push
            best = max(best, d)
            succ = []
            if name == "JUMP":
                succ = [arg]
            elif name in ("JUMPZ", "JUMPNZ"):
                succ = [arg, pc + 1]
            elif name not in ("RET0", "RET1", "DONE"):
                succ = [pc + 1]
            for s in succ:
                if f.start <= s < end and s not in depth:
                    depth[s] = d
                    work.append(s)
        return best


def assemble(src: str) -> bytes:
    a = Assembler()
    a.parse(src)
    return a.assemble()


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: mkbo.py in.s out.bo", file=sys.stderr)
        return 2
    Path(sys.argv[2]).write_bytes(assemble(Path(sys.argv[1]).read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
