"""Upstream's documented examples with their documented output.

Outputs are the reference's, except where PyBuzz fixes an upstream defect (noted with its docs/compatibility.md id).
Examples that need random numbers, files or swarm primitives are not listed.
"""
from __future__ import annotations

EXAMPLES: dict[str, tuple[str, list[str]]] = {
    "ex01": ('a = 4 b = a * 2; log(a, "/", b)\nc = (a +\n     b)\nlog(c)   # a comment ends at the end of the line\n',
             ["4/8", "12"]),
    "ex02": ('log(10 / 4, " ", 10.0 / 4, " ", 10 / 4.0, " ", 3., " ", 0.25)\n'
             'log(2147483647 + 1, " ", 4294967301, " ", 16777217.0)\n',
             ["2 2.500000 2.500000 3.000000 0.250000", "-2147483648 5 16777216.000000"]),
    "ex03": ('log(2 + 3 * 4, " ", 2 * 3 % 4, " ", 1 + 6 & 3, " ", 2 ^ 2 ^ 3, " ", 1 << 3 - 1, " ", 9 - 4 - 2)\n'
             'n = 3\nlog(-n ^ 2, " ", -3 ^ 2, " ", 0 - 3 ^ 2, " ", -n % 2)\n',
             ["14 6 3 256.000000 7 3", "-9.000000 9.000000 -9.000000 1"]),
    "ex04": ('log(9 / 2, " ", -9 / 2, " ", 9 % 4, " ", -9 % 4, " ", 9 % -4, " ", -9 % -4)\n'
             'log(9.5 % 4, " ", -9.5 % 4.0, " ", 2 ^ 10, " ", 1.0 / 0, " ", 6 | 9, " ", 6 & 3, " ", !6, " ", -16 >> 2)\n',
             ["4 -4 1 3 1 -5", "1.500000 2.500000 1024.000000 inf 15 2 -7 -4"]),
    "ex05": ('function show(label, v) { if (v) log(label, " is true") else log(label, " is false") }\n'
             'show("0", 0)\nshow("0.0", 0.0)\nshow("nil", nil)\nshow("empty string", "")\nshow("empty table", {})\n'
             'log((1 and 7), " ", (nil or 0), " ", (not 0.0), " ", (not nil))\n',
             ["0 is false", "0.0 is true", "nil is false", "empty string is true", "empty table is true",
              "1 0 0 1"]),
    "ex06": ('v = 3\nlog(v == nil, " ", v != nil, " ", nil == nil, " ", nil != nil)\nlog(isnil(v), " ", isnil(nil))\n'
             'log(2 == 2.0, " ", "7" == 7, " ", "7.000000" == 7.0, " ", "ab" < "b")\n',
             ["0 1 1 0", "0 1", "1 1 1 1"]),
    "ex06b": ('log(nil < 0, " ", 0 < nil, " ", nil == 0, " ", nil != 0, " ", nil <= nil, " ", {} > nil)\n'
              'log("b" > "a", " ", "c" == "a", " ", "c" < "a", " ", "Z" < "a", " ", "abc" < "abd", " ", "ab" < "abc")\n',
              ["1 0 0 1 1 1", "1 0 0 1 1 1"]),
    "ex07": ('t = {}\nt[2] = "two"\nt[2.0] = "float two"\nt[12] = "twelve"\nt[-3] = "minus three"\n'
             't[7.9] = "seven point nine"\nlog(size(t), " ", t[2])\n'
             'foreach(t, function(k, v) { log(type(k), " ", k, " -> ", v) })\nt[12] = nil\nlog(size(t))\n',
             ["4 float two", "float 2.000000 -> float two", "integer 12 -> twelve", "integer -3 -> minus three",
              "float 7.900000 -> seven point nine", "3"]),
    "ex08": ('colors = {.red = 1, .green = 2, .blue = 3}\ncolors.alpha = 4\n'
             'foreach(colors, function(k, v) { log(k, "=", v) })\n',
             ["red=1", "green=2", "blue=3", "alpha=4"]),
    "ex08b": ("t = {.k1 = 1, .k2 = 2, .k3 = 3, .k4 = 4, .k5 = 5, .k6 = 6, .k7 = 7, .k8 = 8, .k9 = 9, "
              ".k10 = 10, .k11 = 11}\nforeach(t, function(k, v) { log(k, \"=\", v) })\n",
              "k10=10 k1=1 k11=11 k2=2 k3=3 k4=4 k5=5 k6=6 k7=7 k8=8 k9=9".split()),
    "ex09": ('function counter() {\n  var n = 0\n  var bump = function() { n = n + 1 return n }\n  n = 100\n'
             '  log(bump(), " ", bump(), " ", n)\n  return bump\n}\nb = counter()\nlog(b())\nbox = {.n = 0}\n'
             'grow = function() { box.n = box.n + 1 return box.n }\ngrow() grow()\nlog(grow())\n',
             ["1 1 100", "1", "3"]),
    "ex10": ('function whoami() { if (self) return self.tag return "nobody" }\np = {.tag = "p"}\nq = {.tag = "q"}\n'
             'p.who = whoami\nq.who = p.who\nalias = p.who\nlog(whoami(), " ", p.who(), " ", q.who(), " ", alias())\n',
             ["nobody p q p"]),
    "ex11": ('log(twice(21))\nfunction twice(x) { return 2 * x }\nfunction pick() { return "first" }\n'
             'function pick() { return "second" }\nlog(pick())\n',
             ["42", "second"]),
    "ex12": ('scores = {.0 = 7, .1 = 4, .2 = 9, .3 = 2}\ndoubled = map(scores, function(k, v) { return v * 2 })\n'
             'total = reduce(scores, function(k, v, acc) { return acc + v }, 0)\n'
             'big = filter(scores, function(k, v) { return v > 5 })\n'
             'log(doubled[2], " ", total, " ", size(big), " ", big[0], " ", big[1])\n'
             'foreach(big, function(k, v) { log("big ", k, " ", v) })\n'
             'log(type(3), " ", type(3.5), " ", type("x"), " ", type(nil), " ", type({}), " ", type(map))\n'
             'log(int(-2.9), " ", float(5), " ", isint(1), isfloat(1), isstring("s"), istable({}), isclosure(log))\n',
             ["18 22 2 7 [nil]", "big 0 7", "big 2 9", "integer float string nil table closure",
              "-2 5.000000 10111"]),
    "ex12b": ('log(int(7), " ", int(7.9), " ", int(-7.9), " ", float(3), " ", float(0.5), " ", type(int(7)), " ", '
              'type(float(0.5)))\n',
              ["7 7 -7 3.000000 0.500000 integer float"]),
    "ex13a": ('log(math.abs(-4), " ", math.abs(-2.5), " ", math.floor(-1.5), " ", math.ceil(1.2), " ", '
              'math.round(-0.5))\nlog(math.sqrt(16), " ", math.log2(32), " ", math.atan(1, 0), " ", math.pi)\n'
              'log(math.min(3, 2.5), " ", math.max(3, 2.5), " ", math.min(2, 2.0), " ", math.max(2, 2.0))\n',
              ["4 2.500000 -2 2 -1", "4.000000 5.000000 1.570796 3.141593", "2.500000 3 2 2"]),
    "ex14": ('s = "swarming"\nlog(string.length(s), " ", string.sub(s, 5), " ", string.sub(s, 0, 5), " ", '
             'string.sub(s, 3, 3), "|", string.sub(s, 20))\n'
             'log(string.concat("ro", "bot", "s"), " ", string.tostring(12), " ", string.tostring(0.5))\n'
             'log(string.toint("17 apples"), " ", string.toint("x17"), " ", string.tofloat("2.25"), " ", '
             'string.tofloat(""))\n',
             ["8 ing swarm |[nil]", "robots 12 0.500000", "17 [nil] 2.250000 [nil]"]),
    "ex22": ('function makers() {\n  var list = {}\n  var i = 0\n  while (i < 3) {\n    var label = i * 10\n'
             '    list[i] = function() { return label }\n    i = i + 1\n  }\n  return list\n}\nm = makers()\n'
             'log(m[0](), " ", m[1](), " ", m[2]())\nfunction adder(a) { return function(b) { return a + b } }\n'
             'add5 = adder(5)\nlog(add5(1), " ", adder(10)(2))\n'
             'fact = function(n) { if (n <= 1) return 1 return n * fact(n - 1) }\nlog(fact(6))\n'
             'function extra(a) { return a }\nlog(extra(1, 2, 3))\n',
             ["0 10 20", "6 12", "720", "1"]),
    "ex23": ('function make_point(x, y) {\n  return {.x = x, .y = y, .norm2 = function() { return self.x * self.x '
             '+ self.y * self.y }}\n}\np = make_point(3, 4)\nq = make_point(1, 1)\nlog(p.norm2(), " ", q.norm2())\n',
             ["25 2"]),
    "for": ("for (i = 0, i < 3, i = i + 1) log(i)\nlog(i)\n", ["0", "1", "2", "3"]),
    "builtin_print": ('log(1, " ", 2.5, " ", nil, " ", "s", " ", {}, " ", {.a=1})\n',
                      ["1 2.500000 [nil] s [table with 0 elems] [table with 1 elems]"]),
    # BARE-RETURN fixed: the bare return ends at the newline, so f(1) prints nothing
    "b13": ('function f(x) {\n  if (x) return\n  log("continues")\n}\nlog(f(1))\nlog(f(0))\n',
            ["[nil]", "continues", "[nil]"]),
    # PARAM-SHADOW / SURPLUS-ARGS fixed
    "b14": ("function outer(a, b) { return function(b) { return b } }\nlog(outer(1, 2)(99))\n", ["99"]),
    "b15": ("function f(a) { return function(x) { return x } }\nlog(f(1, 2)(3))\n", ["3"]),
    # BLOCK-VAR fixed: a var in a top-level block is a block local, visible to lambdas made there
    "b11": ('x = "global"\nif (1) { var x = 5\n g = function() { return x }\n log(x) }\nlog(x, " ", g())\n',
            ["5", "global 5"]),
    # TOP-RETURN: a top-level return ends the top level
    "b12": ('log("a")\nif (1) { return }\nlog("b")\n', ["a"]),
    # ESCAPE/STRING-NEWLINE fixed: escapes produce exactly the unescaped text, newlines are allowed
    "b1": ('log("x\\ty", "|", "q\\"q", "|", "a\\\\b", "|", \'it\\\'s\', "|", "\\z")\nlog("two\\nlines")\n'
           'log("raw\nnewline")\n',
           ["x\ty|q\"q|a\\b|it's|z", "two\nlines", "raw\nnewline"]),
    "shadow_capture_values": ('function f() {\n var a = 1\n var g = function() { a = a + 1 return a }\n'
                              ' log(g(), g(), a)\n}\nf()\n', ["221"]),
    "method_lambda_self": ('o = {.v = 7}\no.m = function() { return function() { return self.v } }\nh = o.m()\n'
                           'log(h())\n', ["7"]),
    "table_literal_binding": ('t = {.f = function() { return self.n }, .n = 3}\nlog(t.f())\ng = t.f\nlog(g())\n',
                              ["3", "3"]),
    "var_own_initialiser": ('function f() {\n if (1) { var a = 1 }\n if (1) { var b = function() { return b } '
                            'log(b()) }\n}\nf()\n', ["[nil]"]),
    "loop_var_fresh": ('function f() {\n var l = {}\n var i = 0\n while (i < 2) {\n  var c\n  if (i == 0) c = 5\n'
                       '  l[i] = c\n  i = i + 1\n }\n log(l[0], " ", l[1])\n}\nf()\n', ["5 [nil]"]),
    "string_key_order_mod10": ('t = {}\nt.b = 1\nt.a = 2\nforeach(t, function(k, v) { log(k) })\n', ["b", "a"]),
}

#: ex27 and ex28 (the standard libraries)
EX27 = '''include "queue.bzz"
lst = {}
table.append(lst, "x")
table.append(lst, "y")
dup = table.copy(lst)
dup[0] = "changed"
log(size(lst), " ", lst[0], " ", lst[1], " ", dup[0])
line = queue.new(2)
queue.push(line, 5)
queue.push(line, 6)
queue.push(line, 7)
log(queue.pop(line), " ", queue.size(line), " ", queue.empty(line))
queue.print(line)
'''

EX28 = '''include "matrix.bzz"
m = {.0 = {.0 = 1, .1 = 2}, .1 = {.0 = 3, .1 = 4}}
p = math.matrix.multiply(m, math.matrix.identity(2))
log(math.matrix.equal(p, m))
math.matrix.print(math.matrix.scale(3, m))
math.matrix.print(math.matrix.transpose(m))
'''
