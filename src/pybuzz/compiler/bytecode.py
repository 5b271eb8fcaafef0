"""The PyBuzz module file format (docs/bytecode.md), a verifier and a disassembler.

:class:`Module` is the in-memory form of a ``.bo`` file.  ``to_bytes()`` and
``from_bytes()`` implement the format exactly; ``verify()`` performs the checks
the VM's loader does (so codegen can be tested without the C extension);
:func:`disassemble` renders a module as text.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Union

from ..errors import BuzzBytecodeError
from .opcodes import OPS, POP_ARGC1, TERMINATORS, Arg, Op, decode

MAGIC = b"\x89BZC"
VERSION_MAJOR = 1
VERSION_MINOR = 0
NO_NAME = 0xFFFFFFFF
CONST_INT = 1
CONST_FLOAT = 2

_HEADER = struct.Struct("<4sHHIIIIIIII")
_CONST = struct.Struct("<BxxxI")
_FUNC = struct.Struct("<IIHHHHII")
_HOIST = struct.Struct("<II")
_DEBUG = struct.Struct("<IIII")
_U32 = struct.Struct("<I")


@dataclass
class Const:
    """A constant-pool entry: ``type`` 1 = int32, 2 = float32; ``bits`` = raw 32 bits."""

    type: int
    bits: int

    @property
    def value(self) -> Union[int, float]:
        if self.type == CONST_INT:
            return self.bits - (1 << 32) if self.bits & 0x80000000 else self.bits
        return struct.unpack("<f", struct.pack("<I", self.bits))[0]

    @classmethod
    def int(cls, v: int) -> "Const":
        return cls(CONST_INT, v & 0xFFFFFFFF)

    @classmethod
    def float(cls, v: float) -> "Const":
        try:
            bits = struct.unpack("<I", struct.pack("<f", v))[0]
        except OverflowError:
            bits = 0x7F800000 if v > 0 else 0xFF800000
        return cls(CONST_FLOAT, bits)

    def describe(self) -> str:
        if self.type == CONST_INT:
            return f"int {self.value}"
        return f"float {self.value!r}"


@dataclass
class FuncInfo:
    """A function descriptor (24 bytes in the file)."""

    start: int
    end: int
    nparams: int
    ncaptured: int
    nslots: int
    maxstack: int
    name: int = NO_NAME
    line: int = 0


@dataclass
class DebugEntry:
    offset: int
    file: int
    line: int
    col: int


#: the loader's message for a module in upstream Buzz's own format
UPSTREAM_MESSAGE = ("not a PyBuzz module: this is upstream Buzz bytecode (bzzasm/bzzc output), "
                    "which PyBuzz does not load; compile the .bzz source with pybuzz "
                    "(docs/compatibility.md UPSTREAM-BYTECODE)")


def looks_upstream(data: bytes) -> bool:
    """Whether ``data`` has the shape of an upstream Buzz module: a u16 string
    count, that many NUL-terminated printable strings, then whole byte-code
    instructions (opcodes 0..46, those from 35 on with a 4-byte argument)
    starting with the registration prologue (``pushs``, or the ``nop`` ending
    an empty one) and containing a ``done`` (the C loader's rule)."""
    if len(data) < 3:
        return False
    pos = 2
    for _ in range(data[0] | data[1] << 8):
        end = data.find(b"\0", pos)
        if end < 0 or any(c < 0x20 and c not in (9, 10) for c in data[pos:end]):
            return False
        pos = end + 1
    if pos >= len(data) or data[pos] not in (0, 37):
        return False
    done = False
    while pos < len(data):
        op = data[pos]
        if op > 46:
            return False
        done = done or op == 1
        pos += 5 if op >= 35 else 1
    return pos == len(data) and done


@dataclass
class Module:
    """A compiled Buzz module."""

    strings: list[bytes] = field(default_factory=list)
    consts: list[Const] = field(default_factory=list)
    funcs: list[FuncInfo] = field(default_factory=list)
    hoist: list[tuple[int, int]] = field(default_factory=list)
    code: list[int] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    debug: list[DebugEntry] = field(default_factory=list)
    version_minor: int = VERSION_MINOR
    flags: int = 0
    #: compatibility warnings of the compilation (not serialised)
    warnings: list = field(default_factory=list, compare=False, repr=False)

    # ------------------------------------------------------------ serialisation

    def to_bytes(self) -> bytes:
        out = [_HEADER.pack(MAGIC, VERSION_MAJOR, self.version_minor, len(self.strings),
                            len(self.consts), len(self.funcs), len(self.hoist), len(self.code),
                            len(self.files), len(self.debug), self.flags)]
        for s in self.strings:
            out.append(_U32.pack(len(s)))
            out.append(s)
        for c in self.consts:
            out.append(_CONST.pack(c.type, c.bits))
        for f in self.funcs:
            out.append(_FUNC.pack(f.start, f.end, f.nparams, f.ncaptured, f.nslots,
                                  f.maxstack, f.name, f.line))
        for n, fi in self.hoist:
            out.append(_HOIST.pack(n, fi))
        out.append(struct.pack(f"<{len(self.code)}I", *self.code))
        for p in self.files:
            b = p.encode("utf-8", "surrogateescape")
            out.append(_U32.pack(len(b)))
            out.append(b)
        for d in self.debug:
            out.append(_DEBUG.pack(d.offset, d.file, d.line, d.col))
        return b"".join(out)

    @classmethod
    def from_bytes(cls, data: bytes) -> "Module":
        """Parse a module; raises :class:`BuzzBytecodeError` on any structural problem.

        Only the file structure is checked here; call :meth:`verify` for the
        full load-time verification.
        """
        data = bytes(data)
        n = len(data)
        if data[:1] != MAGIC[:1] and looks_upstream(data):
            raise BuzzBytecodeError(UPSTREAM_MESSAGE)
        if n < _HEADER.size:
            raise BuzzBytecodeError("truncated module: header")
        (magic, major, minor, nstr, ncon, nfun, nhoist, ncode, nfiles, ndebug,
         flags) = _HEADER.unpack_from(data, 0)
        if magic != MAGIC:
            raise BuzzBytecodeError("not a Buzz module (bad magic)")
        if major != VERSION_MAJOR:
            raise BuzzBytecodeError(f"unsupported module version {major}.{minor}")
        pos = _HEADER.size

        def need(k: int, what: str) -> None:
            if pos + k > n:
                raise BuzzBytecodeError(f"truncated module: {what}")

        def read_blobs(count: int, what: str) -> list[bytes]:
            nonlocal pos
            res = []
            for _ in range(count):
                need(4, what)
                (ln,) = _U32.unpack_from(data, pos)
                pos += 4
                need(ln, what)
                res.append(data[pos:pos + ln])
                pos += ln
            return res

        m = cls(version_minor=minor, flags=flags)
        m.strings = read_blobs(nstr, "strings")
        need(ncon * _CONST.size, "constants")
        for i in range(ncon):
            t, bits = _CONST.unpack_from(data, pos + i * _CONST.size)
            if data[pos + i * _CONST.size + 1:pos + i * _CONST.size + 4] != b"\0\0\0":
                raise BuzzBytecodeError(f"constant {i}: non-zero padding")
            m.consts.append(Const(t, bits))
        pos += ncon * _CONST.size
        need(nfun * _FUNC.size, "functions")
        for i in range(nfun):
            m.funcs.append(FuncInfo(*_FUNC.unpack_from(data, pos + i * _FUNC.size)))
        pos += nfun * _FUNC.size
        need(nhoist * _HOIST.size, "hoist list")
        for i in range(nhoist):
            m.hoist.append(_HOIST.unpack_from(data, pos + i * _HOIST.size))
        pos += nhoist * _HOIST.size
        need(ncode * 4, "code")
        m.code = list(struct.unpack_from(f"<{ncode}I", data, pos))
        pos += ncode * 4
        m.files = [b.decode("utf-8", "surrogateescape") for b in read_blobs(nfiles, "files")]
        need(ndebug * _DEBUG.size, "debug information")
        for i in range(ndebug):
            m.debug.append(DebugEntry(*_DEBUG.unpack_from(data, pos + i * _DEBUG.size)))
        pos += ndebug * _DEBUG.size
        if pos != n:
            raise BuzzBytecodeError(f"{n - pos} trailing bytes after the debug information")
        return m

    # ------------------------------------------------------------ verification

    def verify(self) -> None:
        """The load-time checks of docs/bytecode.md; raises :class:`BuzzBytecodeError`."""
        err = BuzzBytecodeError
        if self.flags != 0:
            raise err("flags must be 0")
        if not self.funcs:
            raise err("a module needs at least one function")
        if not 1 <= len(self.code) < (1 << 24):
            raise err("bad code size")
        seen: set[bytes] = set()
        for i, s in enumerate(self.strings):
            if b"\0" in s:
                raise err(f"string {i} contains a NUL byte")
            if s in seen:
                raise err(f"duplicate string {s!r}")
            seen.add(s)
        for i, c in enumerate(self.consts):
            if c.type not in (CONST_INT, CONST_FLOAT):
                raise err(f"constant {i}: unknown type {c.type}")
        f0 = self.funcs[0]
        if f0.nparams != 0 or f0.ncaptured != 1:
            raise err("function 0 must have nparams 0 and ncaptured 1")
        ordered = sorted(self.funcs, key=lambda f: f.start)
        expect_start = 0
        for f in ordered:
            if f.start != expect_start or not f.start < f.end <= len(self.code):
                raise err("functions must cover the code without overlap")
            expect_start = f.end
        if expect_start != len(self.code):
            raise err("functions must cover the code")
        for i, f in enumerate(self.funcs):
            if f.ncaptured < 1 or f.nslots < f.ncaptured + f.nparams:
                raise err(f"function {i}: bad slot counts")
            if f.name != NO_NAME and f.name >= len(self.strings):
                raise err(f"function {i}: bad name")
        for n, fi in self.hoist:
            if n >= len(self.strings) or fi >= len(self.funcs):
                raise err("bad hoist entry")
        for i, f in enumerate(self.funcs):
            self._verify_function(i, f)
        last = -1
        for d in self.debug:
            if d.offset <= last or d.offset >= len(self.code) or d.file >= len(self.files):
                raise err("bad debug entry")
            last = d.offset

    def _verify_function(self, index: int, f: FuncInfo) -> None:
        err = BuzzBytecodeError
        depth: dict[int, int] = {f.start: 0}
        work = [f.start]
        maxd = 0
        while work:
            pc = work.pop()
            d = depth[pc]
            op, arg = decode(self.code[pc])
            if op >= len(OPS):
                raise err(f"function {index}: unknown opcode {op} at {pc}")
            info = OPS[op]
            kind = info.arg
            if kind is Arg.NONE and arg != 0:
                raise err(f"function {index}: non-zero argument at {pc}")
            if kind is Arg.STR and arg >= len(self.strings):
                raise err(f"function {index}: bad string index at {pc}")
            if kind is Arg.CONST and arg >= len(self.consts):
                raise err(f"function {index}: bad constant index at {pc}")
            if kind is Arg.SLOT and arg >= f.nslots:
                raise err(f"function {index}: bad slot at {pc}")
            if kind is Arg.FUNC:
                if arg >= len(self.funcs) or self.funcs[arg].ncaptured > f.nslots:
                    raise err(f"function {index}: bad closure at {pc}")
            if kind is Arg.ADDR and not f.start <= arg < f.end:
                raise err(f"function {index}: jump out of the function at {pc}")
            if op == Op.DONE and index != 0:
                raise err(f"DONE outside function 0 at {pc}")
            if op in (Op.RET0, Op.RET1) and index == 0:
                raise err(f"return in function 0 at {pc}")
            pop = arg + 1 if info.pop == POP_ARGC1 else info.pop
            if d < pop:
                raise err(f"function {index}: stack underflow at {pc}")
            nd = d - pop + info.push
            maxd = max(maxd, nd)
            succ = []
            if op not in TERMINATORS:
                succ.append(pc + 1)
            if kind is Arg.ADDR:
                succ.append(arg)
            for s in succ:
                if s >= f.end:
                    raise err(f"function {index}: control falls off the end")
                if s in depth:
                    if depth[s] != nd:
                        raise err(f"function {index}: inconsistent stack depth at {s}")
                else:
                    depth[s] = nd
                    work.append(s)
        if maxd > f.maxstack:
            raise err(f"function {index}: stack depth {maxd} exceeds maxstack {f.maxstack}")


def max_stack(code: list[int], start: int, end: int) -> int:
    """Maximum operand-stack depth of ``code[start:end]`` (absolute jump targets)."""
    depth = {start: 0}
    work = [start]
    maxd = 0
    while work:
        pc = work.pop()
        op, arg = decode(code[pc])
        info = OPS[op]
        pop = arg + 1 if info.pop == POP_ARGC1 else info.pop
        nd = depth[pc] - pop + info.push
        maxd = max(maxd, nd)
        succ = [] if op in TERMINATORS else [pc + 1]
        if info.arg is Arg.ADDR:
            succ.append(arg)
        for s in succ:
            if start <= s < end and s not in depth:
                depth[s] = nd
                work.append(s)
    return maxd


# ---------------------------------------------------------------- disassembler

def _quote(b: bytes) -> str:
    s = b.decode("utf-8", "backslashreplace")
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t") + '"'


def disassemble(module: Union[Module, bytes, bytearray]) -> str:
    """A human-readable listing of a module.

    Sections: strings, constants, hoist list, then every function with a header
    line and one instruction per line: address, mnemonic, decoded operand and
    the source position ``file:line:col``.
    """
    m = module if isinstance(module, Module) else Module.from_bytes(bytes(module))
    lines: list[str] = []
    lines.append(f"; module version {VERSION_MAJOR}.{m.version_minor}: {len(m.strings)} strings, "
                 f"{len(m.consts)} constants, {len(m.funcs)} functions, {len(m.code)} words")
    lines.append("; strings")
    for i, s in enumerate(m.strings):
        lines.append(f";   {i:4d} {_quote(s)}")
    if m.consts:
        lines.append("; constants")
        for i, c in enumerate(m.consts):
            lines.append(f";   {i:4d} {c.describe()}")
    if m.hoist:
        lines.append("; hoist")
        for n, fi in m.hoist:
            name = _quote(m.strings[n]) if n < len(m.strings) else f"<bad string {n}>"
            lines.append(f";   {name} -> function {fi}")

    # position of every word from the debug entries
    pos_of: dict[int, str] = {}
    entries = sorted(m.debug, key=lambda d: d.offset)
    for k, d in enumerate(entries):
        stop = entries[k + 1].offset if k + 1 < len(entries) else len(m.code)
        fname = m.files[d.file] if d.file < len(m.files) else f"<file {d.file}>"
        text = f"{fname}:{d.line}:{d.col}"
        for off in range(d.offset, min(stop, len(m.code))):
            pos_of[off] = text

    for i, f in sorted(enumerate(m.funcs), key=lambda x: x[1].start):
        if i == 0:
            title = "<main>"
        elif f.name != NO_NAME and f.name < len(m.strings):
            title = m.strings[f.name].decode("utf-8", "backslashreplace")
        else:
            title = "<lambda>"
        lines.append("")
        lines.append(f"function {i} {title}: words {f.start}..{f.end - 1}, nparams={f.nparams} "
                     f"ncaptured={f.ncaptured} nslots={f.nslots} maxstack={f.maxstack} line={f.line}")
        for pc in range(f.start, min(f.end, len(m.code))):
            op, raw = decode(m.code[pc])
            if op >= len(OPS):
                lines.append(f"  {pc:6d}  ??? {m.code[pc]:#010x}")
                continue
            info = OPS[op]
            operand = ""
            if info.arg is Arg.IMM:
                operand = str(raw - (1 << 24) if raw & 0x800000 else raw)
            elif info.arg is Arg.STR:
                operand = f"{raw} " + (_quote(m.strings[raw]) if raw < len(m.strings) else "<bad>")
            elif info.arg is Arg.CONST:
                operand = f"{raw} (" + (m.consts[raw].describe() if raw < len(m.consts) else "bad") + ")"
            elif info.arg is Arg.FUNC:
                operand = f"function {raw}"
            elif info.arg is Arg.ADDR:
                operand = f"-> {raw}"
            elif info.arg is not Arg.NONE:
                operand = str(raw)
            text = f"  {pc:6d}  {info.name:<8s} {operand}"
            where = pos_of.get(pc)
            if where is not None:
                text = f"{text:<48s} ; {where}"
            lines.append(text.rstrip())
    return "\n".join(lines) + "\n"
