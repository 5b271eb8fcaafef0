"""The README and docs/language.md are true: their commands and examples run.

* ``test_readme_commands`` runs every ``sh`` block of README.md line by line and
  every ``python`` block, in a temporary directory holding copies of
  ``examples/`` and ``buzz_scripts/``, and requires status 0.  Set-up lines
  (``pip install``, virtual environments, the test suite itself, rebuilds) are
  not run; the study runs with ``--flights 1`` and the sweep with ``--seeds 2``
  (the same commands, smaller).  ``pybuzz emulate`` runs in the background for
  the rest of its block.  A one-command block followed by a ``text`` block must
  print that text; the analysis command must reproduce the study's
  ``table.md``.
* ``test_language_guide_examples`` runs every ``buzz`` block of
  docs/language.md and compares its ``log`` output with the ``text`` block that
  follows it.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", re.M | re.S)
#: README lines that set up the machine rather than use PyBuzz
SETUP = ("pip install", "python3 -m venv", "apt-get", "bash .ci/run", "python -m pytest",
         "python setup.py", "PYBUZZ_SANITIZE=1")
#: smaller versions of the long commands
SMALLER = {"pybuzz experiment fabric": " --flights 1 --no-progress",
           "pybuzz sweep examples/": " --seeds 2 --no-progress"}


def blocks(path: Path) -> list[tuple[str, str]]:
    """(language, text) of every fenced block of ``path``."""
    return FENCE.findall(path.read_text(encoding="utf-8"))


def _command(line: str) -> str:
    """A README line without its trailing comment (two spaces then ``#``)."""
    return re.split(r"\s{2,}#", line, maxsplit=1)[0].strip()


def _screen(text: str) -> str:
    """``text`` without progress bars (tqdm's lines and their blank erasures)."""
    kept = []
    for line in text.splitlines(keepends=True):
        line = line.rsplit("\r", 1)[-1]
        if re.search(r"\d+%\|", line) or not line.strip():
            continue
        kept.append(line)
    return "".join(kept)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.slow
def test_readme_commands(tmp_path: Path) -> None:
    for name in ("examples", "buzz_scripts"):
        shutil.copytree(REPO / name, tmp_path / name)
    env = _env()
    found = blocks(REPO / "README.md")
    ran = 0
    for k, (lang, text) in enumerate(found):
        if lang == "python":
            res = subprocess.run([sys.executable, "-c", text], cwd=tmp_path, env=env,
                                 capture_output=True, text=True, timeout=600)
            assert res.returncode == 0, f"python block {k}:\n{text}\n{res.stderr}"
            ran += 1
            continue
        if lang != "sh":
            continue
        background: list[subprocess.Popen[str]] = []
        commands = [_command(line) for line in text.splitlines()]
        commands = [c for c in commands if c]
        try:
            for cmd in commands:
                # set-up steps are skipped; what follows them in a line is run
                parts = [part.strip() for part in cmd.split("&&")]
                parts = [part for part in parts if not part.startswith(SETUP)]
                if not parts:
                    continue
                cmd = " && ".join(parts)
                for prefix, extra in SMALLER.items():
                    if cmd.startswith(prefix):
                        cmd += extra
                if cmd.startswith("pybuzz emulate"):
                    background.append(subprocess.Popen(
                        ["bash", "-c", f"exec {cmd}"], cwd=tmp_path, env=env,
                        stdout=subprocess.PIPE, text=True))
                    first = background[-1].stdout.readline()        # type: ignore[union-attr]
                    assert first.startswith("crazyflie 0: udp://127.0.0.1:"), first
                    continue
                res = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=tmp_path,
                                     env=env, capture_output=True, text=True, timeout=900)
                assert res.returncode == 0, f"{cmd}\n{res.stdout}\n{res.stderr}"
                ran += 1
                if cmd.startswith("python -m pybuzz.analysis"):
                    assert res.stdout == (tmp_path / "results" / "table.md").read_text()
                nxt = found[k + 1] if k + 1 < len(found) else ("", "")
                if len(commands) == 1 and nxt[0] == "text":
                    assert res.stdout + _screen(res.stderr) == nxt[1], cmd
        finally:
            for proc in background:
                proc.terminate()
                proc.wait(timeout=30)
    assert ran >= 15


def test_language_guide_examples() -> None:
    import pybuzz

    found = blocks(REPO / "docs" / "language.md")
    checked = 0
    for k, (lang, text) in enumerate(found):
        if lang != "buzz":
            continue
        lines: list[str] = []
        vm = pybuzz.BuzzVM(robot_id=1, script=text, log=lines.append)
        vm.close()
        nxt = found[k + 1] if k + 1 < len(found) else ("", "")
        expected = nxt[1] if nxt[0] == "text" else ""
        assert "".join(f"{line}\n" for line in lines) == expected, text
        checked += 1
    assert checked >= 6


def test_readme_names_only_existing_files() -> None:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    names = set(re.findall(r"(?:buzz_scripts|examples|docs|benchmarks)/[\w./-]+\.\w+", text))
    assert names, "no file named?"
    missing = sorted(n for n in names if not (REPO / n).exists()
                     and not n.endswith(".bo"))          # .bo files are made by the commands
    assert missing == []
