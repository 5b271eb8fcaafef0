"""End-to-end through the C VM (``pybuzz._bvm``): our bytecode on the real VM.

Runs only where the extension is built (``pip install -e .`` or an in-place
build); the same examples also run on the pure-Python oracle in
test_compiler_examples.py, so the compiler is covered either way.
"""
from __future__ import annotations

import pytest

from buzz_examples import EX27, EX28, EXAMPLES

pybuzz = pytest.importorskip("pybuzz._bvm", reason="the C extension pybuzz._bvm is not built")

from pybuzz.compiler import compile_source  # noqa: E402


def run(src: str) -> list[str]:
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append)
    try:
        vm.load(compile_source(src))
    finally:
        vm.close()
    return lines


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_reference_example_on_bvm(name: str) -> None:
    src, expected = EXAMPLES[name]
    assert run(src) == expected


def test_ex27_on_bvm() -> None:
    assert run(EX27) == ["2 x y changed", "Item could not be inserted, queue is full.", "5 1 0", "[6]"]


def test_ex28_on_bvm() -> None:
    assert run(EX28) == ["1", "[[3, 6], [9, 12]]", "[[0, 0], [0, 0]]", "[[1, 3], [2, 4]]"]


def test_every_library_loads_on_bvm() -> None:
    for lib in ["vec2", "table", "string", "neighbors", "arrows", "queue", "matrix"]:
        assert run(f'include "{lib}.bzz"') == []
