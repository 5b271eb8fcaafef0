"""Compatibility warnings (docs/compatibility.md BARE-RETURN).

PyBuzz ends a bare ``return`` at a statement end (newline or ``;``) and
returns nil; upstream Buzz reads the next statement as the value to return
(its documented behaviour: ``if(x == 2)`` / ``return`` / ``log("after")`` is
``if(x == 2) return log("after")`` upstream) and rejects a bare ``return``
at the very end of the input.  PyBuzz keeps its parse and warns, with
``file:line:col``, wherever the two readings differ.
"""
from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import pybuzz
from pybuzz.compiler import compile_file, compile_module, compile_source

NEWLINE_CALL = 'function f(x) {\n  if(x == 2)\n    return\n  log("after")\n}\n'


def _warnings(src: str) -> list[pybuzz.BuzzCompatibilityWarning]:
    return compile_module(src, compat_warnings=False).warnings


def test_return_before_a_call_on_the_next_line() -> None:
    (w,) = _warnings(NEWLINE_CALL)
    assert (w.file, w.line, w.col, w.compat_id) == ("<string>", 3, 4, "BARE-RETURN")
    assert w.message == (
        "bare 'return' ends at the statement end here, returning nil; upstream Buzz reads "
        "the call on line 4 as the value to return (it runs that call and returns its "
        "result); write 'return nil' to mean nil in both")
    assert str(w) == f"<string>:3:4: warning: {w.message}"


def test_return_before_a_semicolon_and_a_call() -> None:
    (w,) = _warnings("function f() { return; log(1) }")
    assert (w.line, w.col) == (1, 15)
    assert "reads the call on line 1 as the value to return" in w.message


@pytest.mark.parametrize("src,line,col,tail", [
    ("function f() {\n  return\n  x = 3\n}", 2, 2,
     "upstream Buzz returns the value of what precedes the '=' on line 3 and then rejects "
     "the '=' (syntax error)"),
    ("function f() {\n  return\n  var y = 1\n}", 2, 2,
     "upstream Buzz reads line 3 as the value to return and rejects 'var' there (syntax error)"),
    ("function f(x) {\n  return\n  if(x) { log(x) }\n}", 2, 2,
     "upstream Buzz reads line 3 as the value to return and rejects 'if' there (syntax error)"),
])
def test_return_before_a_statement_upstream_rejects(src: str, line: int, col: int,
                                                    tail: str) -> None:
    (w,) = _warnings(src)
    assert (w.line, w.col) == (line, col)
    assert w.message == ("bare 'return' ends at the statement end here, returning nil; "
                         f"{tail}; write 'return nil' to mean nil in both")


def test_return_at_the_end_of_the_input() -> None:
    (w,) = _warnings("log(1)\nreturn\n")
    assert (w.line, w.col) == (2, 0)
    assert w.message == ("bare 'return' at the end of the input returns nil; upstream Buzz "
                         "rejects it (syntax error); write 'return nil' to mean nil in both")


@pytest.mark.parametrize("src", [
    "function f() { return }",
    "function f() {\n  return\n}",
    "function f(x) { if(x) return\n else log(x) }",
    "function f() { return nil\n log(1) }",
    "function f() { return 1 }\nf()",
    "function f() {\n  return # comment\n}",
])
def test_no_warning_where_both_readings_agree(src: str) -> None:
    assert _warnings(src) == []


def test_python_warnings_and_silencing() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        compile_source(NEWLINE_CALL)
        compile_source(NEWLINE_CALL, compat_warnings=False)
    assert [type(w.message) for w in caught] == [pybuzz.BuzzCompatibilityWarning]
    assert caught[0].filename == "<string>" and caught[0].lineno == 3


def test_vm_load_raises_the_warning(tmp_path: Path) -> None:
    path = tmp_path / "prog.bzz"
    path.write_text(NEWLINE_CALL + "f(2)\n")
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append)
    with pytest.warns(pybuzz.BuzzCompatibilityWarning) as rec:
        vm.load(str(path))
    vm.close()
    assert lines == []  # PyBuzz's reading: f(2) returns nil before the log (upstream logs)
    assert rec[0].message.file == str(path.resolve())
    assert rec[0].message.line == 3


def test_warnings_as_errors_filter() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", pybuzz.BuzzCompatibilityWarning)
        with pytest.raises(pybuzz.BuzzCompatibilityWarning):
            compile_source(NEWLINE_CALL)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pybuzz", *args], cwd=cwd,
                          capture_output=True, text=True, check=False)


def test_cli_compile_and_run_print_the_warning(tmp_path: Path) -> None:
    src = tmp_path / "prog.bzz"
    src.write_text(NEWLINE_CALL + "f(3)\n")
    where = f"{src.resolve()}:3:4: warning: bare 'return' ends at the statement end here"
    res = _cli("compile", "prog.bzz", cwd=tmp_path)
    assert res.returncode == 0 and res.stderr.startswith(where)
    assert (tmp_path / "prog.bo").exists()
    res = _cli("run", "prog.bzz", cwd=tmp_path)
    assert res.returncode == 0 and res.stderr.startswith(where)
    assert res.stdout.startswith("after\n")
    for cmd in ("compile", "run"):
        res = _cli(cmd, "--no-compat-warnings", "prog.bzz", cwd=tmp_path)
        assert res.returncode == 0 and res.stderr == ""
    # a module compiled earlier carries no warnings
    res = _cli("run", "prog.bo", cwd=tmp_path)
    assert res.returncode == 0 and res.stderr == ""


def test_compile_file_warns_with_the_canonical_path(tmp_path: Path) -> None:
    path = tmp_path / "p.bzz"
    path.write_text("return\n")
    with pytest.warns(pybuzz.BuzzCompatibilityWarning) as rec:
        compile_file(path)
    assert str(rec[0].message) .startswith(f"{path.resolve()}:1:0: warning: ")
