"""The fabric-transport experiment (pybuzz.experiments.fabric): short flights
of the study's protocol through the GroundStation (CommHub + Buzz VMs, cflib
to emulated Crazyflies) over the fabric physics; the table, plots and logs;
the weight limit; the CLI."""
from __future__ import annotations

import argparse
import io
import math
from pathlib import Path

import numpy as np
import pytest

from pybuzz.analysis import load_csv
from pybuzz.experiments.cli import add_parser, run
from pybuzz.experiments.fabric.config import (PAYLOAD_MEASURED, FlightConfig, FlightResult,
                                              PayloadTooHeavy, check_payload, flight_seed)
from pybuzz.experiments.fabric.flight import controller_globals, run_flight
from pybuzz.experiments.fabric.protocol import (ProtocolResult, protocol_flights, run_protocol,
                                                write_outputs)

pytestmark = [pytest.mark.slow]

#: a shorter flight than the protocol's (the window stays the study's 7 s)
SHORT = dict(takeoff_duration=2.0, hover_duration=0.3, settle=1.5, tail=0.0)
SEEDS = [flight_seed(11, i) for i in range(8)]


@pytest.fixture(scope="module")
def flights() -> dict[str, list[FlightResult]]:
    """8 short flights per condition (about 15 s in all).  The same seed gives
    the same disturbances of each Crazyflie in every condition (common
    random numbers), so the conditions can be compared flight by flight."""
    out: dict[str, list[FlightResult]] = {}
    for name, ctrl, fabric in (("none", "none", False), ("sd", "spring_damper", True),
                               ("lj", "lennard_jones", True)):
        cfg = FlightConfig(controller=ctrl, fabric=fabric, **SHORT)
        out[name] = [run_flight(cfg, s) for s in SEEDS]
    return out


def means(results: list[FlightResult]) -> np.ndarray:
    return np.array([r.cooperation.mean for r in results])


def test_no_fabric_is_uncorrelated(flights: dict[str, list[FlightResult]]) -> None:
    m = means(flights["none"])
    assert abs(float(m.mean())) < 0.15, m
    assert all(abs(v) < 0.6 for v in m), m


def test_formation_control_raises_correlation(flights: dict[str, list[FlightResult]]) -> None:
    """The study's contrast (fabric + formation controller vs. neither): the
    controllers raise the correlation, flight by flight, but only a little
    with the critically damped "flown" tuning (measured: +0.06 SD, +0.05 LJ
    over these 8 seeds; the factorial design separates fabric and controller)."""
    none = means(flights["none"])
    for key in ("sd", "lj"):
        m = means(flights[key])
        assert float(m.mean()) > 0.05, (key, m)
        # flight by flight (same disturbances)
        gain = m - none
        assert float(gain.mean()) > 0.02, (key, gain)
        assert int(np.sum(gain > 0)) >= 5, (key, gain)


def test_controllers_agree_within_one_sigma(flights: dict[str, list[FlightResult]]) -> None:
    sd, lj = means(flights["sd"]), means(flights["lj"])
    sigma = max(float(np.std(sd, ddof=1)), float(np.std(lj, ddof=1)))
    assert abs(float(sd.mean()) - float(lj.mean())) < sigma, (sd, lj)


def test_safe_separation_and_thrust(flights: dict[str, list[FlightResult]]) -> None:
    for key, results in flights.items():
        for r in results:
            assert r.min_separation > 0.10, (key, r.seed, r.min_separation)
            assert r.thrust_limited_steps == (0, 0, 0), (key, r.seed)
            assert 0.5 < r.max_thrust_fraction < 0.999, (key, r.seed)
            assert r.scripts_errors == ()


def test_flight_shape(flights: dict[str, list[FlightResult]]) -> None:
    r = flights["sd"][0]
    cfg = r.config
    assert r.robots == ("R0", "R1", "R2")
    assert r.positions.shape == (r.t.size, 3, 3)
    assert r.t[0] == 0.0 and r.t[-1] == pytest.approx(cfg.duration)
    assert r.window_end - r.window_start == pytest.approx(7.0)
    # took off from the platforms to 0.8 m and held it through the window
    assert np.allclose(r.positions[0, :, 2], cfg.platform_height, atol=0.02)
    w = r.positions[r.window_slice()]
    assert np.all(np.abs(w[:, :, 2] - 0.8) < 0.05)
    # constant-velocity translation along +x at the configured speed
    centre = w[:, :, :2].mean(axis=1)
    vx = (centre[-1, 0] - centre[0, 0]) / 7.0
    assert vx == pytest.approx(cfg.speed, rel=0.15)
    assert abs(centre[-1, 1] - centre[0, 1]) < 0.1
    # the formation kept about its rest spacing
    lo, hi = r.spacing_range
    assert 0.7 * cfg.spacing < lo <= hi < 1.3 * cfg.spacing
    assert r.control_steps == round((cfg.duration - cfg.translation_start) * cfg.control_rate)
    assert r.station == "groundstation"


def test_deterministic() -> None:
    cfg = FlightConfig(controller="lennard_jones", **SHORT)
    a, b = run_flight(cfg, 5), run_flight(cfg, 5)
    assert a.same_trajectory(b)
    assert a.cooperation == b.cooperation
    assert a.min_separation == b.min_separation
    c = run_flight(cfg, 6)
    assert not a.same_trajectory(c)


def test_overweight_fabric_refused() -> None:
    heavy = FlightConfig(fabric_mass=0.045)
    with pytest.raises(PayloadTooHeavy) as exc:
        run_flight(heavy, 1)
    assert str(exc.value) == (
        "the fabric (45.0 g) is heavier than the fleet can lift: 3 Crazyflies x "
        "(15.0 g payload - 0.1 g marker) = 44.7 g (a Crazyflie weighs 27 g and lifts 42 g)")
    check_payload(heavy.with_(payload_capacity=PAYLOAD_MEASURED))       # 53.7 g: fine
    check_payload(FlightConfig(fabric=False, controller="none", fabric_mass=1.0))
    check_payload(FlightConfig(fabric_mass=0.0447))                    # exactly the limit
    with pytest.raises(PayloadTooHeavy):
        run_protocol(1, base=FlightConfig(fabric_mass=0.05), progress=False)


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="pybuzz")
    add_parser(p.add_subparsers(dest="command"))
    return p.parse_args(list(argv))


def test_cli_refuses_overweight_fabric(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    code = run(_parse("experiment", "fabric", "--fabric-mass", "0.05", "--out",
                      str(tmp_path / "x")), stdout=out, stderr=err)
    assert code == 2 and out.getvalue() == ""
    assert err.getvalue() == (
        "pybuzz experiment fabric: the fabric (50.0 g) is heavier than the fleet can lift: "
        "3 Crazyflies x (15.0 g payload - 0.1 g marker) = 44.7 g "
        "(a Crazyflie weighs 27 g and lifts 42 g)\n")
    assert not (tmp_path / "x").exists()


def test_protocol_plan() -> None:
    plan = protocol_flights(5, seed=3)
    assert [name for name, _, _ in plan] == (["No Fabric"] + ["Spring-Damper"] * 5
                                             + ["Lennard-Jones"] * 5)
    assert [c.controller for _, c, _ in plan] == ["none"] + ["spring_damper"] * 5 + \
        ["lennard_jones"] * 5
    assert [c.fabric for _, c, _ in plan] == [False] + [True] * 10
    seeds = [s for _, _, s in plan]
    assert len(set(seeds)) == 11 and seeds == [s for _, _, s in protocol_flights(5, seed=3)]
    assert seeds != [s for _, _, s in protocol_flights(5, seed=4)]


def test_controller_globals() -> None:
    g = controller_globals(FlightConfig())
    assert g["l0"] == pytest.approx(0.2 * math.sqrt(3)) and g["sigma"] == g["l0"]
    assert g["w_form"] == 1.0 and g["dt"] == pytest.approx(0.1)
    # the flown tuning: LJ's eps is its own (no damper); the study's: eps = k
    assert 0.5 * g["k"] < g["eps"] < g["k"]
    s = controller_globals(FlightConfig(tuning="study"))
    assert s["eps"] == s["k"] and s["B"] > g["B"]
    assert g["goal_x"] > 10.0 and g["goal_y"] == 0.0 and g["speed"] == 0.2
    assert controller_globals(FlightConfig(controller="none", fabric=False))["w_form"] == 0.0


@pytest.fixture(scope="module")
def short_protocol() -> ProtocolResult:
    """The protocol with one flight per controller, short flights."""
    return run_protocol(1, seed=2, base=FlightConfig(**SHORT), progress=False)


def test_parallel_protocol_is_identical(short_protocol: ProtocolResult) -> None:
    par = run_protocol(1, seed=2, base=FlightConfig(**SHORT), progress=False, jobs=2)
    assert list(par.flights) == list(short_protocol.flights)
    for name, fl in short_protocol.flights.items():
        assert [f.seed for f in par.flights[name]] == [f.seed for f in fl]
        for a, b in zip(par.flights[name], fl):
            assert a.same_trajectory(b) and a.cooperation == b.cooperation


def test_outputs_written_and_loadable(tmp_path: Path, short_protocol: ProtocolResult) -> None:
    res = short_protocol
    paths = write_outputs(res, tmp_path)
    names = sorted(p.relative_to(tmp_path).as_posix() for p in paths.values())
    stems = ["no_fabric_1", "spring_damper_1", "lennard_jones_1"]
    expected = sorted(["table.md", "table.csv", "comparison.md", "summary.json"]
                      + [f"trajectories/{s}.csv" for s in stems]
                      + [f"plots/{s}_{k}.png" for s in stems
                         for k in ("trajectory", "deviation_x", "deviation_y")])
    assert names == expected
    notes = (tmp_path / "comparison.md").read_text(encoding="utf-8")
    assert "## What this emulation shows, and what it cannot" in notes
    for phrase in ("Nothing is fitted to Table I", "velocity setpoint", "One baseline flight",
                   "--design factorial", "--design sensitivity"):
        assert phrase in notes, phrase
    md = (tmp_path / "table.md").read_text()
    assert md.splitlines()[0] == "| Condition | ρ̄x | ρ̄y | (ρ̄x + ρ̄y)/2 |"
    assert [line.split("|")[1].strip() for line in md.splitlines()[2:5]] == [
        "No Fabric", "Spring-Damper", "Lennard-Jones"]
    csv_lines = (tmp_path / "table.csv").read_text().splitlines()
    assert csv_lines[0] == "condition,flight,rho_x,rho_y,rho_mean"
    sd = res.flights["Spring-Damper"][0]
    assert csv_lines[2] == f"Spring-Damper,1,{sd.cooperation.rho_x:.4f},{sd.cooperation.rho_y:.4f}," \
        f"{sd.cooperation.mean:.4f}"
    log = load_csv(tmp_path / "trajectories" / "spring_damper_1.csv")
    assert log.robots == ["R0", "R1", "R2"]
    assert np.allclose(log.positions, sd.positions, atol=1e-6)
    assert np.allclose(log.t, sd.t, atol=1e-6)
    for p in paths.values():
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_direct_station_flies_the_same_protocol() -> None:
    cfg = FlightConfig(controller="spring_damper", station="direct", **SHORT)
    r = run_flight(cfg, SEEDS[0])
    g = run_flight(cfg.with_(station="groundstation"), SEEDS[0])
    assert r.station == "direct" and g.station == "groundstation"
    assert r.t.shape == g.t.shape and r.control_steps == g.control_steps
    assert r.min_separation > 0.10 and r.thrust_limited_steps == (0, 0, 0)
    # same physics, disturbances and controller: the windows' paths agree to a few cm
    w = r.window_slice()
    assert np.max(np.abs(r.positions[w] - g.positions[w])) < 0.05
    with pytest.raises(ValueError, match="unknown station 'radio'"):
        FlightConfig(station="radio")


def test_cli_runs_the_protocol(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    d = tmp_path / "res"
    code = run(_parse("experiment", "fabric", "--flights", "1", "--seed", "4", "--no-plots",
                      "--no-progress", "--out", str(d)), stdout=out, stderr=err)
    assert code == 0, err.getvalue()
    text = out.getvalue()
    assert text.startswith("| Condition | ρ̄x | ρ̄y | (ρ̄x + ρ̄y)/2 |\n|---|---|---|---|\n| No Fabric |")
    assert "| Spring-Damper | " in text and "| Lennard-Jones | " in text
    assert text.endswith(f"0 flight(s) at the thrust limit; 7 files in {d}\n")
    assert text.startswith((d / "table.md").read_text(encoding="utf-8"))
    assert sorted(p.name for p in (d / "trajectories").iterdir()) == [
        "lennard_jones_1.csv", "no_fabric_1.csv", "spring_damper_1.csv"]


def test_cli_missing_scripts(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    code = run(_parse("experiment", "fabric", "--scripts", str(tmp_path), "--out",
                      str(tmp_path / "x")), stdout=out, stderr=err)
    assert code == 2 and out.getvalue() == ""
    assert err.getvalue() == (
        f"pybuzz experiment fabric: {tmp_path}/spring_damper.bzz: controller script not found "
        "(set PYBUZZ_SCRIPTS_DIR to the directory of the Buzz scripts)\n")


def test_explicit_formation_parameters_override_the_tuning() -> None:
    from pybuzz.experiments.fabric.flight import controller_globals
    tuned = controller_globals(FlightConfig())
    g = controller_globals(FlightConfig(k=0.5, B=0.25, eps=0.75, sigma=0.3))
    assert (g["k"], g["B"], g["eps"], g["sigma"]) == (0.5, 0.25, 0.75, 0.3)
    assert {k: v for k, v in g.items() if k not in ("k", "B", "eps", "sigma")} == \
        {k: v for k, v in tuned.items() if k not in ("k", "B", "eps", "sigma")}
    with pytest.raises(ValueError, match="B must be a finite number >= 0"):
        FlightConfig(B=-1.0)
