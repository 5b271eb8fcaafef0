"""``pybuzz sweep --report DIR``: summary plots and a Markdown report of a sweep.

From ``DIR/sweep.json`` and the results file it writes into ``DIR/report/``:

* ``report.md`` -- runs, failures, the main metric (``rho`` for the fabric
  experiment) per group (the ``controller`` axis if swept, else the first
  axis) with the mean, a Student-t and a bootstrap 95 % confidence interval,
  the same per group and value of every other axis, violation rates
  (separation below 10 cm, thrust limit hit), and the errors of failed runs;
* ``metric_by_group.png`` -- the metric per group with its interval;
* ``metric_vs_<axis>.png`` -- the metric against each numeric axis, one line
  per group, t-intervals as error bars;
* ``heatmap_<x>_<y>[_<group>].png`` -- the mean metric over two swept axes
  (per group; with a single other axis, the groups against it);
* ``violations.png`` and ``min_separation.png`` (fabric) -- violation rates
  per group and the distribution of the closest approach.

Plots need matplotlib (``pybuzz[plot]``); without it only ``report.md`` is
written.  The bootstrap is seeded: the same results give the same report.
"""
from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import experiments as _experiments
from .store import ResultStore

__all__ = ["read_results", "t_interval", "bootstrap_interval", "write_report", "summarize",
           "paired_difference"]

logger = logging.getLogger(__name__)


def read_results(directory: Any, current_only: bool = True
                 ) -> Tuple[Dict[str, Any], List[Dict[str, Any]]]:
    """``(sweep.json contents, rows)`` of a results directory; with
    ``current_only`` only the runs of the sweep in ``sweep.json`` (a directory
    reused with a changed grid also holds the runs of the older grid)."""
    d = Path(directory)
    meta_path = d / "sweep.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{d}: no sweep.json (not a sweep results directory)")
    meta = json.loads(meta_path.read_text())
    exp = _experiments.get(meta["experiment"])
    axes = list(meta.get("grid", {}))
    rows: List[Dict[str, Any]] = []
    for fmt in ("parquet", "csv"):
        store = ResultStore(d, exp.metric_types, axes, fmt=fmt)
        if store.results_path.exists() or store._part_files():
            if fmt == "parquet":
                try:
                    rows = store.rows()
                except ImportError as exc:
                    raise RuntimeError("reading Parquet results needs pandas and pyarrow "
                                       "(pip install 'pybuzz[dist]')") from exc
            else:
                rows = store.rows()
            break
    if current_only and rows:
        from .config import SweepConfigError, from_dict

        try:
            cfg = from_dict({"experiment": meta["experiment"], "name": meta.get("name", "sweep"),
                             "seeds": meta["seeds"], "base": meta.get("base", {}),
                             "grid": meta.get("grid", {})})
        except (SweepConfigError, KeyError) as exc:
            logger.warning("%s: cannot expand sweep.json (%s): reporting every run", d, exc)
        else:
            ids = {u.run_id for u in cfg.units()}
            rows = [r for r in rows if r["run_id"] in ids]
    return meta, rows


def _values(rows: Sequence[Dict[str, Any]], key: str) -> np.ndarray:
    v = [r.get(key) for r in rows]
    return np.array([math.nan if x is None else float(x) for x in v], dtype=float)


def t_interval(x: np.ndarray, level: float = 0.95) -> Tuple[float, float, float]:
    """``(mean, low, high)``: Student-t interval of the mean (nan if < 2 values)."""
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if x.size < 2:
        return (m, math.nan, math.nan)
    from scipy import stats

    h = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return (m, m - h, m + h)


def bootstrap_interval(x: np.ndarray, level: float = 0.95, n: int = 2000,
                       seed: int = 0) -> Tuple[float, float]:
    """Percentile bootstrap interval of the mean (seeded)."""
    x = x[np.isfinite(x)]
    if x.size < 2:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(n, x.size))].mean(axis=1)
    a = (1 - level) / 2
    return (float(np.quantile(means, a)), float(np.quantile(means, 1 - a)))


def _violated(rows: Sequence[Dict[str, Any]], column: str, threshold: Optional[float]
              ) -> np.ndarray:
    if threshold is None:
        return np.array([bool(r.get(column)) for r in rows], dtype=bool)
    v = _values(rows, column)
    return np.isfinite(v) & (v < threshold)


def _fmt(x: float, digits: int = 3) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def summarize(rows: Sequence[Dict[str, Any]], metric: str, group: Optional[str]
              ) -> List[Dict[str, Any]]:
    """Per group value: n, mean, t-interval, bootstrap interval of ``metric`` (ok runs)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    keys = sorted({r.get(group) for r in ok}, key=repr) if group else [None]
    out = []
    for k in keys:
        sel = [r for r in ok if group is None or r.get(group) == k]
        x = _values(sel, metric)
        m, lo, hi = t_interval(x)
        blo, bhi = bootstrap_interval(x)
        out.append({"group": k, "n": int(np.isfinite(x).sum()), "mean": m, "t_low": lo,
                    "t_high": hi, "boot_low": blo, "boot_high": bhi,
                    "std": float(np.nanstd(x, ddof=1)) if np.isfinite(x).sum() > 1 else math.nan})
    return out


def paired_difference(rows: Sequence[Dict[str, Any]], metric: str, group: str,
                      pair_on: Sequence[str] = ()) -> Optional[Dict[str, Any]]:
    """``metric`` of the first minus the second value of ``group``, paired.

    Runs are paired when they share the seed and the values of the ``pair_on``
    axes: the same seed gives both arms the same disturbances (common random
    numbers), so the paired interval is much tighter than two separate ones.
    ``None`` unless ``group`` has exactly two values among the ok runs.
    """
    ok = [r for r in rows if r.get("status") == "ok"]
    arms = sorted({r.get(group) for r in ok}, key=repr)
    if len(arms) != 2:
        return None

    def key(r: Dict[str, Any]) -> Tuple[Any, ...]:
        return (r.get("seed"), *(repr(r.get(a)) for a in pair_on))

    by_arm = [{key(r): r.get(metric) for r in ok if r.get(group) == arm} for arm in arms]
    common = sorted(set(by_arm[0]) & set(by_arm[1]), key=repr)
    d = np.array([math.nan if by_arm[0][k] is None or by_arm[1][k] is None
                  else float(by_arm[0][k]) - float(by_arm[1][k]) for k in common], dtype=float)
    m, lo, hi = t_interval(d)
    return {"first": arms[0], "second": arms[1], "n": int(np.isfinite(d).sum()), "mean": m,
            "t_low": lo, "t_high": hi,
            "differ": bool(math.isfinite(lo) and (lo > 0 or hi < 0))}


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def write_report(directory: Any, plots: bool = True) -> Path:
    """Write ``DIR/report/report.md`` (and the plots); returns its path."""
    d = Path(directory)
    meta, rows = read_results(d)
    exp = _experiments.get(meta["experiment"])
    grid: Dict[str, List[Any]] = meta.get("grid", {})
    axes = list(grid)
    metric = exp.report_metric or next(iter(exp.metric_types))
    group = "controller" if "controller" in axes else (axes[0] if axes else None)
    others = [a for a in axes if a != group]
    rdir = d / "report"
    rdir.mkdir(parents=True, exist_ok=True)
    plt = None
    if plots:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            logger.warning("matplotlib is not installed: report without plots")
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    expected = len(meta.get("seeds", [])) * int(np.prod([len(v) for v in grid.values()]) if grid else 1)
    md: List[str] = [f"# Sweep report: {meta.get('name', d.name)}", "",
                     f"Experiment `{meta['experiment']}`; {len(meta.get('seeds', []))} "
                     f"seed{'' if len(meta.get('seeds', [])) == 1 else 's'} per grid point; axes: " + (", ".join(f"`{a}` ({len(grid[a])})" for a in axes)
                                              or "none") + ".", "",
                     f"Runs: {len(rows)} recorded of {expected}; {len(ok)} ok, "
                     f"{sum(r.get('status') == 'failed' for r in rows)} failed, "
                     f"{sum(r.get('status') == 'lost' for r in rows)} lost.", ""]
    if meta.get("base"):
        md += ["Fixed: " + ", ".join(f"`{k} = {v!r}`" for k, v in meta["base"].items()) + ".", ""]
    images: List[Tuple[str, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        """Write ``fig`` as ``report/name``, close it, list it under ``caption``."""
        fig.tight_layout()
        fig.savefig(rdir / name, dpi=110)
        plt.close(fig)
        images.append((caption, name))

    # ---- metric per group
    summary = summarize(rows, metric, group)
    md += [f"## `{metric}` per {('`' + group + '`') if group else 'sweep'}", "",
           "| " + (group or "all") + " | n | mean | std | 95 % t-interval | 95 % bootstrap |",
           "|---|---:|---:|---:|---|---|"]
    for s in summary:
        md.append(f"| {s['group']} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['std'])} | "
                  f"[{_fmt(s['t_low'])}, {_fmt(s['t_high'])}] | "
                  f"[{_fmt(s['boot_low'])}, {_fmt(s['boot_high'])}] |")
    md.append("")
    paired = paired_difference(rows, metric, group, others) if group else None
    if paired is not None:
        verdict = ("they differ at 95 %" if paired["differ"] else
                   "no difference detected at 95 %")
        md += [f"Paired by seed{' and ' + ', '.join(f'`{a}`' for a in others) if others else ''}: "
               f"`{metric}`({paired['first']}) − `{metric}`({paired['second']}) = "
               f"{_fmt(paired['mean'])}, 95 % t-interval "
               f"[{_fmt(paired['t_low'])}, {_fmt(paired['t_high'])}] over {paired['n']} pairs: "
               f"{verdict}.", ""]
    if plt is not None and summary:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        xs = np.arange(len(summary))
        means = np.array([s["mean"] for s in summary])
        err = np.array([[s["mean"] - s["t_low"], s["t_high"] - s["mean"]] for s in summary]).T
        ax.bar(xs, means, yerr=np.nan_to_num(err), capsize=4, color="tab:blue", alpha=0.8)
        ax.set_xticks(xs, [str(s["group"]) for s in summary])
        ax.set_ylabel(f"{metric} (mean, 95 % CI)")
        ax.set_xlabel(group or "")
        save(fig, "metric_by_group.png", f"{metric} per {group or 'sweep'}")

    # ---- metric against every other axis, per group
    groups = [s["group"] for s in summary]
    for axis in others:
        vals = grid[axis]
        md += [f"### `{metric}` against `{axis}`", "",
               f"| {group or 'all'} | " + " | ".join(f"{axis} = {v}" for v in vals) + " |",
               "|---|" + "---|" * len(vals)]
        curves = []
        for g in groups:
            cells, ms, lo, hi = [], [], [], []
            for v in vals:
                sel = [r for r in ok if (group is None or r.get(group) == g) and r.get(axis) == v]
                m, a, b = t_interval(_values(sel, metric))
                ms.append(m), lo.append(a), hi.append(b)
                cells.append(f"{_fmt(m)} [{_fmt(a)}, {_fmt(b)}]")
            md.append(f"| {g} | " + " | ".join(cells) + " |")
            curves.append((g, np.array(ms), np.array(lo), np.array(hi)))
        md.append("")
        if plt is not None and _numeric(vals):
            fig, ax = plt.subplots(figsize=(5, 3.5))
            x = np.array(vals, dtype=float)
            for g, ms, lo, hi in curves:
                ax.errorbar(x, ms, yerr=np.nan_to_num(np.stack([ms - lo, hi - ms])), capsize=3,
                            marker="o", label=str(g))
            ax.set_xlabel(axis)
            ax.set_ylabel(f"{metric} (mean, 95 % CI)")
            if group:
                ax.legend(title=group)
            save(fig, f"metric_vs_{axis}.png", f"{metric} against {axis}")

    # ---- heat maps over pairs of the other axes (per group)
    numeric_axes = [a for a in others if len(grid[a]) > 1]
    pairs = [(numeric_axes[i], numeric_axes[j]) for i in range(len(numeric_axes))
             for j in range(i + 1, len(numeric_axes))][:3]
    # one other axis only: the groups against it
    maps: List[Tuple[str, str, List[Any]]] = [(xa, ya, groups) for xa, ya in pairs]
    if not pairs and group is not None and len(numeric_axes) == 1:
        maps = [(numeric_axes[0], group, [None])]
    if plt is not None:
        for xa, ya, split in maps:
            for g in split:
                xv, yv = grid[xa], grid[ya]
                z = np.full((len(yv), len(xv)), math.nan)
                for i, y in enumerate(yv):
                    for j, xx in enumerate(xv):
                        sel = [r for r in ok if (g is None or r.get(group) == g)
                               and r.get(xa) == xx and r.get(ya) == y]
                        v = _values(sel, metric)
                        if np.isfinite(v).any():
                            z[i, j] = float(np.nanmean(v))
                fig, ax = plt.subplots(figsize=(5, 4))
                im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
                lo_z, hi_z = (np.nanmin(z), np.nanmax(z)) if np.isfinite(z).any() else (0, 1)
                ax.set_xticks(range(len(xv)), [str(v) for v in xv])
                ax.set_yticks(range(len(yv)), [str(v) for v in yv])
                for i in range(len(yv)):
                    for j in range(len(xv)):
                        if math.isfinite(z[i, j]):
                            bright = (z[i, j] - lo_z) > 0.6 * (hi_z - lo_z)
                            ax.text(j, i, f"{z[i, j]:.2f}", ha="center", va="center",
                                    color="k" if bright else "w", fontsize=8)
                ax.set_xlabel(xa)
                ax.set_ylabel(ya)
                ax.set_title(f"mean {metric}" + (f" ({group} = {g})" if g is not None else ""))
                fig.colorbar(im, ax=ax)
                where = f", {group} = {g}" if g is not None else ""
                save(fig, f"heatmap_{xa}_{ya}" + (f"_{g}" if g is not None else "") + ".png",
                     f"mean {metric} over {xa} x {ya}{where}")

    # ---- violations
    if exp.violations:
        md += ["## Violations", "",
               f"| {group or 'all'} | n | " + " | ".join(v[0] for v in exp.violations) + " |",
               "|---|---:|" + "---:|" * len(exp.violations)]
        rates: Dict[str, List[float]] = {v[0]: [] for v in exp.violations}
        for g in groups:
            sel = [r for r in ok if group is None or r.get(group) == g]
            cells = []
            for label, col, thr in exp.violations:
                hit = _violated(sel, col, thr)
                rate = float(hit.mean()) if hit.size else math.nan
                rates[label].append(rate)
                cells.append(f"{int(hit.sum())} ({_fmt(100 * rate, 1)} %)")
            md.append(f"| {g} | {len(sel)} | " + " | ".join(cells) + " |")
        md.append("")
        worst = []
        for label, col, thr in exp.violations:
            for r in ok:
                if _violated([r], col, thr)[0]:
                    worst.append((label, r))
        if worst:
            md += ["Grid points with violations:", ""]
            per_point: Dict[Tuple[str, str], int] = {}
            for label, r in worst:
                key = (label, ", ".join(f"{a}={r.get(a)}" for a in axes) or "-")
                per_point[key] = per_point.get(key, 0) + 1
            for (label, where), n in sorted(per_point.items()):
                md.append(f"- {label}: {where}: {n} run(s)")
            md.append("")
        if plt is not None and groups:
            fig, ax = plt.subplots(figsize=(5, 3.5))
            width = 0.8 / len(exp.violations)
            for k, (label, _, _) in enumerate(exp.violations):
                ax.bar(np.arange(len(groups)) + k * width, 100 * np.nan_to_num(rates[label]),
                       width, label=label)
            ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, [str(g) for g in groups])
            ax.set_ylabel("runs (%)")
            ax.legend()
            save(fig, "violations.png", "violation rates")
        if plt is not None and "min_separation" in exp.metric_types and ok:
            fig, ax = plt.subplots(figsize=(5, 3.5))
            for g in groups:
                sel = [r for r in ok if group is None or r.get(group) == g]
                v = _values(sel, "min_separation")
                ax.hist(100 * v[np.isfinite(v)], bins=20, alpha=0.6, label=str(g))
            for label, col, thr in exp.violations:
                if col == "min_separation" and thr is not None:
                    ax.axvline(100 * thr, color="r", ls="--", label=label)
            ax.set_xlabel("closest approach (cm)")
            ax.set_ylabel("runs")
            ax.legend()
            save(fig, "min_separation.png", "closest approach between two vehicles")

    # ---- failures
    if failed:
        md += ["## Failed runs", "", "| status | error | runs |", "|---|---|---:|"]
        errs: Dict[Tuple[str, str], int] = {}
        for r in failed:
            key = (str(r.get("status")), str(r.get("error") or "").replace("|", "\\|"))
            errs[key] = errs.get(key, 0) + 1
        for (st, e), n in sorted(errs.items()):
            md.append(f"| {st} | {e} | {n} |")
        md.append("")
    if images:
        md += ["## Plots", ""]
        for title, name in images:
            md += [f"![{title}]({name})", ""]
    path = rdir / "report.md"
    path.write_text("\n".join(md))
    return path
