#!/usr/bin/env python3
"""Verifier tests: malformed modules must be rejected with a precise message.

    python3 csrc/tools/tests/test_verify.py [BVMRUN]
"""
from __future__ import annotations

import struct
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from mkbo import assemble  # noqa: E402

BVMRUN = sys.argv[1] if len(sys.argv) > 1 else str(HERE.parent / "bvmrun")

GOOD = """
func main
  gload log
  pushs "xyz"
  call 1
  pop
  done
end
"""

# (assembler source, expected message fragment)
CASES: list[tuple[str, str]] = [
    ("func main\n jump #99\nend", "function 0: jump target 99 outside function at word 0"),
    ("func main\n pop\n done\nend", "function 0: stack underflow (POP needs 1 values, depth 0) at word 0"),
    ("func main\n pushnil\nend", "function 0: control falls off the end of the function at word 0"),
    ("func main\n done\nend\nfunc f\n done\nend", "function 1: DONE outside the top level at word 1"),
    ("func main\n pushnil\n ret1\nend", "function 0: RET1 in the top level at word 1"),
    ("func main\n pushi 1\n jumpz l\n pushnil\nl:\n done\nend",
     "function 0: stack depth mismatch at word 3 (0 on one path, 1 on another from word 2)"),
    ("func main\n nop #7\n done\nend", "function 0: NOP takes no argument (got 7) at word 0"),
    ("func main\n pushs #5\n pop\n done\nend", "function 0: string 5 out of range (0 strings) at word 0"),
    ("func main\n pushk #0\n pop\n done\nend", "function 0: constant 0 out of range (0 constants) at word 0"),
    ("func main maxstack=0\n pushnil\n pop\n done\nend",
     "function 0: stack depth 1 above maxstack 0 at word 0"),
    ("func main\n lload 3\n pop\n done\nend", "function 0: slot 3 out of range (1 slots) at word 0"),
    ("func main\n closure f\n pop\n done\nend\nfunc f ncaptured=4\n ret0\nend",
     "function 0: closure of function 1 captures 4 slots, more than the 1 slots of the frame at word 0"),
    ("func main\n closure #0\n pop\n done\nend", "function 0: function 0 out of range at word 0"),
    ("func main\n closure #9\n pop\n done\nend", "function 0: function 9 out of range at word 0"),
    ("func main\n call 0\n done\nend", "function 0: stack underflow (CALL needs 1 values, depth 0) at word 0"),
    ("func main nparams=1\n done\nend", "function 0 (top level) must have nparams 0 and ncaptured 1"),
    ("func main\n done\nend\nfunc f nparams=2 nslots=2\n ret0\nend",
     "function 1: nslots 2 < ncaptured 1 + nparams 2"),
]


# Modules that must run: (source, expected output).  The VM fuses
# LLOAD; PUSHI; ADD; LSTORE into one superinstruction; jumping into the
# middle of such a sequence must run the original instructions.
RUNS: list[tuple[str, str]] = [
    ("""
func main nslots=2
  pushi 5
  lstore 1
  pushi 100
  jump mid
  lload 1
mid:
  pushi 1
  add
  lstore 1
  gload log
  lload 1
  call 1
  pop
  done
end
""", "101\n"),
    ("""
func main nslots=2
  pushi 5
  lstore 1
  lload 1
  pushi 1
  add
  lstore 1
  gload log
  lload 1
  call 1
  pop
  done
end
""", "6\n"),
    ("""
func main nslots=3
  pushi 3
  lstore 1
  pushi 0
  lstore 2
loop:
  lload 1
  pushi 0
  gt
  jumpz out
  lload 2
  lload 1
  add
  lstore 2
  lload 1
  pushi 1
  sub
  lstore 1
  jump loop
out:
  gload log
  lload 2
  call 1
  pop
  done
end
""", "6\n"),
]


def patched(mod: bytes, off: int, fmt: str, *vals: int) -> bytes:
    b = bytearray(mod)
    struct.pack_into(fmt, b, off, *vals)
    return bytes(b)


def byte_cases() -> list[tuple[bytes, str]]:
    good = assemble(GOOD)
    # layout of GOOD: header 40, strings "log","xyz" (4+3 each), no consts, 1 func at 54
    out = [
        (good[:30], "truncated module: 30 bytes, the header alone has 40"),
        (good + b"\0", "1 trailing bytes after the debug table"),
        (b"\x89BZX" + good[4:], "not a Buzz bytecode module (bad magic)"),
        (patched(good, 4, "<H", 2), "unsupported bytecode version 2.0"),
        (patched(good, 36, "<I", 1), "header flags must be 0 (got 1)"),
        (patched(good, 16, "<I", 0), "module has no function (nfuncs = 0)"),
        (patched(good, 24, "<I", 0), "code size 0 out of range"),
        (good[:-3], "truncated module"),
        (patched(good, 51, "<3s", b"log"), "string 1 duplicates string 0"),
        (patched(good, 45, "<B", 0), "string 0 contains a NUL byte"),
        (patched(good, 54 + 4, "<I", 3), "functions do not cover the code: words 3..4 belong to no function"),
        (patched(good, 54 + 4, "<I", 9), "function 0: bad code range 0..9 (code has 5 words)"),
    ]
    # debug entries not increasing: 5 code words, the entries start after the file table
    dbg = len(good) - 5 * 16
    out.append((patched(good, dbg + 16, "<I", 0), "debug entry 1: offsets not strictly increasing"))
    out.append((patched(good, dbg + 4, "<I", 3), "debug entry 0: file 3 out of range"))
    return out


def run(mod: bytes, tmp: Path) -> tuple[int, str]:
    path = tmp / "m.bo"
    path.write_bytes(mod)
    p = subprocess.run([BVMRUN, "-q", str(path)], capture_output=True, text=True, timeout=20)
    return p.returncode, p.stdout + p.stderr


def main() -> int:
    fails = 0
    n = 0
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rc, out = run(assemble(GOOD), tmp)
        n += 1
        if rc != 0 or out != "xyz\n":
            print(f"FAIL good module: rc={rc} {out!r}")
            fails += 1
        for src, want in RUNS:
            n += 1
            rc, out = run(assemble(src), tmp)
            if rc != 0 or out != want:
                print(f"FAIL run: want {want!r}, got rc={rc} {out!r}")
                fails += 1
        cases = [(assemble(src), msg) for src, msg in CASES] + byte_cases()
        for mod, msg in cases:
            n += 1
            rc, out = run(mod, tmp)
            if rc != 1 or "invalid bytecode: " + msg not in out:
                print(f"FAIL: want {msg!r}, got rc={rc} {out.strip()!r}")
                fails += 1
    print(f"test_verify: {n - fails}/{n} passed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
