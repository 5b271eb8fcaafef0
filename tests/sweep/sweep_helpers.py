"""Helpers of the sweep tests."""
from __future__ import annotations

from typing import Any, Dict, List

from pybuzz.sweep.store import INFO_COLUMNS

#: a short fabric flight (about 0.25 s of CPU): the sweep is the point, not the fabric
SHORT_FLIGHT = {"station": "direct", "takeoff_duration": 1.0, "hover_duration": 0.2,
                "settle": 0.5, "window": 1.0, "tail": 0.0}


def canonical_rows(rows: List[Dict[str, Any]]) -> List[Dict[str, Any]]:
    """Rows without the run information, floats as exact hex, sorted by run id."""
    out = []
    for r in rows:
        out.append({k: (v.hex() if isinstance(v, float) else v) for k, v in r.items()
                    if k not in INFO_COLUMNS})
    return sorted(out, key=lambda r: r["run_id"])
