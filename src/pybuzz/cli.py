"""The ``pybuzz`` command line.

Sub-commands (more are added by registering a function in :data:`COMMANDS`)::

    pybuzz compile flock.bzz [-o flock.bo] [-I DIR]...   bytecode + debug info
    pybuzz run flock.bzz|flock.bo [-I DIR]...            as upstream's bzzrun
    pybuzz disasm flock.bo|flock.bzz [-I DIR]...         listing with source positions
    pybuzz swarm SCRIPT --robots N ...                   N emulated robots on a CommHub
    pybuzz fly SCRIPT --uris URI ...                     Crazyflies / MAVLink vehicles
    pybuzz emulate crazyflie --count N [--deck D]        emulated Crazyflies for cflib (UDP)
    pybuzz emulate mavlink --count N                     emulated copters for MAVProxy/QGC
    pybuzz experiment fabric [--out DIR]                 the fabric-transport study, emulated
    pybuzz sweep FILE.toml [--out DIR] | --report DIR    parameter sweeps on Dask

Exit status: 0 on success, 1 on a compile, bytecode, runtime or I/O error,
2 on a usage error; every mistake is one line ``pybuzz COMMAND: ...`` on
standard error (with a traceback only under ``-v``).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Callable, Sequence

from . import __version__
from .cliutil import (CommandError, Parser, check_input_file, check_output_file, int_range,
                      positive_int, run_command, setup_logging)
from .errors import BuzzBytecodeError, BuzzRuntimeError

log = logging.getLogger("pybuzz.cli")

#: ``argparse`` sub-parser factory -> registers one sub-command.
CommandAdder = Callable[["argparse._SubParsersAction[argparse.ArgumentParser]"], None]


#: An error reported as ``pybuzz COMMAND: message`` with exit status 1.
CliError = CommandError


def _err(text: str) -> None:
    sys.stdout.flush()
    sys.stderr.write(text)
    sys.stderr.flush()


def _include_path(args: argparse.Namespace) -> list[str] | None:
    return list(args.include) if args.include else None


def _compile_path(path: str, include_path: list[str] | None, compat_warnings: bool = True) -> bytes:
    """Compile ``path``; compatibility warnings (docs/compatibility.md) go to
    stderr as ``file:line:col: warning: ...`` unless ``compat_warnings`` is false."""
    from .compiler import compile_file_module

    check_input_file(path)
    mod = compile_file_module(path, include_path=include_path, compat_warnings=False)
    if compat_warnings:
        for w in mod.warnings:
            _err(f"{w}\n")
    return mod.to_bytes()


def _read_script(path: str, include_path: list[str] | None, compat_warnings: bool = True) -> bytes:
    """Bytecode of a ``.bo`` file, or of a ``.bzz`` file compiled now."""
    if path.endswith(".bo"):
        check_input_file(path)
        try:
            with open(path, "rb") as f:
                return f.read()
        except OSError as exc:
            raise CliError(f"{path}: {exc.strerror or exc}") from exc
    return _compile_path(path, include_path, compat_warnings)


def _bo_name(path: str) -> str:
    """The bytecode file name bzzrun would have been given for ``path``."""
    if path.endswith(".bo"):
        return path
    root, ext = os.path.splitext(path)
    return (root if ext else path) + ".bo"


# ------------------------------------------------------------ commands
def cmd_compile(args: argparse.Namespace) -> int:
    src: str = args.source
    out = args.output or _bo_name(src)
    check_output_file(out, "-o")
    data = _compile_path(src, _include_path(args), not args.no_compat_warnings)
    try:
        with open(out, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise CliError(f"{out}: {exc.strerror or exc}") from exc
    log.info("wrote %s (%d bytes)", out, len(data))
    return 0


def _add_compile(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("compile", help="compile a Buzz script to bytecode (.bo)",
                       description="Compile a Buzz script (with its includes) to a .bo "
                                   "module holding bytecode and debug information.")
    p.add_argument("source", help="the .bzz script")
    p.add_argument("-o", "--output", help="output file (default: the source with .bo)")
    p.add_argument("-I", "--include", action="append", default=[], metavar="DIR",
                   help="directory searched by include (repeatable)")
    p.add_argument("--no-compat-warnings", action="store_true",
                   help="do not print warnings about constructs upstream Buzz reads "
                        "differently (docs/compatibility.md)")
    p.set_defaults(func=cmd_compile)


def cmd_run(args: argparse.Namespace) -> int:
    from ._bvm import BuzzVM

    script: str = args.script
    name = _bo_name(script)
    data = _read_script(script, _include_path(args), not args.no_compat_warnings)
    _warn_undefined_calls(data, "run")
    try:
        vm = BuzzVM(robot_id=args.robot_id, budget=args.budget, max_depth=args.max_depth,
                    seed=args.seed)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    try:
        vm.load(data)
    except BuzzBytecodeError as exc:
        raise CliError(f"{name}: {exc}") from exc
    except BuzzRuntimeError as exc:
        if exc.file is not None:
            where = f"{exc.file}:{exc.line}:{exc.col} : {exc.message}"
        elif exc.offset is not None:
            where = f"bytecode offset {exc.offset}: {exc.message}"
        else:
            where = f"unknown position : {exc.message}"
        _err(f"{name}: execution terminated abnormally at {where}\n\n")
        return 1
    finally:
        sys.stdout.flush()
    sys.stdout.write(f"{name}: execution terminated correctly\n\n")
    sys.stdout.flush()
    vm.close()
    return 0


def _warn_undefined_calls(data: bytes, command: str) -> None:
    """``pybuzz COMMAND: FILE:L:C: warning: 'x' is called but never assigned ...``
    for each call to a global that neither the script nor the VM defines."""
    from .compiler.lint import builtin_names, undefined_calls

    try:
        found = undefined_calls(data, builtin_names())
    except BuzzBytecodeError:
        return                       # reported when the module is loaded
    for u in found:
        _err(f"pybuzz {command}: {u}\n")


def _add_run(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("run", help="run a script's top level (as bzzrun does)",
                       description="Run the top level of a Buzz script (.bzz or .bo) in one VM "
                                   "with robot id 1 and no neighbours, printing log() output "
                                   "on stdout, like upstream's bzzrun.")
    p.add_argument("script", help="a .bzz script or a .bo module")
    p.add_argument("-I", "--include", action="append", default=[], metavar="DIR",
                   help="directory searched by include (repeatable)")
    p.add_argument("--robot-id", type=int_range(0, 65535), default=1, help="robot id")
    p.add_argument("--no-compat-warnings", action="store_true",
                   help="do not print warnings about constructs upstream Buzz reads "
                        "differently (docs/compatibility.md)")
    p.add_argument("--budget", type=positive_int, default=None,
                   help="maximum number of VM instructions (default: unlimited)")
    p.add_argument("--max-depth", type=positive_int, default=200000, help="maximum call depth")
    p.add_argument("--seed", type=int, default=None,
                   help="seed math.rng before the top level (default: seeded from the clock)")
    p.set_defaults(func=cmd_run)


def cmd_disasm(args: argparse.Namespace) -> int:
    from .compiler import disassemble

    path: str = args.module
    data = _read_script(path, _include_path(args))
    try:
        listing = disassemble(data)
    except BuzzBytecodeError as exc:
        raise CliError(f"{path}: {exc}") from exc
    sys.stdout.write(listing)
    return 0


def _add_disasm(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("disasm", help="list a module's bytecode with source positions",
                       description="Print a human-readable listing of a .bo module (a .bzz "
                                   "script is compiled first), with the source position of "
                                   "every instruction.")
    p.add_argument("module", help="a .bo module or a .bzz script")
    p.add_argument("-I", "--include", action="append", default=[], metavar="DIR",
                   help="directory searched by include (repeatable)")
    p.set_defaults(func=cmd_disasm)


def _subpackage_command(name: str, module: str, help: str) -> CommandAdder:
    """A registrar for a sub-command defined in ``module`` (``add_parser(sub)``),
    imported only when that command is the one run (``pybuzz --help`` lists it
    with ``help`` without importing it)."""

    def add(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
        import importlib

        importlib.import_module(module, __package__).add_parser(sub)

    add.__name__ = add.__qualname__ = f"_add_{name}"
    add.command = name  # type: ignore[attr-defined]
    add.help = help     # type: ignore[attr-defined]
    return add


_add_swarm = _subpackage_command("swarm", ".hub.cli", "run a script on N emulated robots")
_add_fly = _subpackage_command("fly", ".groundstation.cli_fly",
                               "fly a Buzz script on Crazyflies / MAVLink vehicles")
_add_emulate = _subpackage_command("emulate", ".links.cli_emulate",
                                   "serve emulated vehicles on loopback UDP")
_add_experiment = _subpackage_command("experiment", ".experiments.cli",
                                      "reproduce a study in emulation")
_add_sweep = _subpackage_command("sweep", ".sweep.cli",
                                 "parameter sweeps / Monte-Carlo studies (Dask)")


#: Sub-command registrars, in the order they appear in ``pybuzz --help``.
COMMANDS: list[CommandAdder] = [_add_compile, _add_run, _add_disasm, _add_swarm, _add_fly,
                               _add_emulate, _add_experiment, _add_sweep]


def _selected_command(argv: Sequence[str]) -> str | None:
    """The sub-command named on the command line (the first word that is one)."""
    names = {getattr(add, "command", None) for add in COMMANDS}
    for word in argv:
        if word in names:
            return word
        if not word.startswith("-"):
            return None
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``pybuzz`` parser.  With ``argv``, only the sub-command it names is
    fully built (so that ``pybuzz run`` does not import the swarm hub, numpy
    or scipy); the others are listed with their one-line help."""
    parser = Parser(
        prog="pybuzz",
        description="PyBuzz: compile, run and inspect Buzz swarm scripts.")
    parser.add_argument("--version", action="version", version=f"pybuzz {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output on stderr, and tracebacks of errors (repeatable)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    selected = _selected_command(argv) if argv is not None else None
    for add in COMMANDS:
        name = getattr(add, "command", None)
        if name is not None and argv is not None and name != selected:
            sub.add_parser(name, help=getattr(add, "help", None), add_help=False)
        else:
            add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pybuzz`` console script; returns the exit status."""
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(words)
    args = parser.parse_args(words)
    setup_logging(int(args.verbose), args.command)
    return run_command(args.func, args, args.command, verbose=bool(args.verbose))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
