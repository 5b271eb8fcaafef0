"""Sweep throughput: runs per second on 1 and 2 workers, scheduling overhead per run.

    PYTHONPATH=src python benchmarks/sweep.py                 # dask LocalCluster if installed
    PYTHONPATH=src python benchmarks/sweep.py --backend processes
    PYTHONPATH=src python benchmarks/sweep.py --runs 8 --duration 1.0 --overhead-runs 400

* scaling: ``--runs`` runs of the built-in ``toy`` experiment, each busy on
  the CPU for ``--duration`` seconds (``--fabric``: the protocol's fabric
  flight, about 1 s of CPU each), on 1 then 2 workers (the cluster is
  started before the clock starts); the target is >= 1.8x for runs >= 1 s;
* overhead: ``--overhead-runs`` runs that do nothing, on 2 workers, with the
  automatic batch size and with one run per task: wall time per run is the
  cost of the sweep machinery (expansion, scheduling, results to disk).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
from typing import Any, Dict, Optional, Tuple

from pybuzz.sweep import from_dict, sweep
from pybuzz.sweep.runner import worker_env


def _config(runs: int, busy: float) -> Any:
    return from_dict({"experiment": "toy", "seeds": runs, "grid": {"busy": [busy]}})


def _fabric(runs: int) -> Any:
    """The protocol's flight (about 1 s of CPU each with station 'direct')."""
    return from_dict({"experiment": "fabric", "seeds": runs, "base": {"station": "direct"}})


def _run(cfg: Any, backend: str, workers: int, batch_size: Optional[int] = None
         ) -> Tuple[float, int]:
    with tempfile.TemporaryDirectory() as out:
        if backend == "dask":
            from distributed import Client, LocalCluster

            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              dashboard_address=":0", silence_logs=logging.ERROR,
                              env=worker_env()) as lc, Client(lc) as client:
                client.wait_for_workers(workers)
                res = sweep(cfg, client=client, out=out, batch_size=batch_size, progress=False)
        else:
            res = sweep(cfg, backend=backend, workers=workers, out=out, batch_size=batch_size,
                        progress=False)
        return res.wall_time, res.batch_size


def main(argv: Optional[list] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("auto", "dask", "processes"), default="auto")
    ap.add_argument("--runs", type=int, default=8, help="runs in the scaling test (default 8)")
    ap.add_argument("--duration", type=float, default=1.0,
                    help="CPU seconds per run in the scaling test (default 1.0)")
    ap.add_argument("--fabric", action="store_true",
                    help="scale on real fabric flights (station 'direct') instead of busy runs")
    ap.add_argument("--overhead-runs", type=int, default=400,
                    help="empty runs in the overhead test (default 400)")
    a = ap.parse_args(argv)
    backend = a.backend
    if backend == "auto":
        try:
            import distributed  # noqa: F401
            backend = "dask"
        except ImportError:
            backend = "processes"
    print(f"backend {backend}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    cfg = _fabric(a.runs) if a.fabric else _config(a.runs, a.duration)
    what = "fabric flights" if a.fabric else f"runs x {a.duration:.2f} s"
    rates: Dict[int, float] = {}
    for w in (1, 2):
        wall, bs = _run(cfg, backend, w, batch_size=1)
        rates[w] = a.runs / wall
        print(f"scaling: {a.runs} {what} on {w} worker(s): {wall:6.2f} s, "
              f"{rates[w]:.3f} runs/s")
    speedup = rates[2] / rates[1]
    print(f"speed-up 1 -> 2 workers: {speedup:.2f}x (target >= 1.8x)")
    empty = _config(a.overhead_runs, 0.0)
    for bs in (None, 1):
        wall, used = _run(empty, backend, 2, batch_size=bs)
        print(f"overhead: {a.overhead_runs} empty runs on 2 workers, batches of {used}: "
              f"{wall:6.2f} s, {1e3 * wall / a.overhead_runs:.2f} ms/run")
    return 0 if speedup >= 1.8 else 1


if __name__ == "__main__":
    sys.exit(main())
