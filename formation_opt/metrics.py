"""Run metrics, computed from the logged samples exactly as the contract defines them,
so that a checker recomputing them from the CSVs gets the same numbers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formation_opt.build import obstacles_of
from formation_opt.obstacles import min_clearance_kernel, min_robot_gap_kernel
from formation_opt.simulator import SimResult


def sample_clearances(result: SimResult) -> np.ndarray:
    """``(K,)`` min over robots and obstacles of the edge-to-edge clearance at each logged
    sample (m): moving circles at the sample's time, polygons by their signed distance;
    one sample at a time (memory O(N + M))."""
    sc = result.scenario
    obs = obstacles_of(sc)
    out = np.full(len(result.t), math.inf)
    if obs.is_empty:
        return out
    radii, pv, ps = np.ascontiguousarray(obs.radii), obs.poly_vertices, obs.poly_start
    c0, vel = np.ascontiguousarray(obs.centres), np.ascontiguousarray(obs.velocities)
    moving = not obs.is_static
    radius = sc.formation.robot_radius
    for k, t in enumerate(result.t):
        centres = c0 + vel * t if moving else c0
        out[k] = min_clearance_kernel(result.positions[k], centres, radii, pv, ps, radius)
    return out


def sample_robot_gaps(result: SimResult) -> np.ndarray:
    """``(K,)`` min over robot pairs of the edge-to-edge gap at each logged sample (m)."""
    radius = result.scenario.formation.robot_radius
    return np.array([min_robot_gap_kernel(p, radius) for p in result.positions])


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
    and maximised (``max_formation_error``) over samples with t ≥ ``metrics.settle_time``,
    and its root mean square over followers and those samples (``formation_error_rms``,
    ``sqrt(mean ‖δp_f,i‖²)``: √2 times the RMS per coordinate);
    ``path_length`` is the distance the leader centroid travelled (the APF path's own
    length is ``apf_path_length``); deformation = 1 − s_par·s_perp (area lost).
    """
    sc = result.scenario
    nl = sc.n_leaders
    t = result.t
    min_clear = float(sample_clearances(result).min())
    gaps = sample_robot_gaps(result)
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
        "min_inter_robot_distance": float(gaps.min()) if gaps.size else None,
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
        "formation_error_rms": (
            math.sqrt(float(result.formation_error_ms[settle].mean())) if settle.any() else None
        ),
        "mean_deformation": float(deformation.mean()),
        "max_deformation": float(deformation.max()),
        "k_dmax": sc.k_dmax,
    }
    metrics.update(robot_metrics(result))
    metrics.update(result.controller_stats)
    return metrics


def robot_metrics(result: SimResult) -> dict[str, Any]:
    """The robots' limits and the safety filter: ``max_speed`` (m/s), ``max_acceleration``
    (m/s², applied), ``saturated_fraction`` (robot-steps whose applied acceleration
    differs from the command), ``robot_contact`` (robots closer than 0 edge to edge at
    any step), ``control_effort`` (∑ over robots of ∫‖a‖² dt, m²/s³), ``max_omega``
    (rad/s, unicycles) and, with the filter, ``filter_active_fraction``,
    ``filter_time_ms`` and ``filter_infeasible_steps``."""
    ps = result.plant_stats
    out: dict[str, Any] = {
        "robot_model": result.scenario.robots.model,
        "max_speed": ps.max_speed,
        "max_acceleration": ps.max_acceleration,
        "saturated_fraction": ps.saturated / ps.robot_steps if ps.robot_steps else 0.0,
        "robot_contact": bool(result.min_robot_gap_all_steps < 0),
        "control_effort": ps.effort,
    }
    if result.scenario.robots.model == "unicycle":
        out["max_omega"] = ps.max_omega
    fs = result.filter_stats
    if fs is not None:
        out["filter_active_fraction"] = fs.get("filter_active_fraction")
        out["filter_time_ms"] = fs.get("filter_time_ms")
        out["filter_infeasible_steps"] = fs.get("filter_infeasible_steps")
    return out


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
