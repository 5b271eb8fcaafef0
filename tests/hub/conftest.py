"""Helpers of the CommHub tests."""
from __future__ import annotations

from typing import Any, Callable, Iterator

import pytest

import pybuzz

class Lines:
    """A CommHub ``log`` collecting ``[R<id>] line`` strings."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, rid: int, line: str) -> None:
        self.lines.append(f"[R{rid}] {line}")


@pytest.fixture
def lines() -> Lines:
    return Lines()


@pytest.fixture
def make_hub(lines: Lines) -> Iterator[Callable[..., "pybuzz.CommHub"]]:
    """``make_hub(**kwargs)``: a CommHub logging into ``lines``, closed afterwards."""
    made: list[Any] = []

    def make(**kwargs: Any) -> "pybuzz.CommHub":
        kwargs.setdefault("log", lines)
        hub = pybuzz.CommHub(**kwargs)
        made.append(hub)
        return hub

    yield make
    for hub in made:
        hub.close()
