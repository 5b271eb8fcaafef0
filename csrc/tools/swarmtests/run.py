#!/usr/bin/env python3
"""Run the multi-robot swarm runtime tests: each NAME.bzz is compiled with
pybuzz.compiler, run with ../swarmsim (options from its first line,
"# swarmsim: OPTIONS") and its standard output compared exactly with
NAME.out.  Each line "code ||| message" of errors.txt is compiled and run
alone on one robot (top level only) and must fail with exactly that runtime
error message.  If the ../test_api binary exists (make test builds it), it
is run with api/api.bzz compiled and must pass.

    python3 csrc/tools/swarmtests/run.py [--swarmsim PATH] [NAME ...]

Exit status 0 when every test passes.
"""
from __future__ import annotations

import argparse
import difflib
import pathlib
import shlex
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[2]
sys.path.insert(0, str(REPO / "src"))

from pybuzz.compiler import compile_source  # noqa: E402


def options(src: str) -> list[str]:
    """Options of the first line '# swarmsim: ...' (none if absent)."""
    first = src.splitlines()[0] if src else ""
    if first.startswith("# swarmsim:"):
        return shlex.split(first[len("# swarmsim:"):])
    return []


def run_one(bzz: pathlib.Path, swarmsim: pathlib.Path, tmp: pathlib.Path) -> bool:
    src = bzz.read_text()
    expected = bzz.with_suffix(".out").read_text()
    bo = tmp / (bzz.stem + ".bo")
    bo.write_bytes(compile_source(src, filename="<string>"))
    proc = subprocess.run([str(swarmsim), *options(src), str(bo)],
                          capture_output=True, text=True, timeout=60, cwd=HERE)
    if proc.stdout == expected:
        return True
    print(f"FAIL {bzz.name} (exit {proc.returncode})")
    sys.stdout.writelines(difflib.unified_diff(
        expected.splitlines(True), proc.stdout.splitlines(True), "expected", "actual"))
    if proc.stderr:
        print(proc.stderr, end="")
    return False


def run_errors(path: pathlib.Path, swarmsim: pathlib.Path, tmp: pathlib.Path) -> tuple[int, int]:
    """Run every 'code ||| message' case; returns (passed, total)."""
    passed = total = 0
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        code, _, want = line.partition(" ||| ")
        total += 1
        bo = tmp / f"err{n}.bo"
        bo.write_bytes(compile_source(code + "\n", filename="err.bzz"))
        proc = subprocess.run([str(swarmsim), "-n", "1", "-s", "0", str(bo)],
                              capture_output=True, text=True, timeout=20)
        got = None
        for out in proc.stdout.splitlines():
            if out.startswith("[R1] error: "):
                got = out[len("[R1] error: "):]
                if got.endswith(")") and " (" in got:
                    got = got[:got.rindex(" (")]
        if got == want:
            passed += 1
        else:
            print(f"FAIL errors.txt:{n}: {code}\n  expected: {want}\n  got:      {got}")
            if proc.stdout:
                print("  output:", proc.stdout.replace("\n", "\n          "))
    return passed, total


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--swarmsim", default=str(HERE.parent / "swarmsim"))
    ap.add_argument("--test-api", default=str(HERE.parent / "test_api"))
    ap.add_argument("names", nargs="*")
    args = ap.parse_args()
    tests = sorted(HERE.glob("*.bzz"))
    if args.names:
        tests = [t for t in tests if t.stem in args.names]
    ok = 0
    with tempfile.TemporaryDirectory() as d:
        for t in tests:
            if run_one(t, pathlib.Path(args.swarmsim), pathlib.Path(d)):
                ok += 1
        total = len(tests)
        errs = HERE / "errors.txt"
        if errs.exists() and (not args.names or "errors" in args.names):
            p, t = run_errors(errs, pathlib.Path(args.swarmsim), pathlib.Path(d))
            ok += p
            total += t
        api = pathlib.Path(args.test_api)
        if api.exists() and (not args.names or "api" in args.names):
            total += 1
            bo = pathlib.Path(d) / "api.bo"
            bo.write_bytes(compile_source((HERE / "api" / "api.bzz").read_text(), filename="<string>"))
            proc = subprocess.run([str(api), str(bo)], capture_output=True, text=True, timeout=60)
            if proc.returncode == 0:
                ok += 1
            else:
                print("FAIL test_api\n" + proc.stdout + proc.stderr)
    print(f"{ok}/{total} swarm tests passed")
    return 0 if ok == total else 1


if __name__ == "__main__":
    sys.exit(main())
