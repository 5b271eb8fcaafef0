"""The results of a sweep on disk: part files streamed in, one compacted file.

Layout of the output directory::

    sweep.json                 the validated sweep (what the results belong to)
    parts/part-<n>.parquet     batches of finished runs, written as they finish
    results.parquet            the compaction of everything (one row per run)

(``.csv`` instead of ``.parquet`` without pandas + pyarrow.)  Every file is
written to a temporary name and renamed, so a killed sweep leaves only
complete files; the set of finished runs is the union of the compacted file
and the parts (deduplicated by ``run_id``), which is what a resumed sweep
skips.

Columns: ``run_id``, ``config_id``, ``point``, ``seed_index``, ``seed``, the
swept keys (tuples as JSON text), ``params`` (JSON of every override),
``status`` (``ok`` / ``failed`` / ``lost``), ``error``, the experiment's
metrics (missing for a failed run), then the run information that is not a
result: ``traceback``, ``wall_time``, ``worker``.
"""
from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import os
import uuid
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence

__all__ = ["ResultStore", "INFO_COLUMNS", "KEY_COLUMNS", "have_parquet"]

logger = logging.getLogger(__name__)

KEY_COLUMNS = ("run_id", "config_id", "point", "seed_index", "seed")
#: columns describing how a run went, not what it computed
INFO_COLUMNS = ("traceback", "wall_time", "worker")
#: statuses: the run returned / raised / its worker was lost (retried on resume)
STATUSES = ("ok", "failed", "lost")


def have_parquet() -> bool:
    """Whether pandas and pyarrow are importable."""
    try:
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def _json_cell(v: Any) -> Any:
    if isinstance(v, (tuple, list)):
        return json.dumps(list(v))
    return v


class ResultStore:
    """Columnar results of one sweep in ``directory`` (created if needed)."""

    def __init__(self, directory: "os.PathLike[str] | str", metric_types: Mapping[str, str],
                 axes: Sequence[str], fmt: Optional[str] = None) -> None:
        self.dir = Path(directory)
        self.parts = self.dir / "parts"
        self.metric_types = dict(metric_types)
        self.axes = list(axes)
        if fmt is None:
            fmt = "parquet" if have_parquet() else "csv"
        if fmt not in ("parquet", "csv"):
            raise ValueError(f"unknown format {fmt!r}")
        self.fmt = fmt
        self.columns = [*KEY_COLUMNS, *self.axes, "params", "status", "error",
                        *self.metric_types, *INFO_COLUMNS]

    # ------------------------------------------------------------ paths
    @property
    def results_path(self) -> Path:
        return self.dir / f"results.{self.fmt}"

    def _part_files(self) -> List[Path]:
        if not self.parts.is_dir():
            return []
        return sorted(p for p in self.parts.iterdir()
                      if p.suffix == f".{self.fmt}" and p.name.startswith("part-"))

    # ------------------------------------------------------------ writing
    def write_part(self, rows: Sequence[Mapping[str, Any]]) -> Optional[Path]:
        """Write finished runs as a new part file (atomically)."""
        if not rows:
            return None
        self.parts.mkdir(parents=True, exist_ok=True)
        path = self.parts / f"part-{uuid.uuid4().hex}.{self.fmt}"
        self._write(path, rows)
        return path

    def _write(self, path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
        tmp = path.with_name(f".{path.name}.tmp")
        if self.fmt == "parquet":
            self._frame(rows).to_parquet(tmp, index=False)
        else:
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(self.columns)
                for r in rows:
                    w.writerow([self._csv_cell(r.get(c)) for c in self.columns])
        os.replace(tmp, path)

    @staticmethod
    def _csv_cell(v: Any) -> str:
        if v is None:
            return ""
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return repr(v)
        return str(_json_cell(v))

    def _frame(self, rows: Sequence[Mapping[str, Any]]) -> Any:
        import pandas as pd

        data: Dict[str, Any] = {}
        for c in self.columns:
            col = [_json_cell(r.get(c)) for r in rows]
            t = self.metric_types.get(c)
            if c in ("point", "seed_index", "seed"):
                data[c] = pd.array(col, dtype="int64")
            elif c == "wall_time" or t == "float":
                data[c] = pd.array([math.nan if v is None else float(v) for v in col],
                                   dtype="float64")
            elif t == "int":
                data[c] = pd.array(col, dtype="Int64")
            elif t == "bool":
                data[c] = pd.array(col, dtype="boolean")
            elif c in self.axes:
                data[c] = pd.Series(col, dtype=object)
            else:
                data[c] = pd.array(col, dtype="string")
        return pd.DataFrame(data, columns=self.columns)

    # ------------------------------------------------------------ reading
    def _read(self, path: Path) -> List[Dict[str, Any]]:
        if self.fmt == "parquet":
            import pandas as pd

            df = pd.read_parquet(path)
            out = []
            for rec in df.to_dict("records"):
                out.append({k: (None if _isna(v) else _py(v)) for k, v in rec.items()})
            return out
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        return [{k: self._parse_csv(k, v) for k, v in r.items()} for r in rows]

    def _parse_csv(self, col: str, text: str) -> Any:
        if text == "":
            return None
        t = self.metric_types.get(col)
        if col in ("point", "seed_index", "seed") or t == "int":
            return int(text)
        if col == "wall_time" or t == "float":
            return float(text)
        if t == "bool":
            return text == "true"
        if col in self.axes:
            for conv in (int, float):
                try:
                    return conv(text)
                except ValueError:
                    pass
            if text in ("true", "false"):
                return text == "true"
        return text

    def rows(self) -> List[Dict[str, Any]]:
        """Every recorded run, one row per ``run_id`` (an ``ok`` row wins over
        a ``failed`` one, which wins over ``lost``; the latest otherwise)."""
        rank = {"lost": 0, "failed": 1, "ok": 2}
        best: Dict[str, Dict[str, Any]] = {}
        files = ([self.results_path] if self.results_path.exists() else []) + self._part_files()
        for path in files:
            for r in self._read(path):
                old = best.get(r["run_id"])
                if old is None or rank.get(r["status"], 0) >= rank.get(old["status"], 0):
                    best[r["run_id"]] = r
        return list(best.values())

    def finished(self, retry_failed: bool = False) -> Dict[str, str]:
        """``{run_id: status}`` of the runs a resumed sweep does not run again."""
        skip = {"ok"} if retry_failed else {"ok", "failed"}
        return {r["run_id"]: r["status"] for r in self.rows() if r["status"] in skip}

    def compact(self, order: Optional[Iterable[str]] = None) -> Path:
        """Merge everything into :attr:`results_path` (sorted by ``order`` of
        run ids, unknown ones last by point and seed index) and remove the parts."""
        parts = self._part_files()
        rows = self.rows()
        pos = {rid: i for i, rid in enumerate(order)} if order is not None else {}
        rows.sort(key=lambda r: (pos.get(r["run_id"], len(pos)), r["point"], r["seed_index"],
                                 r["run_id"]))
        self.dir.mkdir(parents=True, exist_ok=True)
        self._write(self.results_path, rows)
        for p in parts:
            try:
                p.unlink()
            except OSError:                   # pragma: no cover - best effort
                logger.warning("could not remove %s", p)
        with contextlib.suppress(OSError):
            self.parts.rmdir()                # only if empty
        return self.results_path


def _isna(v: Any) -> bool:
    try:
        import pandas as pd

        r = pd.isna(v)
        return bool(r) if isinstance(r, (bool,)) or getattr(r, "shape", None) == () else False
    except (TypeError, ValueError):
        return False


def _py(v: Any) -> Any:
    """numpy / pandas scalars as Python values."""
    item = getattr(v, "item", None)
    if callable(item) and not isinstance(v, (str, bytes)):
        try:
            return item()
        except (ValueError, TypeError):
            return v
    return v
