"""The controlled 2 x 3 design (pybuzz.experiments.fabric.factorial): common
seeds across cells, the CSV/markdown/plot outputs, the paired differences,
the CLI's ``--design factorial``."""
from __future__ import annotations

import argparse
import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from pybuzz.experiments.cli import add_parser, run
from pybuzz.experiments.fabric.config import FlightConfig
from pybuzz.experiments.fabric.factorial import (FACTORIAL_CONTROLLERS, FactorialResult,
                                                 factorial_plan, paired_differences,
                                                 run_factorial, t_interval, write_factorial)

SHORT = dict(takeoff_duration=2.0, hover_duration=0.3, settle=1.5, tail=0.0, station="direct")

pytestmark = [pytest.mark.slow]


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_parser(p.add_subparsers(dest="command"))
    return p.parse_args(list(argv))


def test_plan_uses_common_seeds() -> None:
    plan = factorial_plan(3, seed=7)
    assert len(plan) == 18
    cells = {}
    for (fabric, ctrl), cfg, s in plan:
        assert cfg.fabric == fabric and cfg.controller == ctrl
        cells.setdefault((fabric, ctrl), []).append(s)
    assert sorted(cells) == sorted((f, c) for f in (True, False) for c in FACTORIAL_CONTROLLERS)
    seeds = list(cells.values())
    assert all(s == seeds[0] for s in seeds) and len(set(seeds[0])) == 3
    assert [s for _, _, s in factorial_plan(3, seed=8)][:3] != seeds[0]


def test_t_interval() -> None:
    iv = t_interval([1.0, 2.0, 3.0])
    # t(0.975, 2) = 4.303; s = 1, n = 3
    assert iv.mean == 2.0 and iv.high - iv.mean == pytest.approx(4.303 / math.sqrt(3), rel=1e-3)
    assert iv.excludes_zero is False
    assert t_interval([1.0, 1.1, 0.9, 1.05]).excludes_zero
    assert math.isnan(t_interval([0.5]).low)


@pytest.fixture(scope="module")
def small() -> FactorialResult:
    return run_factorial(2, seed=3, base=FlightConfig(**SHORT), progress=False)


def test_factorial_outputs(tmp_path: Path, small: FactorialResult) -> None:
    paths = write_factorial(small, tmp_path)
    assert sorted(paths) == ["factorial.csv", "factorial.md", "plots/factorial.png"]
    rows = list(csv.DictReader(open(tmp_path / "factorial.csv", encoding="utf-8")))
    assert len(rows) == 12
    assert list(rows[0]) == ["fabric", "controller", "seed", "rho_x", "rho_y", "rho",
                             "min_separation", "thrust_limited"]
    for r in rows:
        assert r["fabric"] in ("0", "1") and r["controller"] in FACTORIAL_CONTROLLERS
        assert float(r["rho"]) == pytest.approx(0.5 * (float(r["rho_x"]) + float(r["rho_y"])),
                                                abs=2e-6)
        assert 0.10 < float(r["min_separation"]) < 0.5
    # common seeds: every cell flew the same two seeds, and the no-fabric,
    # no-controller cell is the study's baseline flight
    by_cell = {}
    for r in rows:
        by_cell.setdefault((r["fabric"], r["controller"]), []).append(r["seed"])
    assert len({tuple(v) for v in by_cell.values()}) == 1
    md = (tmp_path / "factorial.md").read_text(encoding="utf-8")
    assert "| with | SD | 2 |" in md and "| without | none | 2 |" in md
    assert "does the fabric couple the robots?" in md and "do SD and LJ differ?" in md
    assert (tmp_path / "plots" / "factorial.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_paired_differences_are_per_seed(small: FactorialResult) -> None:
    diffs = {c: iv for _, c, iv in paired_differences(small)}
    d = small.rho(True, "none") - small.rho(False, "none")
    assert diffs["none: with − without fabric"].mean == pytest.approx(float(d.mean()))
    d = small.rho(True, "spring_damper") - small.rho(True, "lennard_jones")
    assert diffs["SD − LJ, with fabric"].mean == pytest.approx(float(d.mean()))
    # the same seed flies the same disturbances: without fabric nor controller
    # the robots are independent, so their correlation is near 0 on average
    assert abs(float(np.mean(small.rho(False, "none")))) < 0.5


def test_cli_factorial(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    d = tmp_path / "f"
    code = run(_parse("experiment", "fabric", "--design", "factorial", "--flights", "1",
                      "--station", "direct", "--no-plots", "--no-progress", "--out", str(d)),
               stdout=out, stderr=err)
    assert code == 0, err.getvalue()
    text = out.getvalue()
    assert text.startswith("# Fabric x controller: 1 flights per cell")
    assert text.endswith(f"6 flights in {text.split('6 flights in ')[1].split(' s;')[0]} s; "
                         f"2 files in {d}\n")
    assert sorted(p.name for p in d.iterdir()) == ["factorial.csv", "factorial.md"]
