"""Fixtures of the ground-station tests: emulated vehicles on loopback only."""
from __future__ import annotations

import itertools
from typing import Any, Iterator

import pytest

_indices = itertools.count(600)


@pytest.fixture
def emu_index() -> Iterator[Any]:
    """A source of emu:// indices no other test uses."""
    yield lambda: next(_indices)
