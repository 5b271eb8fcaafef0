"""The standard include libraries, run on the test oracle."""
from __future__ import annotations

import pytest

from typing import Callable

from buzz_examples import EX27, EX28
from minivm import MiniVM, Native, run_source
from pybuzz.compiler import compile_source


def _run_bvm(src: str) -> list[str]:
    bvm = pytest.importorskip("pybuzz._bvm", reason="the C extension pybuzz._bvm is not built")
    lines: list[str] = []
    vm = bvm.BuzzVM(robot_id=1, log=lines.append)
    try:
        vm.load(compile_source(src))
    finally:
        vm.close()
    return lines


@pytest.fixture(params=["minivm", "bvm"])
def run(request: pytest.FixtureRequest) -> Callable[[str], list[str]]:
    """Runs a script on the pure-Python oracle or on the C VM."""
    return run_source if request.param == "minivm" else _run_bvm

def test_ex27_queue_and_table(run: Callable[[str], list[str]]) -> None:
    assert run(EX27) == ["2 x y changed", "Item could not be inserted, queue is full.", "5 1 0", "[6]"]


def test_ex28_matrix(run: Callable[[str], list[str]]) -> None:
    assert run(EX28) == ["1", "[[3, 6], [9, 12]]", "[[0, 0], [0, 0]]", "[[1, 3], [2, 4]]"]


def test_vec2(run: Callable[[str], list[str]]) -> None:
    out = run('''include "vec2.bzz"
v = math.vec2.new(3, 4)
w = math.vec2.add(v, math.vec2.new(1, 1))
log(w.x, " ", w.y, " ", type(w.x))
d = math.vec2.sub(v, math.vec2.new(1, 1))
log(d.x, " ", d.y)
log(math.vec2.length(v), " ", math.vec2.dot(v, w))
n = math.vec2.norm(v)
log(n.x, " ", n.y)
s = math.vec2.scale(v, 2)
log(s.x, " ", s.y)
log(math.vec2.angle(math.vec2.new(0, 1)))
p = math.vec2.newp(2, 0)
log(p.x, " ", p.y)
r = math.vec2.rotate(math.vec2.new(1, 0), math.pi / 2)
log(math.round(r.x), " ", math.round(r.y))
''')
    assert out == ["4 5 integer", "2 3", "5.000000 32", "0.600000 0.800000", "6 8", "1.570796",
                   "2.000000 0.000000", "0 1"]


def test_table_functions(run: Callable[[str], list[str]]) -> None:
    out = run('''include "table.bzz"
t = {.0 = 5, .1 = 3, .2 = 9, .3 = 1}
log(table.max(t), " ", table.min(t), " ", table.maxkey(t), " ", table.minkey(t))
log(table.max({}), " ", table.cmp_number(1, 2), table.cmp_number(2, 2), table.cmp_number(3, 2))
table.swap(t, 0, 3)
log(t[0], " ", t[3])
table.sort(t, table.cmp_number)
log(t[0], t[1], t[2], t[3], " ", pivot, " ", isclosure(partition), isclosure(qsort))
table.sort(t, function(a, b) { return a >= b })
log(t[0], t[1], t[2], t[3])
table.print({.a = 1})
e = {}
table.append(e, 7)
table.append(e, 8)
log(e[0], " ", e[1], " ", size(e))
''')
    assert out == ["9 1 3 0", "[nil] 110", "1 5", "1359 3 11", "9531", "a -> 1", "7 8 2"]


def test_table_copy_is_deep_and_rebinds_closures(run: Callable[[str], list[str]]) -> None:
    out = run('''include "table.bzz"
o = {.n = 1, .inner = {.v = 2}, .get = function() { return self.n }}
c = table.copy(o)
c.n = 10
c.inner.v = 20
log(o.inner.v, " ", c.inner.v, " ", o.get(), " ", c.get())
log(table.copy(5), " ", table.copy("s"))
''')
    assert out == ["2 20 1 10", "5 s"]


def test_table_sort_longer(run: Callable[[str], list[str]]) -> None:
    out = run('''include "table.bzz"
t = {}
v = {.0 = 31, .1 = 4, .2 = 15, .3 = 9, .4 = 26, .5 = 5, .6 = 3, .7 = 5, .8 = 8, .9 = 97, .10 = 0}
foreach(v, function(k, x) { t[k] = x })
table.sort(t, table.cmp_number)
s = ""
for (i = 0, i < size(t), i = i + 1) s = string.concat(s, string.tostring(t[i]), " ")
log(s)
''')
    assert out == ["0 3 4 5 5 8 9 15 26 31 97 "]


def test_string_library(run: Callable[[str], list[str]]) -> None:
    out = run('''include "string.bzz"
log(string.charat("hello", 1), " ", string.charat("hello", 9))
log(string.indexoffirst("hello world", "o"), " ", string.indexoflast("hello world", "o"))
log(string.indexoflast("abcabc", "abc"), " ", string.indexoffirst("abcabc", "abc"), " ", string.indexoffirst("abc", "x"))
log(string.indexoflast("abc", ""), " ", string.indexoffirst("abc", ""), " ", string.indexoflast("a", "abc"))
p = string.split("a,b;;c", ",;")
log(size(p), " ", p[0], p[1], p[2])
q = string.split(",,", ",")
log(size(q))
r = string.split("one two  three", " ")
log(r[0], "|", r[1], "|", r[2])
''')
    assert out == ["e [nil]", "4 7", "3 0 [nil]", "2 0 [nil]", "3 abc", "0", "one|two|three"]


def test_arrows_works_as_intended(run: Callable[[str], list[str]]) -> None:
    out = run('''include "arrows.bzz"
f = function() { log("f") }
g = function() { log("g") }
h = function() { log("h") }
first = arrows.begin(f)
last = first.next(g).next(h)
arrows.run(first)
arrows.run(last)
log(arrows.begin == nil, " ", isclosure(arrows.wrap))
''')
    assert out == ["f", "g", "h", "h", "0 1"]


def test_neighbors_collect_and_reset() -> None:
    vm = MiniVM(compile_source('''include "neighbors.bzz"
neighbors.collect("temp")
'''))
    listeners: dict[str, object] = {}

    def listen(self_: object, topic: str, fn: object) -> None:
        listeners[topic] = fn

    vm.globals.get("neighbors").put("listen", Native(listen))
    vm.run()
    cb = listeners["temp"]
    vm.call(cb, ["temp", 21, 3])
    vm.call(cb, ["temp", 22, 4])
    vm.call(cb, ["temp", 23, 3])
    msgs = vm.globals.get("neighbors").get("msgs")
    temp = msgs.get("temp")
    assert (temp.get(3), temp.get(4), len(temp.d)) == (23, 22, 2)
    vm.call(vm.globals.get("neighbors").get("reset"), ["temp"])
    assert msgs.get("temp") is None


def test_queue_details(run: Callable[[str], list[str]]) -> None:
    out = run('''include "queue.bzz"
q = queue.new(3)
log(queue.empty(q), queue.full(q), " ", size(q))
queue.print(q)
log(queue.pop(q))
queue.push(q, 1) queue.push(q, 2.5) queue.push(q, "s")
log(queue.full(q), " ", queue.size(q))
queue.print(q)
log(queue.pop(q), " ", item)
queue.push(q, 4)
log(queue.full(q), " ", q.front, " ", q.rear)
queue.print(q)
log(queue.pop(q), queue.pop(q), queue.pop(q), " ", queue.empty(q), " ", q.front, q.rear)
t = {.a = 1}
queue.push(q, t)
c = queue.pop(q)
log(c == t, " ", c.a)
''')
    assert out == ["10 4", "[]", "Queue is empty.", "[nil]", "1 3", "[1, 2.500000, s]", "1 1",
                   "1 1 0", "[2.500000, s, 4]", "2.500000s4 1 -1-1", "0 1"]


def test_queue_runs_library_top_levels_again(run: Callable[[str], list[str]]) -> None:
    out = run('''include "table.bzz"
table.extra = 1
include "queue.bzz"
log(table.extra)
''')
    assert out == ["[nil]"]


@pytest.mark.parametrize("lib", ["vec2", "table", "string", "neighbors", "arrows", "queue", "matrix"])
def test_libraries_load(lib: str, run: Callable[[str], list[str]]) -> None:
    assert run(f'include "{lib}.bzz"') == []


def test_matrix_more(run: Callable[[str], list[str]]) -> None:
    out = run('''include "matrix.bzz"
a = math.matrix.new(2, 3)
log(size(a), " ", size(a[0]), " ", a[1][2], " ", i, " ", j)
v = math.matrix.newv({.x = 1, .y = 2})
math.matrix.print(v)
b = {.0 = {.0 = 1, .1 = 2, .2 = 3}}
c = {.0 = {.0 = 1}, .1 = {.0 = 1}, .2 = {.0 = 1}}
math.matrix.print(math.matrix.multiply(b, c))
math.matrix.print(math.matrix.add(b, b))
math.matrix.print(math.matrix.sub(b, b))
log(math.matrix.equal(b, c), math.matrix.equal(b, b), math.matrix.equal(b, {.0 = {.0 = 1, .1 = 2, .2 = 4}}))
math.matrix.print(math.matrix.identity(3))
log(k)
''')
    assert out == ["2 3 0 2 3", "[[1, 2]]", "[[6]]", "[[2, 4, 6]]", "[[0, 0, 0]]", "010",
                   "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "3"]
