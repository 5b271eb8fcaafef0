"""Expansion decks of the emulated Crazyflie: ``deck.*`` parameters and estimator effects.

Every deck driver of the firmware registers a read-only ``deck.bc<Name>``
parameter that is nonzero when the deck was detected at start-up, so the
parameter TOC lists all of them and a script learns which decks are fitted by
reading them (``cf.param.get_value('deck.bcFlow2')`` or an update callback
on group ``deck``).  A fitted deck also shows up as a 1-wire memory carrying
its vendor/product id and board name, as on a real Crazyflie.

Estimator effects (what matters to scripts, not the sensor physics):

* ``flow2``/``flow``: the height comes from the deck's time-of-flight sensor
  (``range.zrange``, millimetres) and x/y from the optical flow, starting
  where ``kalman.initialX/Y`` put it; no external position is needed;
* ``zranger2``: the height from the time-of-flight sensor only;
* ``lighthouse4``/``locodeck``: an absolute position system -- the estimate is
  the vehicle's true position, whatever the initial-position parameters say;
* ``multiranger``: ``range.front/back/left/right/up`` read 8190 mm (nothing
  in range: the emulated world has no walls);
* the others (``ledring``, ``ai``) only set their parameter.

Without a deck the estimate is ideal too (the truth shifted by the initial
position / external position fed to it), since the emulator has no drift.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterable, List, Tuple

__all__ = ["Deck", "DECKS", "DEFAULT_DECKS", "parse_decks", "DECK_PARAMS"]


@dataclass(frozen=True)
class Deck:
    """One deck type: its parameter name, 1-wire ids and estimator role."""

    param: str                 # the name in group ``deck``
    pid: int                   # 1-wire product id (vendor 0xBC)
    board: str                 # board name in the 1-wire memory
    ranging: bool = False      # a downward time-of-flight sensor
    flow: bool = False         # optical flow (x/y dead reckoning)
    absolute: bool = False     # an absolute positioning system


#: the decks ``pybuzz emulate crazyflie --deck`` knows, by command-line name
DECKS: Dict[str, Deck] = {
    "flow2": Deck("bcFlow2", 0x0F, "bcFlow2", ranging=True, flow=True),
    "flow": Deck("bcFlow", 0x0A, "bcFlow", ranging=True, flow=True),
    "zranger2": Deck("bcZRanger2", 0x0E, "bcZRanger2", ranging=True),
    "multiranger": Deck("bcMultiranger", 0x0C, "bcMultiranger"),
    "lighthouse4": Deck("bcLighthouse4", 0x10, "bcLighthouse4", absolute=True),
    "locodeck": Deck("bcLoco", 0x06, "bcDWM1000", absolute=True),
    "ledring": Deck("bcLedRing", 0x01, "bcLedRing"),
    "ai": Deck("bcAI", 0x12, "bcAI"),
}

#: the command-line default: the flow deck the cflib step-by-step tutorials fly with
DEFAULT_DECKS: Tuple[str, ...] = ("flow2",)

#: every ``deck.*`` parameter in the TOC (fitted or not)
DECK_PARAMS: List[str] = [d.param for d in DECKS.values()]


def parse_decks(specs: Iterable[str]) -> Tuple[str, ...]:
    """Deck names from ``--deck`` values (repeatable, comma-separated, ``none``).

    Raises ``ValueError`` naming an unknown deck.
    """
    out: List[str] = []
    for spec in specs:
        for name in spec.split(","):
            name = name.strip().lower()
            if not name or name == "none":
                continue
            if name not in DECKS:
                raise ValueError(f"unknown deck {name!r} (known: {', '.join(DECKS)}, none)")
            if name not in out:
                out.append(name)
    return tuple(out)
