"""The sweep file: expansion and validation before anything runs."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Dict

import pytest

from pybuzz.sweep.config import SweepConfigError, derive_seed, from_dict, load
from pybuzz.experiments.fabric.config import flight_seed


def fabric(**kw: Any) -> Dict[str, Any]:
    d: Dict[str, Any] = {"experiment": "fabric", "seeds": 2}
    d.update(kw)
    return d


def error(data: Dict[str, Any]) -> str:
    with pytest.raises(SweepConfigError) as ei:
        from_dict(data)
    return str(ei.value)


def test_load_toml_expands_grid_and_seeds(tmp_path: Path) -> None:
    p = tmp_path / "study.toml"
    p.write_text('experiment = "fabric"\nseeds = 3\nseed = 7\n'
                 '[base]\nstation = "direct"\n'
                 '[grid]\ncontroller = ["spring_damper", "lennard_jones"]\n'
                 'gain = [15, 30.0]\n'
                 'gust_peak = { start = 0.0, stop = 0.2, num = 3 }\n'
                 'speed = { start = 0.1, stop = 0.3, step = 0.1 }\n')
    cfg = load(p)
    assert cfg.name == "study"
    assert cfg.axes == ["controller", "gain", "gust_peak", "speed"]
    assert dict(cfg.grid)["gain"] == (15.0, 30.0)
    assert isinstance(dict(cfg.grid)["gain"][0], float)
    assert dict(cfg.grid)["gust_peak"] == (0.0, 0.1, 0.2)
    assert dict(cfg.grid)["speed"] == (0.1, 0.2, 0.3)
    assert cfg.seeds == tuple(flight_seed(7, i) for i in range(3))
    assert cfg.seeds == tuple(derive_seed(7, i) for i in range(3))
    assert cfg.n_runs == 2 * 2 * 3 * 3 * 3
    units = cfg.units()
    assert len(units) == cfg.n_runs == len({u.run_id for u in units})
    assert units[0].params == (("controller", "spring_damper"), ("gain", 15.0),
                               ("gust_peak", 0.0), ("speed", 0.1), ("station", "direct"))
    # same seeds for every grid point (common random numbers)
    assert [u.seed for u in units[:3]] == [u.seed for u in units[3:6]] == list(cfg.seeds)
    # the ids do not depend on where the config came from
    assert from_dict({"experiment": "fabric", "seeds": 3, "seed": 7,
                      "base": {"station": "direct"},
                      "grid": {"controller": ["spring_damper", "lennard_jones"],
                               "gain": [15.0, 30.0], "gust_peak": [0.0, 0.1, 0.2],
                               "speed": [0.1, 0.2, 0.3]}}).units() == units


def test_scalar_grid_value_tuple_fields_and_seed_list() -> None:
    cfg = from_dict(fabric(seeds=[5, 9], grid={"turbulence": [[0.1, 0.1, 0.0], [0.3, 0.3, 0.1]],
                                               "uav_disturbance": [0.0, 0.0, 0.0],
                                               "fabric_nodes": 5}))
    assert cfg.seeds == (5, 9)
    assert dict(cfg.grid) == {"turbulence": ((0.1, 0.1, 0.0), (0.3, 0.3, 0.1)),
                              "uav_disturbance": ((0.0, 0.0, 0.0),), "fabric_nodes": (5,)}


@pytest.mark.parametrize("data, message", [
    ({"experiment": "fabric", "seeds": 2, "grids": {}},
     "unknown key 'grids' (did you mean 'grid'?) (allowed: experiment, seeds, seed, name, "
     "base, grid)"),
    ({"seeds": 2}, "missing key 'experiment'"),
    ({"experiment": "fabrik", "seeds": 2},
     "experiment: unknown experiment 'fabrik' (did you mean 'fabric'?) (known: fabric, toy)"),
    ({"experiment": 3, "seeds": 2}, "experiment: expected a string, got integer 3"),
    ({"experiment": "fabric"}, "missing key 'seeds' (a count, or a list of seeds)"),
    (fabric(seeds=0), "seeds: expected a count >= 1, got 0"),
    (fabric(seeds="many"), "seeds: expected a count or a list of integers, got string 'many'"),
    (fabric(seeds=[1, 1]), "seeds: the list has duplicates"),
    (fabric(seeds=[1, -2]), "seeds[1]: expected an integer >= 0, got -2"),
    (fabric(seed=-1), "seed: expected an integer >= 0, got -1"),
    (fabric(grid={"kp": [0.5, 1.0]}),
     "grid.kp: not a field of FlightConfig (experiment 'fabric') (did you mean 'k'?)"),
    (fabric(grid={"gust": [0.0, 0.1]}),
     "grid.gust: not a field of FlightConfig (experiment 'fabric') (did you mean "
     "'gust_rate' or 'gust_peak'?)"),
    (fabric(base={"controler": "none"}),
     "base.controler: not a field of FlightConfig (experiment 'fabric') "
     "(did you mean 'controller' or 'control_rate'?)"),
    (fabric(grid={"gain": [1.0, "fast"]}), "grid.gain[1]: expected a number, got string 'fast'"),
    (fabric(grid={"fabric": [True, 1]}), "grid.fabric[1]: expected a boolean, got integer 1"),
    (fabric(grid={"fabric_nodes": [5, 6.5]}),
     "grid.fabric_nodes[1]: expected an integer, got float 6.5"),
    (fabric(grid={"gain": []}), "grid.gain: the list of values is empty"),
    (fabric(grid={"gain": [1.0, 1]}), "grid.gain: duplicate values"),
    (fabric(grid={"turbulence": [[0.1, 0.1]]}),
     "grid.turbulence[0]: expected an array of 3 values, got 2"),
    (fabric(grid={"gain": {"start": 1.0, "stop": 0.5, "num": 3}}),
     "grid.gain: stop (0.5) is below start (1.0)"),
    (fabric(grid={"gain": {"start": 1.0, "stop": 2.0}}),
     "grid.gain: a range needs exactly one of 'num' and 'step'"),
    (fabric(grid={"gain": {"start": 1.0, "stop": 2.0, "num": 0}}),
     "grid.gain.num: expected an integer >= 1, got 0"),
    (fabric(grid={"gain": {"start": 1.0, "stop": 2.0, "step": -1}}),
     "grid.gain.step: expected a number > 0, got -1"),
    (fabric(grid={"gain": {"start": 1.0, "end": 2.0, "num": 2}}),
     "grid.gain: unknown range key 'end' (a range is {start, stop, num} or {start, stop, step})"),
    (fabric(grid={"gain": {"stop": 2.0, "num": 2}}), "grid.gain: a range needs 'start'"),
    (fabric(grid={"fabric_nodes": {"start": 3, "stop": 4, "num": 3}}),
     "grid.fabric_nodes: the range gives non-integer values for an integer field"),
    (fabric(grid={"controller": {"start": 0, "stop": 1, "num": 2}}),
     "grid.controller: a range needs a numeric field, not <class 'str'>"),
    (fabric(base={"gain": 3.0}, grid={"gain": [1.0]}), "grid.gain: also set in [base]"),
    (fabric(grid={"controller": ["spring_damper", "pid"]}),
     "grid point controller='pid': unknown controller 'pid' (use one of none, "
     "spring_damper, lennard_jones)"),
])
def test_validation_errors_name_the_key(data: Dict[str, Any], message: str) -> None:
    assert error(data) == message


def test_payload_too_heavy_is_refused_before_running() -> None:
    msg = error(fabric(grid={"fabric_mass": [0.02, 0.05]}))
    assert msg.startswith("grid point fabric_mass=0.05: the fabric (50.0 g) is heavier than "
                          "the fleet can lift: 3 Crazyflies x (15.0 g payload - 0.1 g marker) "
                          "= 44.7 g")


def test_toml_errors(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('experiment = "fabric"\nseeds = \n')
    with pytest.raises(SweepConfigError, match=r"bad\.toml: invalid TOML: "):
        load(p)
    with pytest.raises(SweepConfigError) as ei:
        load(tmp_path / "missing.toml")
    assert str(ei.value) == f"{tmp_path / 'missing.toml'}: No such file or directory"
