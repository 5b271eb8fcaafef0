"""The formation loop as flown (pybuzz.experiments.fabric.loop): the model of
one formation mode against a pair flown by the Buzz script on emulated
Crazyflie bodies, the critically damped "flown" tuning, its stability
margin, and why the study's force-model tuning is not that."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.experiments.fabric.config import FlightConfig
from pybuzz.experiments.fabric.flight import controller_globals, flown_loop
from pybuzz.experiments.fabric.loop import (FlownLoop, fly_pair, formation_modes, step_metrics,
                                            tune_flown)

CFG = FlightConfig()


@pytest.fixture(scope="module")
def loop() -> FlownLoop:
    return flown_loop(CFG)


def test_formation_modes() -> None:
    assert formation_modes(2) == (2.0,)
    assert formation_modes(3) == pytest.approx((1.5, 1.5, 3.0))


def test_step_metrics() -> None:
    t = np.linspace(0.0, 10.0, 101)
    assert step_metrics(t, np.exp(-t)) == (0.0, pytest.approx(4.0))
    o, ts = step_metrics(t, np.exp(-t) * np.cos(2.0 * t))
    assert 0.15 < o < 0.35 and 1.5 < ts < 4.5
    assert step_metrics(t, np.ones_like(t))[1] == math.inf


def test_model_is_the_flown_pair(loop: FlownLoop) -> None:
    """The linear model of the pair's mode (lam = 2) reproduces, step for step,
    the distance of two bodies flown by spring_damper.bzz through a CommHub."""
    g = controller_globals(CFG)
    t, e = fly_pair(g["k"], g["B"], offset=0.05, spacing=CFG.spacing, duration=8.0)
    tm, q = loop.step_response(g["k"], g["B"], 2.0, 8.0)
    assert np.allclose(t, tm)
    assert np.max(np.abs(e / 0.05 - q)) < 1e-3


def test_pair_step_response_is_critically_damped(loop: FlownLoop) -> None:
    """Default gain: no overshoot beyond 2 %, and the 2 % settling time the
    tuning computed (within one control period).  Lennard-Jones is linear
    only near sigma (softer when stretched), so its step is 1 cm."""
    g = controller_globals(CFG)
    tu = tune_flown(loop, (1.5, 2.0, 3.0))
    for script, k, b, step in (("spring_damper.bzz", g["k"], g["B"], 0.05),
                               ("lennard_jones.bzz", g["eps"], 0.0, 0.01)):
        t, e = fly_pair(k, b, offset=step, spacing=CFG.spacing, duration=10.0, script=script)
        overshoot, settling = step_metrics(t, e)
        assert overshoot < 0.02, (script, overshoot)
        _, expected = step_metrics(*loop.step_response(k, b, 2.0, 10.0))
        assert abs(settling - expected) <= 0.1 + 1e-9, (script, settling, expected)
        assert 1.0 < settling < 4.0, (script, settling)
    assert max(tu.overshoot) <= 0.01
    # the dominant pole is real: the fastest mode response without oscillation
    assert abs(tu.dominant_pole.imag) < 1e-9


def test_stability_limit_beyond_three_times_the_gain(loop: FlownLoop) -> None:
    g = controller_globals(CFG)
    for lam in formation_modes(3):
        assert loop.stability_limit(g["k"], g["B"], lam) >= 3.0
        assert loop.stability_limit(g["eps"], 0.0, lam) >= 3.0
    # flown at 3x the default gain the pair stays stable (decays, no growth)
    g3 = controller_globals(CFG.with_(gain=3.0 * CFG.gain))
    t, e = fly_pair(g3["k"], g3["B"], offset=0.05, spacing=CFG.spacing, duration=10.0)
    assert np.max(np.abs(e[t > 5.0])) < 0.1 * 0.05
    assert np.min(e) > -0.05


def test_study_tuning_is_not_damped_as_flown(loop: FlownLoop) -> None:
    """The study's closed forms (k, B critical for a force on 27 g), flown as
    velocity setpoints: the triangle's breathing mode (lam = 3) is already
    unstable at the default gain, the pair's at 1.5x -- and the pair flown
    there does not settle: it grows into a limit cycle (bounded by the speed
    and tilt limits) instead of decaying."""
    s = controller_globals(CFG.with_(tuning="study"))
    assert loop.spectral_radius(s["k"], s["B"], 3.0) > 1.0
    assert 1.2 < loop.stability_limit(s["k"], s["B"], 2.0) < 1.5
    t, e = fly_pair(1.5 * s["k"], 1.5 * s["B"], offset=0.05, spacing=CFG.spacing,
                    duration=6.0)
    assert np.max(np.abs(e[t > 3.0])) > 0.5 * 0.05


@pytest.mark.slow
def test_triangle_with_fabric_flies_at_three_times_the_gain() -> None:
    """The whole flight (3 Crazyflies, fabric, air) at 3x the default gain keeps
    its formation: no loss of separation, no thrust limit, spacing within 15 %."""
    from pybuzz.experiments.fabric.flight import run_flight

    short = dict(takeoff_duration=2.0, hover_duration=0.3, settle=1.5, tail=0.0,
                 station="direct")
    for controller in ("spring_damper", "lennard_jones"):
        cfg = FlightConfig(controller=controller, gain=3.0 * CFG.gain, **short)
        r = run_flight(cfg, 21)
        assert r.min_separation > 0.25, (controller, r.min_separation)
        assert not r.thrust_limited and r.scripts_errors == ()
        lo, hi = r.spacing_range
        assert 0.85 * cfg.spacing < lo <= hi < 1.15 * cfg.spacing, (controller, lo, hi)
