"""Summary tables and paired statistics of a study, computed from the rows of
``runs.csv`` only (so anyone can recompute them from that file).

Per controller: run counts, success / collision / blocked rates over the completed runs
(rows without an error), a Wilson 95 % interval of the success rate, and
mean / std / median / min / max / n of each metric over its finite values.

Paired comparisons, on the scenarios both controllers completed: the difference
``other − baseline`` per scenario; a Wilcoxon signed-rank test
(:func:`scipy.stats.wilcoxon`) and a BCa bootstrap 95 % interval of the mean difference
(:func:`scipy.stats.bootstrap`, fixed seed) for continuous metrics; an exact McNemar test
(binomial test on the discordant pairs) for the binary ones.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats

RATE_FLAGS = ("success", "reached_goal", "collision", "blocked", "diverged", "robot_overlap")
"""Boolean columns summarised as rates (over completed runs; ``robot_overlap``: robots
touched each other at some step, which the method does not prevent)."""

STAT_METRICS = (
    "min_clearance", "min_inter_robot_distance", "mean_formation_error",
    "max_formation_error", "time_to_goal", "path_length", "mean_deformation",
    "scale_min", "theta_min_deg", "theta_max_deg",
    "solve_time_ms_median", "solve_time_ms_p99", "solve_time_ms_max", "qp_failures",
    "wall_time_s",
)  # fmt: skip
"""Numeric columns summarised by their statistics (``time_to_goal`` exists only for runs
that reached the goal)."""

STATS = ("mean", "std", "median", "min", "max", "n")

PAIRED_METRICS: dict[str, tuple[str, bool]] = {
    # metric: (kind, higher is better)
    "success": ("binary", True),
    "collision": ("binary", False),
    "min_clearance": ("continuous", True),
    "mean_formation_error": ("continuous", False),
    "max_formation_error": ("continuous", False),
    "time_to_goal": ("continuous", False),
    "path_length": ("continuous", False),
    "mean_deformation": ("continuous", False),
}
"""Metrics compared pairwise and which direction is better."""

ALPHA = 0.05
BOOTSTRAP_SEED = 20250101
BOOTSTRAP_RESAMPLES = 4999


def _ok(row: Mapping[str, Any]) -> bool:
    return not row.get("error")


def _finite(values: Sequence[Any]) -> np.ndarray:
    arr = np.array([float(v) for v in values if v is not None and not isinstance(v, str)],
                   dtype=float)  # fmt: skip
    return arr[np.isfinite(arr)]


def describe(values: Sequence[Any]) -> dict[str, float | int | None]:
    """mean, std (ddof = 1), median, min, max and n of the finite values."""
    x = _finite(values)
    if x.size == 0:
        return {"mean": None, "std": None, "median": None, "min": None, "max": None, "n": 0}
    return {
        "mean": float(x.mean()),
        "std": float(x.std(ddof=1)) if x.size > 1 else None,
        "median": float(np.median(x)),
        "min": float(x.min()),
        "max": float(x.max()),
        "n": int(x.size),
    }


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float] | None:
    """Wilson score interval (95 % by default) of a proportion k / n."""
    if n == 0:
        return None
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def controller_summary(rows: Sequence[Mapping[str, Any]], controller: str) -> dict[str, Any]:
    """The summary row of one controller (see the module docstring)."""
    mine = [r for r in rows if r["controller"] == controller]
    done = [r for r in mine if _ok(r)]
    out: dict[str, Any] = {
        "controller": controller,
        "runs": len(mine),
        "errors": len(mine) - len(done),
        "completed": len(done),
    }
    for flag in RATE_FLAGS:
        k = sum(bool(r.get(flag)) for r in done)
        out[f"{flag}_rate"] = k / len(done) if done else None
    ci = wilson_interval(sum(bool(r.get("success")) for r in done), len(done))
    out["success_ci_low"], out["success_ci_high"] = ci if ci else (None, None)
    # a run that raised counts as a failure here: a controller that crashes cannot
    # look good by the rate over its completed runs alone
    out["success_rate_all_runs"] = (
        sum(bool(r.get("success")) for r in done) / len(mine) if mine else None
    )
    for metric in STAT_METRICS:
        for stat, value in describe([r.get(metric) for r in done]).items():
            out[f"{metric}_{stat}"] = value
    return out


def summary_columns() -> list[str]:
    """Columns of ``summary.csv``, in order."""
    cols = ["controller", "runs", "errors", "completed"]
    cols += [f"{f}_rate" for f in RATE_FLAGS] + ["success_ci_low", "success_ci_high"]
    cols += ["success_rate_all_runs"]
    cols += [f"{m}_{s}" for m in STAT_METRICS for s in STATS]
    return cols


def paired_values(
    rows: Sequence[Mapping[str, Any]], baseline: str, other: str, metric: str
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Scenario names and the (baseline, other) values of ``metric`` on the scenarios
    both controllers completed with a finite value, sorted by scenario."""
    by = {(r["scenario"], r["controller"]): r for r in rows if _ok(r)}
    names, a, b = [], [], []
    for sc in sorted({r["scenario"] for r in rows}):
        ra, rb = by.get((sc, baseline)), by.get((sc, other))
        if ra is None or rb is None:
            continue
        va, vb = ra.get(metric), rb.get(metric)
        if va is None or vb is None:
            continue
        va, vb = float(va), float(vb)
        if math.isfinite(va) and math.isfinite(vb):
            names.append(sc)
            a.append(va)
            b.append(vb)
    return names, np.array(a), np.array(b)


def _bootstrap_ci(d: np.ndarray) -> tuple[float | None, float | None]:
    if d.size < 2:
        return (None, None)
    if np.all(d == d[0]):
        return (float(d[0]), float(d[0]))
    for method in ("BCa", "percentile"):  # BCa first; percentile when BCa degenerates
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                (d,), np.mean, n_resamples=BOOTSTRAP_RESAMPLES, confidence_level=0.95,
                method=method, rng=np.random.default_rng(BOOTSTRAP_SEED),
            )  # fmt: skip
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(lo) and math.isfinite(hi):
            break
    return (lo, hi)


def compare(
    rows: Sequence[Mapping[str, Any]], baseline: str, other: str, metric: str
) -> dict[str, Any]:
    """One paired comparison ``other`` vs ``baseline`` on ``metric``.

    Returns
    -------
    dict
        ``baseline, other, metric, n_pairs, baseline_mean, other_mean, mean_diff,
        median_diff, ci_low, ci_high, test, statistic, p_value, better`` where ``better``
        is the controller that is significantly better at level :data:`ALPHA` (in the
        metric's good direction), or ``"none"``.
    """
    kind, higher_better = PAIRED_METRICS[metric]
    _, a, b = paired_values(rows, baseline, other, metric)
    d = b - a
    out: dict[str, Any] = {
        "baseline": baseline, "other": other, "metric": metric, "n_pairs": int(d.size),
        "baseline_mean": float(a.mean()) if a.size else None,
        "other_mean": float(b.mean()) if b.size else None,
        "mean_diff": float(d.mean()) if d.size else None,
        "median_diff": float(np.median(d)) if d.size else None,
    }  # fmt: skip
    out["ci_low"], out["ci_high"] = _bootstrap_ci(d)
    stat: float | None = None
    p: float | None = None
    if kind == "binary":
        out["test"] = "mcnemar-exact"
        gain = int(np.sum(d > 0))  # other 1, baseline 0
        loss = int(np.sum(d < 0))
        if gain + loss == 0:
            p = 1.0 if d.size else None
        else:
            stat = float(min(gain, loss))
            p = float(stats.binomtest(min(gain, loss), gain + loss, 0.5).pvalue)
    else:
        out["test"] = "wilcoxon"
        if d.size and np.all(d == 0):
            p = 1.0
        elif d.size:
            try:
                res = stats.wilcoxon(d, zero_method="wilcox")
                stat, p = float(res.statistic), float(res.pvalue)
            except ValueError:
                pass
    out["statistic"], out["p_value"] = stat, p
    better = "none"
    direction = out["mean_diff"] or 0.0
    if out["test"] == "wilcoxon":
        # the signed-rank test is about the location of the differences, not their mean:
        # name a winner only when the median and the mean difference agree in sign
        med = out["median_diff"] or 0.0
        direction = med if med * direction > 0 else 0.0
    if p is not None and p < ALPHA and direction:
        other_higher = direction > 0
        better = other if other_higher == higher_better else baseline
    out["better"] = better
    return out


COMPARISON_COLUMNS = (
    "baseline", "other", "metric", "n_pairs", "baseline_mean", "other_mean", "mean_diff",
    "median_diff", "ci_low", "ci_high", "test", "statistic", "p_value", "better",
)  # fmt: skip


def comparisons(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]
) -> list[dict[str, Any]]:
    """Every paired comparison of each later controller against the first one listed."""
    if len(controllers) < 2:
        return []
    base = controllers[0]
    return [compare(rows, base, other, m) for other in controllers[1:] for m in PAIRED_METRICS]


def density_bins(rows: Sequence[Mapping[str, Any]], n_bins: int = 3) -> np.ndarray:
    """Bin edges of obstacle density: quantiles of the scenarios' densities."""
    dens = _finite(list({r["scenario"]: r.get("obstacle_density") for r in rows}.values()))
    if dens.size == 0:
        return np.array([0.0, 1.0])
    edges = np.unique(np.quantile(dens, np.linspace(0, 1, n_bins + 1)))
    if edges.size < 2:
        edges = np.array([edges[0], edges[0] + 1e-9])
    return edges


def success_by_density(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], n_bins: int = 3
) -> list[dict[str, Any]]:
    """Success rate per controller in each obstacle-density bin (completed runs)."""
    edges = density_bins(rows, n_bins)
    out = []
    for k in range(edges.size - 1):
        lo, hi = float(edges[k]), float(edges[k + 1])
        last = k == edges.size - 2
        entry: dict[str, Any] = {"density_low": lo, "density_high": hi}
        for c in controllers:
            sel = [r for r in rows if r["controller"] == c and _ok(r)
                   and r.get("obstacle_density") is not None
                   and lo <= r["obstacle_density"] and (r["obstacle_density"] < hi or last)]  # fmt: skip
            entry[f"{c}_n"] = len(sel)
            entry[f"{c}_success_rate"] = (
                sum(bool(r.get("success")) for r in sel) / len(sel) if sel else None
            )
        out.append(entry)
    return out
