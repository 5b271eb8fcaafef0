"""Upstream Buzz modules (docs/compatibility.md UPSTREAM-BYTECODE).

PyBuzz does not load upstream's ``.bo`` format (u16 string count, NUL-terminated
strings, byte code; the layout upstream documents for ``bzzasm`` output) yet;
such a module is recognised and rejected with a message that says what it is,
instead of a generic "bad magic".
"""
from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import pytest

import pybuzz

UPSTREAM_MESSAGE = ("not a PyBuzz module: this is upstream Buzz bytecode (bzzasm/bzzc output), "
                    "which PyBuzz does not load; compile the .bzz source with pybuzz "
                    "(docs/compatibility.md UPSTREAM-BYTECODE)")


def _op(code: int, arg: int | None = None) -> bytes:
    return bytes([code]) if arg is None else bytes([code]) + struct.pack("<i", arg)


def upstream_module() -> bytes:
    """``function f() { log(1) }`` / ``f()`` as upstream lays it out: strings,
    the registration prologue (pushs, pushcn, gstore; nop), the top level
    ending in done, then the function body."""
    strings = [b"f", b"log"]
    top = (_op(2) + _op(37, 0) + _op(28) + _op(36, 0) + _op(33) + _op(4) + _op(1))
    prologue_len = 5 + 5 + 1 + 1
    body_at = prologue_len + len(top)
    body = _op(2) + _op(37, 1) + _op(28) + _op(36, 1) + _op(36, 1) + _op(33) + _op(4) + _op(5)
    code = _op(37, 0) + _op(38, body_at) + _op(29) + _op(0) + top + body
    return struct.pack("<H", len(strings)) + b"".join(s + b"\0" for s in strings) + code


def test_vm_rejects_an_upstream_module_with_its_own_message() -> None:
    vm = pybuzz.BuzzVM(robot_id=1, log=lambda line: None)
    with pytest.raises(pybuzz.BuzzBytecodeError) as info:
        vm.load(upstream_module())
    vm.close()
    assert str(info.value) == UPSTREAM_MESSAGE


def test_other_garbage_is_still_bad_magic() -> None:
    vm = pybuzz.BuzzVM(robot_id=1, log=lambda line: None)
    with pytest.raises(pybuzz.BuzzBytecodeError) as info:
        vm.load(b"\x01\x00abc" + bytes(60))  # a string not NUL-terminated before the end
    vm.close()
    assert "bad magic" in str(info.value)


def test_cli_run_reports_an_upstream_module(tmp_path: Path) -> None:
    (tmp_path / "prog.bo").write_bytes(upstream_module())
    res = subprocess.run([sys.executable, "-m", "pybuzz", "run", "prog.bo"], cwd=tmp_path,
                         capture_output=True, text=True, check=False)
    assert res.returncode == 1
    assert res.stderr == f"pybuzz run: prog.bo: {UPSTREAM_MESSAGE}\n"


# ------------------------------------------------------- fuzzing the recogniser
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ = settings(max_examples=300, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


def _load_error(data: bytes) -> pybuzz.BuzzError | None:
    vm = pybuzz.BuzzVM(robot_id=1, log=lambda line: None, budget=10_000)
    try:
        vm.load(data)
    except pybuzz.BuzzError as exc:
        return exc
    finally:
        vm.close()
    return None


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 54), st.integers(0, 255)), min_size=1, max_size=6),
       st.integers(0, 55))
def test_mutated_upstream_modules_are_rejected_cleanly(edits: list[tuple[int, int]],
                                                       cut: int) -> None:
    data = bytearray(upstream_module())
    for pos, byte in edits:
        data[pos % len(data)] = byte
    exc = _load_error(bytes(data[: max(cut, 1)]))
    assert isinstance(exc, pybuzz.BuzzBytecodeError), repr(exc)


@FUZZ
@given(st.lists(st.binary(max_size=12).filter(lambda b: b"\0" not in b), max_size=5),
       st.lists(st.tuples(st.integers(0, 46), st.integers(-3, 300)), max_size=20))
def test_random_upstream_shaped_modules_are_rejected_cleanly(
        strings: list[bytes], code: list[tuple[int, int]]) -> None:
    data = struct.pack("<H", len(strings)) + b"".join(s + b"\0" for s in strings)
    data += b"".join(_op(op, arg if op >= 35 else None) for op, arg in code)
    exc = _load_error(data)
    assert isinstance(exc, pybuzz.BuzzBytecodeError), repr(exc)
    from pybuzz.compiler.bytecode import looks_upstream

    assert (str(exc) == UPSTREAM_MESSAGE) == looks_upstream(data)  # the C and Python rules agree


def test_disasm_reports_an_upstream_module(tmp_path: Path) -> None:
    from pybuzz.compiler import disassemble

    with pytest.raises(pybuzz.BuzzBytecodeError) as info:
        disassemble(upstream_module())
    assert str(info.value) == UPSTREAM_MESSAGE
    (tmp_path / "prog.bo").write_bytes(upstream_module())
    res = subprocess.run([sys.executable, "-m", "pybuzz", "disasm", "prog.bo"], cwd=tmp_path,
                         capture_output=True, text=True, check=False)
    assert res.returncode == 1
    assert res.stderr == f"pybuzz disasm: prog.bo: {UPSTREAM_MESSAGE}\n"


@FUZZ
@given(st.binary(max_size=80))
def test_python_and_c_recognisers_agree(data: bytes) -> None:
    from pybuzz.compiler.bytecode import looks_upstream

    exc = _load_error(b"\x02\x00f\x00g\x00" + data)
    is_up = looks_upstream(b"\x02\x00f\x00g\x00" + data)
    assert isinstance(exc, pybuzz.BuzzBytecodeError)
    assert (str(exc) == UPSTREAM_MESSAGE) == is_up
