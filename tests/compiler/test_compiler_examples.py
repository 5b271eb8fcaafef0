"""End-to-end: reference examples compiled by us and run on the test oracle (minivm)."""
from __future__ import annotations

import pytest

from buzz_examples import EXAMPLES
from minivm import run_source


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_reference_example(name: str) -> None:
    src, expected = EXAMPLES[name]
    assert run_source(src) == expected
