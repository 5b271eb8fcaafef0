"""Run a sweep: grid x seeds -> batches -> dask.distributed (or a process pool).

:func:`sweep` expands the sweep into work units (one per grid point and
seed), drops those already in the output directory (resume), groups the rest
into batches and keeps a bounded number of batches in flight on

* ``"dask"`` -- a :class:`distributed.Client`: the one given, one connected
  to ``scheduler``, or an embedded :class:`distributed.LocalCluster` with one
  single-threaded worker process per core (the default when dask is
  installed);
* ``"processes"`` -- a :class:`concurrent.futures.ProcessPoolExecutor` with
  the same semantics (the default without dask);
* ``"inprocess"`` -- one after the other in this process (debugging, tests).

A run that raises is recorded (``status = "failed"``, ``error``) and the
sweep goes on.  A batch whose worker dies is resubmitted (dask also
reschedules it by itself); after ``batch_retries`` attempts its runs are
recorded as ``lost`` and run again by the next resume.  Finished runs stream
into part files (:mod:`.store`) at most every ``flush_interval`` seconds and
are compacted into one file at the end, also when the sweep is interrupted.

Each worker process compiles a Buzz script once: :func:`run_batch` installs a
per-process cache in front of :func:`pybuzz.compiler.compile_file` (keyed by
the file's path, size and modification time).
"""
from __future__ import annotations

import asyncio
import collections
import concurrent.futures as cf
import contextlib
import json
import logging
import math
import os
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Deque, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

from . import experiments as _experiments
from .config import SweepConfig, SweepConfigError, WorkUnit, canonical, from_dict, load
from .store import ResultStore

__all__ = ["sweep", "SweepResult", "run_batch", "compile_cache_stats", "compile_cache"]

logger = logging.getLogger(__name__)

PathLike = Union[str, "os.PathLike[str]"]
Payload = Tuple[str, Tuple[Tuple[str, Any], ...], int]

# ------------------------------------------------------------ per-process bytecode cache
_CACHE: Dict[Any, bytes] = {}
_STATS = {"hits": 0, "misses": 0}


def compile_cache_stats() -> Dict[str, int]:
    """``{"hits", "misses"}`` of this process's compile cache (misses = compilations)."""
    return dict(_STATS)


def _cached_compile_file(original: Callable[..., bytes]) -> Callable[..., bytes]:
    def compile_file(path: Any, include_path: Any = None) -> bytes:
        try:
            real = os.path.realpath(os.fspath(path))
            st = os.stat(real)
        except (OSError, TypeError):
            return original(path, include_path)
        key = (real, st.st_mtime_ns, st.st_size, repr(include_path))
        data = _CACHE.get(key)
        if data is None:
            _STATS["misses"] += 1
            data = original(path, include_path)
            _CACHE[key] = data
        else:
            _STATS["hits"] += 1
        return data

    compile_file.__wrapped__ = original  # type: ignore[attr-defined]
    compile_file.__doc__ = original.__doc__
    compile_file._sweep_cache = True  # type: ignore[attr-defined]
    return compile_file


def _install_compile_cache() -> Optional[Callable[..., bytes]]:
    """Put the cache in front of ``pybuzz.compiler.compile_file``; returns the
    original function, or None if the cache was already installed."""
    from .. import compiler

    current = compiler.compile_file
    if getattr(current, "_sweep_cache", False):
        return None
    compiler.compile_file = _cached_compile_file(current)  # type: ignore[assignment]
    return current


@contextlib.contextmanager
def compile_cache() -> Iterator[None]:
    """The compile cache for the duration of a ``with`` block (this process)."""
    original = _install_compile_cache()
    try:
        yield
    finally:
        if original is not None:
            from .. import compiler

            compiler.compile_file = original  # type: ignore[assignment]


# ------------------------------------------------------------ the worker side
def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_batch(experiment: str, payload: Sequence[Payload]) -> Dict[str, Any]:
    """Run a batch of ``(run_id, params, seed)`` on a worker.

    Returns ``{"worker", "compiles", "rows"}``; each row has ``run_id``,
    ``status``, ``error``, ``traceback``, ``wall_time`` and the metrics.
    Exceptions of a run are caught and recorded; nothing else is.
    """
    _install_compile_cache()
    exp = _experiments.get(experiment)
    rows: List[Dict[str, Any]] = []
    for run_id, params, seed in payload:
        t0 = time.perf_counter()
        row: Dict[str, Any] = {"run_id": run_id, "status": "ok", "error": None,
                               "traceback": None}
        try:
            config = exp.config_class(**dict(params))
            metrics = exp.metrics(exp.run(config, seed))
            for k in exp.metric_types:
                row[k] = metrics.get(k)
        except Exception as exc:       # a failing run is a result, not a sweep failure
            row["status"] = "failed"
            row["error"] = f"{type(exc).__name__}: {exc}"
            row["traceback"] = traceback.format_exc()
            logger.debug("run %s failed: %s", run_id, row["error"])
        row["wall_time"] = time.perf_counter() - t0
        rows.append(row)
    return {"worker": _worker_name(), "compiles": _STATS["misses"], "rows": rows}


# ------------------------------------------------------------ backends
class _Backend:
    name = "?"
    slots = 1

    def submit(self, experiment: str, payload: Sequence[Payload]) -> Any:
        raise NotImplementedError

    def next_done(self) -> Any:
        raise NotImplementedError

    def recover(self, future: Any, exc: BaseException) -> None:
        """A batch failed without a result (its worker died)."""

    def cancel(self) -> None:
        pass

    def close(self) -> None:
        pass


class _InlineBackend(_Backend):
    name = "inprocess"

    def __init__(self) -> None:
        self._done: Deque[cf.Future] = collections.deque()

    def submit(self, experiment: str, payload: Sequence[Payload]) -> cf.Future:
        f: cf.Future = cf.Future()
        try:
            with compile_cache():
                f.set_result(run_batch(experiment, payload))
        except BaseException as exc:    # pragma: no cover - run_batch catches run errors
            f.set_exception(exc)
        self._done.append(f)
        return f

    def next_done(self) -> cf.Future:
        return self._done.popleft()


class _PoolBackend(_Backend):
    name = "processes"

    def __init__(self, workers: int) -> None:
        self.slots = workers
        self.pool = cf.ProcessPoolExecutor(max_workers=workers)
        self._inflight: set = set()
        self._ready: Deque[cf.Future] = collections.deque()
        self._pool_of: Dict[cf.Future, cf.ProcessPoolExecutor] = {}

    def _restart(self) -> None:
        logger.warning("a worker process died: restarting the pool")
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = cf.ProcessPoolExecutor(max_workers=self.slots)

    def submit(self, experiment: str, payload: Sequence[Payload]) -> cf.Future:
        try:
            f = self.pool.submit(run_batch, experiment, list(payload))
        except cf.process.BrokenProcessPool:
            # broken since the last result: its futures fail (and are retried) later
            self._restart()
            f = self.pool.submit(run_batch, experiment, list(payload))
        self._inflight.add(f)
        self._pool_of[f] = self.pool
        return f

    def next_done(self) -> cf.Future:
        if not self._ready:
            done, _ = cf.wait(self._inflight, return_when=cf.FIRST_COMPLETED)
            self._ready.extend(done)
            self._inflight -= done
        f = self._ready.popleft()
        return f

    def recover(self, future: Any, exc: BaseException) -> None:
        pool = self._pool_of.pop(future, None)
        if isinstance(exc, cf.process.BrokenProcessPool) and pool is self.pool:
            self._restart()

    def cancel(self) -> None:
        for f in self._inflight:
            f.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _DaskBackend(_Backend):
    name = "dask"

    def __init__(self, client: Any, owned: Sequence[Any] = ()) -> None:
        from distributed import as_completed

        self.client = client
        self.owned = list(owned)
        nthreads = client.nthreads()
        self.slots = max(1, sum(nthreads.values()))
        self._ac = as_completed()
        self._futures: set = set()
        self._attempt = 0

    def submit(self, experiment: str, payload: Sequence[Payload]) -> Any:
        self._attempt += 1
        f = self.client.submit(run_batch, experiment, list(payload), pure=False,
                               key=f"pybuzz-sweep-{payload[0][0]}-{self._attempt}")
        self._futures.add(f)
        self._ac.add(f)
        return f

    def next_done(self) -> Any:
        f = next(self._ac)
        self._futures.discard(f)
        return f

    def cancel(self) -> None:
        if self._futures:
            self.client.cancel(list(self._futures))

    def close(self) -> None:
        for obj in self.owned:          # client, then the cluster we started
            try:
                obj.close()
            except Exception:           # pragma: no cover - best effort at shutdown
                logger.debug("closing %r failed", obj, exc_info=True)


#: the BLAS/OpenMP thread-count variables that dask's nanny sets to 1 in its workers
BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def worker_env() -> Dict[str, str]:
    """Environment for spawned workers: PYTHONPATH (where this pybuzz is imported
    from first), and the BLAS thread counts of this process.  Dask's nanny
    pins them to 1 by default; LAPACK's results depend on the thread count in
    the last bits, which chaotic flights (e.g. at the thrust limit) amplify,
    so a local cluster keeps this process's counts (unset: one per core, the
    libraries' default) to give the same results as in-process runs."""
    here = str(Path(__file__).resolve().parents[2])
    old = os.environ.get("PYTHONPATH", "")
    parts = [here] + [p for p in old.split(os.pathsep) if p and p != here]
    env = {"PYTHONPATH": os.pathsep.join(parts)}
    default = str(os.cpu_count() or 1)
    for name in BLAS_THREAD_VARIABLES:
        env[name] = os.environ.get(name, default)
    return env


def _local_cluster(workers: int) -> Tuple[Any, Any]:
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR,
                           env=worker_env())
    return Client(cluster), cluster


def _dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def _make_backend(backend: str, client: Any, scheduler: Optional[str],
                  workers: Optional[int]) -> _Backend:
    if client is not None:
        if isinstance(client, cf.Executor):
            raise TypeError("client: pass a distributed.Client (or use backend='processes')")
        return _DaskBackend(client)
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError("workers must be >= 1")
    if backend == "auto":
        backend = "dask" if (scheduler is not None or _dask_available()) else "processes"
    if backend == "inprocess":
        return _InlineBackend()
    if backend == "processes":
        return _PoolBackend(n)
    if backend == "dask":
        if not _dask_available():
            raise RuntimeError("the dask backend needs dask.distributed: "
                               "pip install 'pybuzz[dist]'")
        if scheduler is not None:
            from distributed import Client

            c = Client(scheduler)
            return _DaskBackend(c, owned=[c])
        c, cluster = _local_cluster(n)
        return _DaskBackend(c, owned=[c, cluster])
    raise ValueError(f"unknown backend {backend!r} (use auto, dask, processes or inprocess)")


# ------------------------------------------------------------ the driver
@dataclass
class SweepResult:
    """What :func:`sweep` did."""

    out: Path
    results_path: Path
    total: int
    #: runs found finished in ``out`` and not run again / run by this call
    skipped: int
    executed: int
    ok: int
    failed: int
    lost: int
    wall_time: float
    backend: str
    batch_size: int
    #: worker name -> scripts it compiled
    compiles: Dict[str, int] = field(default_factory=dict)
    interrupted: bool = False

    def rows(self) -> List[Dict[str, Any]]:
        """Every recorded run (see :mod:`.store`)."""
        from .report import read_results

        return read_results(self.out)[1]

    def frame(self) -> Any:
        """The results as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.rows())


def _as_config(config: Union[SweepConfig, Mapping[str, Any], PathLike]) -> SweepConfig:
    if isinstance(config, SweepConfig):
        return config
    if isinstance(config, Mapping):
        return from_dict(config)
    return load(config)


def _auto_batch(n_todo: int, slots: int) -> int:
    """About 8 batches per worker slot, 1..64 runs each."""
    return max(1, min(64, math.ceil(n_todo / (slots * 8)))) if n_todo else 1


def _unit_row(u: WorkUnit) -> Dict[str, Any]:
    row: Dict[str, Any] = {"run_id": u.run_id, "config_id": u.config_id, "point": u.point,
                           "seed_index": u.seed_index, "seed": u.seed,
                           "params": json.dumps({k: canonical(v) for k, v in u.params},
                                                sort_keys=True)}
    row.update(dict(u.grid_values))
    return row


def sweep(config: Union[SweepConfig, Mapping[str, Any], PathLike], client: Any = None,
          out: PathLike = "sweep-results", *, scheduler: Optional[str] = None,
          workers: Optional[int] = None, backend: str = "auto",
          batch_size: Optional[int] = None, batch_retries: int = 2,
          progress: bool = True, retry_failed: bool = False,
          callback: Optional[Callable[[Dict[str, Any]], None]] = None,
          fmt: Optional[str] = None, flush_interval: float = 1.0) -> SweepResult:
    """Run (or resume) a sweep; results in ``out`` (see :mod:`.store`).

    ``config``: a :class:`SweepConfig`, a dict as parsed from TOML, or the
    path of a sweep file (validated before anything runs).  ``client``: an
    existing :class:`distributed.Client`; else ``scheduler`` (address) or
    ``backend`` decide (see the module docstring); ``workers`` sizes the
    embedded LocalCluster / process pool (default: the machine's cores).
    ``callback(row)`` is called in this process for every finished run;
    an exception from it stops the sweep (what finished is kept).
    """
    cfg = _as_config(config)
    exp = _experiments.get(cfg.experiment)
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    meta = outdir / "sweep.json"
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("experiment", cfg.experiment) != cfg.experiment:
            raise SweepConfigError(f"{outdir} holds results of experiment "
                                   f"{old.get('experiment')!r}, not {cfg.experiment!r}")
    tmp = meta.with_name(".sweep.json.tmp")
    tmp.write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")
    os.replace(tmp, meta)
    store = ResultStore(outdir, exp.metric_types, cfg.axes, fmt=fmt)
    units = cfg.units()
    done = store.finished(retry_failed=retry_failed)
    todo = [u for u in units if u.run_id not in done]
    by_id = {u.run_id: u for u in units}
    skipped = len(units) - len(todo)
    t_start = time.perf_counter()
    counts = {"ok": 0, "failed": 0, "lost": 0}
    for u in units:
        st = done.get(u.run_id)
        if st in counts:
            counts[st] += 1
    compiles: Dict[str, int] = {}
    buffer: List[Dict[str, Any]] = []
    last_flush = [time.perf_counter()]
    interrupted = False
    executed = 0
    bar = None
    be: Optional[_Backend] = None
    bsize = batch_size or 1

    def flush(force: bool = False) -> None:
        if buffer and (force or time.perf_counter() - last_flush[0] >= flush_interval):
            store.write_part(buffer)
            buffer.clear()
            last_flush[0] = time.perf_counter()

    try:
        if todo:
            if progress and client is None and backend in ("auto", "dask"):
                # starting a cluster and its workers takes seconds: say so
                sys.stderr.write(f"{cfg.name}: starting the workers...\n")
                sys.stderr.flush()
            be = _make_backend(backend, client, scheduler, workers)
            bsize = batch_size or _auto_batch(len(todo), be.slots)
            if bsize < 1:
                raise ValueError("batch_size must be >= 1")
            from tqdm import tqdm

            bar = tqdm(total=len(units), initial=skipped, unit="run", disable=not progress,
                       desc=cfg.name, file=sys.stderr, dynamic_ncols=True)
            bar.set_postfix_str(f"{be.slots} workers on {be.name}, waiting for the first "
                                "results (the workers import and compile first)")
            batches: Deque[Tuple[List[WorkUnit], int]] = collections.deque(
                (todo[i:i + bsize], 0) for i in range(0, len(todo), bsize))
            inflight: Dict[Any, Tuple[List[WorkUnit], int]] = {}
            # a few batches queued per slot keep the workers busy; not more, so
            # that a 10k-run sweep does not flood the scheduler
            max_inflight = 1 if isinstance(be, _InlineBackend) else be.slots * 2
            logger.info("%s: %d runs to do (%d done) in batches of %d on %s (%d slots)",
                        cfg.name, len(todo), skipped, bsize, be.name, be.slots)
            while batches or inflight:
                while batches and len(inflight) < max_inflight:
                    b, attempt = batches.popleft()
                    payload = [(u.run_id, u.params, u.seed) for u in b]
                    inflight[be.submit(cfg.experiment, payload)] = (b, attempt)
                fut = be.next_done()
                b, attempt = inflight.pop(fut)
                try:
                    res = fut.result()
                except (Exception, asyncio.CancelledError) as exc:   # worker / scheduler loss
                    be.recover(fut, exc)
                    if attempt < batch_retries:
                        logger.warning("batch of %d runs failed (%s: %s): resubmitting",
                                       len(b), type(exc).__name__, exc)
                        batches.appendleft((b, attempt + 1))
                        continue
                    res = {"worker": None, "compiles": None, "rows": [
                        {"run_id": u.run_id, "status": "lost",
                         "error": f"worker lost: {type(exc).__name__}: {exc}",
                         "traceback": None, "wall_time": None} for u in b]}
                if res["worker"] is not None:
                    compiles[res["worker"]] = max(compiles.get(res["worker"], 0), res["compiles"])
                rows = []
                for r in res["rows"]:
                    row = _unit_row(by_id[r["run_id"]])
                    row.update(r)
                    row["worker"] = res["worker"]
                    rows.append(row)
                    counts[row["status"]] += 1
                buffer.extend(rows)             # kept even if a callback stops the sweep
                executed += len(rows)
                bar.set_postfix(done=counts["ok"], failed=counts["failed"] + counts["lost"],
                                remaining=len(units) - bar.n - len(rows), refresh=False)
                bar.update(len(rows))
                flush()
                if callback is not None:
                    for row in rows:
                        callback(row)
    except BaseException:
        interrupted = True
        raise
    finally:
        if be is not None:
            if interrupted:
                be.cancel()
            be.close()
        if bar is not None:
            bar.close()
        flush(force=True)
        results_path = store.compact(order=[u.run_id for u in units])
    result = SweepResult(out=outdir, results_path=results_path, total=len(units),
                         skipped=skipped, executed=executed, ok=counts["ok"],
                         failed=counts["failed"], lost=counts["lost"],
                         wall_time=time.perf_counter() - t_start,
                         backend=be.name if be is not None else "none", batch_size=bsize,
                         compiles=compiles, interrupted=interrupted)
    logger.info("%s: %d runs (%d now, %d failed, %d lost) in %.1f s", cfg.name, result.total,
                executed, result.failed, result.lost, result.wall_time)
    return result
