"""Every user mistake is one line ``pybuzz COMMAND: ...``, once, status 2 (usage) or 1.

Each case runs the real command line (``python -m pybuzz``) and checks the
exact message and the exit status; none prints a traceback.
"""
from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from pybuzz import cli, cliutil

REPO = Path(__file__).resolve().parent.parent
SCRIPT = "function init() {}\nfunction step() {}\n"
HAS_CFLIB = importlib.util.find_spec("cflib") is not None


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``python -m pybuzz ARGS`` in ``cwd``."""
    return subprocess.run([sys.executable, "-m", "pybuzz", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def script(tmp_path: Path) -> Path:
    path = tmp_path / "s.bzz"
    path.write_text(SCRIPT)
    return path


def _usage(command: str, text: str) -> str:
    return f"pybuzz {command}: {text} (see 'pybuzz {command} --help')\n"


@pytest.mark.parametrize("argv, message", [
    (["--range", "-1"], "argument -r/--range: must be > 0, got -1"),
    (["--loss", "1.5"], "argument --loss: must be in 0..1, got 1.5"),
    (["--latency", "-1"], "argument --latency: must be >= 0, got -1"),
    (["--packet-size", "0"], "argument --packet-size: must be >= 5, got 0"),
    (["--budget", "-1"], "argument --budget: must be >= 0, got -1"),
    (["--watchdog", "-0.5"], "argument --watchdog: must be >= 0, got -0.5"),
    (["--range-noise", "-1"], "argument --range-noise: must be >= 0, got -1"),
    (["--dt", "0"], "argument --dt: must be > 0, got 0"),
    (["--max-speed", "-1"], "argument --max-speed: must be > 0, got -1"),
    (["--spacing", "0"], "argument --spacing: must be > 0, got 0"),
    (["--robots", "many"], "argument -n/--robots: expected an integer, got 'many'"),
])
def test_swarm_bad_arguments(tmp_path: Path, script: Path, argv: list[str], message: str) -> None:
    res = run_cli("swarm", script.name, *argv, cwd=tmp_path)
    assert (res.returncode, res.stdout, res.stderr) == (2, "", _usage("swarm", message))


def test_swarm_unwritable_save_is_refused_before_running(tmp_path: Path, script: Path) -> None:
    res = run_cli("swarm", script.name, "--save", "/nonexistent/dir/t.npz", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz swarm: --save /nonexistent/dir/t.npz: directory /nonexistent/dir does not "
           "exist\n")
    res = run_cli("swarm", script.name, "--report", "/nonexistent/r.csv", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz swarm: --report /nonexistent/r.csv: directory /nonexistent does not exist\n")


def test_missing_files(tmp_path: Path) -> None:
    for command in ("run", "compile", "disasm", "swarm"):
        res = run_cli(command, "nofile.bzz", cwd=tmp_path)
        assert (res.returncode, res.stderr) == (1, f"pybuzz {command}: nofile.bzz: no such file\n")
    res = run_cli("sweep", "nofile.toml", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (1, "pybuzz sweep: nofile.toml: no such file\n")


def test_sweep_file_errors(tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text('experiment = "fabric\nseeds = 2\n')
    res = run_cli("sweep", "bad.toml", "--dry-run", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz sweep: bad.toml: invalid TOML: Illegal character '\\n' (at line 1, "
           "column 21)\n")
    (tmp_path / "neg.toml").write_text('experiment = "fabric"\nseeds = 2\n[grid]\ngain = [-1.0]\n')
    res = run_cli("sweep", "neg.toml", "--dry-run", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz sweep: neg.toml: grid point gain=-1.0: gain must be a finite number >= 0, "
           "got -1.0\n")
    res = run_cli("sweep", "neg.toml", "--workers", "0", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, _usage("sweep", "argument --workers: must be >= 1, got 0"))


def test_undefined_function_is_named_once_for_all_robots(tmp_path: Path) -> None:
    (tmp_path / "typo.bzz").write_text("function init() {}\nfunction step() { velocty(1, 0) }\n")
    res = run_cli("swarm", "typo.bzz", "--robots", "20", "--steps", "2", "--no-progress",
                  cwd=tmp_path)
    real = (tmp_path / "typo.bzz").resolve()
    assert res.returncode == 1
    assert res.stderr.splitlines() == [
        f"pybuzz swarm: {real}:2:18: warning: 'velocty' is called but never assigned by the "
        "script nor provided by the host (a typo or a missing hook?)",
        f"[R0-R19] step 1 (step): {real}:2:18: type mismatch: expected closure, got nil "
        "('velocty' is not defined)",
        "pybuzz swarm: 20 robots, 2 steps, 20 failed; messages sent 0, delivered 0, dropped 0, "
        "oversized 0"]


def test_compile_error_in_swarm_is_reported_once(tmp_path: Path) -> None:
    (tmp_path / "broken.bzz").write_text("x = = 1\n")
    res = run_cli("swarm", "broken.bzz", cwd=tmp_path)
    real = (tmp_path / "broken.bzz").resolve()
    assert res.returncode == 1
    assert res.stderr.startswith(f"{real}:1:4: ") and "Traceback" not in res.stderr


@pytest.mark.parametrize("argv, message", [
    (["--protocol-version", "3"], "argument --protocol-version: must be in 4..12, got 3"),
    (["--port", "70000"], "argument --port: must be in 1..65535, got 70000"),
    (["--count", "0"], "argument --count: must be >= 1, got 0"),
])
def test_emulate_bad_arguments(tmp_path: Path, argv: list[str], message: str) -> None:
    res = run_cli("emulate", "crazyflie", *argv, cwd=tmp_path)
    assert (res.returncode, res.stderr) == (2, _usage("emulate", message))


@pytest.mark.parametrize("argv, message", [
    (["--rate", "0"], "argument --rate: must be > 0, got 0"),
    (["--duration", "-5"], "argument --duration: must be > 0, got -5"),
    (["--uris", "emu://x"], "argument --uris: 'emu://x': an emulated Crazyflie is emu://N "
                            "with N a number (emu://0, emu://1, ...)"),
    (["--uris", "ftp://x"], "argument --uris: 'ftp://x': not a vehicle URI "
                            "(radio://0/80/2M/E7E7E7E701, udp://HOST:PORT, usb://0, emu://N, or "
                            "a MAVLink connection string such as udpout:127.0.0.1:14551)"),
    (["--fence", "5,5,2,-5,-5,0"], "argument --fence: the geofence X0,Y0,Z0,X1,Y1,Z1 needs "
                                   "X1 > X0, Y1 > Y0 and Z1 > Z0 (by more than twice its 0.1 m "
                                   "margin), got '5,5,2,-5,-5,0'"),
])
def test_fly_bad_arguments(tmp_path: Path, script: Path, argv: list[str], message: str) -> None:
    if "--uris" not in argv:
        argv = [*argv, "--uris", "emu://0"]
    res = run_cli("fly", script.name, *argv, cwd=tmp_path)
    assert (res.returncode, res.stdout, res.stderr) == (2, "", _usage("fly", message))


def test_fly_height_outside_the_fence(tmp_path: Path, script: Path) -> None:
    res = run_cli("fly", script.name, "--uris", "emu://0", "--height", "10", cwd=tmp_path)
    assert (res.returncode, res.stderr) == (
        2, "pybuzz fly: --height 10 is outside the geofence (z from 0 to 2.5 m with a 0.1 m "
           "margin; see --fence)\n")


@pytest.mark.skipif(not HAS_CFLIB, reason="needs cflib")
@pytest.mark.parametrize("uri, message", [
    ("radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E701: no Crazyradio dongle found "
                                   "(plug one in; emu://N flies an emulated Crazyflie)"),
    ("usb://0", "usb://0: no Crazyflie connected by USB"),
    ("udp://127.0.0.1:19999", "udp://127.0.0.1:19999: nothing answers on this UDP port (is "
                              "'pybuzz emulate crazyflie' running there?)"),
])
def test_fly_unreachable_uris(tmp_path: Path, script: Path, uri: str, message: str) -> None:
    res = run_cli("fly", script.name, "--uris", uri, "--timeout", "2", cwd=tmp_path)
    if uri.startswith(("radio", "usb")) and res.stderr.count("no answer"):
        pytest.skip("a real radio or Crazyflie is attached")
    assert (res.returncode, res.stdout, res.stderr) == (1, "", f"pybuzz fly: {message}\n")


def test_unexpected_errors_are_one_line_and_traceback_with_v(
        capsys: pytest.CaptureFixture[str]) -> None:
    def boom(args: argparse.Namespace) -> int:
        raise RuntimeError("something broke")

    assert cliutil.run_command(boom, argparse.Namespace(), "swarm") == 1
    assert capsys.readouterr().err == ("pybuzz swarm: internal error: RuntimeError: something "
                                       "broke (run 'pybuzz -v ...' for the traceback)\n")
    assert cliutil.run_command(boom, argparse.Namespace(), "swarm", verbose=True) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):\n")
    assert err.endswith("pybuzz swarm: internal error: RuntimeError: something broke\n")

    def missing(args: argparse.Namespace) -> int:
        open("/nonexistent/file")
        return 0

    assert cliutil.run_command(missing, argparse.Namespace(), "run") == 1
    assert capsys.readouterr().err == "pybuzz run: /nonexistent/file: No such file or directory\n"


def test_help_shows_every_default_without_markup() -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        text = p.format_help()
        assert "``" not in text and ":class:" not in text, name
        for action in p._actions:
            d = action.default
            shown = not (d is None or d is False or d is argparse.SUPPRESS or d == [])
            if action.option_strings and shown and action.help \
                    and action.help is not argparse.SUPPRESS:
                assert "default" in p._get_formatter()._get_help_string(action).lower(), \
                    (name, action.option_strings)


def test_quick_commands_import_only_what_they_need(tmp_path: Path) -> None:
    (tmp_path / "h.bzz").write_text('log("hi")\n')
    code = ("import sys\nfrom pybuzz import cli\nrc = cli.main(['run', 'h.bzz'])\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'pybuzz.hub', 'tqdm') "
            "if m in sys.modules)\nprint(rc, heavy)\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert res.stdout.splitlines()[-1] == "0 []", res.stderr


def test_link_errors_are_explained() -> None:
    from pybuzz.groundstation.cli_fly import explain_link_error

    assert explain_link_error("No module named 'cflib'") == (
        "Crazyflie URIs need cflib: pip install 'pybuzz[crazyflie]'")
    assert explain_link_error("emu://9: connection failed: No driver found or malformed URI: "
                              "emu://9") == "emu://9: malformed URI"
    assert explain_link_error("emu://1: no answer within 0.5 s") == "emu://1: no answer within 0.5 s"
