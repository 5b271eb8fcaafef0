"""Parameter sweeps and Monte-Carlo studies of the experiments, on Dask.

>>> import pybuzz
>>> res = pybuzz.run_sweep("sweep.toml", out="results/")          # doctest: +SKIP
>>> res = pybuzz.run_sweep(cfg, client=distributed.Client("tcp://head:8786"))  # doctest: +SKIP

* :mod:`.config` -- the sweep file (TOML), validated before anything runs;
* :mod:`.experiments` -- name -> config dataclass, run function, metrics;
* :mod:`.runner` -- :func:`sweep`: grid x seeds in batches on
  dask.distributed (or a process pool), streamed to disk, resumable;
* :mod:`.store` -- the part files and the compacted results file;
* :mod:`.report` -- plots and a Markdown report of a results directory;
* :mod:`.cli` -- ``pybuzz sweep``.

dask, pandas and pyarrow are optional (``pip install 'pybuzz[dist]'``):
without them the sweep runs on a process pool and writes CSV.

``pybuzz.run_sweep`` is :func:`sweep`; ``pybuzz.sweep`` is this package.
"""
from __future__ import annotations

from typing import Any

from .config import SweepConfig, SweepConfigError, derive_seed, from_dict, load
from .experiments import Experiment, register
from .runner import SweepResult, sweep

__all__ = ["sweep", "SweepResult", "SweepConfig", "SweepConfigError", "load", "from_dict",
           "derive_seed", "Experiment", "register", "write_report"]


def write_report(directory: Any, **kwargs: Any) -> Any:
    """:func:`pybuzz.sweep.report.write_report`: plots + ``report.md`` of a results directory."""
    from .report import write_report as _write

    return _write(directory, **kwargs)
