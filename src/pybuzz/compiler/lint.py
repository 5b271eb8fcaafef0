"""Load-time checks of a compiled module: calls to globals nobody defines.

A script that calls ``velocty(1, 0)`` compiles (Buzz resolves globals at run
time) and fails only when the call runs, with ``'velocty' is not defined``.
:func:`undefined_calls` finds, before anything runs, every call whose callee
is a global that the script never assigns and the host does not provide --
a likely typo or a missing hook.

>>> from pybuzz.compiler import compile_source
>>> [u.name for u in undefined_calls(compile_source("function step() { velocty(1) }"),
...                                  provided={"log"})]
['velocty']
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Collection, Iterator, Optional, Union

from .bytecode import Module
from .opcodes import OPS, POP_ARGC1, TERMINATORS, Arg, Op, decode

__all__ = ["UndefinedCall", "undefined_calls", "callee_of", "builtin_names"]


@dataclass(frozen=True)
class UndefinedCall:
    """A call to global ``name`` at ``file:line:col`` (``None`` without debug info)."""

    name: str
    offset: int
    file: Optional[str]
    line: Optional[int]
    col: Optional[int]

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}:{self.col}: " if self.file is not None else ""
        return (f"{where}warning: '{self.name}' is called but never assigned by the script "
                "nor provided by the host (a typo or a missing hook?)")


def _effect(word: int) -> tuple[int, int, int, int]:
    op, arg = decode(word)
    info = OPS[op]
    pop = arg + 1 if info.pop == POP_ARGC1 else info.pop
    return op, arg, pop, info.push


def callee_of(code: list[int], call: int, start: int, depth: int) -> Optional[int]:
    """Index of the instruction that pushed the value ``depth`` slots below the
    top of the stack just before ``code[call]`` (a linear walk back, which is
    exact inside an expression: Buzz expressions have no jumps); ``None`` when
    a jump, a return or the function start ``start`` comes first."""
    slot = depth
    pc = call - 1
    while pc >= start:
        op, _arg, pop, push = _effect(code[pc])
        if op in TERMINATORS or OPS[op].arg is Arg.ADDR:
            return None
        if slot < push:
            if op == Op.DUP:          # both copies are the value below
                slot, pc = 0, pc - 1
                continue
            return pc if push == 1 else None
        slot += pop - push
        pc -= 1
    return None


def _calls(m: Module) -> Iterator[tuple[int, str]]:
    """(offset, global name) of every call whose callee is loaded by GLOAD."""
    for f in m.funcs:
        for pc in range(f.start, min(f.end, len(m.code))):
            op, arg = decode(m.code[pc])
            if op != Op.CALL:
                continue
            src = callee_of(m.code, pc, f.start, arg)
            if src is None:
                continue
            sop, sarg = decode(m.code[src])
            if sop == Op.GLOAD and sarg < len(m.strings):
                yield pc, m.strings[sarg].decode("utf-8", "replace")


def _position(m: Module, offset: int) -> tuple[Optional[str], Optional[int], Optional[int]]:
    best = None
    for d in m.debug:
        if d.offset <= offset and (best is None or d.offset >= best.offset):
            best = d
    if best is None or best.file >= len(m.files):
        return None, None, None
    return m.files[best.file], best.line, best.col


def undefined_calls(module: Union[Module, bytes, bytearray],
                    provided: Collection[str]) -> list[UndefinedCall]:
    """Calls to globals that ``module`` never assigns and that are not in
    ``provided`` (the built-ins and hooks the host registers), in code order,
    one per name."""
    m = module if isinstance(module, Module) else Module.from_bytes(bytes(module))
    assigned = {m.strings[arg].decode("utf-8", "replace")
                for op, arg in (decode(w) for w in m.code)
                if op == Op.GSTORE and arg < len(m.strings)}
    assigned.update(m.strings[n].decode("utf-8", "replace")
                    for n, _ in m.hoist if n < len(m.strings))
    seen: set[str] = set()
    found = []
    for offset, name in sorted(_calls(m)):
        if name in assigned or name in provided or name in seen:
            continue
        seen.add(name)
        found.append(UndefinedCall(name, offset, *_position(m, offset)))
    return found


def builtin_names() -> set[str]:
    """The globals a fresh VM provides before any script runs (``log``,
    ``math``, ``neighbors``, ...)."""
    from .._bvm import BuzzVM

    with BuzzVM(robot_id=0, script="") as probe:
        return {k for k in probe.globals.keys() if isinstance(k, str)}
