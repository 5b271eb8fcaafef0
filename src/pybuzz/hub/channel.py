"""The radio and range-and-bearing channel between the robots of a hub.

A :class:`ChannelModel` decides what happens to the packets the hub fans out
and to the neighbour measurements it feeds to the VMs:

* ``loss``: probability that one packet (all messages one robot sends in a
  step, as seen by one receiver) is lost.  Draws are independent per
  (sender, receiver, step).  ``0`` delivers everything, ``1`` nothing.
* ``latency``: extra steps in transit.  With ``latency=0`` a message sent in
  step *t* is processed at step *t + 1* (the host's per-step order); with ``latency=L``
  at step *t + 1 + L*.  Receivers are always the robots in range **at send
  time**.
* ``budget``: the packet size in bytes per robot and step, as the simulator
  host packs it: 2 bytes of sender id, then per message a
  2-byte length and the payload, in priority order, stopping before the
  first message that does not fit (it stays queued for the next step).  A
  message that could never fit (``payload + 4 > budget``) is removed and
  *reported* (``HubStats.oversized``, a warning on the ``pybuzz.hub``
  logger).  ``None``: unlimited.
* ``range_noise`` (metres) and ``bearing_noise`` (radians): standard
  deviations of Gaussian noise added to each measured distance (clipped at
  0) and to azimuth and elevation (azimuth wrapped to (-pi, pi], elevation
  clipped to [-pi/2, pi/2]).

All randomness comes from one :class:`numpy.random.Generator` seeded with
``seed``: the same seed and the same sequence of calls reproduce the same
losses and noise.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from numpy.typing import NDArray

__all__ = ["ChannelModel"]


@dataclass
class ChannelModel:
    """Packet loss, latency, byte budget and measurement noise (see module doc)."""

    loss: float = 0.0
    latency: int = 0
    budget: Optional[int] = None
    range_noise: float = 0.0
    bearing_noise: float = 0.0
    seed: Optional[int] = None
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 <= float(self.loss) <= 1.0:
            raise ValueError(f"loss must be in [0, 1], got {self.loss}")
        if int(self.latency) != self.latency or self.latency < 0:
            raise ValueError(f"latency must be an integer >= 0, got {self.latency}")
        if self.budget is not None and (int(self.budget) != self.budget or self.budget < 5):
            raise ValueError(f"budget must be an integer >= 5 bytes or None, got {self.budget}")
        if self.range_noise < 0 or self.bearing_noise < 0:
            raise ValueError("noise standard deviations must be >= 0")
        self.latency = int(self.latency)
        self.loss = float(self.loss)
        self.rng = np.random.default_rng(self.seed)

    @property
    def lossless(self) -> bool:
        """True when no packet is ever lost."""
        return self.loss == 0.0

    def reseed(self, seed: Optional[int]) -> None:
        """Restart the random stream from ``seed``."""
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def keep_mask(self, n_packets: int) -> NDArray[np.bool_]:
        """Which of ``n_packets`` packets get through (one draw each when 0 < loss < 1)."""
        if self.loss <= 0.0:
            return np.ones(n_packets, dtype=bool)
        if self.loss >= 1.0:
            return np.zeros(n_packets, dtype=bool)
        return self.rng.random(n_packets) >= self.loss

    def perturb(self, distance: NDArray[np.float64], azimuth: NDArray[np.float64],
                elevation: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Noisy copies of the neighbour measurements (unchanged when noise is 0)."""
        m = distance.shape[0]
        if self.range_noise > 0.0:
            distance = np.maximum(distance + self.rng.normal(0.0, self.range_noise, m), 0.0)
        if self.bearing_noise > 0.0:
            azimuth = azimuth + self.rng.normal(0.0, self.bearing_noise, m)
            azimuth = np.pi - np.mod(np.pi - azimuth, 2.0 * np.pi)   # (-pi, pi]
            elevation = np.clip(elevation + self.rng.normal(0.0, self.bearing_noise, m),
                                -np.pi / 2, np.pi / 2)
        return distance, azimuth, elevation
