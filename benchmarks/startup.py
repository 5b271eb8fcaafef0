"""Whole-process start-up time of quick commands.

::

    python benchmarks/startup.py [--repeat 10]

Runs each command as a new process (``python -m pybuzz ...``, from the
repository root) ``--repeat`` times and prints the minimum and the median wall
time: what a user waits for, interpreter start-up and imports included.  The
minimum is the figure least disturbed by other load on the machine.
"""
from __future__ import annotations

import argparse
import logging
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

COMMANDS: list[list[str]] = [
    [sys.executable, "-c", "pass"],                                    # the interpreter alone
    [sys.executable, "-m", "pybuzz", "--version"],
    [sys.executable, "-m", "pybuzz", "run", "examples/hello.bzz"],
    [sys.executable, "-m", "pybuzz", "compile", "examples/hello.bzz", "-o", "/dev/null"],
]

logger = logging.getLogger("benchmarks.startup")


def wall_times(cmd: list[str], repeat: int) -> list[float]:
    """Wall time (s) of ``repeat`` runs of ``cmd``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       check=True)
        times.append(time.perf_counter() - t0)
    return times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=10, help="runs per command (default 10)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for cmd in COMMANDS:
        t = wall_times(cmd, args.repeat)
        shown = " ".join(["python", *cmd[1:]])
        logger.info("%-62s min %.3f s  median %.3f s", shown, min(t), statistics.median(t))
    return 0


if __name__ == "__main__":
    sys.exit(main())
