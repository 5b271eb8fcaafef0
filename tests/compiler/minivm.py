"""A small pure-Python interpreter of PyBuzz modules, used as a test oracle.

It exists so that the compiler and the standard libraries can be tested end
to end without the C extension.  It follows the reference semantics for the
parts the tests need (values, arithmetic, comparison, tables with the
reference iteration order, closures with self binding and capture by value,
the core/math/string built-ins); it is not a complete VM (no swarm, no
stigmergy, no io, no random numbers).
"""
from __future__ import annotations

import math
import struct
from typing import Any, Callable, Optional

from pybuzz.compiler import Module
from pybuzz.compiler.bytecode import NO_NAME
from pybuzz.compiler.opcodes import OPS, Arg, Op, decode

#: runtime names registered at load time, in upstream's order
RUNTIME_NAMES = (
    "get filter kin nonkin foreach map reduce count broadcast listen ignore neighbors "
    "id "
    "type int float clone size foreach map reduce filter isnil isint isfloat isstring istable isclosure isuserdata "
    "stigmergy create "
    "swarm create union intersection difference id "
    "math abs floor ceil round log log2 log10 exp sqrt sin cos tan asin acos atan min max pi rng setseed uniform "
    "gaussian exponential "
    "fopen fclose fsize fforeach fwrite io errno error_message"
).split() + ["No error"] + "length sub concat tostring toint tofloat string".split()


class BuzzError(Exception):
    """A runtime error of the mini VM."""


def f32(x: float) -> float:
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def i32(v: int) -> int:
    v &= 0xFFFFFFFF
    return v - (1 << 32) if v & 0x80000000 else v


class Table:
    def __init__(self, vm: "MiniVM", bind: bool = True) -> None:
        self.vm = vm
        self.bind = bind  # storing a closure binds it to the table (not for the globals)
        self.d: dict[Any, list[Any]] = {}  # key -> [key object, value, sequence]

    def get(self, k: Any) -> Any:
        e = self.d.get(self.vm.norm_key(k))
        return None if e is None else e[1]

    def put(self, k: Any, v: Any) -> None:
        nk = self.vm.norm_key(k)
        self.d.pop(nk, None)
        if v is not None:
            if self.bind and isinstance(v, (Closure, Native)):
                v = v.bound(self)
            self.vm.seq += 1
            self.d[nk] = [k, v, self.vm.seq]

    def items(self) -> list[tuple[Any, Any]]:
        es = sorted(self.d.values(), key=lambda e: (self.vm.bucket(e[0]), e[2]))
        return [(e[0], e[1]) for e in es]


class Closure:
    def __init__(self, func: int, env: list[Any]) -> None:
        self.func = func
        self.env = env  # env[0] is self

    def bound(self, t: Table) -> "Closure":
        return Closure(self.func, [t] + self.env[1:])


class Native:
    def __init__(self, fn: Callable[..., Any], self_: Any = None) -> None:
        self.fn = fn
        self.self_ = self_

    def bound(self, t: Table) -> "Native":
        return Native(self.fn, t)


_ABSENT = object()


def truthy(v: Any) -> bool:
    return not (v is None or (type(v) is int and v == 0))


def type_name(v: Any) -> str:
    if v is None:
        return "nil"
    if type(v) is int:
        return "integer"
    if type(v) is float:
        return "float"
    if type(v) is str:
        return "string"
    if isinstance(v, Table):
        return "table"
    return "closure"


def fmt(v: Any) -> str:
    if v is None:
        return "[nil]"
    if type(v) is int:
        return str(v)
    if type(v) is float:
        if math.isnan(v):
            return "-nan" if math.copysign(1.0, v) < 0 else "nan"
        return "%f" % v
    if type(v) is str:
        return v
    if isinstance(v, Table):
        return f"[table with {len(v.d)} elems]"
    if isinstance(v, Closure):
        return f"[n-closure @{v.func}]"
    return "[c-closure @0]"


class MiniVM:
    """Loads a module and runs its top level; ``out`` collects the log lines."""

    def __init__(self, data: bytes, robot_id: int = 1, max_steps: int = 5_000_000) -> None:
        self.m = Module.from_bytes(data)
        self.m.verify()
        self.out: list[str] = []
        self.seq = 0
        self.steps = max_steps
        self.depth = 0
        self.strs = [s.decode("latin-1") for s in self.m.strings]
        self.ids: dict[str, int] = {}
        for s in self.strs + RUNTIME_NAMES + ["log"]:
            self.intern(s)
        self.globals = Table(self, bind=False)
        for name, fi in self.m.hoist:
            self.globals.put(self.strs[name], Closure(fi, [None]))
        self._builtins(robot_id)

    # ------------------------------------------------------------ strings, keys

    def intern(self, s: str) -> int:
        i = self.ids.get(s)
        if i is None:
            i = self.ids[s] = len(self.ids)
        return i

    def norm_key(self, k: Any) -> Any:
        if type(k) is str:
            return ("s", k)
        if type(k) in (int, float):
            return k
        raise BuzzError(f"type mismatch: a {type_name(k)} value can't be used as table key")

    def bucket(self, k: Any) -> int:
        if type(k) is str:
            return self.intern(k) % 10
        if type(k) is int:
            r = int(math.fmod(k, 10))
            return (r & 0xFFFFFFFF) % 10
        if math.isnan(k) or math.isinf(k):
            return 0
        return (int(k) & 0xFFFFFFFF) % 10

    # ------------------------------------------------------------ built-ins

    def _table(self, fns: dict[str, Any]) -> Table:
        t = Table(self)
        for k, v in fns.items():
            t.put(k, Native(v) if callable(v) else v)
        return t

    def _builtins(self, robot_id: int) -> None:
        g = self.globals

        def num(x: Any) -> Any:
            if type(x) not in (int, float):
                raise BuzzError(f"type mismatch: expected float or integer, got {type_name(x)}")
            return x

        def fl(fn: Callable[[float], float]) -> Callable[..., Any]:
            return lambda s, x: f32(fn(float(num(x))))

        def to_int(s: Any, x: Any) -> int:
            if type(x) is int:
                return x
            if type(x) is float:
                return i32(int(x)) if math.isfinite(x) and abs(x) < 2**31 else -2147483648
            raise BuzzError(f"type mismatch: expected int or float, got {type_name(x)}")

        def to_float(s: Any, x: Any) -> float:
            if type(x) in (int, float):
                return f32(float(x))
            raise BuzzError(f"type mismatch: expected int or float, got {type_name(x)}")

        def rnd(x: Any) -> Any:
            if type(num(x)) is int:
                return x
            return i32(int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1))

        def mn(s: Any, a: Any, b: Any) -> Any:
            if a is None:
                return b
            if b is None:
                return a
            return b if self.cmp(b, a) < 0 else a

        def mx(s: Any, a: Any, b: Any) -> Any:
            return b if self.cmp(b, a) > 0 else a

        def tbl(x: Any) -> Table:
            if not isinstance(x, Table):
                raise BuzzError(f"type mismatch: expected table, got {type_name(x)}")
            return x

        def foreach(s: Any, t: Any, f: Any) -> None:
            for k, v in tbl(t).items():
                self.call(f, [k, v])

        def map_(s: Any, t: Any, f: Any) -> Table:
            r = Table(self)
            for k, v in tbl(t).items():
                r.put(k, self.call(f, [k, v]))
            return r

        def reduce_(s: Any, t: Any, f: Any, a: Any) -> Any:
            for k, v in tbl(t).items():
                a = self.call(f, [k, v, a])
            return a

        def filter_(s: Any, t: Any, f: Any) -> Table:
            r = Table(self)
            for k, v in tbl(t).items():
                if truthy(self.call(f, [k, v])):
                    r.put(k, v)
            return r

        def clone(s: Any, v: Any) -> Any:
            if isinstance(v, Table):
                r = Table(self)
                for k, x in v.items():
                    self.seq += 1
                    r.d[self.norm_key(k)] = [k, clone(None, x), self.seq]
                return r
            return v

        def sstr(x: Any) -> str:
            if type(x) is not str:
                raise BuzzError(f"type mismatch: expected string, got {type_name(x)}")
            return x

        def sint(x: Any) -> int:
            if type(x) is not int:
                raise BuzzError(f"type mismatch: expected integer, got {type_name(x)}")
            return x

        def sub(s: Any, x: Any, n: Any, m: Any = None) -> Optional[str]:
            x, n = sstr(x), sint(n)
            end = len(x) if m is None else min(sint(m), len(x))
            if n < 0 or n >= len(x) or end < n:
                return None
            return x[n:end]

        def concat(s: Any, *parts: Any) -> str:
            if len(parts) < 2:
                raise BuzzError(f"wrong number of local variables: expected at least 2 parameters, got {len(parts)}")
            return "".join(sstr(p) for p in parts)

        def tostring(s: Any, x: Any) -> Optional[str]:
            if type(x) is int:
                return str(x)
            if type(x) is float:
                return fmt(x)
            return None

        def toint(s: Any, x: Any) -> Optional[int]:
            t = sstr(x).lstrip(" \t\n\r\f\v")
            j = 1 if t[:1] in ("+", "-") else 0
            k = j
            while k < len(t) and t[k].isdigit():
                k += 1
            return i32(int(t[:k])) if k > j else None

        def tofloat(s: Any, x: Any) -> Optional[float]:
            import re
            mt = re.match(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", sstr(x))
            return f32(float(mt.group(0))) if mt else None

        def log(s: Any, *args: Any) -> None:
            self.out.append("".join(fmt(a) for a in args))

        g.put("id", robot_id)
        for name, fn in {
            "type": lambda s, x: type_name(x), "int": to_int, "float": to_float, "clone": clone,
            "size": lambda s, t: len(tbl(t).d), "foreach": foreach, "map": map_, "reduce": reduce_,
            "filter": filter_, "isnil": lambda s, x: int(x is None), "isint": lambda s, x: int(type(x) is int),
            "isfloat": lambda s, x: int(type(x) is float), "isstring": lambda s, x: int(type(x) is str),
            "istable": lambda s, x: int(isinstance(x, Table)),
            "isclosure": lambda s, x: int(isinstance(x, (Closure, Native))), "isuserdata": lambda s, x: 0,
        }.items():
            g.put(name, Native(fn))
        g.put("math", self._table({
            "abs": lambda s, x: (i32(abs(x)) if type(num(x)) is int else abs(x)),
            "floor": lambda s, x: x if type(num(x)) is int else i32(math.floor(x)),
            "ceil": lambda s, x: x if type(num(x)) is int else i32(math.ceil(x)),
            "round": lambda s, x: rnd(x),
            "log": fl(lambda v: math.log(v) if v > 0 else -math.inf),
            "log2": fl(lambda v: math.log2(v) if v > 0 else -math.inf),
            "log10": fl(lambda v: math.log10(v) if v > 0 else -math.inf),
            "exp": fl(math.exp), "sqrt": fl(lambda v: math.sqrt(v) if v >= 0 else -math.nan),
            "sin": fl(math.sin), "cos": fl(math.cos), "tan": fl(math.tan), "asin": fl(math.asin),
            "acos": fl(math.acos),
            "atan": lambda s, y, x: f32(math.atan2(float(num(y)), float(num(x)))),
            "min": mn, "max": mx, "pi": f32(math.pi),
        }))
        g.put("string", self._table({"length": lambda s, x: len(sstr(x)), "sub": sub, "concat": concat,
                                     "tostring": tostring, "toint": toint, "tofloat": tofloat}))
        g.put("neighbors", self._table({}))
        g.put("log", Native(log))

    # ------------------------------------------------------------ semantics

    def cmp(self, a: Any, b: Any) -> int:
        if a is None or b is None:
            return 0 if a is b else (-1 if a is None else 1)
        ta, tb = type(a), type(b)
        if ta in (int, float) and tb in (int, float):
            if ta is not tb:
                a, b = float(a), float(b)
            return -1 if a < b else (1 if a > b else 0)
        if ta is str or tb is str:
            sa = a if ta is str else (fmt(a) if ta in (int, float) else None)
            sb = b if tb is str else (fmt(b) if tb in (int, float) else None)
            if sa is not None and sb is not None:
                ea, eb = sa.encode("latin-1"), sb.encode("latin-1")
                return -1 if ea < eb else (1 if ea > eb else 0)
        if isinstance(a, Table) and isinstance(b, Table):
            return 0 if a is b else (-1 if id(a) < id(b) else 1)
        if isinstance(a, Table):
            return 1
        if isinstance(b, Table):
            return -1
        raise BuzzError("comparison of closures")

    def arith(self, op: Op, a: Any, b: Any) -> Any:
        ta, tb = type(a), type(b)
        for t, v in ((ta, a), (tb, b)):
            if t not in (int, float):
                raise BuzzError(f"type mismatch: expected integer or float, got {type_name(v)}")
        if op is Op.POW:
            try:
                return f32(math.pow(f32(float(a)), f32(float(b))))
            except (OverflowError, ValueError):
                return math.nan
        if ta is int and tb is int:
            if op is Op.ADD:
                return i32(a + b)
            if op is Op.SUB:
                return i32(a - b)
            if op is Op.MUL:
                return i32(a * b)
            if b == 0:
                raise BuzzError("division by zero")
            q = abs(a) // abs(b) * (1 if (a < 0) == (b < 0) else -1)
            if op is Op.DIV:
                return i32(q)
            r = a - b * q
            return i32(r + b if r < 0 else r)
        a, b = f32(float(a)), f32(float(b))
        if op is Op.ADD:
            return f32(a + b)
        if op is Op.SUB:
            return f32(a - b)
        if op is Op.MUL:
            return f32(a * b)
        if op is Op.DIV:
            if b == 0:
                return math.nan if a == 0 or math.isnan(a) else math.copysign(math.inf, a) * math.copysign(1, b)
            return f32(a / b)
        if b == 0:
            return math.nan
        r = f32(math.fmod(a, b))
        return f32(r + b) if r < 0 else r

    def bits(self, v: Any) -> int:
        if type(v) is not int:
            raise BuzzError(f"type mismatch: expected integer, got {type_name(v)}")
        return v

    # ------------------------------------------------------------ execution

    def run(self) -> list[str]:
        self.execute(0, [None] * max(1, self.m.funcs[0].nslots))
        return self.out

    def call(self, f: Any, args: list[Any]) -> Any:
        if isinstance(f, Native):
            return f.fn(f.self_, *args)
        if not isinstance(f, Closure):
            raise BuzzError(f"type mismatch: expected closure, got {type_name(f)}")
        fi = self.m.funcs[f.func]
        slots: list[Any] = list(f.env[:fi.ncaptured])
        params = args[:fi.nparams]
        slots += params + [_ABSENT] * (fi.nparams - len(params))
        slots += [None] * (fi.nslots - len(slots))
        self.depth += 1
        if self.depth > 500:
            raise BuzzError("stack error: call depth exceeded")
        try:
            return self.execute(f.func, slots)
        finally:
            self.depth -= 1

    def execute(self, fidx: int, slots: list[Any]) -> Any:
        m = self.m
        code = m.code
        pc = m.funcs[fidx].start
        st: list[Any] = []
        strs = self.strs
        while True:
            self.steps -= 1
            if self.steps < 0:
                raise BuzzError("step budget exhausted")
            op_n, raw = decode(code[pc])
            op = Op(op_n)
            arg = raw - (1 << 24) if (OPS[op_n].arg is Arg.IMM and raw & 0x800000) else raw
            pc += 1
            if op is Op.NOP:
                pass
            elif op is Op.DONE:
                return None
            elif op is Op.PUSHNIL:
                st.append(None)
            elif op is Op.PUSHI:
                st.append(arg)
            elif op is Op.PUSHK:
                st.append(m.consts[arg].value)
            elif op is Op.PUSHS:
                st.append(strs[arg])
            elif op is Op.POP:
                st.pop()
            elif op is Op.DUP:
                st.append(st[-1])
            elif op in (Op.ADD, Op.SUB, Op.MUL, Op.DIV, Op.MOD, Op.POW):
                b = st.pop()
                st[-1] = self.arith(op, st[-1], b)
            elif op is Op.UNM:
                v = st[-1]
                if type(v) is int:
                    st[-1] = i32(-v)
                elif type(v) is float:
                    st[-1] = -v
                else:
                    raise BuzzError(f"type mismatch: expected integer or float, got {type_name(v)}")
            elif op is Op.LAND:
                b = st.pop()
                st[-1] = int(truthy(st[-1]) and truthy(b))
            elif op is Op.LOR:
                b = st.pop()
                st[-1] = int(truthy(st[-1]) or truthy(b))
            elif op is Op.LNOT:
                st[-1] = int(not truthy(st[-1]))
            elif op in (Op.BAND, Op.BOR, Op.SHL, Op.SHR):
                b = self.bits(st.pop())
                a = self.bits(st[-1])
                st[-1] = i32(a & b if op is Op.BAND else a | b if op is Op.BOR
                             else a << (b & 31) if op is Op.SHL else a >> (b & 31))
            elif op is Op.BNOT:
                st[-1] = i32(~self.bits(st[-1]))
            elif op in (Op.EQ, Op.NEQ, Op.LT, Op.LTE, Op.GT, Op.GTE):
                b = st.pop()
                c = self.cmp(st[-1], b)
                st[-1] = int(c == 0 if op is Op.EQ else c != 0 if op is Op.NEQ else c < 0 if op is Op.LT
                             else c <= 0 if op is Op.LTE else c > 0 if op is Op.GT else c >= 0)
            elif op is Op.GLOAD:
                st.append(self.globals.get(strs[arg]))
            elif op is Op.GSTORE:
                self.globals.put(strs[arg], st.pop())
            elif op is Op.LLOAD:
                v = slots[arg]
                if v is _ABSENT:
                    raise BuzzError("wrong number of local variables: not enough local symbols in stack")
                st.append(v)
            elif op is Op.LSTORE:
                slots[arg] = st.pop()
            elif op is Op.PUSHT:
                st.append(Table(self))
            elif op in (Op.TPUT, Op.TLIT):
                v = st.pop()
                k = st.pop()
                t = st[-1] if op is Op.TLIT else st.pop()
                if not isinstance(t, Table):
                    raise BuzzError(f"type mismatch: expected table, got {type_name(t)}")
                t.put(k, v)
            elif op is Op.TGET:
                k = st.pop()
                t = st[-1]
                if not isinstance(t, Table):
                    raise BuzzError(f"type mismatch: expected table, got {type_name(t)}")
                st[-1] = t.get(k)
            elif op is Op.CLOSURE:
                fi = m.funcs[arg]
                st.append(Closure(arg, list(slots[:fi.ncaptured])))
            elif op is Op.CALL:
                args = st[len(st) - arg:] if arg else []
                del st[len(st) - arg:]
                f = st.pop()
                st.append(self.call(f, args))
            elif op is Op.RET0:
                return None
            elif op is Op.RET1:
                return st.pop()
            elif op is Op.JUMP:
                pc = arg
            elif op is Op.JUMPZ:
                if not truthy(st.pop()):
                    pc = arg
            elif op is Op.JUMPNZ:
                if truthy(st.pop()):
                    pc = arg
            else:  # pragma: no cover
                raise BuzzError(f"unknown instruction {op}")


def run_source(src: str, **kw: Any) -> list[str]:
    """Compile ``src`` and run its top level; the log lines."""
    from pybuzz.compiler import compile_source

    return MiniVM(compile_source(src, **kw)).run()


__all__ = ["MiniVM", "run_source", "BuzzError", "NO_NAME"]
