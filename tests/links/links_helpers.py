"""Helpers for the link tests (bounded waits, loopback ports)."""
from __future__ import annotations

import socket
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


