"""Study figures: metric distributions per arm, outcome rates, paired scatter plots (one
point per unit) against the reference arm, success rate by obstacle density and, in a
sweep, heat maps of success and formation error over the swept values. Each is saved
atomically as PNG; none is shown. No figure shows a wall-clock number, so re-running a
study redraws the same figures."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from formation_opt.core.atomic_files import atomic_save
from formation_opt.study.summary import (
    PAIRED_METRICS,
    arm_of,
    comparisons,
    flag,
    paired_values,
    success_by_density,
    sweep_summary,
    wilson_interval,
)

DPI = 110
DIST_METRICS = (
    ("min_clearance", "min clearance (m)"),
    ("mean_formation_error", "mean formation error (m)"),
    ("time_to_goal", "time to goal (s)"),
    ("path_length", "path length (m)"),
    ("mean_deformation", "mean deformation"),
    ("control_effort", "control effort (m²/s³)"),
    ("jerk_rms", "jerk RMS (m/s³)"),
)
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:gray", "tab:olive", "tab:cyan")  # fmt: skip
LOG_METRICS = frozenset({"control_effort", "jerk_rms"})
"""Metrics spanning decades between arms: drawn on a log axis."""


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    plt.close(fig)
    return path


def _arm_ticks(ax: plt.Axes, labels: Sequence[str]) -> None:
    """One tick per arm at 1, 2, ...; past two arms the labels slant, each ending at its
    tick, so that long arm names never run into each other."""
    slant = len(labels) > 2
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8, rotation=30 if slant else 0,
                  ha="right" if slant else "center", rotation_mode="anchor")  # fmt: skip


def _log_axis(ax: plt.Axes, which: str, values: np.ndarray) -> None:
    """Axis ``which`` (``"x"`` or ``"y"``) of ``ax`` on a log scale, labelled with plain
    numbers at each power of ten — and at 2 and 5 times it when ``values`` span under
    two decades — and minor ticks unlabelled: never overlapping labels."""
    from matplotlib.ticker import LogLocator, NullFormatter

    getattr(ax, f"set_{which}scale")("log")
    axis = ax.yaxis if which == "y" else ax.xaxis
    values = values[np.isfinite(values) & (values > 0)]
    decades = np.log10(values.max() / values.min()) if values.size else 0.0
    subs = (1.0, 2.0, 5.0) if decades < 2.0 else (1.0,)
    axis.set_major_locator(LogLocator(base=10.0, subs=subs, numticks=12))
    axis.set_major_formatter(_LOG_TICK_FORMAT)
    axis.set_minor_formatter(NullFormatter())


def _log_tick_text(value: float, _pos: int) -> str:
    """A log axis's tick label: ``%g`` (2, 50, 2000, 1e+04)."""
    return f"{value:g}"


_LOG_TICK_FORMAT = matplotlib.ticker.FuncFormatter(_log_tick_text)


def _values(rows: Sequence[Mapping[str, Any]], controller: str, metric: str) -> np.ndarray:
    x = [r.get(metric) for r in rows if arm_of(r) == controller and not r.get("error")]
    arr = np.array([float(v) for v in x if isinstance(v, int | float) and v is not None])
    return arr[np.isfinite(arr)] if arr.size else arr


def distributions(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                  path: Path) -> Path:  # fmt: skip
    """Box plots (with the runs as dots) of the main metrics, one box per arm."""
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
        _arm_ticks(ax, [f"{c} (n={d.size})" for c, d in zip(controllers, data, strict=True)])
        if metric in LOG_METRICS and all(d.size == 0 or d.min() > 0 for d in data):
            _log_axis(ax, "y", np.concatenate(data))
        ax.set_title(label)
        ax.grid(alpha=0.3, axis="y")
        if metric == "min_clearance":
            ax.axhline(0.0, color="tab:red", lw=1, ls="--", label="collision")
            ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(metrics) :]:
        ax.set_visible(False)
    fig.suptitle("Metric distributions per arm (completed runs)")
    return _save(fig, path)


OUTCOMES: tuple[tuple[str, Callable[[Mapping[str, Any]], bool]], ...] = (
    ("success", lambda r: flag(r, "success")),
    ("goal reached", lambda r: flag(r, "reached_goal")),
    ("obstacle\ncollision", lambda r: flag(r, "collision")),
    ("robot\ncontact", lambda r: flag(r, "robot_contact")),
    ("blocked", lambda r: flag(r, "blocked")),
    ("out of time\n(stalled, timeout)", lambda r: flag(r, "stalled") or flag(r, "timeout")),
)
"""The bars of :func:`rates`: a label and the test of a row."""


def rates(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], path: Path) -> Path:
    """The rates of success, goal reached and each way to fail (:data:`OUTCOMES`) per
    arm, with Wilson 95 % intervals."""
    flags = [test for _, test in OUTCOMES]
    fig, ax = plt.subplots(figsize=(7.5 + 0.6 * max(0, len(controllers) - 2), 3.8))
    width = 0.8 / max(len(controllers), 1)
    for k, c in enumerate(controllers):
        done = [r for r in rows if arm_of(r) == c and not r.get("error")]
        n = len(done)
        vals, lo, hi = [], [], []
        for test in flags:
            hits = sum(test(r) for r in done)
            p = hits / n if n else np.nan
            ci = wilson_interval(hits, n) or (np.nan, np.nan)
            vals.append(p)
            lo.append(max(0.0, p - ci[0]) if n else 0.0)
            hi.append(max(0.0, ci[1] - p) if n else 0.0)
        x = np.arange(len(flags)) + (k - (len(controllers) - 1) / 2) * width
        ax.bar(x, vals, width, yerr=[lo, hi], capsize=3, label=f"{c} (n={n})",
               color=COLOURS[k % len(COLOURS)])  # fmt: skip
    ax.set_xticks(range(len(flags)), [label for label, _ in OUTCOMES])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Outcome rates (95 % Wilson intervals)")
    return _save(fig, path)


def paired_scatter(rows: Sequence[Mapping[str, Any]], baseline: str, other: str,
                   path: Path, comps: Sequence[Mapping[str, Any]] | None = None) -> Path:  # fmt: skip
    """One panel per continuous metric: reference value (x) vs other (y) per unit,
    coloured by obstacle density, with the diagonal and the test's (Holm-adjusted) p-value
    from ``comps`` (default: :func:`~formation_opt.study.summary.comparisons` of the two)."""
    comps = comps if comps is not None else comparisons(rows, [baseline, other])
    by_metric = {c["metric"]: c for c in comps if c["baseline"] == baseline and c["other"] == other}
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
        res = by_metric[metric]
        p = res["p_holm"]
        test = "not tested (cannot differ)" if res["test"] == "not run" else (
            f"Holm p={'–' if p is None else f'{p:.2g}'}, better: {res['better']}")  # fmt: skip
        if metric in LOG_METRICS and a.size and min(a.min(), b.min()) > 0:
            _log_axis(ax, "x", np.concatenate([a, b]))
            _log_axis(ax, "y", np.concatenate([a, b]))
        ax.set_title(f"{metric}\nn={a.size}, {test}", fontsize=9)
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
    """Success rate by obstacle-density bin, one line per arm."""
    n_sc = len({r["scenario"] for r in rows})
    n_bins = 5 if n_sc >= 50 else 3 if n_sc >= 6 else 1
    bins = success_by_density(rows, controllers, n_bins)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    mids = np.array([(b["density_low"] + b["density_high"]) / 2 for b in bins])
    width = min((b["density_high"] - b["density_low"]) for b in bins) if bins else 0.0
    markers = "osD^vP*X"
    for k, c in enumerate(controllers):
        ys = [np.nan if b[f"{c}_success_rate"] is None else b[f"{c}_success_rate"] for b in bins]
        shift = (k - (len(controllers) - 1) / 2) * 0.04 * width  # coincident lines stay visible
        ax.plot(mids + shift, ys, "-", marker=markers[k % len(markers)], ms=5, alpha=0.85,
                color=COLOURS[k % len(COLOURS)], label=c)  # fmt: skip
    for b in bins:
        ax.axvspan(b["density_low"], b["density_high"], alpha=0.05, color="grey")
    counts = [{b[f"{c}_n"] for c in controllers} for b in bins]
    ax.set_xticks(mids, [f"{m:.3f}\n(n={'/'.join(map(str, sorted(n)))})"
                         for m, n in zip(mids, counts, strict=True)], fontsize=8)  # fmt: skip
    ax.set_xlabel("obstacle density (area fraction of the mission box); n runs per arm")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Success by obstacle density (quantile bins)")
    return _save(fig, path)


HEAT_METRICS = (
    ("success_rate", "success rate", "RdYlGn", "{:.0%}"),
    ("mean_formation_error_mean", "mean formation error (m)", "viridis_r", "{:.3g}"),
)


def _value_text(value: Any) -> str:
    return (
        f"{value:g}"
        if isinstance(value, int | float) and not isinstance(value, bool)
        else str(value)
    )


def sweep_heatmaps(rows: Sequence[Mapping[str, Any]], arms: Sequence[str],
                   keys: Sequence[str], out_dir: Path,
                   values: Mapping[str, Sequence[Any]] | None = None) -> list[Path]:  # fmt: skip
    """Heat maps of success and formation error over the swept values, one panel per
    arm: the first swept key on x, the second (if any) on y; one figure per metric and per
    combination of any further keys (``sweep_<metric>[_<k>=<v>...].png``)."""
    if not keys:
        return []
    table = sweep_summary(rows, arms, keys, values)
    xs = list(dict.fromkeys(e[keys[0]] for e in table))
    ys = list(dict.fromkeys(e[keys[1]] for e in table)) if len(keys) > 1 else [None]
    rest = keys[2:]
    combos = list(dict.fromkeys(tuple(e[k] for k in rest) for e in table))
    files = []
    for metric, label, cmap, fmt in HEAT_METRICS:
        for combo in combos:
            sel = [e for e in table if tuple(e[k] for k in rest) == combo]
            grids = {}
            for arm in arms:
                g = np.full((len(ys), len(xs)), np.nan)
                for e in sel:
                    if e["arm"] == arm and e[metric] is not None:
                        y = ys.index(e[keys[1]]) if len(keys) > 1 else 0
                        g[y, xs.index(e[keys[0]])] = e[metric]
                grids[arm] = g
            values = np.concatenate([g.ravel() for g in grids.values()])
            finite = values[np.isfinite(values)]
            vmin, vmax = (0.0, 1.0) if metric == "success_rate" else (
                (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))  # fmt: skip
            n = len(arms)
            fig, axes = plt.subplots(1, n, figsize=(0.9 + 1.0 * len(xs) * n + 1.2 * n,
                                                    1.4 + 0.75 * len(ys)),
                                     squeeze=False, layout="constrained")  # fmt: skip
            im = None
            for ax, arm in zip(axes[0], arms, strict=True):
                g = grids[arm]
                im = ax.imshow(g, cmap=cmap, vmin=vmin, vmax=vmax or 1.0, origin="lower",
                               aspect="auto")  # fmt: skip
                for (iy, ix), v in np.ndenumerate(g):
                    if np.isfinite(v):
                        ax.text(ix, iy, fmt.format(v), ha="center", va="center", fontsize=8,
                                color="black", bbox={"fc": "white", "alpha": 0.6, "lw": 0,
                                                     "pad": 1})  # fmt: skip
                ax.set_xticks(range(len(xs)), [_value_text(x) for x in xs])
                ax.set_xlabel(keys[0])
                if len(keys) > 1:
                    ax.set_yticks(range(len(ys)), [_value_text(y) for y in ys])
                    ax.set_ylabel(keys[1])
                else:
                    ax.set_yticks([])
                ax.set_title(arm, fontsize=10)
            if im is not None:
                fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.9, label=label)
            extra = ", ".join(f"{k} = {_value_text(v)}" for k, v in zip(rest, combo, strict=True))
            fig.suptitle(f"{label} per arm over the sweep" + (f" ({extra})" if extra else ""))
            suffix = "".join(f"_{k}={_value_text(v)}" for k, v in zip(rest, combo, strict=True))
            name = "success" if metric == "success_rate" else "formation_error"
            path = Path(out_dir) / f"sweep_{name}{suffix}.png"
            atomic_save(path, lambda tmp, f=fig: f.savefig(tmp, dpi=DPI, format="png"))
            plt.close(fig)
            files.append(path)
    return files


def write_figures(rows: Sequence[Mapping[str, Any]], arms: Sequence[str], out_dir: Path,
                  comps: Sequence[Mapping[str, Any]] | None = None,
                  sweep: Sequence[str] = (),
                  values: Mapping[str, Sequence[Any]] | None = None) -> list[Path]:  # fmt: skip
    """Every study figure into ``out_dir``; returns the paths. ``comps`` are the study's
    comparisons (for the p-values in the paired plots); ``sweep`` the swept keys and
    ``values`` the order of their values."""
    out_dir = Path(out_dir)
    comps = comps if comps is not None else comparisons(rows, arms)
    files = [distributions(rows, arms, out_dir / "distributions.png"),
             rates(rows, arms, out_dir / "rates.png")]  # fmt: skip
    for other in arms[1:]:
        files.append(paired_scatter(rows, arms[0], other,
                                    out_dir / f"paired_{other}_vs_{arms[0]}.png", comps))  # fmt: skip
    files.append(density_plot(rows, arms, out_dir / "success_by_density.png"))
    files += sweep_heatmaps(rows, arms, sweep, out_dir, values)
    return files
