"""The C-level suites of the VM, run from pytest so that the test command covers them.

* ``make -C csrc/bvm test``: builds the VM with ``-Wall -Wextra -Wpedantic -Werror``
  (a warning fails the build), runs the core's script tests, the verifier tests and
  the C API tests (``csrc/tools/tests``);
* ``csrc/tools/libtests``: every built-in against exact outputs and error messages;
* ``make -C csrc/tools/swarmtests test``: the swarm runtime (messages, stigmergy,
  swarms) on a multi-robot C driver.

They need ``make`` and a C compiler, as building PyBuzz does.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src")}


def _run(cmd: list[str]) -> str:
    proc = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    return out


def test_vm_core_builds_warning_free_and_passes_its_tests() -> None:
    out = _run(["make", "-s", "-C", "csrc/bvm", "test"])
    assert "ALL PASSED" in out
    assert "warning:" not in out


def test_builtin_library_snippets() -> None:
    _run(["make", "-s", "-C", "csrc/bvm"])
    out = _run([sys.executable, "csrc/tools/libtests/run.py"])
    assert " passed" in out and "FAIL" not in out


def test_swarm_runtime_suite() -> None:
    _run(["make", "-s", "-C", "csrc/bvm"])
    out = _run(["make", "-s", "-C", "csrc/tools/swarmtests", "test"])
    assert "swarm tests passed" in out and "FAIL" not in out
