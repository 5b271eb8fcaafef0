"""``pybuzz sweep``: parameter sweeps and Monte-Carlo studies.

::

    pybuzz sweep sweep.toml [--out DIR]                  # embedded LocalCluster, all cores
    pybuzz sweep sweep.toml --scheduler tcp://head:8786  # an existing Dask cluster
    pybuzz sweep sweep.toml --backend processes          # no dask: a process pool
    pybuzz sweep sweep.toml --dry-run                    # validate, count the runs
    pybuzz sweep --report DIR                            # plots + DIR/report/report.md

Rerunning the same command resumes: finished (configuration, seed) pairs in
``--out`` are not run again (``--retry-failed`` reruns the failed ones).
Exit status: 0 when every run is recorded, 1 if the sweep was interrupted or
the report failed, 2 on an invalid sweep file or usage error.

The module exposes :func:`add_parser` (registers ``sweep`` with ``func=run``)
and :func:`run`.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Optional, TextIO

from ..cliutil import CommandError, UsageError, check_input_file, check_output_dir, positive_int

if TYPE_CHECKING:
    from .config import SweepConfig

__all__ = ["add_parser", "run"]


def add_parser(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]"
               ) -> argparse.ArgumentParser:
    """Register ``sweep`` on an ``argparse`` sub-parsers object (``func=run``)."""
    p = subparsers.add_parser(
        "sweep", help="parameter sweeps / Monte-Carlo studies (Dask)",
        description="Run an experiment over a grid of parameters x seeds on a Dask cluster "
                    "(or a process pool), resumable; or write the report of a results "
                    "directory.")
    p.add_argument("config", nargs="?", help="the sweep file (TOML)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="results directory (default: <sweep file stem>-results)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786; default: a "
                        "local cluster started for the sweep)")
    p.add_argument("--backend", choices=("auto", "dask", "processes", "inprocess"),
                   default="auto", help="auto (default): dask if installed, else processes")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="local workers (default: the number of cores)")
    p.add_argument("--batch-size", type=positive_int, default=None, metavar="N",
                   help="runs per task (default: about 8 tasks per worker, at most 64 runs)")
    p.add_argument("--seeds", type=positive_int, default=None, metavar="N",
                   help="run N seeds per grid point instead of the file's 'seeds' (a "
                        "quick trial of a long sweep; default: the file's)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the runs recorded as failed")
    p.add_argument("--dry-run", action="store_true",
                   help="validate the sweep and print what would run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write DIR/report/report.md and plots from a results directory")
    p.add_argument("--no-plots", action="store_true", help="report without plots")
    p.set_defaults(func=run)
    return p


def _load(path: str, seeds: Optional[int]) -> "SweepConfig":
    """The sweep file, with ``seeds = N`` when ``seeds`` is given."""
    from .config import SweepConfigError, _toml_loads, from_dict, load

    if seeds is None:
        return load(path)
    try:
        with open(path, encoding="utf-8") as f:
            data = _toml_loads(f.read(), path)
    except OSError as exc:
        raise SweepConfigError(f"{path}: {exc.strerror or exc}") from exc
    data["seeds"] = seeds
    return from_dict(data, default_name=Path(path).stem)


def run(args: argparse.Namespace, *, stdout: Optional[TextIO] = None,
        stderr: Optional[TextIO] = None) -> int:
    """Execute ``pybuzz sweep ...``; returns the exit status."""
    out = stdout if stdout is not None else sys.stdout
    err = stderr if stderr is not None else sys.stderr
    from .config import SweepConfigError

    if args.report is not None:
        if args.config is not None:
            err.write("pybuzz sweep: give either a sweep file or --report DIR, not both\n")
            return 2
        from .report import write_report

        try:
            path = write_report(args.report, plots=not args.no_plots)
        except (FileNotFoundError, KeyError, RuntimeError, ValueError) as exc:
            err.write(f"pybuzz sweep: {exc}\n")
            return 1
        out.write(f"{path}\n")
        return 0
    if args.config is None:
        err.write("pybuzz sweep: a sweep file (or --report DIR) is required\n")
        return 2
    if args.workers is not None and args.workers < 1:
        err.write("pybuzz sweep: --workers must be >= 1\n")
        return 2
    if args.batch_size is not None and args.batch_size < 1:
        err.write("pybuzz sweep: --batch-size must be >= 1\n")
        return 2
    try:
        check_input_file(args.config)
    except CommandError as exc:
        err.write(f"pybuzz sweep: {exc}\n")
        return 1
    try:
        cfg = _load(args.config, getattr(args, "seeds", None))
    except SweepConfigError as exc:
        text = str(exc)
        if not text.startswith(f"{args.config}: "):
            text = f"{args.config}: {text}"
        err.write(f"pybuzz sweep: {text}\n")
        return 2
    outdir = Path(args.out) if args.out else Path(f"{Path(args.config).stem}-results")
    try:
        check_output_dir(str(outdir), "--out")
    except UsageError as exc:
        err.write(f"pybuzz sweep: {exc}\n")
        return 2
    if args.dry_run:
        out.write(f"{cfg.name}: experiment {cfg.experiment!r}, {len(cfg.points)} grid points x "
                  f"{len(cfg.seeds)} seeds = {cfg.n_runs} runs -> {outdir}\n")
        for k, v in cfg.grid:
            out.write(f"  {k}: {', '.join(repr(x) for x in v)}\n")
        return 0
    from .runner import sweep

    try:
        res = sweep(cfg, out=outdir, scheduler=args.scheduler, workers=args.workers,
                    backend="dask" if args.scheduler else args.backend,
                    batch_size=args.batch_size, progress=not args.no_progress,
                    retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        err.write(f"pybuzz sweep: interrupted; rerun the same command to resume ({outdir})\n")
        return 1
    except (SweepConfigError, RuntimeError, OSError, ValueError) as exc:
        err.write(f"pybuzz sweep: {exc}\n")
        return 2 if isinstance(exc, SweepConfigError) else 1
    where = f" on {res.backend}" if res.executed else ""
    out.write(f"{res.total} runs ({res.skipped} already done, {res.executed} run now{where}): "
              f"{res.ok} ok, {res.failed} failed, {res.lost} lost in "
              f"{res.wall_time:.1f} s -> {res.results_path}\n")
    return 0
