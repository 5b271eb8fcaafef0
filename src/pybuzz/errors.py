"""The PyBuzz exception hierarchy.

Every error the toolchain reports is a :class:`BuzzError`.  Compile errors
carry the source position; runtime errors carry the VM's error code, the
message (``"type mismatch: expected table, got integer"``) and, when the
module has debug information, the script position ``file:line:col``.
"""
from __future__ import annotations


class BuzzError(Exception):
    """Base class of all PyBuzz errors."""


class BuzzCompileError(BuzzError):
    """A script does not compile.

    ``str(err)`` is ``file:line:col: message``, then the source line and a caret
    under the offending column (when the position is known).
    """

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 col: int | None = None, source_line: str | None = None) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.col = col
        self.source_line = source_line
        super().__init__(self._render())

    def _render(self) -> str:
        if self.file is None:
            return self.message
        if self.line is None:
            return f"{self.file}: {self.message}"
        text = f"{self.file}:{self.line}:{self.col}: {self.message}"
        if self.source_line is not None:
            caret_col = max(self.col or 0, 0)
            # keep tabs so the caret lines up under the offending character
            pad = "".join(c if c == "\t" else " " for c in self.source_line[:caret_col])
            text += f"\n{self.source_line}\n{pad}^"
        return text


class BuzzBytecodeError(BuzzError):
    """A bytecode module is malformed (truncated, corrupted, wrong version)."""


class BuzzRuntimeError(BuzzError):
    """A runtime error raised by a script (or by a hook on its behalf).

    Attributes: ``code`` (the VM error code name, e.g. ``"TYPE"``),
    ``message`` (the VM's message), ``file``/``line``/``col`` (the script
    position, ``None`` when unknown) and ``offset`` (the bytecode offset).
    """

    code = "NONE"

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 col: int | None = None, offset: int | None = None, code: str | None = None) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.col = col
        self.offset = offset
        if code is not None:
            self.code = code
        super().__init__(self.location_text() + message)

    @property
    def position(self) -> str | None:
        """``"file:line:col"`` or ``None``."""
        if self.file is None:
            return None
        return f"{self.file}:{self.line}:{self.col}"

    def location_text(self) -> str:
        if self.file is not None:
            return f"{self.position}: "
        if self.offset is not None and self.offset >= 0:
            return f"bytecode offset {self.offset}: "
        return ""


class BuzzTypeError(BuzzRuntimeError):
    """``type mismatch``: wrong operand or argument type, calling a non-closure."""

    code = "TYPE"


class BuzzArgumentError(BuzzRuntimeError):
    """``wrong number of local variables``: wrong argument count, missing parameter."""

    code = "LNUM"


class BuzzStackError(BuzzRuntimeError):
    """``stack error``: call depth exceeded (runaway recursion)."""

    code = "STACK"


class BuzzArithmeticError(BuzzRuntimeError):
    """``division by zero`` (integer division or modulo)."""

    code = "ARITH"


class BuzzSwarmError(BuzzRuntimeError):
    """``unknown swarm id``."""

    code = "SWARM"


class BuzzBudgetError(BuzzRuntimeError):
    """The per-call instruction budget ran out (a runaway loop)."""

    code = "BUDGET"


class BuzzMemoryError(BuzzRuntimeError):
    """The VM's memory cap was exceeded."""

    code = "MEMORY"


class BuzzHostError(BuzzRuntimeError):
    """A Python hook raised; the original exception is chained as ``__cause__``."""

    code = "HOST"


class BuzzStateError(BuzzRuntimeError):
    """The VM is not in a state where the operation is possible."""

    code = "STATE"


class BuzzMessageError(BuzzRuntimeError):
    """A malformed message was fed to the VM."""

    code = "MESSAGE"


#: Runtime error class for each VM error code name.
ERROR_CLASSES: dict[str, type[BuzzRuntimeError]] = {
    "INSTR": BuzzRuntimeError,
    "STACK": BuzzStackError,
    "LNUM": BuzzArgumentError,
    "PC": BuzzRuntimeError,
    "FLIST": BuzzRuntimeError,
    "TYPE": BuzzTypeError,
    "STRING": BuzzRuntimeError,
    "SWARM": BuzzSwarmError,
    "ARITH": BuzzArithmeticError,
    "BUDGET": BuzzBudgetError,
    "MEMORY": BuzzMemoryError,
    "HOST": BuzzHostError,
    "STATE": BuzzStateError,
    "MESSAGE": BuzzMessageError,
}

class BuzzCompatibilityWarning(UserWarning):
    """A construct that PyBuzz and upstream Buzz read differently.

    Emitted by the compiler (``pybuzz compile``/``pybuzz run`` print it, the
    API raises it through :mod:`warnings`) so that a script meant for both
    toolchains can be fixed; ``compat_id`` names the entry of
    ``docs/compatibility.md``.  ``str(w)`` is ``file:line:col: warning: message``.
    Silence it with ``compat_warnings=False`` (compiler functions,
    ``--no-compat-warnings`` on the command line) or a :mod:`warnings` filter.
    """

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 col: int | None = None, compat_id: str | None = None) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.col = col
        self.compat_id = compat_id
        where = f"{file}:{line}:{col}: " if file is not None else ""
        super().__init__(f"{where}warning: {message}")


__all__ = [
    "BuzzCompatibilityWarning",
    "BuzzError", "BuzzCompileError", "BuzzBytecodeError", "BuzzRuntimeError",
    "BuzzTypeError", "BuzzArgumentError", "BuzzStackError", "BuzzArithmeticError",
    "BuzzSwarmError", "BuzzBudgetError", "BuzzMemoryError", "BuzzHostError",
    "BuzzStateError", "BuzzMessageError", "ERROR_CLASSES",
]
