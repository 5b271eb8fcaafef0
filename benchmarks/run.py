#!/usr/bin/env python3
"""Run every benchmark on Buzz (pybuzz), CPython and Lua 5.4 and compare.

Each benchmark ``NAME`` is three programs computing the same thing:
``NAME.bzz``, ``NAME.py`` and ``NAME.lua``; each prints one result line, and
the three lines must agree.

* Buzz runs in this process through :class:`pybuzz.BuzzVM`: the script is
  compiled first (compile time reported separately), then only
  ``vm.load(bytecode)`` -- loading plus running the top level -- is timed.
* CPython runs ``NAME.py`` in a subprocess of ``sys.executable``; Lua runs
  ``NAME.lua`` with ``lua5.4`` (skipped with a message if it is not
  installed).  Each subprocess times the program itself (a small wrapper
  around ``runpy.run_path`` / ``dofile``), so interpreter start-up is not
  counted, just as Buzz's compile time is not: Python reports wall time
  (``time.perf_counter``), Lua CPU time (``os.clock``, standard Lua has no
  sub-second wall clock; the programs are single-threaded and CPU-bound).

Targets: Buzz faster than CPython, and within 1.5x of Lua, on every benchmark.

Usage: ``python benchmarks/run.py [--repeat N] [--only NAME ...]``
(best of N runs per implementation, default 1).
"""
from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

HERE = Path(__file__).resolve().parent
LUA = "lua5.4"
LUA_TARGET = 1.5


@dataclass
class Result:
    name: str
    outputs: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    compile_seconds: float = 0.0
    errors: list[str] = field(default_factory=list)

    def ratio(self, other: str) -> Optional[float]:
        if "buzz" in self.seconds and other in self.seconds and self.seconds[other] > 0:
            return self.seconds["buzz"] / self.seconds[other]
        return None


def benchmarks() -> list[str]:
    return sorted(p.stem for p in HERE.glob("*.bzz"))


#: Wrappers that run a benchmark program and report its own duration on stderr.
PY_WRAPPER = ("import runpy, sys, time\n"
              "t = time.perf_counter()\n"
              "runpy.run_path(sys.argv[1], run_name='__main__')\n"
              "sys.stdout.flush()\n"
              "sys.stderr.write('BENCH_SECONDS=%r\\n' % (time.perf_counter() - t))\n")
LUA_WRAPPER = ("local t = os.clock() dofile(%r) io.stdout:flush() "
               "io.stderr:write(string.format('BENCH_SECONDS=%%.6f\\n', os.clock() - t))")


def _timed(cmd: list[str]) -> tuple[float, str]:
    """Run ``cmd``; (seconds reported by the wrapper, stdout)."""
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    marks = [ln for ln in proc.stderr.splitlines() if ln.startswith("BENCH_SECONDS=")]
    if not marks:
        raise RuntimeError(f"{' '.join(cmd)}: no timing reported")
    return float(marks[-1].split("=", 1)[1]), proc.stdout.strip()


def run_buzz(name: str, repeat: int) -> tuple[float, float, str]:
    import pybuzz
    import pybuzz.compiler

    src = HERE / f"{name}.bzz"
    t0 = time.perf_counter()
    bytecode = pybuzz.compiler.compile_file(str(src))
    compile_s = time.perf_counter() - t0
    best = math.inf
    out = ""
    for _ in range(repeat):
        lines: list[str] = []
        vm = pybuzz.BuzzVM(robot_id=1, log=lines.append)
        try:
            t0 = time.perf_counter()
            vm.load(bytecode)
            best = min(best, time.perf_counter() - t0)
        finally:
            vm.close()
        out = "\n".join(lines)
    return best, compile_s, out


def run_external(cmd: list[str], repeat: int) -> tuple[float, str]:
    best = math.inf
    out = ""
    for _ in range(repeat):
        dt, out = _timed(cmd)
        best = min(best, dt)
    return best, out


def _fmt(x: Optional[float], digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _geomean(xs: list[float]) -> Optional[float]:
    xs = [x for x in xs if x > 0]
    return math.exp(sum(math.log(x) for x in xs) / len(xs)) if xs else None


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="best of N runs (default 1)")
    ap.add_argument("--only", nargs="*", help="benchmark names to run")
    args = ap.parse_args(argv)
    names = [n for n in benchmarks() if not args.only or n in args.only]

    have_lua = shutil.which(LUA) is not None
    if not have_lua:
        print(f"note: {LUA} not found on PATH: Lua columns skipped "
              f"(install it with `apt-get install lua5.4`)")
    print(f"buzz: pybuzz in-process (load+run; compile separate); python: {sys.executable} "
          f"{sys.version.split()[0]}" + (f"; lua: {shutil.which(LUA)}" if have_lua else ""))

    results: list[Result] = []
    for name in names:
        r = Result(name)
        try:
            r.seconds["buzz"], r.compile_seconds, r.outputs["buzz"] = run_buzz(name, args.repeat)
        except Exception as exc:  # report and go on with the other implementations
            r.errors.append(f"buzz: {type(exc).__name__}: {exc}")
        r.seconds["python"], r.outputs["python"] = run_external(
            [sys.executable, "-c", PY_WRAPPER, f"{name}.py"], args.repeat)
        if have_lua:
            r.seconds["lua"], r.outputs["lua"] = run_external([LUA, "-e", LUA_WRAPPER % f"{name}.lua"],
                                                              args.repeat)
        if len(set(r.outputs.values())) > 1:
            r.errors.append("results differ: " + ", ".join(f"{k}={v!r}" for k, v in r.outputs.items()))
        results.append(r)
        print(f"  {name}: done", file=sys.stderr)

    header = ["benchmark", "result", "buzz s", "compile s", "python s", "lua s", "buzz/python", "buzz/lua"]
    rows = []
    for r in results:
        rows.append([r.name, r.outputs.get("buzz") or r.outputs.get("python", ""),
                     _fmt(r.seconds.get("buzz")), _fmt(r.compile_seconds, 4), _fmt(r.seconds.get("python")),
                     _fmt(r.seconds.get("lua")), _fmt(r.ratio("python"), 2), _fmt(r.ratio("lua"), 2)])
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths))
    print()
    print(line)
    print("-" * len(line))
    for row in rows:
        print("  ".join(str(c).rjust(w) if i > 1 else str(c).ljust(w) for i, (c, w) in enumerate(zip(row, widths))))
    print()

    ok = True
    for r in results:
        for e in r.errors:
            print(f"ERROR {r.name}: {e}")
            ok = False
    py_ratios = [x for x in (r.ratio("python") for r in results) if x is not None]
    lua_ratios = [x for x in (r.ratio("lua") for r in results) if x is not None]
    faster = sum(1 for x in py_ratios if x < 1.0)
    within = sum(1 for x in lua_ratios if x <= LUA_TARGET)
    gm_py, gm_lua = _geomean(py_ratios), _geomean(lua_ratios)
    print(f"target 1 (faster than CPython): {faster}/{len(results)} benchmarks, "
          f"geometric mean buzz/python = {_fmt(gm_py, 2)} -> {'MET' if faster == len(results) else 'NOT MET'}")
    if have_lua:
        print(f"target 2 (within {LUA_TARGET}x of Lua 5.4): {within}/{len(results)} benchmarks, "
              f"geometric mean buzz/lua = {_fmt(gm_lua, 2)} -> "
              f"{'MET' if within == len(results) else 'NOT MET'}")
    else:
        print(f"target 2 (within {LUA_TARGET}x of Lua 5.4): not measured, {LUA} missing")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
