"""Running sweeps: determinism across backends, failures, resume, worker loss, no dask."""
from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Any, Dict, List

import pytest

from pybuzz.sweep import SweepConfigError, from_dict, sweep
from pybuzz.sweep.experiments import TRACE_ENV
from pybuzz.sweep.report import read_results
from pybuzz.sweep.runner import compile_cache, compile_cache_stats

from sweep_helpers import SHORT_FLIGHT, canonical_rows


def toy(seeds: int = 4, **grid: Any) -> Dict[str, Any]:
    return {"experiment": "toy", "seeds": seeds,
            "grid": grid or {"a": [1.0, 2.0], "mode": ["sum", "max"]}}


def traced(path: Path) -> List[str]:
    return path.read_text().splitlines() if path.exists() else []


def test_failing_runs_are_recorded_and_the_sweep_goes_on(tmp_path: Path) -> None:
    cfg = from_dict({"experiment": "toy", "seeds": [3, 4, 5, 6, 9], "grid": {"fail_mod": [0, 3]}})
    res = sweep(cfg, out=tmp_path / "r", backend="inprocess", progress=False)
    assert (res.total, res.executed, res.ok, res.failed, res.lost) == (10, 10, 7, 3, 0)
    _, rows = read_results(tmp_path / "r")
    bad = sorted((r["seed"], r["error"]) for r in rows if r["status"] == "failed")
    assert bad == [(3, "RuntimeError: toy run failed for seed 3"),
                   (6, "RuntimeError: toy run failed for seed 6"),
                   (9, "RuntimeError: toy run failed for seed 9")]
    failed = [r for r in rows if r["status"] == "failed"]
    assert all(r["value"] is None and "Traceback" in r["traceback"] for r in failed)
    ok = [r for r in rows if r["status"] == "ok"]
    assert all(isinstance(r["value"], float) and r["error"] is None for r in ok)
    # the compacted file is in the sweep's order: grid point, then seed
    assert [(r["point"], r["seed_index"]) for r in rows] == [(p, i) for p in range(2)
                                                             for i in range(5)]
    assert not (tmp_path / "r" / "parts").exists()
    # a rerun does nothing (failed runs are finished runs) unless asked to retry them
    again = sweep(cfg, out=tmp_path / "r", backend="inprocess", progress=False)
    assert (again.skipped, again.executed, again.failed) == (10, 0, 3)
    retry = sweep(cfg, out=tmp_path / "r", backend="inprocess", progress=False,
                  retry_failed=True)
    assert (retry.skipped, retry.executed, retry.failed) == (7, 3, 3)


def test_resume_runs_only_the_missing_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                           ) -> None:
    trace = tmp_path / "trace.txt"
    monkeypatch.setenv(TRACE_ENV, str(trace))
    cfg = from_dict(toy(seeds=5))            # 4 points x 5 seeds
    seen: List[str] = []

    def interrupt_after_7(row: Dict[str, Any]) -> None:
        seen.append(row["run_id"])
        if len(seen) == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep(cfg, out=tmp_path / "r", backend="inprocess", batch_size=3, progress=False,
              callback=interrupt_after_7)
    first = traced(trace)
    assert len(first) == 9                   # 3 batches of 3 ran, the 7th run stopped it
    _, rows = read_results(tmp_path / "r")
    stored = {r["run_id"] for r in rows}
    assert len(rows) == 9 and set(seen) <= stored
    trace.unlink()
    res = sweep(cfg, out=tmp_path / "r", backend="processes", workers=2, progress=False)
    assert (res.total, res.skipped, res.executed, res.ok) == (20, 9, 11, 20)
    second = traced(trace)

    def line(u: Any) -> str:
        p = dict(u.params)
        return f"{p['a']!r} 0 {p['mode']} {u.seed}"

    assert sorted(second) == sorted(line(u) for u in cfg.units() if u.run_id not in stored)
    _, rows = read_results(tmp_path / "r")
    assert len(rows) == 20 and len({r["run_id"] for r in rows}) == 20
    assert all(r["status"] == "ok" for r in rows)


def test_without_dask_the_process_pool_runs_it(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("dask", "distributed", "pandas", "pyarrow"):
        monkeypatch.setitem(sys.modules, name, None)       # import raises ImportError
    res = sweep(toy(), out=tmp_path / "r", workers=2, progress=False)
    assert res.backend == "processes"
    assert res.results_path.name == "results.csv"
    assert (res.total, res.ok) == (16, 16)
    assert len(res.compiles) == 2                          # two worker processes
    _, rows = read_results(tmp_path / "r")
    ref = sweep(toy(), out=tmp_path / "ref", backend="inprocess", progress=False)
    _, ref_rows = read_results(ref.out)
    assert canonical_rows(rows) == canonical_rows(ref_rows)
    with pytest.raises(RuntimeError, match=r"pip install 'pybuzz\[dist\]'"):
        sweep(toy(), out=tmp_path / "x", backend="dask", progress=False)


def test_each_worker_compiles_a_script_once(tmp_path: Path) -> None:
    cfg = {"experiment": "fabric", "seeds": 3, "base": SHORT_FLIGHT,
           "grid": {"controller": ["spring_damper", "lennard_jones"]}}
    res = sweep(cfg, out=tmp_path / "r", backend="processes", workers=1, batch_size=2,
                progress=False)
    assert res.ok == 6
    # one worker process, 3 batches, 6 flights of 3 VMs: two scripts compiled once each
    assert list(res.compiles.values()) == [2]
    # in-process the cache lives for the sweep only
    import pybuzz.compiler as compiler

    before = compiler.compile_file
    with compile_cache():
        assert compiler.compile_file is not before
        n = compile_cache_stats()["misses"]
    assert compiler.compile_file is before
    assert n >= 0


def test_results_are_identical_in_process_in_a_pool_and_on_a_cluster(
        tmp_path: Path, cluster: Any, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = {"experiment": "fabric", "seeds": 2, "seed": 3, "base": SHORT_FLIGHT,
           "grid": {"controller": ["spring_damper", "lennard_jones"]}}
    inproc = sweep(cfg, out=tmp_path / "a", backend="inprocess", progress=False)
    pool = sweep(cfg, out=tmp_path / "b", backend="processes", workers=2, progress=False)
    # on the cluster through the command line (--scheduler ADDRESS)
    toml = tmp_path / "fabric.toml"
    toml.write_text('experiment = "fabric"\nseeds = 2\nseed = 3\n[base]\n'
                    + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in SHORT_FLIGHT.items())
                    + '[grid]\ncontroller = ["spring_damper", "lennard_jones"]\n')
    from pybuzz.sweep import cli
    import argparse

    ap = argparse.ArgumentParser()
    cli.add_parser(ap.add_subparsers())
    args = ap.parse_args(["sweep", str(toml), "--out", str(tmp_path / "c"), "--scheduler",
                          cluster.scheduler_address, "--no-progress"])
    assert args.func(args) == 0
    assert capsys.readouterr().out.startswith("4 runs (0 already done, 4 run now on dask): "
                                              "4 ok, 0 failed, 0 lost in ")
    rows = [canonical_rows(read_results(d)[1]) for d in (inproc.out, pool.out, tmp_path / "c")]
    assert len(rows[0]) == 4 and all(r["status"] == "ok" for r in rows[0])
    assert rows[0] == rows[1] == rows[2]
    # and the same as calling run_flight directly
    from pybuzz.experiments.fabric import FlightConfig, run_flight

    u = from_dict(cfg).units()[0]
    direct = run_flight(FlightConfig(**dict(u.params)), u.seed)
    r0 = next(r for r in read_results(tmp_path / "c")[1] if r["run_id"] == u.run_id)
    assert r0["rho_x"] == direct.cooperation.rho_x and r0["rho"] == direct.cooperation.mean
    assert r0["min_separation"] == direct.min_separation


def test_a_killed_worker_does_not_lose_or_duplicate_runs(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    distributed = pytest.importorskip("distributed")
    from pybuzz.sweep.runner import worker_env
    import logging

    trace = tmp_path / "trace.txt"
    monkeypatch.setenv(TRACE_ENV, str(trace))
    cfg = from_dict({"experiment": "toy", "seeds": 12,
                     "grid": {"a": [1.0, 2.0], "sleep": [0.05]}})
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", silence_logs=logging.CRITICAL,
                                  env=worker_env()) as lc, distributed.Client(lc) as client:
        pids = client.run(os.getpid)
        killed: List[int] = []

        def kill_one(row: Dict[str, Any]) -> None:
            if not killed and row["worker"] is not None:
                pid = next(iter(pids.values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        res = sweep(cfg, client=client, out=tmp_path / "r", batch_size=2, progress=False,
                    callback=kill_one)
        assert killed
        assert killed[0] not in client.run(os.getpid).values()
    assert (res.total, res.ok, res.failed, res.lost) == (24, 24, 0, 0)
    _, rows = read_results(tmp_path / "r")
    assert sorted(r["run_id"] for r in rows) == sorted(u.run_id for u in cfg.units())
    assert all(r["status"] == "ok" for r in rows)
    # every run executed at least once (some twice: the killed worker's batch)
    assert len(set(traced(trace))) == 24


def test_pybuzz_run_sweep_is_the_function_and_pybuzz_sweep_the_package(tmp_path: Path) -> None:
    import pybuzz.sweep.config  # noqa: F401  (importing a submodule does not shadow anything)

    assert pybuzz.sweep is sys.modules["pybuzz.sweep"] and not callable(pybuzz.sweep)
    res = pybuzz.run_sweep(toy(seeds=1), out=tmp_path / "r", backend="inprocess", progress=False)
    assert res.ok == 4
    with pytest.raises(SweepConfigError, match="missing key 'seeds'"):
        pybuzz.run_sweep({"experiment": "toy"}, out=tmp_path / "x")


def test_out_dir_of_another_experiment_is_refused(tmp_path: Path) -> None:
    sweep(toy(seeds=1), out=tmp_path / "r", backend="inprocess", progress=False)
    cfg = {"experiment": "fabric", "seeds": 1, "base": SHORT_FLIGHT}
    with pytest.raises(SweepConfigError) as ei:
        sweep(cfg, out=tmp_path / "r", backend="inprocess", progress=False)
    assert str(ei.value) == f"{tmp_path / 'r'} holds results of experiment 'toy', not 'fabric'"


def test_process_pool_survives_a_dead_worker(tmp_path: Path) -> None:
    marker = tmp_path / "crashed"
    cfg = {"experiment": "toy", "seeds": 6, "grid": {"crash": [str(marker)], "a": [1.0, 3.0]}}
    res = sweep(cfg, out=tmp_path / "r", backend="processes", workers=2, batch_size=2,
                progress=False)
    assert marker.exists()                      # a worker process did die
    assert (res.total, res.ok, res.failed, res.lost) == (12, 12, 0, 0)
    _, rows = read_results(tmp_path / "r")
    assert len({r["run_id"] for r in rows}) == 12


def test_runs_of_a_worker_that_always_dies_are_lost_then_retried(tmp_path: Path) -> None:
    cfg = {"experiment": "toy", "seeds": [1, 2], "grid": {"crash": ["always"]}}
    res = sweep(cfg, out=tmp_path / "r", backend="processes", workers=1, batch_size=2,
                batch_retries=1, progress=False)
    assert (res.total, res.ok, res.lost) == (2, 0, 2)
    _, rows = read_results(tmp_path / "r")
    assert {r["error"] for r in rows} == {
        "worker lost: BrokenProcessPool: A process in the process pool was terminated "
        "abruptly while the future was running or pending."}
    again = sweep(cfg, out=tmp_path / "r", backend="processes", workers=1, batch_size=2,
                  batch_retries=0, progress=False)
    assert (again.skipped, again.executed, again.lost) == (0, 2, 2)


def test_large_sweeps_are_batched(tmp_path: Path) -> None:
    from pybuzz.sweep.runner import _auto_batch

    assert [_auto_batch(n, 2) for n in (0, 1, 16, 17, 200, 10_000)] == [1, 1, 1, 2, 13, 64]
    res = sweep(toy(seeds=500), out=tmp_path / "r", backend="processes", workers=2,
                progress=False)
    assert (res.total, res.ok, res.batch_size) == (2000, 2000, 64)
    _, rows = read_results(tmp_path / "r")
    assert len(rows) == 2000


def test_a_changed_grid_reuses_the_finished_runs(tmp_path: Path) -> None:
    first = sweep(toy(seeds=2, a=[1.0, 2.0]), out=tmp_path / "r", backend="inprocess",
                  progress=False)
    assert first.executed == 4
    grown = sweep(toy(seeds=3, a=[2.0, 3.0]), out=tmp_path / "r", backend="inprocess",
                  progress=False)
    # a=2.0 with the first 2 seeds is already there
    assert (grown.total, grown.skipped, grown.executed) == (6, 2, 4)
    _, rows = read_results(tmp_path / "r")
    assert sorted((r["a"], r["seed_index"]) for r in rows) == [
        (2.0, 0), (2.0, 1), (2.0, 2), (3.0, 0), (3.0, 1), (3.0, 2)]
    _, every = read_results(tmp_path / "r", current_only=False)
    assert len(every) == 8                    # the a=1.0 runs are kept on disk


def test_pool_backend_restarts_a_broken_pool_on_submit() -> None:
    import concurrent.futures as cf
    from pybuzz.sweep.runner import _PoolBackend

    be = _PoolBackend(1)
    try:
        dead = be.submit("toy", [("x", (("crash", "always"),), 1)])
        with pytest.raises(cf.process.BrokenProcessPool):
            dead.result(timeout=30)
        # the pool is broken and nobody has called recover(): submit restarts it
        ok = be.submit("toy", [("y", (("a", 2.0),), 1)])
        assert [r["status"] for r in ok.result(timeout=30)["rows"]] == ["ok"]
    finally:
        be.close()
