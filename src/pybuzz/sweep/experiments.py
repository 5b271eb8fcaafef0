"""The experiments a sweep can run: name -> configuration class, run function, metrics.

An :class:`Experiment` ties together

* ``config_class`` -- a frozen dataclass; the sweep's ``[base]`` and
  ``[grid]`` keys must be its fields;
* ``run(config, seed)`` -- a pure function of ``(config, seed)``;
* ``metrics(result)`` -- the result as a flat ``{name: float | int | bool}``
  dict whose keys and types are declared in ``metric_types``;
* an optional ``validate(config)`` run on every grid point *before* anything
  runs (the fabric experiment checks the payload there).

Built in: ``"fabric"`` (:func:`pybuzz.experiments.fabric.run_flight`) and
``"toy"``, a fast deterministic experiment for tests and benchmarks.
:func:`register` adds more; the module defining them must be importable on
every worker (the workers look experiments up by name).
"""
from __future__ import annotations

import importlib
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Mapping, Optional, Tuple

__all__ = ["Experiment", "ToyConfig", "register", "get", "names", "run_toy", "TRACE_ENV"]

#: metric type names used in :attr:`Experiment.metric_types`
METRIC_TYPES = ("float", "int", "bool")


@dataclass(frozen=True)
class Experiment:
    """One kind of run that a sweep can expand over a grid and seeds."""

    name: str
    config_class: type
    run: Callable[[Any, int], Any]
    metrics: Callable[[Any], Dict[str, Any]]
    #: metric name -> "float" | "int" | "bool" (the columns of the results file)
    metric_types: Mapping[str, str]
    validate: Optional[Callable[[Any], None]] = None
    #: the report: the main metric, and named violations (a metric column that
    #: is true, or a float metric below a threshold)
    report_metric: str = ""
    violations: Tuple[Tuple[str, str, Optional[float]], ...] = field(default=())

    def __post_init__(self) -> None:
        for k, t in self.metric_types.items():
            if t not in METRIC_TYPES:
                raise ValueError(f"metric {k!r}: type {t!r} is not one of {METRIC_TYPES}")


_REGISTRY: Dict[str, Any] = {}


def register(experiment: Experiment) -> None:
    """Add (or replace) an experiment under ``experiment.name``."""
    _REGISTRY[experiment.name] = experiment


def names() -> Tuple[str, ...]:
    """Registered experiment names (the built-ins included)."""
    return tuple(sorted(set(_REGISTRY) | set(_BUILTIN)))


def get(name: str) -> Experiment:
    """The experiment called ``name``; ``KeyError`` naming the known ones."""
    exp = _REGISTRY.get(name)
    if exp is None and name in _BUILTIN:
        module, attr = _BUILTIN[name]
        exp = getattr(importlib.import_module(module), attr)()
        _REGISTRY[name] = exp
    if exp is None:
        raise KeyError(f"unknown experiment {name!r} (known: {', '.join(names())})")
    return exp


# ---------------------------------------------------------------- fabric
def _fabric_metrics(result: Any) -> Dict[str, Any]:
    coop = result.cooperation
    return {
        "rho_x": float(coop.rho_x),
        "rho_y": float(coop.rho_y),
        "rho": float(coop.mean),
        "min_separation": float(result.min_separation),
        "thrust_saturated": bool(result.thrust_limited),
        "thrust_limited_steps": int(sum(result.thrust_limited_steps)),
        "saturated_steps": int(sum(result.saturated_steps)),
        "max_thrust_fraction": float(result.max_thrust_fraction),
        "spacing_min": float(result.spacing_range[0]),
        "spacing_max": float(result.spacing_range[1]),
        "control_steps": int(result.control_steps),
        "script_errors": int(len(result.scripts_errors)),
    }


#: the ground station's safety distance (m): closer is a separation violation
FABRIC_MIN_SEPARATION = 0.10


def fabric_experiment() -> Experiment:
    """The fabric-transport flight (:mod:`pybuzz.experiments.fabric`)."""
    from ..experiments.fabric.config import FlightConfig, check_payload
    from ..experiments.fabric.flight import run_flight

    return Experiment(
        name="fabric", config_class=FlightConfig, run=run_flight, metrics=_fabric_metrics,
        metric_types={"rho_x": "float", "rho_y": "float", "rho": "float",
                      "min_separation": "float", "thrust_saturated": "bool",
                      "thrust_limited_steps": "int", "saturated_steps": "int",
                      "max_thrust_fraction": "float", "spacing_min": "float",
                      "spacing_max": "float", "control_steps": "int", "script_errors": "int"},
        validate=check_payload, report_metric="rho",
        violations=(("separation < 10 cm", "min_separation", FABRIC_MIN_SEPARATION),
                    ("thrust limit hit", "thrust_saturated", None)))


# ---------------------------------------------------------------- toy
#: if set, every toy run appends ``"<a> <b> <mode> <seed>"`` to this file
#: (the tests count executions across processes with it)
TRACE_ENV = "PYBUZZ_SWEEP_TRACE"


@dataclass(frozen=True)
class ToyConfig:
    """A fast, deterministic stand-in experiment (tests, benchmarks)."""

    #: scale and offset of the result
    a: float = 1.0
    b: int = 0
    #: "sum" or "max" of the random draws
    mode: str = "sum"
    #: draws per run
    n: int = 16
    #: seconds slept / spent busy (CPU) per run: the result does not depend on them
    sleep: float = 0.0
    busy: float = 0.0
    #: the run raises for seeds divisible by ``fail_mod`` (0: never)
    fail_mod: int = 0
    #: worker death: if this file does not exist the run creates it and kills
    #: its process (once: a worker lost mid-run); "always" kills it every time
    crash: str = ""

    def __post_init__(self) -> None:
        if self.mode not in ("sum", "max"):
            raise ValueError(f"unknown mode {self.mode!r} (use 'sum' or 'max')")
        if self.n < 1:
            raise ValueError("n must be >= 1")


@dataclass(frozen=True)
class ToyResult:
    value: float
    total: int
    positive: bool


def run_toy(config: ToyConfig, seed: int) -> ToyResult:
    """A pure function of ``(config, seed)``."""
    import numpy as np

    trace = os.environ.get(TRACE_ENV)
    if trace:
        with open(trace, "a") as f:
            f.write(f"{config.a!r} {config.b} {config.mode} {seed}\n")
    if config.crash == "always" or (config.crash and not os.path.exists(config.crash)):
        if config.crash != "always":
            with open(config.crash, "w") as f:
                f.write(f"{os.getpid()}\n")
        os._exit(70)
    if config.sleep > 0:
        time.sleep(config.sleep)
    if config.busy > 0:
        end = time.perf_counter() + config.busy
        x = 0.0
        while time.perf_counter() < end:
            for i in range(1000):
                x += math.sin(i)
    if config.fail_mod and seed % config.fail_mod == 0:
        raise RuntimeError(f"toy run failed for seed {seed}")
    draws = np.random.default_rng(seed).standard_normal(config.n)
    v = float(draws.sum() if config.mode == "sum" else draws.max())
    value = config.a * v + config.b
    return ToyResult(value=value, total=int(np.floor(value * 1000)), positive=value > 0)


def toy_experiment() -> Experiment:
    return Experiment(
        name="toy", config_class=ToyConfig, run=run_toy,
        metrics=lambda r: {"value": r.value, "total": r.total, "positive": r.positive},
        metric_types={"value": "float", "total": "int", "positive": "bool"},
        report_metric="value", violations=(("negative", "value", 0.0),))


_BUILTIN: Dict[str, Tuple[str, str]] = {
    "fabric": (__name__, "fabric_experiment"),
    "toy": (__name__, "toy_experiment"),
}
