"""The Buzz compiler: Buzz source text -> PyBuzz bytecode (docs/bytecode.md).

>>> from pybuzz.compiler import compile_source, disassemble
>>> code = compile_source("x = 1")
>>> print(disassemble(code))  # doctest: +SKIP

Pipeline: :mod:`.lexer` (tokens, ``include`` splicing via :mod:`.includes`)
-> :mod:`.parser` (AST of :mod:`.ast`, names resolved, string table in
reference order) -> :mod:`.codegen` -> :class:`.bytecode.Module`.
"""
from __future__ import annotations

import os
import sys
import warnings
from typing import Optional, Union

from ..errors import BuzzCompatibilityWarning, BuzzCompileError
from .bytecode import Module, disassemble
from .codegen import CodeGen
from .includes import IncludePath, resolve_include
from .lexer import SourceFile, TokenStream
from .parser import Parser


#: recursion limit while compiling (the parser is recursive descent; about a
#: dozen Python frames per nesting level of parentheses / blocks)
_RECURSION_LIMIT = 20000


def _canonical_name(filename: str) -> str:
    if filename.startswith("<") and filename.endswith(">"):
        return filename
    return os.path.realpath(filename)


def _emit(found: list[BuzzCompatibilityWarning]) -> None:
    for w in found:
        warnings.warn_explicit(w, BuzzCompatibilityWarning, w.file or "<buzz>", w.line or 0)


def _compile(src: SourceFile, include_path: IncludePath, compat_warnings: bool = True) -> Module:
    files: list[str] = []

    def on_file(path: str) -> None:
        if path not in files:
            files.append(path)

    stream = TokenStream(src, lambda name: resolve_include(name, include_path), on_file)
    old_limit = sys.getrecursionlimit()
    if old_limit < _RECURSION_LIMIT:
        sys.setrecursionlimit(_RECURSION_LIMIT)
    try:
        parser = Parser(stream)
        prog = parser.parse()
        mod = CodeGen(prog, files).build()
        mod.warnings = parser.warnings
    except RecursionError:
        raise BuzzCompileError("Syntax error: program nested too deeply", src.path) from None
    finally:
        if old_limit < _RECURSION_LIMIT:
            sys.setrecursionlimit(old_limit)
    if compat_warnings:
        _emit(mod.warnings)
    return mod


def compile_module(text: Union[str, bytes], filename: str = "<string>",
                   include_path: IncludePath = None, compat_warnings: bool = True) -> Module:
    """Compile source text to a :class:`Module` (see :func:`compile_source`)."""
    return _compile(SourceFile(_canonical_name(filename), text), include_path, compat_warnings)


def compile_source(text: Union[str, bytes], filename: str = "<string>",
                   include_path: IncludePath = None, compat_warnings: bool = True) -> bytes:
    """Compile Buzz source text to module bytes.

    ``filename`` names the source in positions (made canonical unless it is
    of the form ``<...>``).  ``include_path`` is an optional list of
    directories (or an ``os.pathsep``-separated string) searched for
    ``include`` files after the working directory and before
    ``BUZZ_INCLUDE_PATH`` and the bundled standard library.
    Constructs that upstream Buzz reads differently are reported as
    :class:`~pybuzz.BuzzCompatibilityWarning` through :mod:`warnings`
    (``file:line:col``, docs/compatibility.md), unless ``compat_warnings``
    is false; the module's ``warnings`` list holds them either way.
    Raises :class:`BuzzCompileError`.
    """
    return compile_module(text, filename, include_path, compat_warnings).to_bytes()


def compile_file_module(path: Union[str, "os.PathLike[str]"], include_path: IncludePath = None,
                        compat_warnings: bool = True) -> Module:
    """Compile a source file to a :class:`Module` (see :func:`compile_file`)."""
    name = os.fspath(path)
    real: Optional[str] = resolve_include(name, include_path)
    if real is None:
        raise BuzzCompileError(f"Can't read '{name}'")
    try:
        with open(real, "rb") as fh:
            data = fh.read()
    except OSError:
        raise BuzzCompileError(f"Can't read '{name}'") from None
    return _compile(SourceFile(real, data), include_path, compat_warnings)


def compile_file(path: Union[str, "os.PathLike[str]"], include_path: IncludePath = None,
                 compat_warnings: bool = True) -> bytes:
    """Compile a Buzz source file to module bytes.

    The file is located like an ``include`` (as given, then the include
    path); positions use its canonical absolute path.  Compatibility
    warnings as for :func:`compile_source`.
    Raises :class:`BuzzCompileError`.
    """
    return compile_file_module(path, include_path, compat_warnings).to_bytes()


__all__ = ["compile_source", "compile_file", "compile_module", "compile_file_module",
           "Module", "disassemble", "BuzzCompileError", "BuzzCompatibilityWarning"]
