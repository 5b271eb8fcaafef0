"""Per-step counters of a :class:`~pybuzz.hub.CommHub`."""
from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = ["HubStats"]


@dataclass
class HubStats:
    """What happened on the channel and in the VMs during one step.

    Message counts are per message and receiver for ``delivered`` and
    ``dropped`` (a message sent to 5 robots in range counts 5 times) and per
    message for ``sent`` and ``oversized``.

    * ``sent``/``bytes_sent``: messages (payload bytes) collected from the
      robots at the end of this step;
    * ``delivered``/``bytes_delivered``: messages (bytes) pushed into a
      receiver's incoming queue this step;
    * ``dropped``: deliveries due this step that did not happen (packet lost
      by the channel, receiver removed or failed);
    * ``oversized``: messages removed because they can never fit the packet
      budget (reported, see :class:`~pybuzz.hub.ChannelModel`);
    * ``rejected``: incoming messages the VMs rejected as malformed;
    * ``errors``: robots that failed this step;
    * ``robots``/``active``: robots in the hub / still running;
    * ``links``: directed neighbour pairs in range;
    * ``hub_time``/``vm_time``: seconds spent in the hub (geometry, channel,
      feeding and collecting) and inside the VMs (process_in, step,
      process_out); ``feed_time`` is the part of ``hub_time`` spent in the C
      loop feeding the VMs (neighbour tables, incoming messages, pose) and
      collecting their messages.
    """

    step: int = 0
    robots: int = 0
    active: int = 0
    links: int = 0
    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    oversized: int = 0
    rejected: int = 0
    errors: int = 0
    bytes_sent: int = 0
    bytes_delivered: int = 0
    hub_time: float = 0.0
    vm_time: float = 0.0
    feed_time: float = 0.0

    _SUMMED = ("links", "sent", "delivered", "dropped", "oversized", "rejected", "errors",
               "bytes_sent", "bytes_delivered", "hub_time", "vm_time", "feed_time")

    def accumulate(self, other: "HubStats") -> None:
        """Add ``other``'s counters into this one (step/robots/active: latest)."""
        for name in self._SUMMED:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.step = other.step
        self.robots = other.robots
        self.active = other.active

    def as_dict(self) -> dict[str, float]:
        """The counters as a plain dict."""
        return {f.name: getattr(self, f.name) for f in fields(self)}
