"""``pybuzz sweep`` on the command line and ``--report``."""
from __future__ import annotations

import argparse
import io
from pathlib import Path
from typing import List, Tuple

import numpy as np
import pytest

from pybuzz.sweep import cli
from pybuzz.sweep.report import bootstrap_interval, t_interval

from sweep_helpers import SHORT_FLIGHT

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sweep_controllers.toml"


def run_cli(argv: List[str]) -> Tuple[int, str, str]:
    ap = argparse.ArgumentParser()
    cli.add_parser(ap.add_subparsers())
    args = ap.parse_args(["sweep", *argv])
    out, err = io.StringIO(), io.StringIO()
    return args.func(args, stdout=out, stderr=err), out.getvalue(), err.getvalue()


def test_intervals() -> None:
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    m, lo, hi = t_interval(x)
    # t(0.975, 4) = 2.7764451; s = sqrt(2.5)
    assert m == 3.0
    assert hi - m == pytest.approx(2.7764451 * np.sqrt(2.5) / np.sqrt(5), rel=1e-6)
    assert m - lo == pytest.approx(hi - m)
    blo, bhi = bootstrap_interval(x)
    assert 1.0 < blo < 3.0 < bhi < 5.0
    assert bootstrap_interval(x) == (blo, bhi)             # seeded
    assert np.isnan(t_interval(np.array([2.0]))[1])
    assert t_interval(np.array([np.nan, 1.0, 3.0]))[0] == 2.0


def test_cli_usage_and_validation_errors(tmp_path: Path) -> None:
    assert run_cli([]) == (2, "", "pybuzz sweep: a sweep file (or --report DIR) is required\n")
    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "fabric"\nseeds = 2\n[grid]\nkp = [0.5, 1.0]\n')
    assert run_cli([str(bad)]) == (
        2, "", f"pybuzz sweep: {bad}: grid.kp: not a field of FlightConfig (experiment 'fabric') "
               "(did you mean 'k'?)\n")
    assert not (tmp_path / "bad-results").exists()          # nothing ran
    assert run_cli([str(bad), "--report", str(tmp_path)])[0] == 2
    assert run_cli(["--report", str(tmp_path / "none")]) == (
        1, "", f"pybuzz sweep: {tmp_path / 'none'}: no sweep.json (not a sweep results "
               "directory)\n")
    with pytest.raises(SystemExit):                          # refused by the parser
        run_cli([str(bad), "--workers", "0"])


def test_example_sweep_file_is_valid() -> None:
    code, out, err = run_cli([str(EXAMPLE), "--dry-run", "--out", "x"])
    assert (code, err) == (0, "")
    assert out.splitlines()[0] == ("controllers: experiment 'fabric', 18 grid points x 200 "
                                   "seeds = 3600 runs -> x")


def test_sweep_then_report(tmp_path: Path) -> None:
    toml = tmp_path / "study.toml"
    toml.write_text('experiment = "fabric"\nseeds = 1\nname = "study"\n[base]\n'
                    + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in SHORT_FLIGHT.items())
                    + '[grid]\ncontroller = ["spring_damper", "lennard_jones"]\n'
                      'gain = [20.0, 30.0]\nradius = [0.2, 0.25]\n')
    out = tmp_path / "res"
    code, text, err = run_cli([str(toml), "--out", str(out), "--backend", "processes",
                               "--workers", "2", "--no-progress"])
    assert (code, err) == (0, "")
    assert text.startswith("8 runs (0 already done, 8 run now on processes): 8 ok, "
                           "0 failed, 0 lost in ")
    code, text, err = run_cli([str(toml), "--out", str(out), "--no-progress",
                               "--backend", "processes"])
    assert text.startswith("8 runs (8 already done, 0 run now): 8 ok, 0 failed, 0 lost in ")
    code, text, err = run_cli(["--report", str(out)])
    assert (code, text, err) == (0, f"{out / 'report' / 'report.md'}\n", "")
    md = (out / "report" / "report.md").read_text().splitlines()
    assert md[0] == "# Sweep report: study"
    assert md[2] == ("Experiment `fabric`; 1 seed per grid point; axes: `controller` (2), "
                     "`gain` (2), `radius` (2).")
    assert md[4] == "Runs: 8 recorded of 8; 8 ok, 0 failed, 0 lost."
    assert "## `rho` per `controller`" in md
    i = md.index("## `rho` per `controller`")
    assert md[i + 2] == "| controller | n | mean | std | 95 % t-interval | 95 % bootstrap |"
    assert [line.split(" | ")[0] for line in md[i + 4:i + 6]] == ["| lennard_jones",
                                                                   "| spring_damper"]
    assert all(line.split(" | ")[1] == "4" for line in md[i + 4:i + 6])
    assert "### `rho` against `gain`" in md and "### `rho` against `radius`" in md
    assert "| controller | n | separation < 10 cm | thrust limit hit |" in md
    files = sorted(p.name for p in (out / "report").iterdir())
    assert files == ["heatmap_gain_radius_lennard_jones.png",
                     "heatmap_gain_radius_spring_damper.png", "metric_by_group.png",
                     "metric_vs_gain.png", "metric_vs_radius.png", "min_separation.png",
                     "report.md", "violations.png"]
    for name in files:
        if name.endswith(".png"):
            assert f"]({name})" in "\n".join(md)
            assert (out / "report" / name).read_bytes()[:4] == b"\x89PNG"


def test_report_lists_failures(tmp_path: Path) -> None:
    from pybuzz.sweep import sweep, write_report

    sweep({"experiment": "toy", "seeds": [2, 3, 4], "grid": {"fail_mod": [2]}},
          out=tmp_path / "r", backend="inprocess", progress=False)
    md = write_report(tmp_path / "r", plots=False).read_text().splitlines()
    assert md[4] == "Runs: 3 recorded of 3; 1 ok, 2 failed, 0 lost."
    i = md.index("## Failed runs")
    assert md[i + 2:i + 6] == ["| status | error | runs |", "|---|---|---:|",
                               "| failed | RuntimeError: toy run failed for seed 2 | 1 |",
                               "| failed | RuntimeError: toy run failed for seed 4 | 1 |"]
    assert "## Plots" not in md


def test_paired_difference_pairs_by_seed_and_other_axes() -> None:
    from pybuzz.sweep.report import paired_difference
    rng = np.random.default_rng(5)

    def rows_with(offset: float) -> list:
        rows = []
        for seed in range(30):
            for gain in (1.0, 2.0):
                shared = float(rng.normal(0.0, 1.0))     # common random numbers: one seed
                wiggle = 0.01 if (seed + int(gain)) % 2 else -0.01   # mean exactly 0
                rows.append({"status": "ok", "seed": seed, "gain": gain, "controller": "a",
                             "rho": shared + offset})
                rows.append({"status": "ok", "seed": seed, "gain": gain, "controller": "b",
                             "rho": shared + wiggle})
        rows.append({"status": "failed", "seed": 99, "gain": 1.0, "controller": "a", "rho": None})
        return rows

    p = paired_difference(rows_with(0.1), "rho", "controller", ["gain"])
    assert p is not None and (p["first"], p["second"], p["n"]) == ("a", "b", 60)
    assert abs(p["mean"] - 0.1) < 1e-12 and 0.095 < p["t_low"] < 0.1 < p["t_high"] < 0.105
    assert p["differ"]           # although the arms' own spread (sd 1) hides 0.1 entirely
    p0 = paired_difference(rows_with(0.0), "rho", "controller", ["gain"])
    assert abs(p0["mean"]) < 1e-12 and p0["t_low"] < 0 < p0["t_high"] and not p0["differ"]
    one_arm = [r for r in rows_with(0.0) if r["controller"] == "a"]
    assert paired_difference(one_arm, "rho", "controller") is None
