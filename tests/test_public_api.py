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
