"""Argument validation and error reporting shared by every ``pybuzz`` command.

Every user mistake is reported as one line ``pybuzz COMMAND: what is wrong``
on standard error, once, with exit status 2 for a usage error (a bad
argument, an unwritable output path, an invalid configuration) and 1 for a
failure (a missing input file, a compile or runtime error, a link that does
not answer).  Tracebacks are shown only with ``pybuzz -v``.

* :class:`Parser` -- an :class:`argparse.ArgumentParser` whose errors are
  that one line, and whose help shows every default (:class:`HelpFormatter`);
* argument types that check ranges while parsing: :func:`int_range`,
  :func:`float_range` and the common ones (:data:`positive_int`,
  :data:`positive_float`, :data:`probability`, :data:`port`, ...);
* :class:`UsageError` / :class:`CommandError`: raise them from a command,
  :func:`report_error` turns any exception into the one line and the status;
* :func:`check_output_file`, :func:`check_output_dir`,
  :func:`check_input_file`: path checks run before any work starts.

This module imports only the standard library: it is loaded by every
command, quick ones included.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import sys
from typing import Any, Callable, NoReturn, Optional, TextIO

__all__ = ["UsageError", "CommandError", "Parser", "HelpFormatter", "int_range", "float_range",
           "positive_int", "nonneg_int", "positive_float", "nonneg_float", "probability",
           "port", "check_output_file", "check_output_dir", "check_input_file",
           "report_error", "run_command", "setup_logging", "split_names", "EXIT_FAILURE", "EXIT_USAGE"]

logger = logging.getLogger("pybuzz.cli")

#: Exit status of a failure (missing file, compile/runtime error, link error).
EXIT_FAILURE = 1
#: Exit status of a usage error (bad argument, unwritable output, invalid configuration).
EXIT_USAGE = 2


class UsageError(Exception):
    """A mistake in the command line or its configuration: exit status 2."""


class CommandError(Exception):
    """A failure while doing what was asked (missing file, ...): exit status 1."""


# ------------------------------------------------------------ the parser
class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to every option whose help does not give it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or not action.option_strings:
            return text
        d = action.default
        if d is None or d is False or d is argparse.SUPPRESS or (isinstance(d, list) and not d) \
                or isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``PROG: message (see PROG --help)``.

    Sub-parsers created from it are of the same class (argparse's default), so
    ``pybuzz swarm --range -1`` says ``pybuzz swarm: argument -r/--range: ...``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see '{self.prog} --help')\n")


# ------------------------------------------------------------ argument types
def _bound_text(lo: Optional[float], hi: Optional[float], lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        if not lo_open and not hi_open:
            return f"in {lo:g}..{hi:g}"
        return f"{'>' if lo_open else '>='} {lo:g} and {'<' if hi_open else '<='} {hi:g}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    assert hi is not None
    return f"{'<' if hi_open else '<='} {hi:g}"


def int_range(lo: Optional[int] = None, hi: Optional[int] = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``lo..hi`` (either bound optional)."""
    bounds = _bound_text(lo, hi, False, False)

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be {bounds}, got {value}")
        return value

    parse.__name__ = f"integer {bounds}"
    return parse


def float_range(lo: Optional[float] = None, hi: Optional[float] = None, *,
                lo_open: bool = False, hi_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in [lo, hi] (``lo_open``/``hi_open``
    exclude the bound; either bound optional)."""
    bounds = _bound_text(lo, hi, lo_open, hi_open) if (lo, hi) != (None, None) else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        bad = ((lo is not None and (value < lo or (lo_open and value == lo)))
               or (hi is not None and (value > hi or (hi_open and value == hi))))
        if bad:
            raise argparse.ArgumentTypeError(f"must be {bounds}, got {value:g}")
        return value

    parse.__name__ = f"number {bounds}".strip()
    return parse


#: an integer >= 1
positive_int = int_range(1)
#: an integer >= 0
nonneg_int = int_range(0)
#: a number > 0
positive_float = float_range(0.0, lo_open=True)
#: a number >= 0
nonneg_float = float_range(0.0)
#: a probability in [0, 1]
probability = float_range(0.0, 1.0)
#: a TCP/UDP port number
port = int_range(1, 65535)


# ------------------------------------------------------------ paths
def _existing_ancestor(path: str) -> str:
    cur = os.path.abspath(path)
    while not os.path.exists(cur):
        parent = os.path.dirname(cur)
        if parent == cur:
            break
        cur = parent
    return cur


def check_output_file(path: str, option: str) -> None:
    """Raise :class:`UsageError` unless ``path`` can be written (its directory
    exists and is writable, and it is not a directory)."""
    directory = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise UsageError(f"{option} {path}: is a directory")
    if not os.path.isdir(directory):
        raise UsageError(f"{option} {path}: directory {os.path.dirname(path) or '.'} "
                         "does not exist")
    if not os.access(directory, os.W_OK) or (os.path.exists(path) and
                                             not os.access(path, os.W_OK)):
        raise UsageError(f"{option} {path}: permission denied")


def check_output_dir(path: str, option: str) -> None:
    """Raise :class:`UsageError` unless directory ``path`` exists and is
    writable, or can be created."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise UsageError(f"{option} {path}: not a directory")
    anc = _existing_ancestor(path)
    if not os.path.isdir(anc):
        raise UsageError(f"{option} {path}: {anc} is not a directory")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: permission denied")


def check_input_file(path: str, what: str = "") -> None:
    """Raise :class:`CommandError` unless ``path`` is a readable file."""
    prefix = f"{what} " if what else ""
    if not os.path.exists(path):
        raise CommandError(f"{prefix}{path}: no such file")
    if os.path.isdir(path):
        raise CommandError(f"{prefix}{path}: is a directory, not a file")
    if not os.access(path, os.R_OK):
        raise CommandError(f"{prefix}{path}: permission denied")


# ------------------------------------------------------------ reporting
def _oserror_text(exc: OSError) -> str:
    text = exc.strerror or str(exc)
    if exc.filename is not None:
        return f"{exc.filename}: {text}"
    return text


def report_error(exc: BaseException, command: str, *, verbose: bool = False,
                 stream: Optional[TextIO] = None) -> int:
    """Print ``exc`` as the one line ``pybuzz COMMAND: ...`` and return the exit status.

    Compile errors keep their compiler format (``file:line:col: message``, the
    source line and a caret).  With ``verbose`` the traceback is printed first.
    """
    from .errors import BuzzBytecodeError, BuzzCompileError, BuzzRuntimeError

    out = stream if stream is not None else sys.stderr
    sys.stdout.flush()
    prog = f"pybuzz {command}" if command else "pybuzz"
    if verbose and not isinstance(exc, (UsageError, KeyboardInterrupt)):
        import traceback

        out.write("".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    status = EXIT_FAILURE
    if isinstance(exc, UsageError):
        text, status = str(exc), EXIT_USAGE
    elif isinstance(exc, BuzzCompileError):
        out.write(f"{exc}\n")
        out.flush()
        return EXIT_FAILURE
    elif isinstance(exc, (CommandError, BuzzBytecodeError, BuzzRuntimeError)):
        text = str(exc)
    elif isinstance(exc, KeyboardInterrupt):
        text, status = "interrupted", 130
    elif isinstance(exc, OSError):
        text = _oserror_text(exc)
    else:
        text = f"internal error: {type(exc).__name__}: {exc}"
        if not verbose:
            text += " (run 'pybuzz -v ...' for the traceback)"
    out.write(f"{prog}: {text}\n")
    out.flush()
    return status


def setup_logging(verbose: int, command: str) -> None:
    """Log output of a ``pybuzz`` command on standard error: warnings as
    ``pybuzz COMMAND: message``; with ``-v`` PyBuzz's INFO lines too (named by
    logger), with ``-vv`` DEBUG and the INFO lines of cflib, which otherwise
    stays at WARNING (its connection chatter would drown everything).  Leaves
    an already configured root logger (an embedding program, pytest) alone."""
    root = logging.getLogger()
    if root.handlers:
        return
    handler = logging.StreamHandler(sys.stderr)
    prog = f"pybuzz {command}" if command else "pybuzz"
    handler.setFormatter(logging.Formatter(
        "%(name)s: %(message)s" if verbose else f"{prog}: %(message)s"))
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbose > 1 else logging.INFO if verbose else logging.WARNING)
    if verbose < 2:
        logging.getLogger("cflib").setLevel(logging.WARNING)


def run_command(func: Callable[[argparse.Namespace], int], args: argparse.Namespace,
                command: str, verbose: bool = False) -> int:
    """Call ``func(args)`` and turn any exception into the one-line report."""
    try:
        return int(func(args))
    except BrokenPipeError:
        return EXIT_FAILURE
    except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - every mistake is one line
        return report_error(exc, command, verbose=verbose)


def split_names(text: str) -> list[str]:
    """``"a,b, c"`` -> ``["a", "b", "c"]`` (an argparse ``type``)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected comma-separated names")
    return names

