"""Generates ids.bzz/ids.out: checks the string identifiers in upstream's order (compiled
strings, runtime names, field names natives create at run time) through the iteration
order of a table whose keys are the runtime names rebuilt with string.concat.
Run from this directory: python3 gen_ids.py"""
import struct
import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[3] / 'src'))  # the checkout's sources
from pybuzz.compiler import compile_source
step2 = """get filter kin nonkin foreach map reduce count broadcast listen ignore neighbors
id type int float clone size foreach map reduce filter isnil isint isfloat isstring istable isclosure isuserdata
stigmergy create swarm create union intersection difference id
math abs floor ceil round log log2 log10 exp sqrt sin cos tan asin acos atan min max pi rng setseed uniform gaussian exponential
fopen fclose fsize fforeach fwrite io errno error_message""".split() + ["No error"] + "length sub concat tostring toint tofloat string".split()
names = "get filter kin nonkin foreach map reduce count broadcast listen ignore neighbors stigmergy create swarm union intersection difference id others join leave in select exec poses distance azimuth elevation __stigmergy put onconflict onconflictlost robot data timestamp".split()
allrt = set(step2) | set(names)
lines = ["v = stigmergy.create(1)", "s = swarm.create(1)",
         "function init() { v.put(1, id) }",
         "function step() {", "  if (id == 1 and isnil(done)) {", "    done = 1", "    var t = {}"]
for n in names:
    for i in range(1, len(n)):
        a, b = n[:i], n[i:]
        if a not in allrt and b not in allrt and a not in ("t", "v", "s", "done", "x", "k") and b not in ("t", "v", "s", "done", "x", "k"):
            break
    else:
        raise SystemExit(n)
    lines.append(f'    t[string.concat("{a}", "{b}")] = 1')
lines += ["    foreach(t, function(k, x) { log(k) })", "  }", "}"]
src = "\n".join(lines) + "\n"
open("ids.bzz","w").write("# swarmsim: -n 2 -s 2\n" + src)
bo = compile_source("# swarmsim: -n 2 -s 2\n" + src)
n = struct.unpack_from("<I", bo, 8)[0]
pos = 40; comp = []
for i in range(n):
    l = struct.unpack_from("<I", bo, pos)[0]; comp.append(bo[pos+4:pos+4+l].decode()); pos += 4 + l
ids = {}
def reg(x):
    if x not in ids: ids[x] = len(ids)
for x in comp: reg(x)
for x in step2: reg(x)
reg("log")
# run-time field names, in run order: top level stigmergy.create, swarm.create, reset (poses), add, conflict
for x in "id __stigmergy foreach reduce map size put get onconflict onconflictlost".split(): reg(x)
for x in "others join leave in select exec".split(): reg(x)
for x in "poses distance azimuth elevation robot data timestamp".split(): reg(x)
order = sorted(names, key=lambda x: (ids[x] % 10, 0))
# stable by insertion order inside bucket
buckets = [[] for _ in range(10)]
for x in names: buckets[ids[x] % 10].append(x)
exp = [x for b in buckets for x in b]
open("ids.out","w").write("".join(f"[R1] {x}\n" for x in exp))
