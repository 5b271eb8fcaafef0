"""Locating Buzz source files for ``include``.

Search order for a name (the same for ``include`` and for the main file):

1. the name as given: absolute paths as such, relative paths relative to the
   current working directory (not to the including file);
2. each directory of the ``include_path`` argument, if any;
3. each directory of ``BUZZ_INCLUDE_PATH`` (colon-separated, empty entries
   skipped, ``dir + "/" + name``);
4. the package's own standard-library directory (``pybuzz/stdlib``), so that
   ``include "vec2.bzz"`` and ``include "include/vec2.bzz"`` (the upstream
   source-distribution spelling) work without any configuration.

Files are identified by their canonical absolute path (``os.path.realpath``).
Only regular files are accepted.
"""
from __future__ import annotations

import os
from typing import Iterable, Optional, Sequence, Union

#: the directory of the standard include libraries shipped with pybuzz
STDLIB_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "stdlib")

IncludePath = Union[None, str, Sequence[str]]


def _split(path: IncludePath) -> list[str]:
    if path is None:
        return []
    if isinstance(path, (str, os.PathLike)):
        return [d for d in os.fspath(path).split(os.pathsep) if d]
    return [os.fspath(d) for d in path if d]


def search_dirs(include_path: IncludePath = None) -> list[str]:
    """The directories searched after the name as given, in order."""
    dirs = _split(include_path)
    dirs += [d for d in os.environ.get("BUZZ_INCLUDE_PATH", "").split(":") if d]
    dirs.append(STDLIB_DIR)
    return dirs


def _candidates(name: str, include_path: IncludePath) -> Iterable[str]:
    yield name
    if os.path.isabs(name):
        return
    for d in search_dirs(include_path):
        yield d + "/" + name
    # upstream spells the library directory "include/": accept that prefix too
    if name.startswith("include/"):
        yield os.path.join(STDLIB_DIR, name[len("include/"):])


def resolve_include(name: str, include_path: IncludePath = None) -> Optional[str]:
    """Canonical absolute path of the file ``name`` refers to, or None."""
    if not name or "\0" in name:
        return None
    for cand in _candidates(name, include_path):
        try:
            if os.path.isfile(cand):
                return os.path.realpath(cand)
        except (OSError, ValueError):
            continue
    return None
