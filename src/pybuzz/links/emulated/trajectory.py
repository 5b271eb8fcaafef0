"""Piecewise polynomial trajectories of the high-level commander.

Memory layout of one uncompressed segment (``Poly4D``, 132 bytes, little
endian): 8 ``float32`` coefficients of x, then 8 of y, 8 of z, 8 of yaw
(radians), then the segment's duration (``float32``, seconds).  Coefficient
``i`` multiplies ``t**i``, ``t`` the time since the segment began.

:class:`PiecewiseTrajectory` evaluates a trajectory as the firmware's planner
does when ``start_trajectory`` runs it: ``time_scale`` stretches every
segment (2.0 flies it half as fast), ``reversed`` runs the segments backwards
from the end, ``shift`` translates it (relative start), ``yaw_shift`` turns it
about its first point (relative yaw).  After its end it holds the last point
with zero velocity.

Compressed trajectories (cflib's ``CompressedStart`` + ``CompressedSegment``):
a start point (x, y, z as ``int16`` millimetres, yaw as ``int16`` tenths of a
degree), then per segment a ``uint8`` of 2-bit element types (x in bits 0-1,
y 2-3, z 4-5, yaw 6-7), the duration (``uint16`` ms) and each axis's control
points (``int16``, same units): type 0 none (the axis stays put), 1 one
(linear), 2 three (cubic Bezier), 3 seven (degree-7 Bezier); the segment's
first control point is where the previous one ended.  A zero duration ends
the list.  :func:`parse_compressed` turns them into Poly4D segments.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np

__all__ = ["POLY4D_SIZE", "Poly4DSegment", "parse_poly4d", "parse_compressed",
           "bezier_to_power", "PiecewiseTrajectory"]

POLY4D_SIZE = 4 * 8 * 4 + 4
_POLY4D = struct.Struct("<32ff")


@dataclass(frozen=True)
class Poly4DSegment:
    """One segment: ``coeffs`` is 4 x 8 (x, y, z, yaw rows), ``duration`` in s."""

    coeffs: np.ndarray
    duration: float

    def eval(self, t: float) -> Tuple[np.ndarray, float, np.ndarray, float]:
        """Position, yaw, velocity and yaw rate at local time ``t``."""
        powers = t ** np.arange(8)
        dpowers = np.concatenate(([0.0], np.arange(1, 8) * t ** np.arange(7)))
        val = self.coeffs @ powers
        der = self.coeffs @ dpowers
        return val[:3].copy(), float(val[3]), der[:3].copy(), float(der[3])


def parse_poly4d(memory: bytes, offset: int, n_pieces: int) -> List[Poly4DSegment]:
    """Decode ``n_pieces`` Poly4D segments stored at ``offset``.

    Raises ``ValueError`` if they do not fit in ``memory`` or a duration is not
    a finite positive number.
    """
    if n_pieces < 1:
        raise ValueError("a trajectory needs at least one segment")
    end = offset + n_pieces * POLY4D_SIZE
    if offset < 0 or end > len(memory):
        raise ValueError(f"{n_pieces} segments at offset {offset} end at byte {end}, "
                         f"past the {len(memory)}-byte trajectory memory")
    out = []
    for k in range(n_pieces):
        vals = _POLY4D.unpack_from(memory, offset + k * POLY4D_SIZE)
        dur = float(vals[32])
        if not (math.isfinite(dur) and dur > 0.0):
            raise ValueError(f"segment {k}: duration {dur!r} is not a positive number")
        out.append(Poly4DSegment(np.array(vals[:32], dtype=float).reshape(4, 8), dur))
    return out


def bezier_to_power(points: Sequence[float], duration: float) -> np.ndarray:
    """The 8 power-basis coefficients (in seconds) of a Bezier curve over ``duration``."""
    n = len(points) - 1
    out = np.zeros(8)
    for k in range(n + 1):
        acc = sum((-1) ** (k - i) * math.comb(k, i) * points[i] for i in range(k + 1))
        out[k] = math.comb(n, k) * acc / duration ** k
    return out


_COMPRESSED_COUNTS = (0, 1, 3, 7)


def parse_compressed(memory: bytes, offset: int, n_pieces: int) -> List[Poly4DSegment]:
    """Decode a compressed trajectory at ``offset`` (at most ``n_pieces`` segments).

    Raises ``ValueError`` if it runs past ``memory`` or has no segment.
    """
    mem = bytes(memory)

    def take(fmt: str, at: int) -> Tuple[Tuple[int, ...], int]:
        size = struct.calcsize(fmt)
        if at < 0 or at + size > len(mem):
            raise ValueError(f"compressed trajectory runs past byte {len(mem)}")
        return struct.unpack_from(fmt, mem, at), at + size

    (x, y, z, yaw), at = take("<hhhh", offset)
    last = [x / 1000.0, y / 1000.0, z / 1000.0, math.radians(yaw / 10.0)]
    out: List[Poly4DSegment] = []
    while len(out) < max(n_pieces, 1):
        if at + 3 > len(mem):
            break
        (types, dur_ms), at = take("<BH", at)
        if dur_ms == 0:
            break
        dur = dur_ms / 1000.0
        coeffs = np.zeros((4, 8))
        for axis in range(4):
            count = _COMPRESSED_COUNTS[(types >> (2 * axis)) & 3]
            raw, at = take(f"<{count}h", at) if count else ((), at)
            scale = 1000.0 if axis < 3 else 1.0
            vals = [v / scale if axis < 3 else math.radians(v / 10.0) for v in raw]
            if not vals:
                coeffs[axis, 0] = last[axis]
                continue
            coeffs[axis] = bezier_to_power([last[axis], *vals], dur)
            last[axis] = vals[-1]
        out.append(Poly4DSegment(coeffs, dur))
    if not out:
        raise ValueError("compressed trajectory has no segment")
    return out


class PiecewiseTrajectory:
    """A started trajectory: segments, start time and the start options."""

    def __init__(self, segments: Sequence[Poly4DSegment], t_begin: float = 0.0, *,
                 time_scale: float = 1.0, reversed: bool = False) -> None:
        if not segments:
            raise ValueError("no segments")
        if not (math.isfinite(time_scale) and time_scale > 0.0):
            raise ValueError(f"time scale must be > 0, got {time_scale!r}")
        self.segments = list(segments)
        self.t_begin = t_begin
        self.time_scale = time_scale
        self.reversed = reversed
        self.shift = np.zeros(3)
        self.yaw_shift = 0.0
        self._pivot = np.zeros(3)

    @property
    def duration(self) -> float:
        return sum(s.duration for s in self.segments) * self.time_scale

    def _raw(self, t: float) -> Tuple[np.ndarray, float, np.ndarray, float, bool]:
        """Unshifted evaluation at absolute time ``t``."""
        tau = t - self.t_begin
        order = self.segments[::-1] if self.reversed else self.segments
        s = self.time_scale
        for seg in order:
            span = seg.duration * s
            if tau <= span:
                local = max(tau, 0.0) / s
                if self.reversed:
                    p, y, v, w = seg.eval(seg.duration - local)
                    return p, y, -v / s, -w / s, False
                p, y, v, w = seg.eval(local)
                return p, y, v / s, w / s, False
            tau -= span
        last = order[-1]
        p, y, _v, _w = last.eval(0.0 if self.reversed else last.duration)
        return p, y, np.zeros(3), 0.0, True

    def start_point(self) -> Tuple[np.ndarray, float]:
        """Unshifted position and yaw where the trajectory begins."""
        p, y, _v, _w, _d = self._raw(self.t_begin)
        return p, y

    def make_relative(self, position: np.ndarray, yaw: float, relative_yaw: bool) -> None:
        """Move (and with ``relative_yaw`` turn) it to begin at ``position``/``yaw``."""
        p0, y0 = self.start_point()
        self._pivot = p0
        self.yaw_shift = (yaw - y0) if relative_yaw else 0.0
        self.shift = np.asarray(position, dtype=float) - p0

    def sample(self, t: float) -> Tuple[np.ndarray, np.ndarray, float, bool]:
        """(position, velocity, yaw, done) at absolute time ``t``."""
        p, y, v, _w, done = self._raw(t)
        if self.yaw_shift:
            c, s = math.cos(self.yaw_shift), math.sin(self.yaw_shift)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            p = self._pivot + rot @ (p - self._pivot)
            v = rot @ v
        return p + self.shift, v, y + self.yaw_shift, done
