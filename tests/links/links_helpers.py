"""Helpers for the link tests (bounded waits, loopback ports)."""
from __future__ import annotations

import argparse
import contextlib
import io
import socket
import threading
import time
from typing import Callable, Iterator, List

import numpy as np
import pytest


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def wait_for(pred: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(poll)
    return bool(pred())


def near(p: np.ndarray, q, tol: float) -> bool:
    return float(np.linalg.norm(np.asarray(p) - np.asarray(q, dtype=float))) < tol




@contextlib.contextmanager
def served(argv: List[str], lines: int) -> Iterator[List[str]]:
    """Run ``pybuzz emulate ARGV`` in a thread until the block ends.

    Yields the first ``lines`` lines it prints (the connection strings).
    """
    from pybuzz.links import cli_emulate
    parser = argparse.ArgumentParser(prog="pybuzz")
    cli_emulate.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["emulate", *argv])
    stop = threading.Event()
    out = io.StringIO()
    rc: List[int] = []
    with contextlib.redirect_stdout(out):
        th = threading.Thread(target=lambda: rc.append(args.func(args, stop)), daemon=True)
        th.start()
        assert wait_for(lambda: out.getvalue().count("\n") >= lines or not th.is_alive(), 5.0)
    assert th.is_alive(), f"pybuzz emulate exited: {rc}"
    try:
        yield out.getvalue().splitlines()[:lines]
    finally:
        stop.set()
        th.join(5.0)
    assert rc == [0]
