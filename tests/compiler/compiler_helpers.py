"""Helpers shared by the compiler tests."""
from __future__ import annotations

from pybuzz.compiler import ast as A
from pybuzz.compiler import compile_module
from pybuzz.compiler.bytecode import Module
from pybuzz.compiler.includes import resolve_include
from pybuzz.compiler.lexer import SourceFile, TokenStream
from pybuzz.compiler.opcodes import OPS, Arg, decode
from pybuzz.compiler.parser import Parser
from pybuzz.errors import BuzzCompileError


def parse(src: str, filename: str = "<string>") -> A.Program:
    ts = TokenStream(SourceFile(filename, src), lambda n: resolve_include(n))
    return Parser(ts).parse()


def sexpr(e: A.Expr, strings: list[str]) -> str:
    """A compact rendering of an expression tree."""
    if isinstance(e, A.Int):
        return str(e.value)
    if isinstance(e, A.Float):
        return repr(e.value)
    if isinstance(e, A.Str):
        return '"' + strings[e.sid] + '"'
    if isinstance(e, A.Nil):
        return "nil"
    if isinstance(e, A.GlobalVar):
        return e.name
    if isinstance(e, A.LocalVar):
        return f"{e.name}@{e.slot}"
    if isinstance(e, A.Binary):
        return f"({e.op} {sexpr(e.left, strings)} {sexpr(e.right, strings)})"
    if isinstance(e, A.Unary):
        return f"({e.op} {sexpr(e.operand, strings)})"
    if isinstance(e, A.Index):
        if e.dot:
            assert isinstance(e.key, A.Str)
            return f"{sexpr(e.obj, strings)}.{strings[e.key.sid]}"
        return f"{sexpr(e.obj, strings)}[{sexpr(e.key, strings)}]"
    if isinstance(e, A.Call):
        return f"{sexpr(e.callee, strings)}(" + ", ".join(sexpr(a, strings) for a in e.args) + ")"
    if isinstance(e, A.TableLit):
        return "{" + ", ".join(f"{sexpr(k, strings)}={sexpr(v, strings)}" for k, v, _ in e.fields) + "}"
    if isinstance(e, A.Lambda):
        return f"fn#{e.func}"
    raise TypeError(e)


def cond(src: str) -> str:
    """Shape of a condition, parsed as the argument of a call."""
    p = parse(f"log({src})")
    st = p.functions[0].body[0]
    assert isinstance(st, A.CallStmt)
    return sexpr(st.call.args[0], p.strings)


def expr(src: str) -> str:
    """Shape of an expression, parsed as the right-hand side of an assignment."""
    p = parse(f"zz = {src}")
    st = p.functions[0].body[0]
    assert isinstance(st, A.Assign)
    return sexpr(st.value, p.strings)


def error(src: str, **kw: object) -> BuzzCompileError:
    try:
        compile_module(src, **kw)  # type: ignore[arg-type]
    except BuzzCompileError as e:
        return e
    raise AssertionError(f"no compile error for {src!r}")


def module(src: str, **kw: object) -> Module:
    m = compile_module(src, **kw)  # type: ignore[arg-type]
    m.verify()
    return m


def strings(src: str, **kw: object) -> list[str]:
    return [s.decode("latin-1") for s in module(src, **kw).strings]


def listing(m: Module, func: int = 0) -> list[str]:
    """Instructions of one function as ``"OP arg"`` strings (operands decoded)."""
    f = m.funcs[func]
    out = []
    for pc in range(f.start, f.end):
        op, raw = decode(m.code[pc])
        info = OPS[op]
        if info.arg is Arg.NONE:
            out.append(info.name)
        elif info.arg is Arg.IMM:
            out.append(f"{info.name} {raw - (1 << 24) if raw & 0x800000 else raw}")
        elif info.arg is Arg.STR:
            out.append(f"{info.name} {m.strings[raw].decode('latin-1')}")
        elif info.arg is Arg.CONST:
            out.append(f"{info.name} {m.consts[raw].value!r}")
        elif info.arg is Arg.ADDR:
            out.append(f"{info.name} @{raw - f.start}")
        else:
            out.append(f"{info.name} {raw}")
    return out
