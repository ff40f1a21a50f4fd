"""Figures of the stability report. Every function draws into a new figure, saves it to
``path`` atomically (temporary name in the same folder, then :func:`os.replace`) and
closes it; nothing is shown."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from analysis.regions import GainRegion
from analysis.stability import StabilityAnalysis
from formation_opt.core.atomic_files import atomic_save

#: One colour and marker per loop, fixed so every figure agrees.
STYLE = {
    "follower_exact": ("tab:blue", "o"),
    "follower_delayed": ("tab:orange", "s"),
    "follower_no_feedforward_without_D": ("tab:red", "^"),
    "follower_no_feedforward_with_D": ("tab:green", "v"),
    "leader": ("tab:purple", "D"),
}
#: Step-response lines are drawn with at most about this many points each.
MAX_LINE_POINTS = 600
LABEL = {
    "follower_exact": "follower, exact",
    "follower_delayed": "follower, delayed",
    "follower_no_feedforward_without_D": "follower, no feedforward, D = I",
    "follower_no_feedforward_with_D": "follower, no feedforward, with D",
    "leader": "leader tracking",
}


def save(fig: plt.Figure, path: Path) -> Path:
    """Save ``fig`` to ``path`` atomically and close it."""
    atomic_save(
        Path(path), lambda tmp: fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    )
    plt.close(fig)
    return Path(path)


def plot_pole_maps(analysis: StabilityAnalysis, path: Path) -> Path:
    """Poles of every loop: s-plane, z-plane, and the z-plane near z = 1."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.6), layout="constrained")
    dt = analysis.scenario.control.dt
    for ax in axes[1:]:
        th = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(th), np.sin(th), color="0.5", lw=0.8)
    sizes = {name: 140 - 25 * k for k, name in enumerate(STYLE)}
    for lp in analysis.loops:
        colour, marker = STYLE[lp.name]
        kw = {"s": sizes[lp.name], "facecolors": "none", "edgecolors": colour,
              "marker": marker, "linewidths": 1.4}  # fmt: skip
        if lp.time == "continuous":
            axes[0].scatter(lp.poles.real, lp.poles.imag, label=LABEL[lp.name], **kw)
        else:
            axes[1].scatter(lp.poles.real, lp.poles.imag, **kw)
            axes[2].scatter(lp.poles.real, lp.poles.imag, **kw)
    axes[0].axvline(0, color="k", lw=0.8)
    cont = [p for lp in analysis.loops if lp.time == "continuous" for p in lp.poles]
    if cont:
        re_span = max(1.0, max(abs(p.real) for p in cont))
        im_span = max(abs(p.imag) for p in cont)
        if im_span < 0.3 * re_span:  # real poles: show them on a readable scale
            axes[0].set_ylim(-0.3 * re_span, 0.3 * re_span)
    axes[0].set(title="continuous time (s-plane)", xlabel="Re λ (1/s)", ylabel="Im λ (1/s)")
    axes[1].set(title=f"discrete time, dt = {dt:g} s (z-plane)", xlabel="Re z", ylabel="Im z",
                aspect="equal")  # fmt: skip
    near = [p for lp in analysis.loops if lp.time == "discrete" for p in lp.poles
            if abs(p - 1) < 0.5]  # fmt: skip
    span = max(0.02, 1.3 * max((abs(p - 1) for p in near), default=0.1))
    axes[2].set(xlim=(1 - span, 1 + 0.25 * span), ylim=(-0.6 * span, 0.6 * span),
                title="z-plane, zoom near z = 1", xlabel="Re z", ylabel="Im z")  # fmt: skip
    for ax in axes:
        ax.grid(alpha=0.3)
    # the legend below the panels (never over a pole), one entry per loop
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=5,
               fontsize=8, frameon=False)  # fmt: skip
    fig.suptitle("Closed-loop poles (one coordinate; each occurs twice in the plane)")
    return save(fig, path)


def plot_step_responses(analysis: StabilityAnalysis, path: Path) -> Path:
    """Step response of each loop, continuous and discrete: followers pushed by 1 m/s²
    each (output δp, m), leaders' targets stepped by 1 m (output p_l, m); the responses
    the settling times were read from, over three settling times."""
    names = list(dict.fromkeys(lp.name for lp in analysis.loops))
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        colour, _ = STYLE[name]
        horizon = None
        for lp in (analysis.loop(name, "continuous"), analysis.loop(name, "discrete")):
            if not lp.stable or lp.step is None:
                ax.text(0.5, 0.5 if lp.time == "continuous" else 0.4, f"{lp.time}: unstable",
                        transform=ax.transAxes, ha="center", color="crimson")  # fmt: skip
                continue
            t, y = lp.step
            if horizon is None:
                horizon = max(3.0 * (lp.settling_time_s or 1.0), 1.0)
            keep = np.flatnonzero(t <= horizon)
            keep = keep[:: max(1, len(keep) // MAX_LINE_POINTS)]
            lines = _distinct_rows(y[:, keep])
            ax.add_collection(LineCollection(
                [np.column_stack([t[keep], row]) for row in lines],
                colors=colour if lp.time == "continuous" else "k", lw=1.0, alpha=0.8,
                linestyles="-" if lp.time == "continuous" else "--", label=lp.time,
            ))  # fmt: skip
            ax.autoscale_view()
        ax.set(title=LABEL[name], xlabel="t (s)",
               ylabel="p_l (m)" if name == "leader" else "δp (m)")  # fmt: skip
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle("Step responses: every follower pushed by 1 m/s² (δp), every leader "
                 "target stepped by 1 m (p_l); one line per robot (coinciding lines once)")  # fmt: skip
    fig.tight_layout()
    return save(fig, path)


def _distinct_rows(y: np.ndarray, rel_tol: float = 1e-6) -> np.ndarray:
    """The rows of ``y`` that differ (robots whose responses coincide are drawn once)."""
    scale = max(float(np.abs(y).max(initial=0.0)), 1e-300)
    _, first = np.unique(np.round(y / (rel_tol * scale)), axis=0, return_index=True)
    return y[np.sort(first)]


def plot_gain_regions(
    regions: dict[str, GainRegion], point: tuple[float, float], path: Path, title: str
) -> Path:
    """Stable part of the (k_p, k_v) plane per loop, coloured by the smallest damping
    ratio, with the scenario's gains marked."""
    fig, axes = plt.subplots(1, len(regions), figsize=(4.2 * len(regions), 4), squeeze=False)
    mesh = None
    for ax, (name, reg) in zip(axes[0], regions.items(), strict=True):
        ax.pcolormesh(reg.kp, reg.kv, np.where(reg.stable, np.nan, 1.0), cmap="Greys",
                      vmin=0, vmax=3, shading="nearest")  # fmt: skip
        mesh = ax.pcolormesh(reg.kp, reg.kv, reg.min_damping, cmap="viridis", vmin=0, vmax=1,
                             shading="nearest")  # fmt: skip
        if reg.stable.any() and not reg.stable.all():
            ax.contour(reg.kp, reg.kv, reg.stable.astype(float), levels=[0.5], colors="k",
                       linewidths=1.0)  # fmt: skip
        ax.plot(*point, marker="*", color="crimson", ms=14, mec="k", label="scenario")
        suffix = " (dt → 0 limit)" if name == "follower_delayed" and reg.dt is None else ""
        ax.set(title=f"{LABEL[name]}{suffix}\n{100 * reg.stable_fraction:.0f}% of grid stable",
               xlabel="k_p (1/s²)", ylabel="k_v (1/s)")  # fmt: skip
        ax.legend(fontsize=8, loc="upper right")
    if mesh is not None:
        fig.colorbar(mesh, ax=axes[0].tolist(), label="smallest damping ratio ζ (grey: unstable)")
    fig.suptitle(title, y=1.06)
    return save(fig, path)


def plot_dt_sweep(
    sweep: dict[str, np.ndarray],
    dt_axis: np.ndarray,
    dt: float,
    limits: dict[str, float | None],
    path: Path,
) -> Path:
    """Spectral radius of each discrete loop against the step dt, with the scenario's dt
    and each loop's largest stable step marked."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, rho in sweep.items():
        colour, marker = STYLE[name]
        ax.semilogx(dt_axis, rho, color=colour, label=LABEL[name])
        lim = limits.get(name)
        if lim is not None and dt_axis[0] <= lim <= dt_axis[-1]:
            ax.plot(lim, 1.0, marker=marker, color=colour, ms=8, mec="k")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axvline(dt, color="crimson", ls="--", label=f"scenario dt = {dt:g} s")
    ax.set(xlabel="time step dt (s)", ylabel="spectral radius max |z|",
           ylim=(0, min(3.0, max(1.6, float(np.nanmax([r.min() for r in sweep.values()])) + 1))),
           title="Discrete loops against dt (stable below 1; markers: largest stable dt)")  # fmt: skip
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save(fig, path)


def plot_leader_gain(analysis: StabilityAnalysis, path: Path) -> Path:
    """Largest singular value of the leader acceleration → formation error response of
    each follower loop, continuous (solid) and discrete (dashed): the curves the H∞
    gains were read from."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    zero = []
    for lp in analysis.loops:
        if lp.name == "leader" or lp.leader_accel_to_error is None:
            continue
        if lp.leader_accel_to_error["hinf"] == 0.0:
            zero.append(f"{LABEL[lp.name]} ({lp.time})")
            continue
        if lp.leader_gain_curve is None:
            continue
        colour, _ = STYLE[lp.name]
        ax.loglog(*lp.leader_gain_curve, "-" if lp.dt is None else "--", color=colour,
                  label=f"{LABEL[lp.name]} ({lp.time})")  # fmt: skip
    ax.set(xlabel="ω (rad/s)", ylabel="σ_max (m per m/s², i.e. s²)",
           title="Gain from leader acceleration to formation error")  # fmt: skip
    if zero:
        ax.text(0.02, 0.02, "exactly zero (not drawn):\n" + "\n".join(zero),
                transform=ax.transAxes, fontsize=8, va="bottom")  # fmt: skip
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:  # every gain may be zero or undefined
        ax.legend(fontsize=8, loc="upper right")
    return save(fig, path)
