"""The public API: everything a user needs is reachable from ``import pybuzz``."""
from __future__ import annotations

import ast
from pathlib import Path

import pybuzz
import pybuzz._bvm as _bvm


def test_dir_lists_every_public_name_and_nothing_leaked() -> None:
    names = dir(pybuzz)
    assert names == sorted(pybuzz.__all__)
    for expected in ("BuzzVM", "BuzzModule", "CommHub", "GroundStation", "load_module",
                     "BuzzGlobals", "BuzzUserdata", "HubStats", "Link", "RobotError",
                     "Command", "HOOKS", "FlightReport", "run_sweep", "BuzzError"):
        assert expected in names
    for leaked in ("Any", "annotations", "errors", "_LAZY", "_errors_all"):
        assert leaked not in names


def test_every_public_name_resolves() -> None:
    for name in pybuzz.__all__:
        assert getattr(pybuzz, name) is not None, name
    assert pybuzz.BuzzModule is _bvm.BuzzModule
    assert callable(pybuzz.run_sweep) and pybuzz.run_sweep.__module__ == "pybuzz.sweep.runner"
    assert not callable(pybuzz.sweep)                  # the subpackage, a plain module


def test_the_stubs_cover_the_extension() -> None:
    stub = ast.parse((Path(_bvm.__file__).parent / "_bvm.pyi").read_text())
    declared = {n.name for n in stub.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    declared |= {t.id for n in stub.body if isinstance(n, ast.AnnAssign)
                 for t in [n.target] if isinstance(t, ast.Name)}
    public = {n for n, v in vars(_bvm).items() if not n.startswith("_")
              and (isinstance(v, type) or callable(v)) and getattr(v, "__module__", "") ==
              "pybuzz._bvm"}
    assert public <= declared, public - declared
    # and every member the stubs give BuzzVM exists
    members = {n.name if isinstance(n, ast.FunctionDef) else n.target.id
               for c in stub.body if isinstance(c, ast.ClassDef) and c.name == "BuzzVM"
               for n in c.body if isinstance(n, (ast.FunctionDef, ast.AnnAssign))}
    for m in members:
        assert hasattr(_bvm.BuzzVM, m), m


def test_one_magic_and_version_for_the_vm_the_compiler_and_the_tools() -> None:
    import importlib.util

    from pybuzz.compiler import bytecode

    assert _bvm.BYTECODE_MAGIC == bytecode.MAGIC == b"\x89BZC"
    assert _bvm.BYTECODE_VERSION == (bytecode.VERSION_MAJOR, bytecode.VERSION_MINOR)
    tool = Path(__file__).resolve().parents[1] / "csrc" / "tools" / "mkbo.py"
    if tool.exists():                       # a source checkout: the assembler reads bvm.h
        spec = importlib.util.spec_from_file_location("mkbo", tool)
        assert spec is not None and spec.loader is not None
        mkbo = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mkbo)
        assert (mkbo.MAGIC, mkbo.VERSION_MAJOR, mkbo.VERSION_MINOR) == \
            (_bvm.BYTECODE_MAGIC, *_bvm.BYTECODE_VERSION)
