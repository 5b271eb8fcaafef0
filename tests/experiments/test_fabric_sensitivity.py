"""One-at-a-time sensitivity (pybuzz.experiments.fabric.sensitivity): the
shipped plan, plan checks, a tiny run, its report and plots."""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

from pybuzz.experiments.fabric.sensitivity import (DEFAULT_PLAN, load_plan, plan_from_dict,
                                                   run_sensitivity, write_sensitivity)

ROOT = Path(__file__).resolve().parents[2]
SHORT = {"takeoff_duration": 2.0, "hover_duration": 0.3, "settle": 1.5, "tail": 0.0,
         "station": "direct"}

pytestmark = [pytest.mark.slow]


def test_shipped_plan_is_the_default() -> None:
    if sys.version_info >= (3, 11):
        import tomllib
    else:                                   # pragma: no cover
        import tomli as tomllib
    with open(ROOT / "examples" / "fabric_sensitivity.toml", "rb") as f:
        data = tomllib.load(f)
    assert data == DEFAULT_PLAN
    plan = load_plan(ROOT / "examples" / "fabric_sensitivity.toml")
    assert [f.name for f in plan.factors] == ["gain", "wind_scale", "fabric_mass", "k_p_source",
                                              "tuning", "downwash", "air_on_uavs"]
    kp = plan.factors[3]
    cfg = plan.config("spring_damper", kp, "measured")
    assert cfg.tuning == "study" and cfg.k_p_source == "measured" and cfg.station == "direct"
    # every factor varies alone: the other fields stay at their defaults
    g = plan.config("lennard_jones", plan.factors[0], 90.0)
    assert g.gain == 90.0 and g.tuning == "flown" and g.downwash == 0.25


def test_plan_errors() -> None:
    with pytest.raises(ValueError, match="factors.gian: not a FlightConfig field"):
        plan_from_dict({"factors": {"gian": [1.0]}})
    with pytest.raises(ValueError, match="unknown key"):
        plan_from_dict({"factor": {}})
    with pytest.raises(ValueError, match="non-empty list"):
        plan_from_dict({"factors": {"gain": []}})
    with pytest.raises(ValueError, match="heavier than the fleet"):
        plan_from_dict({"factors": {"fabric_mass": [0.02, 0.08]}})


def test_small_run_report_and_plots(tmp_path: Path) -> None:
    plan = plan_from_dict({"seeds": 2, "controllers": ["spring_damper"], "base": SHORT,
                           "factors": {"gain": [30.0, 60.0], "air_on_uavs": [False, True]}})
    res = run_sensitivity(plan, progress=False)
    # the base configuration (gain 30, air on the UAVs) is shared: flown once
    assert res.flown == 2 * 3
    a = res.flights[("spring_damper", "gain", 30.0)]
    b = res.flights[("spring_damper", "air_on_uavs", True)]
    assert [x.seed for x in a] == [x.seed for x in b] and a[0] is b[0]
    paths = write_sensitivity(res, tmp_path)
    assert sorted(paths) == ["plots/sensitivity_air_on_uavs.png", "plots/sensitivity_gain.png",
                             "sensitivity.csv", "sensitivity.md"]
    rows = list(csv.DictReader(open(tmp_path / "sensitivity.csv", encoding="utf-8")))
    assert len(rows) == 8 and {r["level"] for r in rows} == {"30", "60", "off", "on"}
    md = (tmp_path / "sensitivity.md").read_text(encoding="utf-8")
    assert "## gain" in md and "| 60 | SD |" in md and "goes unstable at" in md
    for p in paths.values():
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_sensitivity(tmp_path: Path) -> None:
    import argparse
    import io

    from pybuzz.experiments.cli import add_parser, run

    plan = tmp_path / "plan.toml"
    plan.write_text('seeds = 3\ncontrollers = ["lennard_jones"]\n[base]\n'
                    + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in SHORT.items())
                    + "[factors]\nwind_scale = [0.0]\n", encoding="utf-8")
    p = argparse.ArgumentParser()
    add_parser(p.add_subparsers(dest="command"))
    out, err = io.StringIO(), io.StringIO()
    args = p.parse_args(["experiment", "fabric", "--design", "sensitivity", "--plan", str(plan),
                         "--flights", "1", "--no-plots", "--no-progress", "--out",
                         str(tmp_path / "s")])
    assert run(args, stdout=out, stderr=err) == 0, err.getvalue()
    text = out.getvalue()
    assert "1 seeds per level" in text and "## wind_scale" in text and "| 0 | LJ |" in text
    assert text.endswith(f"2 files in {tmp_path / 's'}\n")
    bad = p.parse_args(["experiment", "fabric", "--design", "sensitivity", "--plan",
                        str(tmp_path / "missing.toml")])
    assert run(bad, stdout=io.StringIO(), stderr=err) == 2
    assert "missing.toml" in err.getvalue()
