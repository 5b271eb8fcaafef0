"""Buzz lexer: source text -> tokens, with ``include`` splicing.

Source files are byte streams; internally a file is held as a
``str`` decoded with latin-1, so that one character is one byte and columns
are byte columns exactly as in the reference.  Columns are 0-based, lines
1-based.

Statement ends (newline, ``;``) are not tokens: the parser ignores them
everywhere except after a bare ``return`` (docs/compatibility.md BARE-RETURN), so each
token instead records in :attr:`Token.nl_before` whether a statement end
preceded it.

``include "file"`` is handled here, at token level: the tokens of the
included file are spliced in place.  Unlike the reference, only the complete
word ``include`` is the directive (defect INCLUDE-WORD fixed).
"""
from __future__ import annotations

import enum
import logging
import os
import re
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

from ..errors import BuzzCompileError

log = logging.getLogger(__name__)


class Pos(NamedTuple):
    """A source position: canonical file path, 1-based line, 0-based column."""

    file: str
    line: int
    col: int


class T(enum.Enum):
    """Token kinds; the value is the upstream description used in messages."""

    EOF = "end of file"
    ID = "identifier"
    NUMBER = "numeric constant"
    STRING = "string"
    VAR = "var"
    NIL = "nil"
    IF = "if"
    ELSE = "else"
    FUNCTION = "function"
    RETURN = "return"
    FOR = "for"
    WHILE = "while"
    LANDOR = "logic and/or"
    LNOT = "logic not"
    ADDSUB = "+ or -"
    MULDIV = "* or /"
    MOD = "%"
    POW = "^"
    SHIFT = "<< or >>"
    BANDOR = "& or |"
    BNOT = "!"
    CMP = "== != < <= > >="
    ASSIGN = "="
    DOT = "."
    COMMA = ","
    LPAREN = "("
    RPAREN = ")"
    LBRACKET = "["
    RBRACKET = "]"
    LBRACE = "{"
    RBRACE = "}"


KEYWORDS: dict[str, T] = {
    "var": T.VAR, "nil": T.NIL, "if": T.IF, "else": T.ELSE, "function": T.FUNCTION,
    "return": T.RETURN, "for": T.FOR, "while": T.WHILE,
    "and": T.LANDOR, "or": T.LANDOR, "not": T.LNOT,
}

_TWO_CHAR: dict[str, T] = {
    "<<": T.SHIFT, ">>": T.SHIFT, "<=": T.CMP, ">=": T.CMP, "==": T.CMP, "!=": T.CMP,
}
_ONE_CHAR: dict[str, T] = {
    "<": T.CMP, ">": T.CMP, "=": T.ASSIGN, "!": T.BNOT, "+": T.ADDSUB, "-": T.ADDSUB,
    "*": T.MULDIV, "/": T.MULDIV, "%": T.MOD, "^": T.POW, "&": T.BANDOR, "|": T.BANDOR,
    ".": T.DOT, ",": T.COMMA, "(": T.LPAREN, ")": T.RPAREN, "[": T.LBRACKET,
    "]": T.RBRACKET, "{": T.LBRACE, "}": T.RBRACE,
}

_ID_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_NUM_RE = re.compile(r"[0-9][0-9.]*")
_FLOAT_PREFIX_RE = re.compile(r"[0-9]+(?:\.[0-9]*)?")

#: string value of ``include`` directive (whole word only, INCLUDE-WORD fixed)
INCLUDE_WORD = "include"


@dataclass
class Token:
    """One token.

    ``text`` is the identifier / operator / raw number text; ``value`` is the
    string literal's value (latin-1 ``str``) for ``STRING`` tokens.
    """

    kind: T
    text: str
    pos: Pos
    nl_before: bool = False
    value: str = ""

    def describe(self) -> str:
        return self.kind.value


class SourceFile:
    """One source file's text (latin-1 decoded bytes) and its canonical name."""

    def __init__(self, path: str, data: bytes | str) -> None:
        self.path = path
        if isinstance(data, bytes):
            self.text = data.decode("latin-1")
        else:
            # a Python str: encode as UTF-8 so that columns are byte columns
            self.text = data.encode("utf-8", "surrogateescape").decode("latin-1")
        self._lines: Optional[list[str]] = None

    def line_text(self, line: int) -> Optional[str]:
        """The text of a 1-based line (decoded for display), or None."""
        if self._lines is None:
            self._lines = self.text.split("\n")
        if 1 <= line <= len(self._lines):
            raw = self._lines[line - 1].rstrip("\r")
            return raw.encode("latin-1").decode("utf-8", "replace")
        return None


def compile_error(src: Optional[SourceFile], message: str, pos: Optional[Pos]) -> BuzzCompileError:
    """Build a :class:`BuzzCompileError` at ``pos`` (None: end of input)."""
    if pos is None:
        return BuzzCompileError(message, src.path if src else None)
    line_text = src.line_text(pos.line) if src is not None and src.path == pos.file else None
    return BuzzCompileError(message, pos.file, pos.line, pos.col, line_text)


# ---------------------------------------------------------------- numbers

def int_literal(digits: str, negative: bool = False) -> int:
    """Value of an integer literal: ``strtoull`` then 32-bit wrap."""
    mag = int(digits)
    if mag > 0xFFFFFFFFFFFFFFFF:
        return -1  # strtoull saturates; low 32 bits of ULLONG_MAX
    v = (-mag if negative else mag) & 0xFFFFFFFF
    return v - (1 << 32) if v & 0x80000000 else v


def _fraction_to_f32(num: int, den: int) -> float:
    """Correctly rounded (nearest, ties to even) float32 of ``num/den >= 0``."""
    if num == 0:
        return 0.0
    # exponent e with 2**e <= num/den < 2**(e+1)
    e = num.bit_length() - den.bit_length()
    if (num << max(0, -e)) < (den << max(0, e)):
        e -= 1
    if e > 127:
        return float("inf")
    # quantum: 2**(e-23) for normal numbers, 2**-149 for subnormals
    q = max(e - 23, -149)
    if q >= 0:
        m_num, m_den = num, den << q
    else:
        m_num, m_den = num << (-q), den
    m, rem = divmod(m_num, m_den)
    if 2 * rem > m_den or (2 * rem == m_den and m & 1):
        m += 1
    value = m * (2.0 ** q) if q >= -1074 else float(m) * 2.0 ** q
    if value > 3.4028234663852886e38:
        return float("inf")
    return value


def float_literal(text: str, negative: bool = False) -> float:
    """Value of a float literal: longest decimal prefix, float32 rounding."""
    m = _FLOAT_PREFIX_RE.match(text)
    assert m is not None
    s = m.group(0)
    intpart, _, frac = s.partition(".")
    num = int(intpart + frac) if (intpart + frac) else 0
    den = 10 ** len(frac)
    v = _fraction_to_f32(num, den)
    return -v if negative else v


# ---------------------------------------------------------------- file lexer

class FileLexer:
    """Lexes the tokens of one file (no include handling)."""

    def __init__(self, src: SourceFile) -> None:
        self.src = src
        self.text = src.text
        self.pos = 0
        self.line = 1
        self.line_start = 0

    def _here(self, p: Optional[int] = None) -> Pos:
        if p is None:
            p = self.pos
        return Pos(self.src.path, self.line, p - self.line_start)

    def error(self, message: str, pos: Pos) -> BuzzCompileError:
        return compile_error(self.src, message, pos)

    def skip(self) -> bool:
        """Skip blanks, comments and statement ends; True if a statement end was seen."""
        text = self.text
        n = len(text)
        p = self.pos
        nl = False
        while p < n:
            c = text[p]
            if c == " " or c == "\t" or c == "\r":
                p += 1
            elif c == "\n":
                nl = True
                p += 1
                self.line += 1
                self.line_start = p
            elif c == ";":
                nl = True
                p += 1
            elif c == "#":
                e = text.find("\n", p)
                p = n if e < 0 else e  # the newline itself is handled above
            else:
                break
        self.pos = p
        if p >= n:
            nl = True  # every file behaves as if it ended with a newline
        return nl

    def at_end(self) -> bool:
        return self.pos >= len(self.text)

    def at_include(self) -> bool:
        """True if the next token is the complete word ``include``."""
        if not self.text.startswith(INCLUDE_WORD, self.pos):
            return False
        m = _ID_RE.match(self.text, self.pos)
        return m is not None and m.group(0) == INCLUDE_WORD

    def read_include(self) -> tuple[str, Pos]:
        """Consume ``include "name"``; return the name and the directive's position."""
        text = self.text
        start = self._here()
        p = self.pos + len(INCLUDE_WORD)
        while p < len(text) and text[p] in " \t\r":
            p += 1
        if p >= len(text) or text[p] not in "\"'":
            self.pos = p
            raise self.error("Syntax error: expected string after include", self._here(p))
        quote = text[p]
        q = p + 1
        while q < len(text) and text[q] != quote and text[q] != "\n":
            q += 1
        if q >= len(text) or text[q] != quote:
            raise self.error("Syntax error: expected end of string", self._here(p))
        self.pos = q + 1
        return text[p + 1:q], start

    def token(self) -> Token:
        """Lex one token at the current position (``skip`` was called)."""
        text = self.text
        p = self.pos
        c = text[p]
        pos = self._here(p)
        if c.isascii() and c.isalpha():
            m = _ID_RE.match(text, p)
            assert m is not None
            word = m.group(0)
            self.pos = m.end()
            return Token(KEYWORDS.get(word, T.ID), word, pos)
        if "0" <= c <= "9":
            m = _NUM_RE.match(text, p)
            assert m is not None
            self.pos = m.end()
            return Token(T.NUMBER, m.group(0), pos)
        if c == '"' or c == "'":
            return self._string(pos)
        two = text[p:p + 2]
        kind = _TWO_CHAR.get(two)
        if kind is not None:
            self.pos = p + 2
            return Token(kind, two, pos)
        kind = _ONE_CHAR.get(c)
        if kind is not None:
            self.pos = p + 1
            return Token(kind, c, pos)
        o = ord(c)
        shown = c if o < 0x80 else f"\\x{o:02x}"  # a lone byte of a UTF-8 sequence
        raise self.error(f"Syntax error: unknown character '{shown}' (octal: {o:o}; hex: {o:x})", pos)

    def _string(self, pos: Pos) -> Token:
        """A string literal (docs/compatibility.md ESCAPE, STRING-NEWLINE)."""
        text = self.text
        quote = text[self.pos]
        start = self.pos + 1
        p = start
        # find the closing quote with the reference's rule: a quote preceded by
        # a backslash does not close, unless that backslash is itself preceded
        # by a backslash
        while True:
            p = text.find(quote, p)
            if p < 0:
                raise self.error("Syntax error: string closing quote not found", pos)
            if text[p - 1] != "\\" or (p - 2 >= start and text[p - 2] == "\\"):
                break
            p += 1
        raw = text[start:p]
        if "\0" in raw:
            raise self.error("Syntax error: string closing quote not found", pos)
        # count lines spanned by the literal (STRING-NEWLINE fixed: newlines are allowed)
        nls = raw.count("\n")
        if nls:
            self.line += nls
            self.line_start = start + raw.rfind("\n") + 1
        self.pos = p + 1
        if "\\" in raw:
            out = []
            i = 0
            while i < len(raw):
                ch = raw[i]
                if ch == "\\" and i + 1 < len(raw):
                    e = raw[i + 1]
                    out.append("\n" if e == "n" else "\t" if e == "t" else e)
                    i += 2
                else:
                    out.append(ch)
                    i += 1
            value = "".join(out)
        else:
            value = raw
        return Token(T.STRING, text[start - 1:p + 1], pos, value=value)


# ---------------------------------------------------------------- token stream

#: resolver(name) -> canonical path or None
Resolver = Callable[[str], Optional[str]]


class TokenStream:
    """Tokens of a main file with includes spliced in.

    ``resolve(name)`` returns the canonical path of an include or None;
    ``on_file(path)`` is called for every file that is opened (main first).
    """

    def __init__(self, main: SourceFile, resolve: Resolver,
                 on_file: Optional[Callable[[str], None]] = None,
                 max_depth: int = 200) -> None:
        self.main = main
        self.resolve = resolve
        self.on_file = on_file
        self.max_depth = max_depth
        self.stack: list[FileLexer] = [FileLexer(main)]
        self.chain: list[str] = [main.path]
        self.sources: dict[str, SourceFile] = {main.path: main}
        if on_file is not None:
            on_file(main.path)

    def source(self, path: str) -> Optional[SourceFile]:
        return self.sources.get(path)

    def next(self) -> Token:
        nl = False
        while True:
            fl = self.stack[-1]
            nl = fl.skip() or nl
            if fl.at_end():
                if len(self.stack) == 1:
                    return Token(T.EOF, "", fl._here(), True)
                self.stack.pop()
                self.chain.pop()
                nl = True
                continue
            if fl.at_include():
                name, ipos = fl.read_include()
                path = self.resolve(name)
                if path is None:
                    if os.environ.get("BUZZ_INCLUDE_PATH"):
                        log.info("Can't find file '%s'", name)
                    raise fl.error(f"Can't read '{name}'", ipos)
                if path in self.chain:
                    continue  # include-once rule of the reference (INCLUDE-TWICE): skip only the chain
                if len(self.stack) >= self.max_depth:
                    raise fl.error(f"Can't read '{name}'", ipos)
                try:
                    with open(path, "rb") as fh:
                        data = fh.read()
                except OSError:
                    raise fl.error(f"Can't read '{name}'", ipos) from None
                src = SourceFile(path, data)
                self.sources.setdefault(path, src)
                if self.on_file is not None:
                    self.on_file(path)
                self.stack.append(FileLexer(src))
                self.chain.append(path)
                continue
            tok = fl.token()
            tok.nl_before = nl
            return tok


def tokenize(text: str, filename: str = "<string>") -> list[Token]:
    """All tokens of ``text`` (no include resolution beyond the default search)."""
    from .includes import resolve_include

    ts = TokenStream(SourceFile(filename, text), lambda n: resolve_include(n))
    out = []
    while True:
        t = ts.next()
        out.append(t)
        if t.kind is T.EOF:
            return out
