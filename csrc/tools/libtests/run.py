#!/usr/bin/env python3
"""Run the built-in library snippets against csrc/tools/bvmrun.

Each ``X.bzz`` with an ``X.out`` next to it is compiled with the Python
compiler, run with bvmrun, and its standard output compared exactly with
``X.out`` (the runner's final "execution terminated correctly" line and the
empty line after it are ignored).  Each line ``code ||| message`` of
``errors.txt`` is compiled and run on its own and must fail with exactly that
runtime error message (the text after the last " : " of bvmrun's report).

Usage: python3 csrc/tools/libtests/run.py [-v] [NAME ...]
(set BVMRUN=csrc/tools/bvmrun-san to use the ASan/UBSan build)
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))
BVMRUN = os.environ.get("BVMRUN") or os.path.join(ROOT, "csrc", "tools", "bvmrun")
sys.path.insert(0, os.path.join(ROOT, "src"))

from pybuzz.compiler import compile_source  # noqa: E402


def run_source(src: str, name: str, tmp: str) -> subprocess.CompletedProcess[str]:
    """Compile Buzz source text and run it with bvmrun (in directory tmp)."""
    path = os.path.join(tmp, name + ".bzz")
    with open(path, "w") as f:
        f.write(src)
    bo = os.path.join(tmp, name + ".bo")
    with open(bo, "wb") as f:
        f.write(compile_source(src, path))
    return subprocess.run([BVMRUN, bo], capture_output=True, text=True, cwd=tmp, timeout=20)


def strip_trailer(out: str) -> str:
    lines = out.split("\n")
    while lines and lines[-1] == "":
        lines.pop()
    if lines and lines[-1].endswith("execution terminated correctly"):
        lines.pop()
    return "\n".join(lines) + ("\n" if lines else "")


def main(argv: list[str]) -> int:
    verbose = "-v" in argv
    names = [a for a in argv if not a.startswith("-")]
    failures = 0
    total = 0
    with tempfile.TemporaryDirectory() as tmp:
        for fn in sorted(os.listdir(HERE)):
            if not fn.endswith(".bzz"):
                continue
            base = fn[:-4]
            if names and base not in names:
                continue
            exp_path = os.path.join(HERE, base + ".out")
            if not os.path.exists(exp_path):
                continue
            total += 1
            with open(os.path.join(HERE, fn)) as f:
                src = f.read()
            with open(exp_path) as f:
                expected = f.read()
            try:
                p = run_source(src, base, tmp)
            except Exception as e:  # compile error or timeout
                print(f"FAIL {base}: {e}")
                failures += 1
                continue
            got = strip_trailer(p.stdout)
            if got != expected or p.returncode != 0:
                failures += 1
                print(f"FAIL {base} (rc {p.returncode})")
                if True:
                    import difflib
                    for line in difflib.unified_diff(expected.splitlines(), got.splitlines(),
                                                     "expected", "got", lineterm=""):
                        print("   ", line)
                    if p.stderr:
                        print("    stderr:", p.stderr.strip())
            elif verbose:
                print(f"ok   {base}")
        if not names or "errors" in names:
            with open(os.path.join(HERE, "errors.txt")) as f:
                cases = [l.rstrip("\n") for l in f if l.strip() and not l.startswith("#")]
            for i, case in enumerate(cases):
                code, msg = (s.strip() for s in case.split("|||"))
                total += 1
                try:
                    p = run_source(code + "\n", f"err{i}", tmp)
                except Exception as e:
                    print(f"FAIL error case {code!r}: {e}")
                    failures += 1
                    continue
                report = p.stderr.strip().split("\n")[0] if p.stderr.strip() else ""
                got = report.rsplit(" : ", 1)[-1] if " : " in report else report
                if p.returncode == 0 or got != msg:
                    failures += 1
                    print(f"FAIL error case {code!r}\n    expected: {msg}\n    got:      {got!r}"
                          f" (rc {p.returncode})")
                elif verbose:
                    print(f"ok   {code!r}")
    print(f"{total - failures}/{total} passed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
