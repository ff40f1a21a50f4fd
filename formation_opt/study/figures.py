"""Study figures: metric distributions per controller, outcome rates, paired scatter
plots (one point per scenario) and success rate by obstacle density. Each is saved
atomically as PNG; none is shown."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from formation_opt.outputs import atomic_save
from formation_opt.study.summary import (
    PAIRED_METRICS,
    compare,
    paired_values,
    success_by_density,
    wilson_interval,
)

DPI = 110
DIST_METRICS = (
    ("min_clearance", "min clearance (m)"),
    ("mean_formation_error", "mean formation error (m)"),
    ("time_to_goal", "time to goal (s)"),
    ("path_length", "path length (m)"),
    ("mean_deformation", "mean deformation"),
    ("solve_time_ms_median", "median solve time (ms)"),
)
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    plt.close(fig)
    return path


def _values(rows: Sequence[Mapping[str, Any]], controller: str, metric: str) -> np.ndarray:
    x = [r.get(metric) for r in rows if r["controller"] == controller and not r.get("error")]
    arr = np.array([float(v) for v in x if isinstance(v, int | float) and v is not None])
    return arr[np.isfinite(arr)] if arr.size else arr


def distributions(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                  path: Path) -> Path:  # fmt: skip
    """Box plots (with the runs as dots) of the main metrics, one box per controller."""
    metrics = [(m, lab) for m, lab in DIST_METRICS
               if any(_values(rows, c, m).size for c in controllers)]  # fmt: skip
    ncol = 3
    nrow = max(1, -(-len(metrics) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False)
    rng = np.random.default_rng(0)
    for ax, (metric, label) in zip(axes.flat, metrics, strict=False):
        data = [_values(rows, c, metric) for c in controllers]
        ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=False)
        for k, d in enumerate(data):
            ax.scatter(k + 1 + rng.uniform(-0.15, 0.15, d.size), d, s=8, alpha=0.5,
                       color=COLOURS[k % len(COLOURS)], zorder=3)  # fmt: skip
        ax.set_xticks(range(1, len(controllers) + 1),
                      [f"{c}\n(n={d.size})" for c, d in zip(controllers, data, strict=True)])  # fmt: skip
        ax.set_title(label)
        ax.grid(alpha=0.3, axis="y")
        if metric == "min_clearance":
            ax.axhline(0.0, color="tab:red", lw=1, ls="--", label="collision")
            ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(metrics) :]:
        ax.set_visible(False)
    fig.suptitle("Metric distributions per controller (completed runs)")
    return _save(fig, path)


def rates(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], path: Path) -> Path:
    """Success / collision / blocked / goal-reached rates per controller, with Wilson
    95 % intervals."""
    flags = ("success", "reached_goal", "collision", "blocked")
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    width = 0.8 / max(len(controllers), 1)
    for k, c in enumerate(controllers):
        done = [r for r in rows if r["controller"] == c and not r.get("error")]
        n = len(done)
        vals, lo, hi = [], [], []
        for f in flags:
            hits = sum(bool(r.get(f)) for r in done)
            p = hits / n if n else np.nan
            ci = wilson_interval(hits, n) or (np.nan, np.nan)
            vals.append(p)
            lo.append(max(0.0, p - ci[0]) if n else 0.0)
            hi.append(max(0.0, ci[1] - p) if n else 0.0)
        x = np.arange(len(flags)) + (k - (len(controllers) - 1) / 2) * width
        ax.bar(x, vals, width, yerr=[lo, hi], capsize=3, label=f"{c} (n={n})",
               color=COLOURS[k % len(COLOURS)])  # fmt: skip
    ax.set_xticks(range(len(flags)), ["success", "goal reached", "collision", "blocked"])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    ax.set_title("Outcome rates (95 % Wilson intervals)")
    return _save(fig, path)


def paired_scatter(rows: Sequence[Mapping[str, Any]], baseline: str, other: str,
                   path: Path) -> Path:  # fmt: skip
    """One panel per continuous metric: baseline value (x) vs other (y) per scenario,
    coloured by obstacle density, with the diagonal and the Wilcoxon p-value."""
    metrics = [m for m, (kind, _) in PAIRED_METRICS.items() if kind == "continuous"]
    density = {r["scenario"]: r.get("obstacle_density") for r in rows}
    ncol = 3
    nrow = -(-len(metrics) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 4.0 * nrow), squeeze=False,
                             layout="constrained")  # fmt: skip
    sc_handle = None
    for ax, metric in zip(axes.flat, metrics, strict=False):
        names, a, b = paired_values(rows, baseline, other, metric)
        if a.size:
            col = [density.get(n) or 0.0 for n in names]
            sc_handle = ax.scatter(a, b, c=col, cmap="viridis", s=14, alpha=0.8)
            lo, hi = float(min(a.min(), b.min())), float(max(a.max(), b.max()))
            pad = 0.05 * (hi - lo or 1.0)
            ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], color="grey", lw=1, ls="--")
        res = compare(rows, baseline, other, metric)
        p = res["p_value"]
        ax.set_title(f"{metric}\nn={a.size}, p={'–' if p is None else f'{p:.2g}'}, "
                     f"better: {res['better']}", fontsize=9)  # fmt: skip
        ax.set_xlabel(baseline)
        ax.set_ylabel(other)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(metrics) :]:
        ax.set_visible(False)
    if sc_handle is not None:
        fig.colorbar(sc_handle, ax=axes.ravel().tolist(), shrink=0.6, label="obstacle density")
    fig.suptitle(f"Paired per-scenario comparison: {other} vs {baseline}")
    atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    plt.close(fig)
    return path


def density_plot(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                 path: Path) -> Path:  # fmt: skip
    """Success rate by obstacle-density bin, one line per controller."""
    n_sc = len({r["scenario"] for r in rows})
    n_bins = 5 if n_sc >= 50 else 3 if n_sc >= 6 else 1
    bins = success_by_density(rows, controllers, n_bins)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    mids = [(b["density_low"] + b["density_high"]) / 2 for b in bins]
    for k, c in enumerate(controllers):
        ys = [np.nan if b[f"{c}_success_rate"] is None else b[f"{c}_success_rate"] for b in bins]
        ax.plot(mids, ys, "o-", color=COLOURS[k % len(COLOURS)], label=c)
        for x, y, b in zip(mids, ys, bins, strict=True):
            if np.isfinite(y):
                ax.annotate(f"n={b[f'{c}_n']}", (x, y), textcoords="offset points",
                            xytext=(0, 6 + 10 * k), fontsize=7, ha="center")  # fmt: skip
    for b in bins:
        ax.axvspan(b["density_low"], b["density_high"], alpha=0.05, color="grey")
    ax.set_xlabel("obstacle density (area fraction of the mission box)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.15)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Success by obstacle density (quantile bins)")
    return _save(fig, path)


def write_figures(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                  out_dir: Path) -> list[Path]:  # fmt: skip
    """Every study figure into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    files = [distributions(rows, controllers, out_dir / "distributions.png"),
             rates(rows, controllers, out_dir / "rates.png")]  # fmt: skip
    for other in controllers[1:]:
        files.append(paired_scatter(rows, controllers[0], other,
                                    out_dir / f"paired_{other}_vs_{controllers[0]}.png"))  # fmt: skip
    files.append(density_plot(rows, controllers, out_dir / "success_by_density.png"))
    return files
