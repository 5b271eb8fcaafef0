"""Shared helpers of the CommHub tests (imported as ``hub_helpers``)."""
from __future__ import annotations

import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPTS = os.path.join(ROOT, "buzz_scripts")


def line_positions(n: int, spacing: float = 1.0) -> np.ndarray:
    """n robots on the x axis, ``spacing`` metres apart."""
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n) * spacing
    return pos
