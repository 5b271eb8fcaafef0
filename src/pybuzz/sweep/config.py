"""The sweep file: load and validate it before anything runs.

::

    experiment = "fabric"          # a registered experiment (experiments.names())
    seeds = 200                    # runs per grid point, or an explicit list of seeds
    seed = 0                       # base of the derived seeds (optional, default 0)
    name = "controllers"           # optional, used in the report
    [base]                         # optional: fixed fields of the experiment's config
    station = "direct"
    [grid]                         # the swept fields: the runs are their product
    controller = ["spring_damper", "lennard_jones"]
    gain = [15.0, 30.0]
    gust_peak = { start = 0.0, stop = 0.2, num = 3 }     # 0.0, 0.1, 0.2
    speed = { start = 0.1, stop = 0.3, step = 0.1 }      # 0.1, 0.2, 0.3

With ``seeds = N`` the seeds are ``derive_seed(seed, 0..N-1)``, the same for
every grid point (common random numbers: grid points are compared on the
same disturbances).  Every key, type and range is checked, every grid point
is built (the config class's own checks) and validated by the experiment;
any problem raises :class:`SweepConfigError` naming the key.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import sys
import typing
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Sequence, Tuple, Union

from . import experiments as _experiments

__all__ = ["SweepConfig", "SweepConfigError", "load", "from_dict", "derive_seed", "WorkUnit"]

TOP_KEYS = ("experiment", "seeds", "seed", "name", "base", "grid")
RANGE_KEYS = ("start", "stop", "num", "step")
#: more runs than this is refused (a typo such as ``seeds = 2000000``)
MAX_RUNS = 10_000_000


class SweepConfigError(ValueError):
    """An invalid sweep file; the message names the offending key."""


def derive_seed(base: int, index: int) -> int:
    """Seed number ``index`` of a sweep with base seed ``base``: independent
    32-bit streams (the same derivation as the fabric protocol's
    :func:`~pybuzz.experiments.fabric.config.flight_seed`)."""
    import numpy as np

    ss = np.random.SeedSequence([int(base), int(index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def canonical(value: Any) -> Any:
    """A JSON-able canonical form of a config value (tuples become lists)."""
    if isinstance(value, (tuple, list)):
        return [canonical(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def params_id(experiment: str, params: Mapping[str, Any]) -> str:
    """Stable id of a configuration: hash of the experiment and its overrides."""
    text = json.dumps({"experiment": experiment,
                       "params": {k: canonical(v) for k, v in sorted(params.items())}},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class WorkUnit:
    """One run: a grid point and a seed."""

    #: stable id of (experiment, params, seed): the resume key
    run_id: str
    config_id: str
    #: index of the grid point (expansion order) and of the seed
    point: int
    seed_index: int
    seed: int
    #: the grid point's values only (the file's parameter columns)
    grid_values: Tuple[Tuple[str, Any], ...]
    #: base + grid overrides: ``config_class(**params)``
    params: Tuple[Tuple[str, Any], ...]


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep."""

    experiment: str
    seeds: Tuple[int, ...]
    grid: Tuple[Tuple[str, Tuple[Any, ...]], ...]
    base: Tuple[Tuple[str, Any], ...] = ()
    name: str = "sweep"
    base_seed: int = 0

    @property
    def axes(self) -> List[str]:
        """The swept keys, in file order."""
        return [k for k, _ in self.grid]

    @property
    def points(self) -> List[Dict[str, Any]]:
        """Every grid point (the product of the axes, last axis fastest)."""
        keys = self.axes
        return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in self.grid))]

    @property
    def n_runs(self) -> int:
        return len(self.points) * len(self.seeds)

    def units(self) -> List[WorkUnit]:
        """The work units: grid points x seeds, point-major."""
        out: List[WorkUnit] = []
        base = dict(self.base)
        for p, point in enumerate(self.points):
            params = {**base, **point}
            cid = params_id(self.experiment, params)
            gv = tuple(point.items())
            pv = tuple(sorted(params.items()))
            for i, s in enumerate(self.seeds):
                out.append(WorkUnit(run_id=f"{cid}-{s}", config_id=cid, point=p,
                                    seed_index=i, seed=s, grid_values=gv, params=pv))
        return out

    def to_dict(self) -> Dict[str, Any]:
        """The JSON form written next to the results (``sweep.json``)."""
        return {"experiment": self.experiment, "name": self.name, "seed": self.base_seed,
                "seeds": list(self.seeds),
                "base": {k: canonical(v) for k, v in self.base},
                "grid": {k: [canonical(x) for x in v] for k, v in self.grid}}


# ------------------------------------------------------------------ loading
def _toml_loads(text: str, source: str) -> Dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:                                              # pragma: no cover - 3.9/3.10
        try:
            import tomli as tomllib
        except ImportError as exc:
            raise SweepConfigError("reading a sweep file on Python < 3.11 needs tomli "
                                   "(pip install tomli)") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepConfigError(f"{source}: invalid TOML: {exc}") from exc


def load(path: Union[str, "os.PathLike[str]"]) -> SweepConfig:
    """Read and validate a sweep TOML file."""
    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise SweepConfigError(f"{p}: {exc.strerror or exc}") from exc
    data = _toml_loads(text, p)
    name = os.path.splitext(os.path.basename(p))[0]
    return from_dict(data, default_name=name)


def _suggest(key: str, choices: Sequence[str]) -> str:
    """`` (did you mean 'a' or 'b'?)``: keys starting with ``key``, then close ones."""
    close = [c for c in choices if c.startswith(key) and c != key]
    close += [c for c in difflib.get_close_matches(key, list(choices), n=2) if c not in close]
    close = close[:3]
    if not close:
        return ""
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)"


def _field_types(cls: type) -> Dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls) if f.init}


def _type_name(v: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string",
            list: "array", dict: "table"}.get(type(v), type(v).__name__)


def _coerce(where: str, value: Any, tp: Any) -> Any:
    """``value`` (from TOML) as a value of field type ``tp``; error naming ``where``."""
    origin = typing.get_origin(tp)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise SweepConfigError(f"{where}: expected a boolean, got {_type_name(value)} {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise SweepConfigError(f"{where}: expected an integer, got {_type_name(value)} {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise SweepConfigError(f"{where}: expected a number, got {_type_name(value)} {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise SweepConfigError(f"{where}: expected a string, got {_type_name(value)} {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise SweepConfigError(f"{where}: expected an array, got {_type_name(value)} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{where}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(value) != len(args):
            raise SweepConfigError(f"{where}: expected an array of {len(args)} values, "
                                   f"got {len(value)}")
        return tuple(_coerce(f"{where}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
    return value                                      # Any / unsupported: as given


def _expand_range(where: str, spec: Mapping[str, Any], tp: Any) -> List[Any]:
    unknown = [k for k in spec if k not in RANGE_KEYS]
    if unknown:
        raise SweepConfigError(f"{where}: unknown range key {unknown[0]!r}"
                               f"{_suggest(unknown[0], RANGE_KEYS)} "
                               "(a range is {start, stop, num} or {start, stop, step})")
    for k in ("start", "stop"):
        if k not in spec:
            raise SweepConfigError(f"{where}: a range needs '{k}'")
        v = spec[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SweepConfigError(f"{where}.{k}: expected a finite number, got {v!r}")
    if ("num" in spec) == ("step" in spec):
        raise SweepConfigError(f"{where}: a range needs exactly one of 'num' and 'step'")
    if tp not in (int, float):
        raise SweepConfigError(f"{where}: a range needs a numeric field, not {tp}")
    start, stop = spec["start"], spec["stop"]
    if stop < start:
        raise SweepConfigError(f"{where}: stop ({stop!r}) is below start ({start!r})")
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise SweepConfigError(f"{where}.num: expected an integer >= 1, got {num!r}")
        if num == 1:
            values = [float(start)]
        else:
            values = [start + (stop - start) * i / (num - 1) for i in range(num)]
    else:
        step = spec["step"]
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not step > 0:
            raise SweepConfigError(f"{where}.step: expected a number > 0, got {step!r}")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        if n > MAX_RUNS:
            raise SweepConfigError(f"{where}: {n} values is too many")
        values = [start + i * step for i in range(n)]
    if tp is int:
        if not all(float(v).is_integer() for v in values):
            raise SweepConfigError(f"{where}: the range gives non-integer values for an "
                                   "integer field")
        return [int(v) for v in values]
    return [round(float(v), 12) for v in values]


def from_dict(data: Mapping[str, Any], default_name: str = "sweep") -> SweepConfig:
    """Validate a parsed sweep file (see the module docstring)."""
    if not isinstance(data, Mapping):
        raise SweepConfigError("a sweep is a table of keys")
    for key in data:
        if key not in TOP_KEYS:
            raise SweepConfigError(f"unknown key {key!r}{_suggest(key, TOP_KEYS)} "
                                   f"(allowed: {', '.join(TOP_KEYS)})")
    if "experiment" not in data:
        raise SweepConfigError("missing key 'experiment'")
    name = data["experiment"]
    if not isinstance(name, str):
        raise SweepConfigError(f"experiment: expected a string, got {_type_name(name)} {name!r}")
    try:
        exp = _experiments.get(name)
    except KeyError:
        raise SweepConfigError(f"experiment: unknown experiment {name!r}"
                               f"{_suggest(name, _experiments.names())} "
                               f"(known: {', '.join(_experiments.names())})") from None
    # seeds
    base_seed = data.get("seed", 0)
    if isinstance(base_seed, bool) or not isinstance(base_seed, int) or base_seed < 0:
        raise SweepConfigError(f"seed: expected an integer >= 0, got {base_seed!r}")
    if "seeds" not in data:
        raise SweepConfigError("missing key 'seeds' (a count, or a list of seeds)")
    seeds_spec = data["seeds"]
    if isinstance(seeds_spec, int) and not isinstance(seeds_spec, bool):
        if seeds_spec < 1:
            raise SweepConfigError(f"seeds: expected a count >= 1, got {seeds_spec}")
        if seeds_spec > MAX_RUNS:
            raise SweepConfigError(f"seeds: {seeds_spec} is too many (at most {MAX_RUNS})")
        seeds = tuple(derive_seed(base_seed, i) for i in range(seeds_spec))
    elif isinstance(seeds_spec, list):
        if not seeds_spec:
            raise SweepConfigError("seeds: the list is empty")
        for i, s in enumerate(seeds_spec):
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise SweepConfigError(f"seeds[{i}]: expected an integer >= 0, got {s!r}")
        if len(set(seeds_spec)) != len(seeds_spec):
            raise SweepConfigError("seeds: the list has duplicates")
        if "seed" in data:
            raise SweepConfigError("seed: only used with a count of seeds, not a list")
        seeds = tuple(int(s) for s in seeds_spec)
    else:
        raise SweepConfigError(f"seeds: expected a count or a list of integers, got "
                               f"{_type_name(seeds_spec)} {seeds_spec!r}")
    sweep_name = data.get("name", default_name)
    if not isinstance(sweep_name, str) or not sweep_name:
        raise SweepConfigError(f"name: expected a non-empty string, got {sweep_name!r}")
    fields = _field_types(exp.config_class)
    cls_name = exp.config_class.__name__

    def check_key(section: str, key: str) -> Any:
        if key not in fields:
            raise SweepConfigError(f"{section}.{key}: not a field of {cls_name} (experiment "
                                   f"{name!r}){_suggest(key, list(fields))}")
        return fields[key]

    # base
    base_spec = data.get("base", {})
    if not isinstance(base_spec, Mapping):
        raise SweepConfigError(f"base: expected a table, got {_type_name(base_spec)}")
    base = {k: _coerce(f"base.{k}", v, check_key("base", k)) for k, v in base_spec.items()}
    # grid
    grid_spec = data.get("grid", {})
    if not isinstance(grid_spec, Mapping):
        raise SweepConfigError(f"grid: expected a table, got {_type_name(grid_spec)}")
    grid: List[Tuple[str, Tuple[Any, ...]]] = []
    for key, spec in grid_spec.items():
        tp = check_key("grid", key)
        where = f"grid.{key}"
        if key in base:
            raise SweepConfigError(f"{where}: also set in [base]")
        if isinstance(spec, Mapping):
            values = _expand_range(where, spec, tp)
        elif isinstance(spec, list) and typing.get_origin(tp) is not tuple:
            if not spec:
                raise SweepConfigError(f"{where}: the list of values is empty")
            values = [_coerce(f"{where}[{i}]", v, tp) for i, v in enumerate(spec)]
        elif isinstance(spec, list) and spec and isinstance(spec[0], list):
            values = [_coerce(f"{where}[{i}]", v, tp) for i, v in enumerate(spec)]
        else:
            values = [_coerce(where, spec, tp)]
        if len(set(map(repr, values))) != len(values):
            raise SweepConfigError(f"{where}: duplicate values")
        grid.append((key, tuple(values)))
    cfg = SweepConfig(experiment=name, seeds=seeds, grid=tuple(grid),
                      base=tuple(base.items()), name=sweep_name, base_seed=int(base_seed))
    if cfg.n_runs > MAX_RUNS:
        raise SweepConfigError(f"grid x seeds is {cfg.n_runs} runs (at most {MAX_RUNS})")
    # every grid point must make a valid configuration
    for point in cfg.points:
        params = {**base, **point}
        try:
            conf = exp.config_class(**params)
            if exp.validate is not None:
                exp.validate(conf)
        except (ValueError, TypeError) as exc:
            where = ", ".join(f"{k}={v!r}" for k, v in point.items()) or "base"
            raise SweepConfigError(f"grid point {where}: {exc}") from exc
    return cfg
