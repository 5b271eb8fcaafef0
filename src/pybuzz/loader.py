"""One loader for every way a script reaches a VM.

:func:`load_module` turns a path, source text, bytecode or an existing
:class:`pybuzz.BuzzModule` into one shared, verified module.  It is what
:meth:`pybuzz.BuzzVM.load`, :meth:`pybuzz.CommHub.spawn`,
:class:`pybuzz.GroundStation` and the command line use, so a script given
the same way means the same thing everywhere.

>>> import pybuzz
>>> mod = pybuzz.load_module("x = 6 * 7")
>>> pybuzz.BuzzVM(script=mod).globals["x"]
42
"""
from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Union

from .compiler.bytecode import MAGIC as MODULE_MAGIC
from .errors import BuzzCompileError

__all__ = ["load_module", "ScriptSource"]

#: What :func:`load_module` accepts.
ScriptSource = Union[str, bytes, bytearray, memoryview, "os.PathLike[str]", Any]

_SCRIPT_SUFFIXES = (".bzz", ".bo")


def _is_path(text: str) -> bool:
    """Whether a ``str`` names a file rather than holding Buzz source.

    One line ending in ``.bzz`` or ``.bo`` is a path (a missing one is an
    error, never compiled as source); so is one line naming an existing file.
    """
    if "\n" in text:
        return False
    return text.endswith(_SCRIPT_SUFFIXES) or os.path.isfile(text)


def _read_bytecode(path: str) -> Optional[bytes]:
    """The file's bytes if it is a bytecode module, else None."""
    with open(path, "rb") as f:
        head = f.read(len(MODULE_MAGIC))
        if head != MODULE_MAGIC and not path.endswith(".bo"):
            return None
        return head + f.read()


def load_module(script: ScriptSource, *, include_path: Optional[Sequence[str]] = None,
                filename: str = "<string>") -> Any:
    """A verified, shareable :class:`pybuzz.BuzzModule` for ``script``.

    ``script`` is a :class:`~pybuzz.BuzzModule` (returned as is), bytecode
    (``bytes``), a path (``str`` or ``os.PathLike``: ``.bzz`` source compiled
    with its includes, or a ``.bo`` module), or Buzz source text (a ``str``
    that is not a path: several lines, or one line not ending in ``.bzz`` /
    ``.bo`` that names no file).  ``include_path``: directories searched by
    ``include``; ``filename``: the name given to source text in positions.

    Raises :class:`~pybuzz.BuzzCompileError` (``missing.bzz: no such file``
    for a script path that does not exist) and
    :class:`~pybuzz.BuzzBytecodeError`.
    """
    from . import compiler
    from ._bvm import BuzzModule

    inc = list(include_path) if include_path else None
    if isinstance(script, BuzzModule):
        return script
    if isinstance(script, (bytes, bytearray, memoryview)):
        return BuzzModule(bytes(script))
    if isinstance(script, str) and not _is_path(script):
        return BuzzModule(compiler.compile_source(script, filename=filename, include_path=inc))
    if isinstance(script, (str, os.PathLike)):
        path = os.fspath(script)
        if isinstance(path, bytes):
            path = os.fsdecode(path)
        if not os.path.isfile(path):
            # an include-path lookup may still find a .bzz given by name
            if path.endswith(".bo") or compiler.resolve_include(path, inc) is None:
                raise BuzzCompileError("no such file", file=path)
        else:
            data = _read_bytecode(path)
            if data is not None:
                return BuzzModule(data)
        return BuzzModule(compiler.compile_file(path, include_path=inc))
    raise TypeError(f"cannot load a {type(script).__name__}: expected a path, "
                    "source text (str), bytecode (bytes) or a BuzzModule")
