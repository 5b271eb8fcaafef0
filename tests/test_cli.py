"""The ``pybuzz`` command line: compile, run, disasm."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from pybuzz import cli
from pybuzz.compiler import compile_file, compile_source, disassemble
from pybuzz.errors import BuzzCompileError

REPO = Path(__file__).resolve().parent.parent


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m pybuzz ARGS`` and capture its output."""
    return subprocess.run([sys.executable, "-m", "pybuzz", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)

HELLO = 'x = 7\nlog("x = ", x, " half = ", x / 2.0)\n'


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_run_bzz(tmp_path: Path) -> None:
    _write(tmp_path, "hello.bzz", HELLO)
    res = run_cli("run", "hello.bzz", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "x = 7 half = 3.500000\nhello.bo: execution terminated correctly\n\n"
    assert res.stderr == ""


def test_run_uses_robot_id_1_and_only_the_top_level(tmp_path: Path) -> None:
    _write(tmp_path, "t.bzz", "log(id)\nfunction init() { log(\"init\") }\n"
                              "function step() { log(\"step\") }\n")
    res = run_cli("run", "t.bzz", cwd=tmp_path)
    assert (res.returncode, res.stdout) == (0, "1\nt.bo: execution terminated correctly\n\n")


def test_compile_then_run_bo(tmp_path: Path) -> None:
    src = _write(tmp_path, "hello.bzz", HELLO)
    res = run_cli("compile", "hello.bzz", cwd=tmp_path)
    assert (res.returncode, res.stdout, res.stderr) == (0, "", "")
    bo = tmp_path / "hello.bo"
    assert bo.read_bytes() == compile_file(src)
    res = run_cli("run", "hello.bo", cwd=tmp_path)
    assert res.returncode == 0
    assert res.stdout == "x = 7 half = 3.500000\nhello.bo: execution terminated correctly\n\n"


def test_compile_output_option_and_includes(tmp_path: Path) -> None:
    libs = tmp_path / "libs"
    libs.mkdir()
    _write(libs, "util.bzz", "function triple(v) { return 3 * v }\n")
    _write(tmp_path, "main.bzz", 'include "util.bzz"\nlog(triple(5))\n')
    res = run_cli("compile", "main.bzz", "-o", "out/prog.bo", "-I", "libs", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz compile: -o out/prog.bo: directory out does not exist\n")
    (tmp_path / "out").mkdir()
    res = run_cli("compile", "main.bzz", "-o", "out/prog.bo", "-I", "libs", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    res = run_cli("run", "out/prog.bo", cwd=tmp_path)
    assert res.stdout == "15\nout/prog.bo: execution terminated correctly\n\n"
    res = run_cli("run", "-I", str(libs), "main.bzz", cwd=tmp_path)
    assert res.stdout == "15\nmain.bo: execution terminated correctly\n\n"


def test_runtime_error_report(tmp_path: Path) -> None:
    src = _write(tmp_path, "bad.bzz", 'log("before")\nfunction half(x) {\n  return x / 2\n}\n'
                                      'log(half("eight"))\nlog("unreachable")\n')
    res = run_cli("run", "bad.bzz", cwd=tmp_path)
    assert res.returncode == 1
    assert res.stdout == "before\n"
    assert res.stderr == (f"bad.bo: execution terminated abnormally at {os.path.realpath(src)}:3:11"
                          " : type mismatch: expected integer or float, got string\n\n")


def test_runtime_error_without_debug_info(tmp_path: Path) -> None:
    code = compile_source("x = 1\ny = x.z\n")
    ndebug = struct.unpack_from("<I", code, 32)[0]
    stripped = bytearray(code[:len(code) - 16 * ndebug])
    struct.pack_into("<I", stripped, 32, 0)
    (tmp_path / "nodebug.bo").write_bytes(bytes(stripped))
    res = run_cli("run", "nodebug.bo", cwd=tmp_path)
    assert res.returncode == 1
    prefix = "nodebug.bo: execution terminated abnormally at bytecode offset "
    assert res.stderr.startswith(prefix)
    offset, _, message = res.stderr[len(prefix):].partition(": ")
    assert offset.isdigit()
    assert message == "type mismatch: expected table, got integer (reading key 'z' of 'x')\n\n"


def test_compile_error_report(tmp_path: Path) -> None:
    src = _write(tmp_path, "broken.bzz", "x = 1\ny = = 2\n")
    with pytest.raises(BuzzCompileError) as info:
        compile_file(src)
    for command in ("compile", "run", "disasm"):
        res = run_cli(command, "broken.bzz", cwd=tmp_path)
        assert res.returncode == 1
        assert res.stdout == ""
        assert res.stderr == f"{info.value}\n"
        assert res.stderr.startswith(f"{os.path.realpath(src)}:2:")
    assert not (tmp_path / "broken.bo").exists()


def test_bad_bytecode_and_missing_files(tmp_path: Path) -> None:
    (tmp_path / "junk.bo").write_bytes(b"not a module")
    res = run_cli("run", "junk.bo", cwd=tmp_path)
    assert res.returncode == 1
    assert res.stderr.startswith("pybuzz run: junk.bo: ")
    res = run_cli("disasm", "junk.bo", cwd=tmp_path)
    assert res.returncode == 1 and res.stderr.startswith("pybuzz disasm: junk.bo: ")
    for command in ("compile", "run", "disasm"):
        res = run_cli(command, "nope.bzz", cwd=tmp_path)
        assert (res.returncode, res.stderr) == (1, f"pybuzz {command}: nope.bzz: no such file\n")
    res = run_cli("run", "nope.bo", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (1, "pybuzz run: nope.bo: no such file\n")


def test_disasm(tmp_path: Path) -> None:
    src = _write(tmp_path, "d.bzz", "function sq(v) {\n  return v * v\n}\nr = sq(3)\n")
    res = run_cli("disasm", "d.bzz", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    code = compile_file(src)
    assert res.stdout == disassemble(code)
    lines = res.stdout.splitlines()
    assert lines[0].startswith("; module version 1.0: ")
    real = os.path.realpath(src)
    mul = [line for line in lines if " MUL " in line or line.split()[1:2] == ["MUL"]]
    assert len(mul) == 1 and mul[0].endswith(f"; {real}:2:11")
    assert any(line.startswith("function 1 sq:") for line in lines)
    (tmp_path / "d.bo").write_bytes(code)
    res2 = run_cli("disasm", "d.bo", cwd=tmp_path)
    assert res2.stdout == res.stdout


def test_run_options(tmp_path: Path) -> None:
    _write(tmp_path, "o.bzz", "log(id, \" \", math.rng.uniform(1000))\nwhile (1) {}\n")
    res = run_cli("run", "--robot-id", "7", "--seed", "3", "--budget", "1000", "o.bzz",
                  cwd=tmp_path)
    again = run_cli("run", "--robot-id", "7", "--seed", "3", "--budget", "1000", "o.bzz",
                    cwd=tmp_path)
    assert res.returncode == 1
    assert res.stdout == again.stdout and res.stdout.startswith("7 ")
    assert res.stderr.startswith(f"o.bo: execution terminated abnormally at "
                                 f"{os.path.realpath(tmp_path / 'o.bzz')}:2:")
    assert res.stderr.endswith(" : instruction budget exceeded\n\n")
    res = run_cli("run", "--robot-id", "70000", "o.bzz", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz run: argument --robot-id: must be in 0..65535, got 70000 "
           "(see 'pybuzz run --help')\n")


def test_usage_errors() -> None:
    res = run_cli()
    assert (res.returncode, res.stderr) == (
        2, "pybuzz: the following arguments are required: COMMAND (see 'pybuzz --help')\n")
    res = run_cli("frobnicate")
    assert res.returncode == 2
    res = run_cli("--version")
    assert (res.returncode, res.stdout) == (0, "pybuzz 0.1.0\n")


def test_main_in_process(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = _write(tmp_path, "p.bzz", 'log("in process")\n')
    assert cli.main(["run", str(src)]) == 0
    out = capsys.readouterr().out
    assert out == f"in process\n{str(src)[:-4]}.bo: execution terminated correctly\n\n"
    assert cli.main(["compile", str(src)]) == 0
    assert (tmp_path / "p.bo").exists()
    assert [c.__name__ for c in cli.COMMANDS] == ["_add_compile", "_add_run", "_add_disasm", "_add_swarm",
                                                 "_add_fly", "_add_emulate", "_add_experiment",
                                                 "_add_sweep"]


def test_example_hello_runs() -> None:
    res = run_cli("run", "examples/hello.bzz", cwd=REPO)
    assert res.returncode == 0, res.stderr
    assert res.stdout == ("Hello from robot 1: 7 squared is 49\n"
                          "examples/hello.bo: execution terminated correctly\n\n")


def test_console_script_entry_point() -> None:
    import importlib

    text = (REPO / "pyproject.toml").read_text()
    if sys.version_info >= (3, 11):
        import tomllib

        target = tomllib.loads(text)["project"]["scripts"]["pybuzz"]
    else:   # no TOML reader in the standard library: find the line
        assert '\npybuzz = "pybuzz.cli:main"\n' in text
        target = "pybuzz.cli:main"
    assert target == "pybuzz.cli:main"
    module, _, attr = target.partition(":")
    assert getattr(importlib.import_module(module), attr) is cli.main
