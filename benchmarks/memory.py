#!/usr/bin/env python3
"""Memory per idle VM holding a 200-line script (target: 64 KiB per VM).

Compiles a generated 200-line robot script once, then creates N VMs (default
10,000) that each load it and run its top level, and reports

* ``vm.memory_used`` (bytes accounted by the VM's allocator), per VM;
* the growth of the process's resident set size (RSS) divided by N, which
  also counts the wrapper objects, the module and allocator overhead.

Usage: ``python benchmarks/memory.py [--vms N]``
"""
from __future__ import annotations

import argparse
import gc
import sys
from typing import Any

TARGET = 64 * 1024


def script(lines: int = 200) -> str:
    """A typical robot controller of exactly ``lines`` lines."""
    out = ["# generated 200-line robot script for the memory benchmark",
           "speed = 5.0", "group = swarm.create(1)", "counter = 0",
           "config = {.gain = 0.5, .limit = 10, .name = \"robot\"}"]
    i = 0
    while len(out) < lines - 9:
        out += [f"function helper{i}(x, y) {{",
                f"  var a = x * {i} + y",
                f"  if (a > {i * 3}) return a - {i}",
                f"  return {{.v = a, .w = \"h{i}\"}}",
                "}",
                f"table{i} = {{.id = {i}, .k = {i}.5, .s = \"t{i}\"}}"]
        i += 1
    out += ["function init() {",
            "  group.select(id % 2 == 0)",
            "}",
            "function step() {",
            "  counter = counter + 1",
            "  var r = helper0(counter, speed)",
            "  neighbors.broadcast(\"c\", counter)",
            "}"]
    while len(out) < lines:
        out.append("# padding")
    assert len(out) == lines
    return "\n".join(out) + "\n"


def rss_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vms", type=int, default=10_000)
    args = ap.parse_args(argv)

    import pybuzz
    import pybuzz.compiler

    src = script()
    bytecode = pybuzz.compiler.compile_source(src, filename="memory_bench.bzz")
    # share one verified module between the VMs when the wrapper offers it
    module: Any = bytecode
    try:
        from pybuzz._bvm import BuzzModule  # type: ignore[attr-defined]

        module = BuzzModule(bytecode)
    except (ImportError, TypeError):
        pass

    probe = pybuzz.BuzzVM(robot_id=1, log=lambda line: None)
    probe.load(module)
    probe.call("init")
    probe.close()

    gc.collect()
    before = rss_bytes()
    vms = []
    used = 0
    for i in range(args.vms):
        vm = pybuzz.BuzzVM(robot_id=i % 65536, log=lambda line: None)
        vm.load(module)
        used += vm.memory_used
        vms.append(vm)
    gc.collect()
    after = rss_bytes()
    per_vm_used = used / args.vms
    per_vm_rss = (after - before) / args.vms

    print(f"script: {src.count(chr(10))} lines, bytecode {len(bytecode)} bytes"
          f" ({'shared BuzzModule' if module is not bytecode else 'bytes per VM'})")
    print(f"VMs created and loaded: {args.vms}")
    print(f"vm.memory_used per VM : {per_vm_used / 1024:8.1f} KiB  "
          f"({'within' if per_vm_used <= TARGET else 'OVER'} the 64 KiB target)")
    print(f"RSS growth per VM     : {per_vm_rss / 1024:8.1f} KiB  "
          f"({'within' if per_vm_rss <= TARGET else 'OVER'} the 64 KiB target)")
    print(f"total RSS growth      : {(after - before) / 2 ** 20:8.1f} MiB")
    for vm in vms:
        vm.close()
    return 0 if max(per_vm_used, per_vm_rss) <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
