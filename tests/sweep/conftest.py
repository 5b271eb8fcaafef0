"""Fixtures of the sweep tests: a shared LocalCluster."""
from __future__ import annotations

import logging
from typing import Any, Iterator

import pytest


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    """A real LocalCluster: 2 single-threaded worker processes."""
    distributed = pytest.importorskip("distributed")
    from pybuzz.sweep.runner import worker_env

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", silence_logs=logging.ERROR,
                                  env=worker_env()) as c:
        yield c
