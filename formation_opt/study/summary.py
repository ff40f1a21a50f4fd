"""Summary tables and paired statistics of a study, computed from the rows of
``runs.csv`` only (so anyone can recompute them from that file).

Rows belong to an *arm* (column ``arm``; older files: ``controller``) and a *unit*: the
scenario and, in a sweep, the sweep point (``sweep_point``). Paired statistics pair two
arms' rows of the same unit.

Per arm: run counts, the success rate and the rate of each failure class
(:data:`~formation_opt.sim.metrics.FAILURE_CLASSES`: collision, robot contact, blocked,
stalled, diverged, timeout; a run may fail in several ways) and of a contact of any kind
(:data:`CONTACT_FLAGS`) over the completed runs (rows without an error), a Wilson 95 %
interval of the success rate, and mean / std / median / min / max / n of each metric over
its finite values. ``success`` is the row's own: goal reached and settled with no contact
of either kind at any simulated step.

Paired comparisons, on the units both arms completed: the difference ``other −
baseline`` per unit; a Wilcoxon signed-rank test (:func:`scipy.stats.wilcoxon`) and a
BCa bootstrap 95 % interval of the mean difference (:func:`scipy.stats.bootstrap`,
fixed seed) for continuous metrics, on differences rounded to
:data:`PAIRED_RESOLUTION`; an exact McNemar test (binomial test on the
discordant pairs) for the binary ones. The p-values of one table are adjusted for
multiple comparisons by Holm's step-down method (:func:`holm`). The formation-error
metrics are not tested where they cannot differ between arms
(:func:`cannot_differ`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_opt.sim.metrics import FAILURE_CLASSES, run_end_flags

RATE_FLAGS = ("success", "reached_goal", *FAILURE_CLASSES)
"""Boolean columns summarised as rates (over completed runs): success, goal reached and
each failure class."""

CONTACT_FLAGS = ("collision", "robot_contact")
"""A run made contact of some kind when either is true: with an obstacle or between two
robots, at some simulated step (``contact_rate``)."""

STAT_METRICS = (
    "min_clearance", "min_inter_robot_distance", "mean_formation_error",
    "max_formation_error", "time_to_goal", "path_length", "mean_deformation",
    "scale_min", "theta_min_deg", "theta_max_deg",
    "control_effort", "jerk_rms", "saturated_fraction", "max_speed", "max_acceleration",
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
    "robot_contact": ("binary", False),
    "min_clearance": ("continuous", True),
    "mean_formation_error": ("continuous", False),
    "max_formation_error": ("continuous", False),
    "time_to_goal": ("continuous", False),
    "path_length": ("continuous", False),
    "mean_deformation": ("continuous", False),
    "control_effort": ("continuous", False),
    "jerk_rms": ("continuous", False),
}
"""Metrics compared pairwise and which direction is better."""

LEADER_INDEPENDENT_METRICS = frozenset({"mean_formation_error", "max_formation_error"})
"""Metrics that cannot depend on the leader controller when the formation error does not
(:func:`formation_opt.sim.metrics.leader_independent_error`)."""

PAIRED_RESOLUTION = 1e-6
"""Resolution of the paired differences of a continuous metric, in the metric's own unit
(m, s, m²/s³, ...): each difference is rounded to a multiple of it before the tests and
the interval, so that floating-point noise (differences of about 1e-13 between two runs
that agree) counts as a tie, and the p values are the same on every machine."""

ALPHA = 0.05
BOOTSTRAP_SEED = 20250101
BOOTSTRAP_RESAMPLES = 4999


def _ok(row: Mapping[str, Any]) -> bool:
    return not row.get("error")


def flag(row: Mapping[str, Any], name: str) -> bool:
    """The boolean ``name`` of a row; ``stalled`` and ``timeout`` of a row written
    before those columns existed follow from its other columns
    (:func:`~formation_opt.sim.metrics.run_end_flags`)."""
    if name in ("stalled", "timeout") and name not in row and "reached_goal" in row:
        return run_end_flags(row)[name]
    return bool(row.get(name))


def arm_of(row: Mapping[str, Any]) -> str:
    """The arm of a row (``controller`` for rows written before arms existed)."""
    return str(row.get("arm") or row["controller"])


def unit_of(row: Mapping[str, Any]) -> tuple[str, str]:
    """The pairing unit of a row: ``(scenario, sweep point)``."""
    return (str(row["scenario"]), str(row.get("sweep_point") or ""))


def _leader_independent(row: Mapping[str, Any]) -> bool:
    flag = row.get("formation_error_leader_independent")
    if flag is None:  # rows from before the flag: no sensing, limits or filter existed
        return row.get("follower_law") == "exact"
    return bool(flag)


def cannot_differ(rows: Sequence[Mapping[str, Any]], metric: str) -> bool:
    """Whether ``metric`` cannot depend on the arm in these (paired) rows: a
    formation-error metric when every row's formation error is independent of the
    leaders' motion (the ``exact`` law with exact sensing, no limits, no filter). The
    error trajectory is then the same for every arm, and only a run's length changes its
    mean."""
    return (
        metric in LEADER_INDEPENDENT_METRICS
        and bool(rows)
        and all(_leader_independent(r) for r in rows)
    )


def holm(p_values: Sequence[float | None]) -> list[float | None]:
    """Holm's step-down adjustment of a family of p-values (None entries are not tests
    and stay None): the k-th smallest of m becomes max over j ≤ k of
    min(1, (m − j + 1) p_(j)). Controls the family-wise error rate at the nominal level."""
    idx = [k for k, p in enumerate(p_values) if p is not None]
    m = len(idx)
    out: list[float | None] = [None] * len(p_values)
    running = 0.0
    for rank, k in enumerate(sorted(idx, key=lambda k: p_values[k])):  # type: ignore[arg-type, return-value]
        running = max(running, min(1.0, (m - rank) * float(p_values[k])))  # type: ignore[arg-type]
        out[k] = running
    return out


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


def arm_summary(rows: Sequence[Mapping[str, Any]], arm: str) -> dict[str, Any]:
    """The summary row of one arm (see the module docstring)."""
    mine = [r for r in rows if arm_of(r) == arm]
    done = [r for r in mine if _ok(r)]
    out: dict[str, Any] = {
        "arm": arm,
        "controller": mine[0]["controller"] if mine else None,
        "runs": len(mine),
        "errors": len(mine) - len(done),
        "completed": len(done),
    }
    for name in RATE_FLAGS:
        k = sum(flag(r, name) for r in done)
        out[f"{name}_rate"] = k / len(done) if done else None
    contact = sum(any(flag(r, f) for f in CONTACT_FLAGS) for r in done)
    out["contact_rate"] = contact / len(done) if done else None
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
    cols = ["arm", "controller", "runs", "errors", "completed"]
    cols += [f"{f}_rate" for f in RATE_FLAGS] + ["contact_rate"]
    cols += ["success_ci_low", "success_ci_high"]
    cols += ["success_rate_all_runs"]
    cols += [f"{m}_{s}" for m in STAT_METRICS for s in STATS]
    return cols


def paired_rows(
    rows: Sequence[Mapping[str, Any]], baseline: str, other: str
) -> list[tuple[Mapping[str, Any], Mapping[str, Any]]]:
    """``(baseline row, other row)`` of every unit both arms completed, sorted by unit."""
    by = {(unit_of(r), arm_of(r)): r for r in rows if _ok(r)}
    out = []
    for unit in sorted({unit_of(r) for r in rows}):
        ra, rb = by.get((unit, baseline)), by.get((unit, other))
        if ra is not None and rb is not None:
            out.append((ra, rb))
    return out


def paired_values(
    rows: Sequence[Mapping[str, Any]], baseline: str, other: str, metric: str
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Scenario names and the (baseline, other) values of ``metric`` on the units both
    arms completed with a finite value, sorted by unit."""
    names, a, b = [], [], []
    for ra, rb in paired_rows(rows, baseline, other):
        va, vb = ra.get(metric), rb.get(metric)
        if va is None or vb is None:
            continue
        va, vb = float(va), float(vb)
        if math.isfinite(va) and math.isfinite(vb):
            names.append(ra["scenario"])
            a.append(va)
            b.append(vb)
    return names, np.array(a), np.array(b)


def _bootstrap_ci(d: np.ndarray) -> tuple[float | None, float | None]:
    from scipy import stats  # scipy.stats only when a summary is computed: light workers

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
        median_diff, ci_low, ci_high, test, statistic, p_value, p_holm, better, note``
        where ``better`` is the arm that is significantly better at level :data:`ALPHA`
        (by ``p_holm``, in the metric's good direction), or ``"none"``. Alone, ``p_holm``
        is ``p_value``; :func:`comparisons` adjusts it over its table. Where the metric
        cannot differ (:func:`cannot_differ`) no test is run: ``test`` is
        ``"not run"`` and ``note`` says why.
    """
    from scipy import stats  # scipy.stats only when a summary is computed: light workers

    kind, _ = PAIRED_METRICS[metric]
    _, a, b = paired_values(rows, baseline, other, metric)
    d = b - a
    if kind == "continuous":
        d = np.round(d / PAIRED_RESOLUTION) * PAIRED_RESOLUTION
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
    note = ""
    pairs = [r for pair in paired_rows(rows, baseline, other) for r in pair]
    if cannot_differ(pairs, metric):
        out["test"] = "not run"
        note = ("cannot differ: exact follower law without noise, delay, limits or filter, so "
                "the error does not depend on the leaders; a difference reflects run length")  # fmt: skip
    elif kind == "binary":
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
    out["statistic"], out["p_value"], out["p_holm"] = stat, p, p
    out["better"] = _better(out)
    out["note"] = note
    return out


def _better(c: Mapping[str, Any]) -> str:
    """The arm significantly better in comparison ``c`` (by its ``p_holm``), or "none"."""
    _, higher_better = PAIRED_METRICS[c["metric"]]
    p = c["p_holm"]
    direction = c["mean_diff"] or 0.0
    if c["test"] == "wilcoxon":
        # the signed-rank test is about the location of the differences, not their mean:
        # name a winner only when the median and the mean difference agree in sign
        med = c["median_diff"] or 0.0
        direction = med if med * direction > 0 else 0.0
    if p is None or p >= ALPHA or not direction:
        return "none"
    return c["other"] if (direction > 0) == higher_better else c["baseline"]


def adjust_holm(comps: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The comparisons with ``p_holm`` adjusted over all of them (:func:`holm`) and
    ``better`` decided on it."""
    out = [dict(c) for c in comps]
    for c, adj in zip(out, holm([c["p_value"] for c in out]), strict=True):
        c["p_holm"] = adj
        c["better"] = _better(c)
    return out


COMPARISON_COLUMNS = (
    "baseline", "other", "metric", "n_pairs", "baseline_mean", "other_mean", "mean_diff",
    "median_diff", "ci_low", "ci_high", "test", "statistic", "p_value", "p_holm", "better",
    "note",
)  # fmt: skip


def comparisons(rows: Sequence[Mapping[str, Any]], arms: Sequence[str]) -> list[dict[str, Any]]:
    """Every paired comparison of each later arm against the first one listed (the
    reference arm), Holm-adjusted over the whole table."""
    if len(arms) < 2:
        return []
    base = arms[0]
    return adjust_holm(
        [compare(rows, base, other, m) for other in arms[1:] for m in PAIRED_METRICS]
    )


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
    rows: Sequence[Mapping[str, Any]], arms: Sequence[str], n_bins: int = 3
) -> list[dict[str, Any]]:
    """Success rate per arm in each obstacle-density bin (completed runs)."""
    edges = density_bins(rows, n_bins)
    out = []
    for k in range(edges.size - 1):
        lo, hi = float(edges[k]), float(edges[k + 1])
        last = k == edges.size - 2
        entry: dict[str, Any] = {"density_low": lo, "density_high": hi}
        for c in arms:
            sel = [r for r in rows if arm_of(r) == c and _ok(r)
                   and r.get("obstacle_density") is not None
                   and lo <= r["obstacle_density"] and (r["obstacle_density"] < hi or last)]  # fmt: skip
            entry[f"{c}_n"] = len(sel)
            entry[f"{c}_success_rate"] = (
                sum(bool(r.get("success")) for r in sel) / len(sel) if sel else None
            )
        out.append(entry)
    return out


ABLATION_COLUMNS = (
    "kind", "from_arm", "to_arm", "adds", "n_pairs", "from_success", "to_success",
    "diff", "ci_low", "ci_high", "p_value", "p_holm", "share_of_gap",
)  # fmt: skip


def ablation(rows: Sequence[Mapping[str, Any]], arms: Sequence[Any]) -> list[dict[str, Any]]:
    """How much of the success gap between the paper's heuristic and the mpc each factor
    explains (:mod:`formation_opt.study.arms`: planner, radius-aware k_dmax, bounds on s,
    the rule).

    Over the units every arm of the ablation chain completed (so the steps add up to the
    total exactly): one ``step`` row per consecutive pair of the chain, the ``total``
    (first to last arm), and one ``alone`` row per heuristic arm adding a single factor
    to the paper's rule. ``diff`` = success rate of ``to_arm`` − ``from_arm`` with its
    paired BCa bootstrap 95 % CI, exact McNemar ``p_value`` (Holm-adjusted over the
    table: ``p_holm``) and ``share_of_gap`` = diff / total diff (steps only).

    Parameters
    ----------
    rows
        ``runs.csv`` rows.
    arms
        The study's :class:`~formation_opt.study.arms.Arm` objects.
    """
    from formation_opt.study.arms import ablation_steps, single_factor_arms

    steps = ablation_steps(arms)
    if not steps:
        return []
    chain = [steps[0].before.name, *(s.after.name for s in steps)]
    done: dict[tuple[str, str], set[str]] = {}
    for r in rows:
        if _ok(r):
            done.setdefault(unit_of(r), set()).add(arm_of(r))
    units = {u for u, a in done.items() if set(chain) <= a}
    sel = [r for r in rows if unit_of(r) in units]

    def entry(kind: str, a: str, b: str, adds: str, data: Sequence[Mapping[str, Any]]) -> dict:
        c = compare(data, a, b, "success")
        return {"kind": kind, "from_arm": a, "to_arm": b, "adds": adds, "n_pairs": c["n_pairs"],
                "from_success": c["baseline_mean"], "to_success": c["other_mean"],
                "diff": c["mean_diff"], "ci_low": c["ci_low"], "ci_high": c["ci_high"],
                "p_value": c["p_value"], "share_of_gap": None}  # fmt: skip

    out = [entry("step", s.before.name, s.after.name, " + ".join(s.added), sel) for s in steps]
    total = entry("total", chain[0], chain[-1], "all of the above", sel)
    if total["diff"]:
        for e in out:
            e["share_of_gap"] = e["diff"] / total["diff"] if e["diff"] is not None else None
    if len(out) > 1:
        out.append(total)
    for arm, factor in single_factor_arms(arms):
        if arm.name not in chain[1:2]:
            out.append(entry("alone", chain[0], arm.name, factor, rows))
    for e, adj in zip(out, holm([e["p_value"] for e in out]), strict=True):
        e["p_holm"] = adj
    return out


def sweep_keys(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The swept keys of a study: the dotted column names of its rows."""
    return sorted({k for r in rows for k in r if "." in k})


SWEEP_FAILURES = ("collision", "robot_contact", "blocked", "stalled", "diverged", "timeout")
"""The failure classes whose rates the sweep table gives per point (``<class>_rate``)."""


def sweep_summary(
    rows: Sequence[Mapping[str, Any]],
    arms: Sequence[str],
    keys: Sequence[str],
    values: Mapping[str, Sequence[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Per sweep point and arm: runs completed, success rate, the rate of each failure
    class of :data:`SWEEP_FAILURES`, and the mean and median of ``mean_formation_error``
    (completed runs); ordered by the swept
    values (in the order of ``values`` where given, else sorted), then by arm order."""
    if not keys:
        return []
    values = values or {}

    def order(key: str, value: Any) -> tuple[int, Any]:
        given = list(values.get(key, ()))
        if value in given:
            return (0, given.index(value))
        return (1, value) if isinstance(value, int | float) else (2, str(value))

    points = sorted({tuple(r.get(k) for k in keys) for r in rows},
                    key=lambda p: tuple(order(k, v) for k, v in zip(keys, p, strict=True)))  # fmt: skip
    out = []
    for point in points:
        here = [r for r in rows if tuple(r.get(k) for k in keys) == point]
        for arm in arms:
            done = [r for r in here if arm_of(r) == arm and _ok(r)]
            err = describe([r.get("mean_formation_error") for r in done])
            n = len(done)
            out.append({
                **dict(zip(keys, point, strict=True)), "arm": arm, "completed": n,
                "success_rate": sum(bool(r.get("success")) for r in done) / n if n else None,
                **{f"{c}_rate": sum(flag(r, c) for r in done) / n if n else None
                   for c in SWEEP_FAILURES},
                "mean_formation_error_mean": err["mean"],
                "mean_formation_error_median": err["median"],
            })  # fmt: skip
    return out
