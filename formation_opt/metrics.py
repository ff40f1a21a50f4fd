"""Run metrics, computed from the logged samples exactly as the contract defines them,
so that a checker recomputing them from the CSVs gets the same numbers.

Memory: every pairwise quantity (robot–obstacle clearance, robot–robot gap) is reduced
one sample at a time by a compiled loop, so computing the metrics of a run of K samples,
N robots and M obstacles needs no more than the run's own O(K·N + M) arrays."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formation_opt.dynamics import min_clearance, min_robot_gap
from formation_opt.simulator import SimResult


def min_clearance_over(
    positions: np.ndarray, centres: np.ndarray, radii: np.ndarray, robot_radius: float
) -> float:
    """min over samples, robots and obstacles of ‖p_i − c_o‖ − R_o − robot_radius (m),
    for positions ``(K, N, 2)``; inf without obstacles. One sample at a time: no
    ``(K, N, M)`` array."""
    if not len(radii):
        return math.inf
    centres = np.ascontiguousarray(centres, dtype=float)
    radii = np.ascontiguousarray(radii, dtype=float)
    return float(
        min(min_clearance(np.ascontiguousarray(p), centres, radii, robot_radius) for p in positions)
    )


def min_gap_over(positions: np.ndarray, robot_radius: float) -> float | None:
    """min over samples and robot pairs i < j of ‖p_i − p_j‖ − 2·robot_radius (m), for
    positions ``(K, N, 2)``; None with one robot. One sample at a time: no ``(K, N², 2)``
    array."""
    if positions.shape[1] < 2:
        return None
    return float(min(min_robot_gap(np.ascontiguousarray(p), robot_radius) for p in positions))


def theta_rate(t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """|dθ/dt| between samples (rad/s) of the unwrapped θ."""
    dt = np.diff(t)
    ok = dt > 0
    return np.abs(np.diff(np.unwrap(theta))[ok] / dt[ok])


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """The ``metrics.json`` dictionary of a run (contract keys first, then extras).

    Definitions: clearance and inter-robot distance over all logged samples;
    formation error = mean over followers of ‖δp_f,i‖, averaged (``mean_formation_error``)
    and maximised (``max_formation_error``) over samples with t ≥ ``metrics.settle_time``;
    ``path_length`` is the distance the leader centroid travelled (the APF path's own
    length is ``apf_path_length``); deformation = 1 − s_par·s_perp (area lost).
    """
    sc = result.scenario
    centres, radii = sc.obstacle_arrays()
    radius = sc.formation.robot_radius
    nl = sc.n_leaders
    t = result.t
    min_clear = min_clearance_over(result.positions, centres, radii, radius)
    min_gap = min_gap_over(result.positions, radius)
    settle = t >= sc.metrics.settle_time
    err = result.formation_error
    centroid = result.positions[:, :nl].mean(axis=1)
    rates = theta_rate(t, result.theta)
    theta_deg = np.degrees(np.unwrap(result.theta))
    deformation = 1.0 - result.s_par * result.s_perp
    goal = np.asarray(sc.mission.goal, dtype=float)
    collision = min_clear < 0
    metrics: dict[str, Any] = {
        "scenario": sc.name,
        "controller": result.controller,
        "reached_goal": bool(result.reached_goal),
        "collision": bool(collision),
        "blocked": bool(result.blocked),
        "success": bool(result.reached_goal and not collision),
        "time_to_goal": result.time_to_goal,
        "min_clearance": _finite(min_clear),
        "min_inter_robot_distance": min_gap,
        "mean_formation_error": float(err[settle].mean()) if settle.any() else None,
        "max_formation_error": float(err[settle].max()) if settle.any() else None,
        "scale_min": float(min(result.s_par.min(), result.s_perp.min())),
        "scale_max": float(max(result.s_par.max(), result.s_perp.max())),
        "theta_min_deg": float(theta_deg.min()),
        "theta_max_deg": float(theta_deg.max()),
        "max_theta_rate": float(rates.max()) if rates.size else 0.0,
        "path_length": float(np.linalg.norm(np.diff(centroid, axis=0), axis=1).sum()),
        "wall_time_s": float(result.wall_time_s),
        # extras
        "diverged": bool(result.diverged),
        "reason": result.reason,
        "follower_law": sc.control.follower_law,
        "t_end": float(t[-1]),
        "steps": int(result.steps),
        "loop_steps_per_s": (
            float(result.steps / result.loop_wall_time_s) if result.loop_wall_time_s > 0 else None
        ),
        # every simulated step, not only the logged samples (they differ with log_every > 1)
        "min_clearance_all_steps": _finite(result.min_clearance_all_steps),
        "collision_all_steps": bool(result.min_clearance_all_steps < 0),
        "min_inter_robot_distance_all_steps": _finite(result.min_robot_gap_all_steps),
        "robot_overlap": bool(result.min_robot_gap_all_steps < 0),
        "final_goal_distance": float(np.linalg.norm(centroid[-1] - goal)),
        "apf_path_length": result.path.length,
        "apf_path_points": len(result.path.points),
        "apf_escapes": result.path.escapes,
        "max_formation_error_all": float(err.max()),
        "mean_deformation": float(deformation.mean()),
        "max_deformation": float(deformation.max()),
        "k_dmax": sc.k_dmax,
    }
    metrics.update(result.controller_stats)
    return metrics


def exit_status(metrics: dict[str, Any]) -> int:
    """The CLI's exit status for a finished run: 0 on success, 1 if the mission failed
    (collision with an obstacle at any simulated step, goal not reached, blocked or
    diverged). Robots overlapping each other is reported (``robot_overlap``) but is not
    a mission failure: the paper's method has no inter-robot avoidance."""
    collided = metrics["collision"] or metrics.get("collision_all_steps", False)
    ok = metrics["reached_goal"] and not collided and not metrics["blocked"]
    return 0 if ok else 1


def summary_line(m: dict[str, Any]) -> str:
    """One line a person reads: OK/FAILED, goal, collision, error, clearance, scale."""
    status = "OK" if exit_status(m) == 0 else "FAILED"
    ttg = f"{m['time_to_goal']:.2f} s" if m["time_to_goal"] is not None else "-"
    err = m["mean_formation_error"]
    clear = m["min_clearance"]
    return (
        f"{status}  {m['scenario']}/{m['controller']}: goal {'reached' if m['reached_goal'] else 'NOT reached'}"
        f" in {ttg}, collision {m['collision'] or m.get('collision_all_steps', False)}, "
        f"blocked {m['blocked']}, robots overlap {m.get('robot_overlap', False)}, "
        f"mean formation error {err if err is None else f'{err:.4f}'} m, "
        f"min clearance {clear if clear is None else f'{clear:.3f}'} m, "
        f"s in [{m['scale_min']:.3f}, {m['scale_max']:.3f}]"
        + (f"  ({m['reason']})" if m["reason"] else "")
    )
