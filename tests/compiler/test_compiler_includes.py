"""include: splicing, search order, include-once on the chain only (docs/compatibility.md INCLUDE-TWICE)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from compiler_helpers import error, listing, module, strings
from pybuzz.compiler import compile_file, compile_file_module, compile_source
from pybuzz.compiler.includes import STDLIB_DIR, resolve_include
from pybuzz.errors import BuzzCompileError


def write(p: Path, text: str) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


@pytest.fixture
def incdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.delenv("BUZZ_INCLUDE_PATH", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_relative_to_cwd_and_splice(incdir: Path) -> None:
    write(incdir / "a.bzz", "a = 1\n")
    assert listing(module('include "a.bzz"\nb = a')) == ["PUSHI 1", "GSTORE a", "GLOAD a", "GSTORE b", "DONE"]


def test_splice_at_token_level_inside_an_expression(incdir: Path) -> None:
    write(incdir / "one.bzz", "1 +")
    assert listing(module('x = include "one.bzz" 2')) == ["PUSHI 1", "PUSHI 2", "ADD", "GSTORE x", "DONE"]


def test_single_quotes_and_whitespace(incdir: Path) -> None:
    write(incdir / "a.bzz", "a = 1\n")
    assert strings("include \t 'a.bzz'") == ["a"]


def test_buzz_include_path_env(incdir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write(incdir / "d1" / "x.bzz", "from1 = 1\n")
    write(incdir / "d2" / "x.bzz", "from2 = 1\n")
    write(incdir / "d2" / "y.bzz", "why = 1\n")
    monkeypatch.setenv("BUZZ_INCLUDE_PATH", f"::{incdir}/d1::{incdir}/d2:")
    assert strings('include "x.bzz"\ninclude "y.bzz"') == ["from1", "why"]


def test_include_path_argument_searched_before_env(incdir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write(incdir / "d1" / "x.bzz", "from1 = 1\n")
    write(incdir / "d2" / "x.bzz", "from2 = 1\n")
    monkeypatch.setenv("BUZZ_INCLUDE_PATH", f"{incdir}/d1")
    assert strings('include "x.bzz"', include_path=[str(incdir / "d2")]) == ["from2"]
    assert strings('include "x.bzz"', include_path=f"{incdir}/d2") == ["from2"]


def test_cwd_wins_over_search_path(incdir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write(incdir / "x.bzz", "here = 1\n")
    write(incdir / "d1" / "x.bzz", "there = 1\n")
    monkeypatch.setenv("BUZZ_INCLUDE_PATH", f"{incdir}/d1")
    assert strings('include "x.bzz"') == ["here"]


def test_relative_to_cwd_not_to_including_file(incdir: Path) -> None:
    write(incdir / "sub" / "a.bzz", 'include "b.bzz"\n')
    write(incdir / "sub" / "b.bzz", "inner = 1\n")
    write(incdir / "b.bzz", "outer = 1\n")
    assert strings('include "sub/a.bzz"') == ["outer"]


def test_names_with_directories(incdir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write(incdir / "lib" / "include" / "v.bzz", "vv = 1\n")
    monkeypatch.setenv("BUZZ_INCLUDE_PATH", f"{incdir}/lib")
    assert strings('include "include/v.bzz"') == ["vv"]


def test_stdlib_fallback_without_env(incdir: Path) -> None:
    got = strings('include "vec2.bzz"')
    assert got[:2] == ["math", "vec2"]
    assert strings('include "include/vec2.bzz"') == got
    assert resolve_include("table.bzz") == os.path.realpath(os.path.join(STDLIB_DIR, "table.bzz"))


def test_every_stdlib_file_compiles_and_verifies(incdir: Path) -> None:
    names = sorted(n for n in os.listdir(STDLIB_DIR) if n.endswith(".bzz"))
    assert names == ["arrows.bzz", "matrix.bzz", "neighbors.bzz", "queue.bzz", "string.bzz",
                     "table.bzz", "vec2.bzz"]
    for n in names:
        compile_file_module(os.path.join(STDLIB_DIR, n)).verify()


def test_queue_includes_string_and_table(incdir: Path) -> None:
    m = module('include "queue.bzz"')
    files = [os.path.basename(f) for f in m.files]
    assert files == ["<string>", "queue.bzz", "string.bzz", "table.bzz"]


def test_include_twice_in_sequence_runs_twice(incdir: Path) -> None:
    write(incdir / "a.bzz", "n = n + 1\nfunction fa() {}\n")
    m = module('n = 0\ninclude "a.bzz"\ninclude "./a.bzz"\n')
    assert listing(m).count("GSTORE n") == 3
    assert len(m.hoist) == 2 and len(m.funcs) == 3


def test_self_include_is_skipped(incdir: Path) -> None:
    write(incdir / "a.bzz", 'a = 1\ninclude "a.bzz"\nb = 2\n')
    m = compile_file_module("a.bzz")
    assert listing(m) == ["PUSHI 1", "GSTORE a", "PUSHI 2", "GSTORE b", "DONE"]


def test_chain_cycle_is_skipped_but_not_siblings(incdir: Path) -> None:
    write(incdir / "a.bzz", 'a = 1\ninclude "b.bzz"\n')
    write(incdir / "b.bzz", 'b = 1\ninclude "a.bzz"\ninclude "c.bzz"\n')
    write(incdir / "c.bzz", "c = 1\n")
    m = module('include "a.bzz"\ninclude "c.bzz"\n')
    assert [i for i in listing(m) if i.startswith("GSTORE")] == ["GSTORE a", "GSTORE b", "GSTORE c", "GSTORE c"]


def test_main_file_on_chain_is_skipped(incdir: Path) -> None:
    write(incdir / "main.bzz", 'x = 1\ninclude "lib.bzz"\n')
    write(incdir / "lib.bzz", 'y = 1\ninclude "main.bzz"\n')
    assert [i for i in listing(compile_file_module("main.bzz")) if "STORE" in i] == ["GSTORE x", "GSTORE y"]


def test_main_file_located_with_search_rules(incdir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write(incdir / "d" / "prog.bzz", "p = 1\n")
    monkeypatch.setenv("BUZZ_INCLUDE_PATH", str(incdir / "d"))
    m = compile_file_module("prog.bzz")
    assert m.files == [os.path.realpath(incdir / "d" / "prog.bzz")]
    assert isinstance(compile_file(incdir / "d" / "prog.bzz"), bytes)


def test_missing_main_file(incdir: Path) -> None:
    with pytest.raises(BuzzCompileError) as ei:
        compile_file("nope.bzz")
    assert str(ei.value) == "Can't read 'nope.bzz'"


def test_missing_include(incdir: Path) -> None:
    e = error('x = 1\n  include "missing.bzz"\n')
    assert (e.message, e.line, e.col) == ("Can't read 'missing.bzz'", 2, 2)


def test_directory_is_not_readable_source(incdir: Path) -> None:
    (incdir / "adir").mkdir()
    assert error('include "adir"').message == "Can't read 'adir'"


def test_include_errors(incdir: Path) -> None:
    e = error("include x")
    assert (e.message, e.line, e.col) == ("Syntax error: expected string after include", 1, 8)
    e = error("include\n'a.bzz'")
    assert (e.message, e.line, e.col) == ("Syntax error: expected string after include", 1, 7)
    e = error('include "abc\nx"')
    assert (e.message, e.line, e.col) == ("Syntax error: expected end of string", 1, 8)
    e = error("x = 1 include")
    assert e.message == "Syntax error: expected string after include"


def test_include_only_as_whole_word(incdir: Path) -> None:
    assert strings("included = 1 includes = 2 x_include = 3") == ["included", "includes", "x_include"]


def test_include_name_is_not_unescaped(incdir: Path) -> None:
    write(incdir / "a\\n.bzz", "odd = 1\n")
    assert strings('include "a\\n.bzz"') == ["odd"]


def test_included_file_error_reports_its_path(incdir: Path) -> None:
    write(incdir / "bad.bzz", "ok = 1\n\n  x = @\n")
    e = error('include "bad.bzz"')
    assert (e.file, e.line, e.col) == (os.path.realpath(incdir / "bad.bzz"), 3, 6)
    assert str(e).splitlines()[1] == "  x = @"


def test_hoisting_includes_included_functions_in_source_order(incdir: Path) -> None:
    write(incdir / "lib.bzz", "function libf() {}\n")
    m = module('function first() {}\ninclude "lib.bzz"\nfunction last() {}\n')
    assert [m.strings[n].decode() for n, _ in m.hoist] == ["first", "libf", "last"]


def test_compile_source_returns_bytes(incdir: Path) -> None:
    assert compile_source("x = 1")[:4] == b"\x89BZC"
