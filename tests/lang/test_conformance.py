"""Language conformance corpus: every ``cases/NAME.bzz`` is run and checked.

Each case is a Buzz script plus one or more expectation files:

``NAME.out``
    the exact text printed through ``log`` (one line per ``log`` call, each
    followed by a newline).  For error cases it is the output printed before
    the error.  A missing ``.out`` means "no output".
``NAME.err``
    the script must stop with a :class:`pybuzz.BuzzRuntimeError` whose
    ``.message`` matches the last line of the file.
``NAME.cerr``
    the script must be rejected by :func:`pybuzz.compiler.compile_file` with a
    :class:`pybuzz.BuzzCompileError` whose ``.message`` matches the last line.

In ``.err``/``.cerr`` files, optional header lines ``line: N`` and ``col: N``
pin the reported position (only where upstream's documentation
makes it certain).  The message is compared exactly, except that each
``...`` in it stands for any text (used where the reference describes a
message family but not its exact wording, e.g. the detail after
``not enough local symbols``).

Each case runs in its own empty temporary working directory (``io`` cases
create files there) with ``BuzzVM(robot_id=1, log=lines.append)``, like the
reference command-line runner.  Standard libraries (``include "vec2.bzz"``)
are found through the bundled library directory.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import pytest

import pybuzz
import pybuzz.compiler

CASES_DIR = Path(__file__).resolve().parent / "cases"

#: Guard against hangs: far above what any case needs (the slowest uses ~1e5).
BUDGET = 50_000_000


@dataclass
class Expectation:
    """A parsed ``.err`` / ``.cerr`` file."""

    message: str
    line: Optional[int] = None
    col: Optional[int] = None

    def matches(self, actual: str) -> bool:
        if "..." not in self.message:
            return actual == self.message
        pattern = ".*".join(re.escape(p) for p in self.message.split("..."))
        return re.fullmatch(pattern, actual, flags=re.S) is not None


@dataclass
class Case:
    name: str
    source: Path
    out: str
    err: Optional[Expectation]
    cerr: Optional[Expectation]


def _parse_expectation(path: Path) -> Expectation:
    lines = [ln for ln in path.read_text().split("\n") if ln != ""]
    exp_line: Optional[int] = None
    exp_col: Optional[int] = None
    while lines and re.fullmatch(r"(line|col): \d+", lines[0]):
        key, value = lines.pop(0).split(": ")
        if key == "line":
            exp_line = int(value)
        else:
            exp_col = int(value)
    assert len(lines) == 1, f"{path}: expected exactly one message line"
    return Expectation(lines[0], exp_line, exp_col)


def load_cases() -> list[Case]:
    cases = []
    for src in sorted(CASES_DIR.glob("*.bzz")):
        stem = src.with_suffix("")
        out_path = stem.with_suffix(".out")
        err_path = stem.with_suffix(".err")
        cerr_path = stem.with_suffix(".cerr")
        out = out_path.read_text() if out_path.exists() else ""
        err = _parse_expectation(err_path) if err_path.exists() else None
        cerr = _parse_expectation(cerr_path) if cerr_path.exists() else None
        assert not (err and cerr), f"{src.name}: both .err and .cerr"
        assert out_path.exists() or err or cerr, f"{src.name}: no expectation file"
        cases.append(Case(src.stem, src, out, err, cerr))
    return cases


CASES = load_cases()
RUN_CASES = [c for c in CASES if c.cerr is None]
COMPILE_ERROR_CASES = [c for c in CASES if c.cerr is not None]


def _joined(lines: list[str]) -> str:
    return "".join(line + "\n" for line in lines)


def _run(case: Case) -> tuple[list[str], Optional[BaseException]]:
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=BUDGET)
    try:
        vm.load(str(case.source))
    except pybuzz.BuzzError as exc:  # noqa: PERF203 - we want the exception object
        return lines, exc
    finally:
        vm.close()
    return lines, None


def test_corpus_is_large_enough() -> None:
    assert len(CASES) >= 150
    assert len(COMPILE_ERROR_CASES) >= 20
    assert sum(1 for c in CASES if c.err) >= 50


@pytest.mark.parametrize("case", RUN_CASES, ids=[c.name for c in RUN_CASES])
def test_case(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("BUZZ_INCLUDE_PATH", raising=False)
    lines, exc = _run(case)
    if case.err is None:
        if exc is not None:
            pytest.fail(f"unexpected {type(exc).__name__}: {exc}\noutput so far:\n{_joined(lines)}")
        assert _joined(lines) == case.out
        return
    assert exc is not None, f"expected runtime error {case.err.message!r}; output:\n{_joined(lines)}"
    assert isinstance(exc, pybuzz.BuzzRuntimeError), f"{type(exc).__name__}: {exc}"
    assert case.err.matches(exc.message), f"message {exc.message!r} != {case.err.message!r}"
    assert _joined(lines) == case.out
    if case.err.line is not None:
        assert exc.line == case.err.line, f"error reported at {exc.position}"
        assert exc.file is not None and Path(exc.file).name == case.source.name
    if case.err.col is not None:
        assert exc.col == case.err.col, f"error reported at {exc.position}"


@pytest.mark.parametrize("case", RUN_CASES, ids=[c.name for c in RUN_CASES])
def test_case_from_bytecode(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Compiling is deterministic and the bytecode alone reproduces the case."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("BUZZ_INCLUDE_PATH", raising=False)
    bytecode = pybuzz.compiler.compile_file(str(case.source))
    assert pybuzz.compiler.compile_file(str(case.source)) == bytecode
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=BUDGET)
    try:
        if case.err is None:
            vm.load(bytecode)
        else:
            with pytest.raises(pybuzz.BuzzRuntimeError) as info:
                vm.load(bytecode)
            assert case.err.matches(info.value.message)
    finally:
        vm.close()
    assert _joined(lines) == case.out


@pytest.mark.parametrize("case", COMPILE_ERROR_CASES, ids=[c.name for c in COMPILE_ERROR_CASES])
def test_compile_error(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("BUZZ_INCLUDE_PATH", raising=False)
    assert case.cerr is not None
    with pytest.raises(pybuzz.BuzzCompileError) as info:
        pybuzz.compiler.compile_file(str(case.source))
    err = info.value
    assert case.cerr.matches(err.message), f"message {err.message!r} != {case.cerr.message!r}"
    if case.cerr.line is not None:
        assert err.line == case.cerr.line, f"reported at {err.file}:{err.line}:{err.col}"
    if case.cerr.col is not None:
        assert err.col == case.cerr.col, f"reported at {err.file}:{err.line}:{err.col}"


@pytest.mark.parametrize("case", COMPILE_ERROR_CASES, ids=[c.name for c in COMPILE_ERROR_CASES])
def test_compile_error_through_vm(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Loading a script that does not compile raises the compile error, runs nothing."""
    monkeypatch.chdir(tmp_path)
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=BUDGET)
    try:
        with pytest.raises(pybuzz.BuzzCompileError):
            vm.load(str(case.source))
    finally:
        vm.close()
    assert lines == []


# --------------------------------------------------------------- special cases

def _load_source(text: str, tmp_path: Path) -> tuple[list[str], Optional[BaseException]]:
    src = tmp_path / "case.bzz"
    src.write_text(text)
    return _run(Case("inline", src, "", None, None))


def test_clone_of_cyclic_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """CLONE-CYCLES: cloning a table that contains itself must not crash.

    Either sharing is preserved (the clone's self-reference points to the
    clone) or a runtime error is raised; both are allowed by the reference.
    """
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        't = {.name = "t"}\n'
        "t.me = t\n"
        "c = clone(t)\n"
        'log(c.name, " ", c == t, " ", c.me == c, " ", c.me.me == c, " ", size(c))\n'
        'log("end")\n', tmp_path)
    if exc is None:
        assert lines == ["t 0 1 1 2", "end"]
    else:
        assert isinstance(exc, pybuzz.BuzzRuntimeError)
        assert lines == []


def test_clone_of_shared_subtable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A clone is a deep copy: it never aliases the original's sub-tables."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        "s = {.v = 1}\n"
        "t = {.a = s, .b = s}\n"
        "c = clone(t)\n"
        "c.a.v = 5\n"
        'log(s.v, " ", c.a.v, " ", c.a != s, " ", c.b != s)\n', tmp_path)
    assert exc is None, exc
    assert lines[0].startswith("1 5 1 1")


def test_ex19_position_names_the_script(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runtime error positions name the canonical absolute path of the script."""
    monkeypatch.chdir(tmp_path)
    case = next(c for c in CASES if c.name == "ex19_error_after_output")
    _, exc = _run(case)
    assert isinstance(exc, pybuzz.BuzzRuntimeError)
    assert exc.file == os.path.realpath(case.source)


def test_printing_of_closures_and_userdata(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Closure and userdata addresses are implementation-specific; the forms are not."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        "function f() {}\n"
        "log(f)\n"
        "log(function() {})\n"
        "log(log, \" \", math.sqrt)\n"
        "h = io.fopen(\"p.txt\", \"w\")\n"
        "log(h.handle)\n", tmp_path)
    assert exc is None, exc
    assert re.fullmatch(r"\[n-closure @\d+\]", lines[0]), lines
    assert re.fullmatch(r"\[n-closure @\d+\]", lines[1]), lines
    assert lines[0] != lines[1]
    assert re.fullmatch(r"\[c-closure @\d+\] \[c-closure @\d+\]", lines[2]), lines
    assert re.fullmatch(r"\[userdata @0x[0-9a-f]+\]", lines[3]), lines


def test_error_inside_included_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An error raised in library code is reported in the library file."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source('include "vec2.bzz"\nlog("x")\nlog(math.vec2.length(5))\n', tmp_path)
    assert lines == ["x"]
    assert isinstance(exc, pybuzz.BuzzTypeError), exc
    assert exc.message.startswith("type mismatch: expected table, got integer (reading key ")
    assert exc.file is not None and Path(exc.file).name == "vec2.bzz"


def test_runtime_error_classes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The exception class follows the error code (errors.py)."""
    monkeypatch.chdir(tmp_path)
    expected = {"arith_div_zero_var": pybuzz.BuzzArithmeticError,
                "arith_add_string": pybuzz.BuzzTypeError,
                "ex20_missing_parameter": pybuzz.BuzzArgumentError,
                "rec_depth_exceeded": pybuzz.BuzzStackError,
                "swarm_unknown_id": pybuzz.BuzzSwarmError,
                "builtin_int_argcount": pybuzz.BuzzArgumentError}
    for name, cls in expected.items():
        case = next(c for c in CASES if c.name == name)
        _, exc = _run(case)
        assert isinstance(exc, cls), f"{name}: {type(exc).__name__}"


def test_native_closures_registered_once_native_dedup(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """NATIVE-DEDUP: methods of tables built by natives are registered once (stable [c-closure @N])."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        "log(neighbors.kin().count)\nlog(neighbors.kin().count)\n"
        "log(swarm.create(1).join)\nlog(swarm.create(2).join)\n"
        "log(stigmergy.create(1).put)\nlog(stigmergy.create(2).put)\n", tmp_path)
    assert exc is None, exc
    assert lines[0] == lines[1] and lines[2] == lines[3] and lines[4] == lines[5], lines
    assert all(re.fullmatch(r"\[c-closure @\d+\]", line) for line in lines), lines


@pytest.mark.parametrize("value", [
    "stigmergy.create(1)",                                   # holds a userdata
    "io.fopen(\"h.txt\", \"w\").handle",                     # userdata
    "mk(1)",                                                 # closure with a captured local
])
@pytest.mark.parametrize("sink", ["neighbors.broadcast(\"topic\", V)", "stigmergy.create(9).put(\"k\", V)"])
def test_unserialisable_values_are_rejected_serialise_limits(value: str, sink: str, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """SERIALISE-LIMITS: broadcasting or putting a value that cannot be sent is a runtime error."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        "function mk(a) { return function() { return a } }\n"
        'log("before")\n' + sink.replace("V", value) + '\nlog("after")\n', tmp_path)
    assert lines == ["before"], lines
    assert isinstance(exc, pybuzz.BuzzRuntimeError), exc


def test_serialisable_values_are_accepted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        "function named() { return 1 }\n"
        'neighbors.broadcast("t", {.a = 1, .b = {.c = "x", .d = 2.5}, .f = named, .g = function() { return 2 }})\n'
        'stigmergy.create(3).put("k", {.n = nil, .s = "s"})\n'
        'log("ok")\n', tmp_path)
    assert exc is None, exc
    assert lines == ["ok"]


def test_stigmergy_map_unusual_keys(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """STIGMERGY-MAP-KEYS: entries with a nil/table key are skipped by v.map, or raise the key error."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _load_source(
        "v = stigmergy.create(4)\n"
        'v.put("a", 1)\nv.put({}, 2)\n'
        "m = v.map(function(k, x, w) { return x * 10 })\n"
        'log(size(m), " ", m.a)\n', tmp_path)
    if exc is None:
        assert lines == ["1 10"]
    else:
        assert isinstance(exc, pybuzz.BuzzRuntimeError)
        assert exc.message == "type mismatch: a table value can't be used as table key"


# ------------------------------------------------- includes of user files

def _run_files(files: dict[str, str], main: str) -> tuple[list[str], Optional[BaseException]]:
    for name, text in files.items():
        path = Path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return _run(Case("inline", Path(main).resolve(), "", None, None))


def test_include_relative_to_working_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Relative include names resolve against the cwd, not the including file's directory."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _run_files({"lib.bzz": 'where = "cwd"\n',
                             "sub/lib.bzz": 'where = "sub"\n',
                             "sub/main.bzz": 'include "lib.bzz"\nlog(where)\n'}, "sub/main.bzz")
    assert exc is None, exc
    assert lines == ["cwd"]


def test_include_twice_runs_twice(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """INCLUDE-TWICE (kept): only files on the current include chain are skipped."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _run_files({"count.bzz": "n = n + 1\nlog(\"count \", n)\n",
                             "main.bzz": 'n = 0\ninclude "count.bzz"\ninclude "count.bzz"\n'
                                         'include "./count.bzz"\nlog(n)\n'}, "main.bzz")
    assert exc is None, exc
    assert lines == ["count 1", "count 2", "count 3", "3"]


def test_recursive_include_is_skipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    lines, exc = _run_files({"a.bzz": 'log("a start")\ninclude "b.bzz"\nlog("a end")\n',
                             "b.bzz": 'log("b start")\ninclude "a.bzz"\ninclude "main.bzz"\nlog("b end")\n',
                             "main.bzz": 'include "a.bzz"\nlog("main")\n'}, "main.bzz")
    assert exc is None, exc
    assert lines == ["a start", "b start", "b end", "a end", "main"]


def test_include_is_a_token_level_splice(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An include may appear in the middle of an expression."""
    monkeypatch.chdir(tmp_path)
    lines, exc = _run_files({"five.bzz": "5", "main.bzz": 'x = 1 + include "five.bzz" * 2\nlog(x)\n'},
                            "main.bzz")
    assert exc is None, exc
    assert lines == ["11"]


def test_included_named_functions_are_hoisted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    lines, exc = _run_files({"lib.bzz": "function helper() { return 42 }\n",
                             "main.bzz": 'log(helper())\ninclude "lib.bzz"\n'}, "main.bzz")
    assert exc is None, exc
    assert lines == ["42"]


def test_include_search_path_variable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """BUZZ_INCLUDE_PATH: colon-separated, empty entries skipped, names may contain directories."""
    monkeypatch.chdir(tmp_path)
    libs = tmp_path / "libs"
    (libs / "deep").mkdir(parents=True)
    (libs / "mylib.bzz").write_text('function greet() { return "hello" }\n')
    (libs / "deep" / "other.bzz").write_text("other = 7\n")
    monkeypatch.setenv("BUZZ_INCLUDE_PATH", f"::{tmp_path / 'missing'}:{libs}:")
    (tmp_path / "work").mkdir()
    (tmp_path / "work" / "main.bzz").write_text(
        'include "mylib.bzz"\ninclude "deep/other.bzz"\ninclude "vec2.bzz"\n'
        'log(greet(), " ", other, " ", istable(math.vec2))\n')
    monkeypatch.chdir(tmp_path / "work")
    lines: list[str] = []
    vm = pybuzz.BuzzVM(robot_id=1, log=lines.append, budget=BUDGET)
    try:
        vm.load(str(tmp_path / "work" / "main.bzz"))
    finally:
        vm.close()
    assert lines == ["hello 7 1"]


def test_include_error_in_included_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Compile errors inside an included file carry that file's canonical path and position."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.bzz").write_text("x = 1\ny = (2 +\n@)\n")
    (tmp_path / "main.bzz").write_text('log(1)\ninclude "bad.bzz"\n')
    with pytest.raises(pybuzz.BuzzCompileError) as info:
        pybuzz.compiler.compile_file(str(tmp_path / "main.bzz"))
    err = info.value
    assert err.file == os.path.realpath(tmp_path / "bad.bzz")
    assert (err.line, err.col) == (3, 0)
    assert err.message.startswith("Syntax error: unknown character '@'")


# ------------------------------------------------------------------- the CLI

CLI_CASES = ["ex01_separators", "ex07_table_keys", "ex13_math", "ex22_closures_misc",
             "lex_string_newlines", "ex27_queue_table", "ex25_io"]


@pytest.mark.parametrize("name", CLI_CASES)
def test_cli_run(name: str, tmp_path: Path) -> None:
    case = next(c for c in CASES if c.name == name)
    env = dict(os.environ)
    env.pop("BUZZ_INCLUDE_PATH", None)
    proc = subprocess.run([sys.executable, "-m", "pybuzz", "run", str(case.source)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    trailer = re.search(r"^[^\n]*: execution terminated correctly\n\n?\Z", out, flags=re.M)
    assert trailer is not None, f"no trailer in {out!r}"
    assert out[:trailer.start()] == case.out


def test_cli_runtime_error(tmp_path: Path) -> None:
    case = next(c for c in CASES if c.name == "ex19_error_after_output")
    proc = subprocess.run([sys.executable, "-m", "pybuzz", "run", str(case.source)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stdout == case.out
    assert "execution terminated abnormally" in proc.stderr
    assert "type mismatch: expected integer or float, got string" in proc.stderr


def test_cli_compile_error(tmp_path: Path) -> None:
    case = next(c for c in CASES if c.name == "syntax_if_or_outside_parens")
    proc = subprocess.run([sys.executable, "-m", "pybuzz", "run", str(case.source)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert proc.stdout == ""
    assert f"{os.path.realpath(case.source)}:2:11: Syntax error: expected identifier, found logic and/or" \
        in proc.stderr
