"""Swarm benchmark: CommHub + flocking at N = 10 .. 10,000 robots, constant density.

    python benchmarks/swarm.py [--sizes 10,100,1000,10000] [--steps 100]
                               [--big-steps 100] [--repeat 1]
                               [--script buzz_scripts/flocking.bzz]

Robots are placed uniformly at random in a square of side sqrt(N) metres
(one robot per m^2) with a 1.5 m communication range (about 7 neighbours
each, fewer at the border), and run ``buzz_scripts/flocking.bzz``: each
step every robot does neighbors.reduce over its neighbours (Lennard-Jones
forces), handles the headings broadcast by its neighbours in the previous
step (neighbors.listen), broadcasts its own heading (a 2-entry table) and
calls goto().  Positions are kept fixed so that every size does the same
work per robot in every step.

Printed per N: microseconds per robot-step in total, in the hub (of which
in the C feed/collect loop; the rest is geometry, channel and bookkeeping
in numpy) and inside the VMs (process_in + step + process_out), and for
N = 1000 the speed relative to real time at 10 Hz.  The 10,000-vs-100
ratio is also given per delivered message: robots near the border of the
square have fewer neighbours, and the small swarms have more of them.  With ``--repeat R`` every
size runs R times (a new hub each time) and the fastest run is shown: on a
shared machine the minimum is the figure least disturbed by other work.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # no BLAS threads spinning

import argparse  # noqa: E402
import gc  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))

import pybuzz  # noqa: E402
from pybuzz._bvm import BuzzModule  # noqa: E402
from pybuzz.compiler import compile_file  # noqa: E402


def bench(n: int, steps: int, module: BuzzModule, warmup: int = 3) -> dict[str, float]:
    hub = pybuzz.CommHub(comm_range=1.5, log=lambda rid, line: None)
    hub.spawn(range(n), module, seed=1)
    pos = np.random.default_rng(0).uniform(0, np.sqrt(n), (n, 3))
    pos[:, 2] = 0.0
    for _ in range(warmup):
        hub.step(pos)
    gc.collect()
    hub.totals = type(hub.totals)()
    t0 = time.perf_counter()
    for _ in range(steps):
        hub.step(pos)
    wall = time.perf_counter() - t0
    tot = hub.totals
    rs = n * steps
    out = {
        "n": n, "steps": steps, "wall": wall,
        "total_us": 1e6 * wall / rs,
        "hub_us": 1e6 * (wall - tot.vm_time) / rs,
        "feed_us": 1e6 * tot.feed_time / rs,
        "vm_us": 1e6 * tot.vm_time / rs,
        "links": tot.links / rs,
        "msgs": tot.delivered / rs,
        "errors": len(hub.errors),
    }
    hub.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="10,100,1000,10000")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--big-steps", type=int, default=100,
                    help="steps for N >= 10000 (lower it to save time)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per size; the fastest is reported")
    ap.add_argument("--script", default=os.path.join(HERE, "..", "buzz_scripts", "flocking.bzz"))
    args = ap.parse_args()
    module = BuzzModule(compile_file(args.script))
    rows = []
    print(f"script: {os.path.relpath(args.script)}; density 1 robot/m^2, range 1.5 m")
    print(f"{'N':>6} {'steps':>5} {'nbrs':>5} {'msgs':>5} {'total':>8} {'hub':>7} "
          f"{'(feed)':>7} {'vm':>7}   us per robot-step")
    for n in (int(x) for x in args.sizes.split(",")):
        steps = args.big_steps if n >= 10000 else args.steps
        r = min((bench(n, steps, module) for _ in range(max(1, args.repeat))),
                key=lambda x: x["total_us"])
        rows.append(r)
        print(f"{n:>6} {steps:>5} {r['links']:>5.1f} {r['msgs']:>5.1f} {r['total_us']:>8.2f} "
              f"{r['hub_us']:>7.2f} {r['feed_us']:>7.2f} {r['vm_us']:>7.2f}"
              + (f"   ({r['errors']} robots failed)" if r["errors"] else ""), flush=True)
    by_n = {r["n"]: r for r in rows}
    if 100 in by_n and 10000 in by_n:
        ratio = by_n[10000]["total_us"] / by_n[100]["total_us"]
        print(f"per-robot-step cost 10000 vs 100: x{ratio:.2f} (target <= 1.5)")
        # robots near the border have fewer neighbours, and a small swarm has
        # more of them: the same ratio per delivered message, for context
        per_msg = ((by_n[10000]["total_us"] / max(by_n[10000]["msgs"], 1e-9))
                   / (by_n[100]["total_us"] / max(by_n[100]["msgs"], 1e-9)))
        print(f"  (per delivered message: x{per_msg:.2f}; "
              f"{by_n[100]['msgs']:.1f} vs {by_n[10000]['msgs']:.1f} messages per robot-step)")
    if 1000 in by_n:
        step_s = by_n[1000]["total_us"] * 1000 * 1e-6
        print(f"1000 robots: {step_s * 1e3:.1f} ms per step -> {0.1 / step_s:.1f}x real time "
              f"at 10 Hz (target >= 10x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
