"""Shared fixtures of the PyBuzz test-suite.

The tests import the *installed* ``pybuzz`` (``pip install .`` or
``pip install -e .``); with an in-place build (``python setup.py build_ext
--inplace``) run them with ``PYTHONPATH=src``.
"""
from __future__ import annotations

from typing import Callable, Iterator

import pytest

import pybuzz


class LogCapture:
    """A ``log=`` callable that records every line."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, line: str) -> None:
        self.lines.append(line)


@pytest.fixture
def logs() -> LogCapture:
    return LogCapture()


@pytest.fixture
def make_vm(logs: LogCapture) -> Iterator[Callable[..., "pybuzz.BuzzVM"]]:
    """``make_vm(script, **kwargs)``: a VM logging into ``logs``, closed afterwards."""
    made: list[pybuzz.BuzzVM] = []

    def make(script: object = None, **kwargs: object) -> "pybuzz.BuzzVM":
        kwargs.setdefault("log", logs)
        vm = pybuzz.BuzzVM(script=script, **kwargs)
        made.append(vm)
        return vm

    yield make
    for vm in made:
        vm.close()
