"""Recursive-descent parser for Buzz (upstream's grammar and precedence).

The parser also does name resolution (locals vs globals, slot allocation,
captures) and registers strings in the order the reference meets them
(upstream's compiled-string order), so its output (:class:`~pybuzz.compiler.ast.Program`) only
needs to be translated to instructions.

Scoping (docs/compatibility.md BLOCK-VAR, PARAM-SHADOW):

* top level outside blocks: every variable is global (``var`` included);
  ``self`` is a global there;
* a ``var`` in a top-level block is a block local of the top-level function;
* inside a function: slot 0 is ``self``, then the captured slots (the prefix
  of the creator's slots in scope), then the parameters, then locals; blocks
  allocate like a stack, so the slots in scope are always a prefix;
* parameters shadow captured names; ``var`` of a visible local name is
  "Duplicated symbol".
"""
from __future__ import annotations

from typing import Optional

from ..errors import BuzzCompatibilityWarning, BuzzCompileError
from . import ast as A
from .lexer import Pos, T, Token, TokenStream, compile_error, float_literal, int_literal

NESTED_FUNCTION_MESSAGE = (
    "Syntax error: named functions can be defined only at the top level; "
    "use a lambda instead (name = function(...) { ... })"
)


class StringTable:
    """Strings in registration order; first occurrence wins."""

    def __init__(self) -> None:
        self.strings: list[str] = []
        self.index: dict[str, int] = {}

    def intern(self, s: str) -> int:
        i = self.index.get(s)
        if i is None:
            i = len(self.strings)
            self.index[s] = i
            self.strings.append(s)
        return i


class FuncState:
    """Compile-time scope information of the function being parsed."""

    def __init__(self, node: A.Function, is_main: bool) -> None:
        self.node = node
        self.is_main = is_main
        self.scopes: list[dict[str, int]] = []
        self.next_slot = 1
        self.block_depth = 0

    def lookup(self, name: str) -> Optional[int]:
        for sc in reversed(self.scopes):
            s = sc.get(name)
            if s is not None:
                return s
        return None

    def visible(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for sc in self.scopes:
            out.update(sc)
        return out

    def alloc(self) -> int:
        s = self.next_slot
        self.next_slot += 1
        if self.next_slot > self.node.nslots:
            self.node.nslots = self.next_slot
        return s


def _observes_slot(e: A.Expr, slot: int) -> bool:
    """True if evaluating ``e`` may observe local ``slot`` (reads it or creates a lambda)."""
    stack: list[object] = [e]
    while stack:
        n = stack.pop()
        if isinstance(n, A.Lambda):
            return True
        if isinstance(n, A.LocalVar):
            if n.slot == slot:
                return True
        elif isinstance(n, A.Index):
            stack += (n.obj, n.key)
        elif isinstance(n, A.Call):
            stack.append(n.callee)
            stack += n.args
        elif isinstance(n, A.Unary):
            stack.append(n.operand)
        elif isinstance(n, A.Binary):
            stack += (n.left, n.right)
        elif isinstance(n, A.TableLit):
            for k, v, _ in n.fields:
                stack += (k, v)
    return False


_BLOCK_END = (T.RBRACE, T.ELSE, T.EOF)


class Parser:
    """Parses one program (main file plus spliced includes)."""

    def __init__(self, stream: TokenStream) -> None:
        self.ts = stream
        self.strings = StringTable()
        self.functions: list[A.Function] = []
        self.hoist: list[tuple[int, int]] = []
        start = Pos(stream.main.path, 1, 0)
        main = A.Function(0, None, 0, 1, 0, start)
        self.functions.append(main)
        self.fs = FuncState(main, True)
        self.prev: Optional[Token] = None
        self.tok: Token = stream.next()
        #: constructs upstream Buzz reads differently (docs/compatibility.md)
        self.warnings: list[BuzzCompatibilityWarning] = []
        #: a bare ``return`` that ended at a statement end before a statement:
        #: (the return token, the next token), classified by :meth:`statement`
        self._bare_return: Optional[tuple[Token, Token]] = None

    # ------------------------------------------------------------ helpers

    def advance(self) -> Token:
        t = self.tok
        self.prev = t
        self.tok = self.ts.next()
        return t

    def error(self, message: str, tok: Optional[Token] = None) -> BuzzCompileError:
        tok = tok or self.tok
        if tok.kind is T.EOF:
            return compile_error(self.ts.main, message, None)
        return compile_error(self.ts.source(tok.pos.file), message, tok.pos)

    def expect(self, kind: T) -> Token:
        if self.tok.kind is not kind:
            raise self.error(f"Syntax error: expected {kind.value}, found {self.tok.describe()}")
        return self.advance()

    def last_pos(self) -> Pos:
        return self.prev.pos if self.prev is not None else Pos(self.ts.main.path, 1, 0)

    # ------------------------------------------------------------ program

    def parse(self) -> A.Program:
        body = self.functions[0].body
        while self.tok.kind is not T.EOF:
            st = self.statement()
            if st is not None:
                body.append(st)
        self.functions[0].end_pos = self.last_pos()
        return A.Program(self.functions, self.strings.strings, self.hoist, [])

    # ------------------------------------------------------------ statements

    def statement(self) -> Optional[A.Stmt]:
        pending, self._bare_return = self._bare_return, None
        st = self._statement()
        if pending is not None:
            self._warn_bare_return(pending[0], pending[1], st)
        return st

    def _warn(self, pos: Pos, message: str, compat_id: str) -> None:
        self.warnings.append(BuzzCompatibilityWarning(message, pos.file, pos.line, pos.col,
                                                      compat_id))

    def _warn_bare_return(self, kw: Token, nxt: Token, st: Optional[A.Stmt]) -> None:
        """A bare ``return`` ended by a statement end, followed by statement ``st``
        starting at ``nxt``: upstream reads on (docs/compatibility.md BARE-RETURN)."""
        where = f"line {nxt.pos.line}" if nxt.pos.file == kw.pos.file else \
            f"{nxt.pos.file}:{nxt.pos.line}"
        if isinstance(st, A.CallStmt):
            what = (f"upstream Buzz reads the call on {where} as the value to return "
                    f"(it runs that call and returns its result)")
        elif isinstance(st, A.Assign) and nxt.kind is T.ID:
            what = (f"upstream Buzz returns the value of what precedes the '=' on {where} "
                    f"and then rejects the '=' (syntax error)")
        else:
            what = (f"upstream Buzz reads {where} as the value to return and rejects "
                    f"'{nxt.text}' there (syntax error)")
        self._warn(kw.pos, f"bare 'return' ends at the statement end here, returning nil; "
                           f"{what}; write 'return nil' to mean nil in both",
                   "BARE-RETURN")

    def _statement(self) -> Optional[A.Stmt]:
        k = self.tok.kind
        if k is T.VAR:
            return self.var_decl()
        if k is T.FUNCTION:
            self.fun_def()
            return None
        if k is T.IF:
            return self.if_stmt()
        if k is T.WHILE:
            return self.while_stmt()
        if k is T.FOR:
            return self.for_stmt()
        if k is T.RETURN:
            return self.return_stmt()
        return self.command()

    def body(self) -> list[A.Stmt]:
        """``block | statement``."""
        if self.tok.kind is T.LBRACE:
            return self.block()
        st = self.statement()
        return [] if st is None else [st]

    def block(self) -> list[A.Stmt]:
        """A ``{ }`` block of an if/while/for: a new local scope."""
        self.expect(T.LBRACE)
        fs = self.fs
        saved = fs.next_slot
        fs.scopes.append({})
        fs.block_depth += 1
        out: list[A.Stmt] = []
        while self.tok.kind is not T.RBRACE and self.tok.kind is not T.EOF:
            st = self.statement()
            if st is not None:
                out.append(st)
        self.expect(T.RBRACE)
        fs.block_depth -= 1
        fs.scopes.pop()
        fs.next_slot = saved
        return out

    def var_decl(self) -> A.Stmt:
        self.advance()
        name = self.expect(T.ID)
        fs = self.fs
        if fs.is_main and fs.block_depth == 0:
            target: A.Expr = A.GlobalVar(self.strings.intern(name.text), name.text, name.pos)
            slot = -1
        else:
            if fs.lookup(name.text) is not None or (not fs.is_main and name.text == "self"):
                raise self.error(f"Duplicated symbol '{name.text}'", name)
            slot = fs.alloc()
            fs.scopes[-1][name.text] = slot
            target = A.LocalVar(slot, name.text, name.pos)
        if self.tok.kind is T.ASSIGN:
            eq = self.advance()
            value = self.expression()
            pre = slot >= 0 and _observes_slot(value, slot)
            return A.Assign(target, value, eq.pos, pre)
        return A.Assign(target, A.Nil(name.pos), name.pos)

    def params(self, fs: FuncState) -> int:
        """``( [ID {, ID}] )`` declared in the current (innermost) scope."""
        self.expect(T.LPAREN)
        n = 0
        if self.tok.kind is T.ID:
            while True:
                p = self.expect(T.ID)
                level = fs.scopes[-1]
                if p.text in level:
                    raise self.error(f"Duplicated symbol '{p.text}'", p)
                level[p.text] = fs.alloc()
                n += 1
                if self.tok.kind is not T.COMMA:
                    break
                self.advance()
        self.expect(T.RPAREN)
        return n

    def function_body(self, node: A.Function, captured: dict[str, int]) -> None:
        """Parameters and body of a named function or lambda (sets ``self.fs``)."""
        outer = self.fs
        fs = FuncState(node, False)
        fs.scopes = [captured, {"self": 0}]
        fs.next_slot = node.ncaptured
        node.nslots = max(node.nslots, node.ncaptured)
        self.fs = fs
        try:
            node.nparams = self.params(fs)
            if node.name is not None and self.tok.kind is T.STRING:
                self.advance()  # docstring: ignored, not registered
            self.expect(T.LBRACE)
            while self.tok.kind is not T.RBRACE and self.tok.kind is not T.EOF:
                st = self.statement()
                if st is not None:
                    node.body.append(st)
            node.end_pos = self.tok.pos if self.tok.kind is T.RBRACE else self.last_pos()
            self.expect(T.RBRACE)
        finally:
            self.fs = outer

    def fun_def(self) -> None:
        kw = self.tok
        if not (self.fs.is_main and self.fs.block_depth == 0):
            raise self.error(NESTED_FUNCTION_MESSAGE, kw)
        self.advance()
        name = self.expect(T.ID)
        sid = self.strings.intern(name.text)
        node = A.Function(len(self.functions), sid, 0, 1, kw.pos.line, kw.pos)
        self.functions.append(node)
        self.hoist.append((sid, node.index))
        self.function_body(node, {})

    def if_stmt(self) -> A.Stmt:
        kw = self.advance()
        self.expect(T.LPAREN)
        cond = self.condition()
        self.expect(T.RPAREN)
        then = self.body()
        orelse = None
        if self.tok.kind is T.ELSE:
            self.advance()
            orelse = self.body()
        return A.If(cond, then, orelse, kw.pos)

    def while_stmt(self) -> A.Stmt:
        kw = self.advance()
        self.expect(T.LPAREN)
        cond = self.condition()
        self.expect(T.RPAREN)
        return A.While(cond, self.body(), kw.pos)

    def for_stmt(self) -> A.Stmt:
        kw = self.advance()
        self.expect(T.LPAREN)
        init = self.command()
        self.expect(T.COMMA)
        cond = self.condition()
        self.expect(T.COMMA)
        step = self.command()
        self.expect(T.RPAREN)
        return A.For(init, cond, step, self.body(), kw.pos)

    def return_stmt(self) -> A.Stmt:
        kw = self.advance()
        t = self.tok
        if t.nl_before or t.kind in _BLOCK_END:
            if t.kind is T.EOF:
                self._warn(kw.pos, "bare 'return' at the end of the input returns nil; upstream "
                                   "Buzz rejects it (syntax error); write 'return nil' to mean "
                                   "nil in both", "BARE-RETURN")
            elif t.kind not in _BLOCK_END:
                self._bare_return = (kw, t)
            return A.Return(None, kw.pos)  # BARE-RETURN fixed
        return A.Return(self.condition(), kw.pos)

    def command(self) -> A.Stmt:
        """``reference = expression`` or a call statement."""
        if self.tok.kind is not T.ID:
            self.expect(T.ID)
        ref, is_call = self.reference()
        if self.tok.kind is T.ASSIGN:
            if is_call:
                raise self.error("Syntax error: can't have a function call as lvalue")
            eq = self.advance()
            return A.Assign(ref, self.expression(), eq.pos)
        if is_call:
            assert isinstance(ref, A.Call)
            return A.CallStmt(ref)
        raise self.error("Syntax error: expected function call or assignment")

    # ------------------------------------------------------------ expressions

    def condition(self) -> A.Expr:
        if self.tok.kind is T.LNOT:
            op = self.advance()
            return A.Unary("not", self.condition(), op.pos)
        left = self.comparison()
        while self.tok.kind is T.LANDOR:
            op = self.advance()
            left = A.Binary(op.text, left, self.comparison(), op.pos)
        return left

    def comparison(self) -> A.Expr:
        left = self.expression()
        if self.tok.kind is T.CMP:
            op = self.advance()
            return A.Binary(op.text, left, self.expression(), op.pos)
        return left

    def expression(self) -> A.Expr:
        if self.tok.kind is T.LBRACE:
            return self.table_literal()
        return self.sum()

    def sum(self) -> A.Expr:
        left = self.product()
        while self.tok.kind is T.ADDSUB:
            op = self.advance()
            left = A.Binary(op.text, left, self.product(), op.pos)
        return left

    def product(self) -> A.Expr:
        left = self.modulo()
        while self.tok.kind is T.MULDIV:
            op = self.advance()
            left = A.Binary(op.text, left, self.modulo(), op.pos)
        return left

    def modulo(self) -> A.Expr:
        left = self.power()
        while self.tok.kind is T.MOD:
            op = self.advance()
            left = A.Binary("%", left, self.power(), op.pos)
        return left

    def power(self) -> A.Expr:
        base = self.shift()
        if self.tok.kind is T.POW:
            op = self.advance()
            return A.Binary("^", base, self.power(), op.pos)
        return base

    def shift(self) -> A.Expr:
        left = self.bitandor()
        while self.tok.kind is T.SHIFT:
            op = self.advance()
            left = A.Binary(op.text, left, self.bitandor(), op.pos)
        return left

    def bitandor(self) -> A.Expr:
        left = self.bitnot()
        while self.tok.kind is T.BANDOR:
            op = self.advance()
            left = A.Binary(op.text, left, self.bitnot(), op.pos)
        return left

    def bitnot(self) -> A.Expr:
        if self.tok.kind is T.BNOT:
            op = self.advance()
            return A.Unary("!", self.bitnot(), op.pos)
        return self.operand()

    def number(self, tok: Token, negative: bool, pos: Pos) -> A.Expr:
        if "." in tok.text:
            return A.Float(float_literal(tok.text, negative), pos)
        return A.Int(int_literal(tok.text, negative), pos)

    def operand(self) -> A.Expr:
        t = self.tok
        k = t.kind
        if k is T.ID:
            return self.reference()[0]
        if k is T.NUMBER:
            self.advance()
            return self.number(t, False, t.pos)
        if k is T.STRING:
            self.advance()
            return A.Str(self.strings.intern(t.value), t.pos)
        if k is T.NIL:
            self.advance()
            return A.Nil(t.pos)
        if k is T.LPAREN:
            self.advance()
            c = self.condition()
            self.expect(T.RPAREN)
            return c
        if k is T.ADDSUB:
            self.advance()
            if self.tok.kind is T.NUMBER:  # signed literal folding
                num = self.advance()
                return self.number(num, t.text == "-", t.pos)
            p = self.power()
            return A.Unary(t.text, p, t.pos) if t.text == "-" else p
        if k is T.FUNCTION:
            return self.lambda_expr()
        self.expect(T.ID)
        raise AssertionError("unreachable")

    def lambda_expr(self) -> A.Expr:
        kw = self.advance()
        fs = self.fs
        captured = fs.visible()
        captured.pop("self", None)
        node = A.Function(len(self.functions), None, 0, fs.next_slot, kw.pos.line, kw.pos)
        self.functions.append(node)
        if self.tok.kind is not T.LPAREN:
            self.expect(T.LPAREN)
        self.function_body(node, captured)
        return A.Lambda(node.index, kw.pos)

    def resolve(self, tok: Token) -> A.Expr:
        slot = self.fs.lookup(tok.text)
        if slot is not None:
            return A.LocalVar(slot, tok.text, tok.pos)
        return A.GlobalVar(self.strings.intern(tok.text), tok.text, tok.pos)

    def reference(self) -> tuple[A.Expr, bool]:
        """``ID { .ID | [expression] | ( args ) }``; returns (node, ends in a call)."""
        name = self.advance()
        node = self.resolve(name)
        is_call = False
        while True:
            k = self.tok.kind
            if k is T.DOT:
                self.advance()
                f = self.expect(T.ID)
                node = A.Index(node, A.Str(self.strings.intern(f.text), f.pos), f.pos, True)
                is_call = False
            elif k is T.LBRACKET:
                lb = self.advance()
                key = self.expression()
                self.expect(T.RBRACKET)
                node = A.Index(node, key, lb.pos)
                is_call = False
            elif k is T.LPAREN:
                lp = self.advance()
                args: list[A.Expr] = []
                if self.tok.kind is not T.RPAREN:
                    args.append(self.condition())
                    while self.tok.kind is T.COMMA:
                        self.advance()
                        args.append(self.condition())
                self.expect(T.RPAREN)
                if isinstance(node, (A.GlobalVar, A.LocalVar)) or (isinstance(node, A.Index) and node.dot):
                    cpos = node.pos
                else:
                    cpos = lp.pos
                node = A.Call(node, args, cpos)
                is_call = True
            else:
                return node, is_call

    def table_literal(self) -> A.Expr:
        lb = self.advance()
        fields: list[tuple[A.Expr, A.Expr, Pos]] = []
        if self.tok.kind is not T.RBRACE:
            while True:
                self.expect(T.DOT)
                kt = self.tok
                if kt.kind is T.ID:
                    self.advance()
                    key: A.Expr = A.Str(self.strings.intern(kt.text), kt.pos)
                elif kt.kind is T.NUMBER:
                    self.advance()
                    key = self.number(kt, False, kt.pos)
                else:
                    raise self.error(f"Syntax error: expected id or numeric constant, found {kt.describe()}")
                eq = self.expect(T.ASSIGN)
                fields.append((key, self.expression(), eq.pos))
                if self.tok.kind is not T.COMMA:
                    break
                self.advance()
        self.expect(T.RBRACE)
        return A.TableLit(fields, lb.pos)
