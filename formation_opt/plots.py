"""Figures of a run, after the paper's Figs. 7, 8a–c and 9a–b, plus an animation.

Every function takes results, draws on a new figure and saves it atomically; none calls
``plt.show()``. The Agg backend is used, so no display is needed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon

from formation_opt.outputs import atomic_save
from formation_opt.simulator import SimResult

DPI = 110
LEADER_COLOUR = "tab:blue"
FOLLOWER_COLOUR = "tab:orange"


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    plt.close(fig)
    return path


def _obstacles(ax: plt.Axes, result: SimResult) -> None:
    for ob in result.scenario.obstacles:
        ax.add_patch(Circle(ob.center, ob.radius, color="tab:red", alpha=0.55, lw=0))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)


def _endpoints(ax: plt.Axes, result: SimResult) -> None:
    m = result.scenario.mission
    ax.plot(*m.start, marker="*", ms=14, color="tab:blue", ls="none", label="start")
    ax.plot(*m.goal, marker="o", ms=9, color="tab:green", ls="none", label="goal")


def _map_figsize(result: SimResult, width: float = 7.0) -> tuple[float, float]:
    """A figure size that fits the scene's aspect ratio (equal axes, little white space)."""
    pts = [result.positions.reshape(-1, 2), result.path.points]
    for ob in result.scenario.obstacles:
        pts.append(np.array(ob.center) + ob.radius * np.array([[-1, -1], [1, 1]]))
    allp = np.vstack(pts)
    span = np.ptp(allp, axis=0) + 4.0
    height = float(np.clip(width * span[1] / span[0], 3.0, 1.1 * width)) + 0.9
    return width, height


def _hull_order(points: np.ndarray) -> np.ndarray:
    centre = points.mean(axis=0)
    return points[np.argsort(np.arctan2(*(points - centre).T[::-1]))]


def plot_path(result: SimResult, path: Path) -> Path:
    """Fig. 7: obstacles, start, goal and the APF path of the centroid."""
    fig, ax = plt.subplots(figsize=_map_figsize(result, 6.4))
    _obstacles(ax, result)
    pts = result.path.points
    ax.plot(pts[:, 0], pts[:, 1], "k-", lw=1.4, label=f"APF path ({result.path.length:.1f} m)")
    _endpoints(ax, result)
    ax.set_title(f"{result.scenario.name}: obstacle-avoidance path (Fig. 7)")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_trajectories(result: SimResult, path: Path, snapshots: int = 9) -> Path:
    """Fig. 8a: every robot's trajectory with formation snapshots."""
    fig, ax = plt.subplots(figsize=_map_figsize(result))
    _obstacles(ax, result)
    nl = result.scenario.n_leaders
    pos = result.positions
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 0], pos[:, i, 1], lw=0.8,
                color=LEADER_COLOUR if i < nl else FOLLOWER_COLOUR, alpha=0.8)  # fmt: skip
    for k in np.linspace(0, len(result.t) - 1, snapshots).astype(int):
        p = pos[k]
        ax.add_patch(Polygon(_hull_order(p), closed=True, fill=False, ec="0.35", lw=0.7))
        ax.plot(p[:nl, 0], p[:nl, 1], "o", ms=3.5, color=LEADER_COLOUR)
        ax.plot(p[nl:, 0], p[nl:, 1], "s", ms=3, color=FOLLOWER_COLOUR)
        ax.annotate(f"{result.t[k]:.0f} s", p.max(axis=0), fontsize=7, color="0.3")
    _endpoints(ax, result)
    ax.plot([], [], color=LEADER_COLOUR, label="leaders")
    ax.plot([], [], color=FOLLOWER_COLOUR, label="followers")
    ax.set_title(f"{result.scenario.name} / {result.controller}: trajectories (Fig. 8a)")
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    return _save(fig, path)


def plot_formation_error(result: SimResult, path: Path) -> Path:
    """Fig. 8b: formation error over time (log scale), settle time marked."""
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.semilogy(result.t, np.maximum(result.formation_error, 1e-12), color="tab:purple")
    settle = result.scenario.metrics.settle_time
    ax.axvline(settle, color="0.5", ls="--", lw=0.8, label=f"settle time {settle:g} s")
    m = result.t >= settle
    if m.any():
        mean = result.formation_error[m].mean()
        ax.axhline(mean, color="tab:green", lw=0.8, label=f"mean after settle {mean:.3g} m")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("formation error (m)")
    ax.set_title(f"{result.controller}: formation error, mean over followers ‖δp_f‖ (Fig. 8b)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_obstacle_distance(result: SimResult, path: Path) -> Path:
    """Fig. 8c: nearest robot–obstacle clearance over time."""
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.plot(result.t, result.min_clearance, color="tab:red", label="min clearance (robot edge)")
    ax.axhline(0.0, color="k", lw=0.8, label="contact")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("clearance (m)")
    finite = np.isfinite(result.min_clearance)
    if finite.any():
        ax.set_ylim(min(-0.5, result.min_clearance[finite].min() - 0.5), None)
    ax.set_title(f"{result.controller}: distance to the nearest obstacle (Fig. 8c)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_rotation(result: SimResult, path: Path) -> Path:
    """Fig. 9a: formation rotation angle θ over time."""
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.plot(result.t, np.degrees(np.unwrap(result.theta)), color="tab:blue")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("θ (deg)")
    ax.set_title(f"{result.controller}: formation rotation angle (Fig. 9a)")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def centroid_obstacle_distance(result: SimResult) -> np.ndarray:
    """``(K,)`` distance from the leader centroid to the nearest obstacle edge (m)."""
    centres, radii = result.scenario.obstacle_arrays()
    centroid = result.positions[:, : result.scenario.n_leaders].mean(axis=1)
    if not len(radii):
        return np.full(len(result.t), np.inf)
    from formation_opt.obstacles import Obstacles, min_clearance_kernel

    circles = Obstacles.from_arrays(centres, radii)  # one sample at a time: no (K, M) array
    c0, r0 = np.ascontiguousarray(circles.centres), np.ascontiguousarray(circles.radii)
    pv, ps = circles.poly_vertices, circles.poly_start
    return np.array([min_clearance_kernel(c[None], c0, r0, pv, ps, 0.0) for c in centroid])


def plot_scale(result: SimResult, path: Path) -> Path:
    """Fig. 9b: scale (%) with the centroid's nearest-obstacle distance and k_dmax."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(result.t, 100 * result.s_par, color="tab:green", label="s_par (%)")
    if not np.allclose(result.s_par, result.s_perp):
        ax.plot(result.t, 100 * result.s_perp, color="tab:olive", ls="--", label="s_perp (%)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("scale (%)")
    ax.set_ylim(0, 110)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(result.t, centroid_obstacle_distance(result), color="tab:gray", lw=0.9,
             label="centroid to nearest obstacle (m)")  # fmt: skip
    ax2.axhline(result.scenario.k_dmax, color="tab:gray", ls=":", lw=0.9,
                label=f"k_dmax = {result.scenario.k_dmax:.2f} m")  # fmt: skip
    ax2.set_ylabel("distance (m)")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="lower left")
    ax.set_title(f"{result.controller}: scaling coefficient (Fig. 9b)")
    return _save(fig, path)


def write_run_figures(result: SimResult, out_dir: Path) -> list[Path]:
    """All run figures into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    return [
        plot_path(result, out_dir / "fig7_path.png"),
        plot_trajectories(result, out_dir / "fig8a_trajectories.png"),
        plot_formation_error(result, out_dir / "fig8b_formation_error.png"),
        plot_obstacle_distance(result, out_dir / "fig8c_obstacle_distance.png"),
        plot_rotation(result, out_dir / "fig9a_rotation.png"),
        plot_scale(result, out_dir / "fig9b_scale.png"),
    ]


def plot_comparison(results: Sequence[SimResult], path: Path) -> Path:
    """Side by side: trajectories, scale and clearance of several runs of one scenario."""
    n = len(results)
    fig, axes = plt.subplots(2, n, figsize=(5.6 * n, 8.4), squeeze=False,
                             gridspec_kw={"height_ratios": [2.2, 1]})  # fmt: skip
    for col, result in enumerate(results):
        ax = axes[0, col]
        _obstacles(ax, result)
        nl = result.scenario.n_leaders
        for i in range(result.positions.shape[1]):
            ax.plot(*result.positions[:, i].T, lw=0.7,
                    color=LEADER_COLOUR if i < nl else FOLLOWER_COLOUR)  # fmt: skip
        for k in np.linspace(0, len(result.t) - 1, 9).astype(int):
            ax.add_patch(Polygon(_hull_order(result.positions[k]), fill=False, ec="0.3", lw=0.6))
        _endpoints(ax, result)
        ax.set_title(f"{result.controller}")
        ax = axes[1, col]
        ax.plot(result.t, result.s_par, label="s_par")
        ax.plot(result.t, result.s_perp, ls="--", label="s_perp")
        ax.plot(result.t, np.clip(result.min_clearance, -1, 20) / 20, color="tab:red", lw=0.8,
                label="min clearance / 20 m")  # fmt: skip
        ax.set_ylim(-0.1, 1.1)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{results[0].scenario.name}: " + " vs ".join(r.controller for r in results))
    return _save(fig, path)


def write_animation(result: SimResult, path: Path, frames: int = 120, fps: int = 12) -> Path:
    """An animated GIF (Pillow) of the formation moving along its path."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    nl = result.scenario.n_leaders
    pos = result.positions
    lo, hi = pos.reshape(-1, 2).min(axis=0) - 5, pos.reshape(-1, 2).max(axis=0) + 5
    span = hi - lo
    fig, ax = plt.subplots(figsize=(6.0, float(np.clip(6.0 * span[1] / span[0], 2.0, 6.6)) + 0.8))
    _obstacles(ax, result)
    ax.set_aspect("equal", adjustable="box")  # fixed limits below: keep them, shape the box
    ax.plot(*result.path.points.T, "k-", lw=0.6, alpha=0.5)
    _endpoints(ax, result)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    (leaders,) = ax.plot([], [], "o", color=LEADER_COLOUR, ms=5)
    (followers,) = ax.plot([], [], "s", color=FOLLOWER_COLOUR, ms=4)
    hull = ax.add_patch(Polygon(np.zeros((3, 2)), fill=False, ec="0.3", lw=0.8))
    label = ax.set_title("")
    idx = np.linspace(0, len(result.t) - 1, frames).astype(int)

    def draw(k: int):
        p = pos[idx[k]]
        leaders.set_data(p[:nl, 0], p[:nl, 1])
        followers.set_data(p[nl:, 0], p[nl:, 1])
        hull.set_xy(_hull_order(p))
        label.set_text(f"{result.controller}  t = {result.t[idx[k]]:.1f} s")
        return leaders, followers, hull, label

    fig.tight_layout()
    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    atomic_save(path, lambda tmp: anim.save(tmp, writer=PillowWriter(fps=fps)))
    plt.close(fig)
    return path
