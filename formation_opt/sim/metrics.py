"""Run metrics, computed from the logged samples exactly as the README ("Outputs of a
run") defines them, so that a checker recomputing them from the CSVs gets the same
numbers; except contact: ``collision``, ``robot_contact`` and ``success`` come from the
simulator's test of every step's swept motion
(:class:`~formation_opt.sim.contact.ContactMonitor`), which includes every logged
sample, so a contact at a sample is always one of them.

Memory: every pairwise quantity (robot–obstacle clearance, robot–robot gap) is reduced
one sample at a time by a compiled loop, so computing the metrics of a run of K samples,
N robots and M obstacles needs no more than the run's own O(K·N + M) arrays."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numba
import numpy as np

from formation_opt.geometry.obstacles import min_robot_gap_kernel
from formation_opt.sim.simulator import SimResult
from formation_opt.sim.stall import (
    FINAL_WINDOW_S,
    NOT_MEASURED,
    THETA_REVERSAL_DEG,
    is_stall,
    stall_cause,
    stall_detail,
)


def sample_robot_gaps(result: SimResult) -> np.ndarray:
    """``(K,)`` min over robot pairs of the edge-to-edge gap at each logged sample (m)."""
    radius = result.graph.robot_radius
    return np.array([min_robot_gap_kernel(p, radius) for p in result.positions])


def theta_rate(t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """|dθ/dt| between samples (rad/s) of the unwrapped θ."""
    dt = np.diff(t)
    ok = dt > 0
    return np.abs(np.diff(np.unwrap(theta))[ok] / dt[ok])


@numba.njit(cache=True)
def theta_reversals(theta: np.ndarray, hysteresis: float) -> int:
    """Number of reversals of the unwrapped rotation θ (rad): changes of its direction
    of turning, a turn counting once θ has moved ``hysteresis`` (rad) from its last
    extreme (smaller wiggles are not reversals); the first turn is not a reversal."""
    n = theta.shape[0]
    if n == 0:
        return 0
    count = 0
    direction = 0
    lo = hi = extreme = theta[0]
    for k in range(1, n):
        x = theta[k]
        if direction == 0:
            lo = min(lo, x)
            hi = max(hi, x)
            if x - lo >= hysteresis:
                direction, extreme = 1, x
            elif hi - x >= hysteresis:
                direction, extreme = -1, x
        elif direction == 1:
            if x > extreme:
                extreme = x
            elif extreme - x >= hysteresis:
                count += 1
                direction, extreme = -1, x
        else:
            if x < extreme:
                extreme = x
            elif x - extreme >= hysteresis:
                count += 1
                direction, extreme = 1, x
    return count


def progress_metrics(result: SimResult) -> dict[str, Any]:
    """How far along its path a run got, and what the formation was doing in the last
    :data:`FINAL_WINDOW_S` seconds (the samples with t ≥ t_end − window): the quantities
    the study uses to say why a run that ran out of time stalled.

    Keys: ``path_progress`` (arc length of the path up to the command's final path
    index / the path's length, 0–1), ``path_progress_m`` (that arc length, m),
    ``time_since_path_advance_s`` (t_end − the last time the path index increased;
    t_end − the first sample's time if it never did), ``leaders_limited_fraction`` (samples at which a limit changed
    some leader's acceleration in the step that led to them), ``theta_reversals``
    (:func:`theta_reversals` with :data:`THETA_REVERSAL_DEG`), and over the final window
    (``final_window_s``: its length, from the first sample at t ≥ t_end −
    :data:`FINAL_WINDOW_S`, at least two samples; the other ``final_`` keys are None
    when the run has fewer than two samples): ``final_path_advance_m`` (arc length the path index
    advanced), ``final_theta_swing_rate_deg_s`` (∑ |Δθ| of the unwrapped θ / window),
    ``final_theta_reversals_per_min``, ``final_leaders_limited_fraction``,
    ``final_filter_active_fraction`` (samples at which the safety filter changed some
    robot's command; None without the filter) and ``final_scale_mean`` (mean of
    min(s_par, s_perp)).
    """
    t = result.t
    arc = result.path.arc_lengths
    idx = np.clip(result.path_index, 0, len(arc) - 1)
    theta = np.unwrap(result.theta)
    hysteresis = math.radians(THETA_REVERSAL_DEG)
    limited = result.leaders_limited > 0
    t_end = float(t[-1])
    advanced = np.nonzero(np.diff(idx) > 0)[0]
    out: dict[str, Any] = {
        "path_progress": float(arc[idx[-1]] / arc[-1]) if arc[-1] > 0 else 1.0,
        "path_progress_m": float(arc[idx[-1]]),
        "time_since_path_advance_s": t_end - float(t[advanced[-1] + 1] if advanced.size else t[0]),
        "leaders_limited_fraction": float(limited[1:].mean()) if t.size > 1 else 0.0,
        "theta_reversals": int(theta_reversals(theta, hysteresis)),
    }
    keys = ("final_path_advance_m", "final_theta_swing_rate_deg_s",
            "final_theta_reversals_per_min", "final_leaders_limited_fraction",
            "final_filter_active_fraction", "final_scale_mean")  # fmt: skip
    if t.size < 2 or t_end <= t[0]:
        return out | {"final_window_s": 0.0} | dict.fromkeys(keys)
    # the window: from the first sample at t ≥ t_end − FINAL_WINDOW_S (at least two samples)
    first = min(int(np.argmax(t >= t_end - FINAL_WINDOW_S)), t.size - 2)
    window = t_end - float(t[first])
    steps = slice(first + 1, None)  # the flags of sample k describe the step k − 1 → k
    th = theta[first:]
    out |= {
        "final_window_s": window,
        "final_path_advance_m": float(arc[idx[-1]] - arc[idx[first]]),
        "final_theta_swing_rate_deg_s": math.degrees(float(np.abs(np.diff(th)).sum())) / window,
        "final_theta_reversals_per_min": 60.0 * theta_reversals(th, hysteresis) / window,
        "final_leaders_limited_fraction": float(limited[steps].mean()),
        "final_filter_active_fraction": (
            float((result.filter_active[steps] > 0).mean())
            if result.filter_stats is not None
            else None
        ),
        "final_scale_mean": float(np.minimum(result.s_par, result.s_perp)[first:].mean()),
    }
    return out


def contacts(result: SimResult) -> tuple[bool, bool]:
    """``(collision, robot_contact)``: a robot touched an obstacle, two robots touched
    each other, at some simulated step (on the steps' swept motion)."""
    return bool(result.min_clearance_all_steps < 0), bool(result.min_robot_gap_all_steps < 0)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def sample_accelerations(t: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations of every robot between logged samples.

    Parameters
    ----------
    t
        ``(K,)`` sample times (s).
    velocities
        ``(K, N, 2)`` velocities (m/s).

    Returns
    -------
    dt, accel
        ``(K-1,)`` sample intervals (s) and ``(K-1, N, 2)`` accelerations
        a_k = (v_k − v_{k−1}) / (t_k − t_{k−1}) (m/s²), over intervals with t_k > t_{k−1}.
    """
    dt = np.diff(t)
    ok = dt > 0
    return dt[ok], np.diff(velocities, axis=0)[ok] / dt[ok, None, None]


def jerk_rms(t: np.ndarray, velocities: np.ndarray) -> float:
    """RMS jerk (m/s³): sqrt of the mean over robots and intervals of ‖j‖², with
    j = Δa / Δt between consecutive accelerations of :func:`sample_accelerations`
    (Δt the mean of the two intervals they span)."""
    dt, acc = sample_accelerations(t, velocities)
    if dt.size < 2:
        return 0.0
    jerk = np.diff(acc, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None, None]
    return float(np.sqrt((jerk**2).sum(axis=-1).mean()))


def leader_independent_error(
    follower_law: str,
    measured_exactly: bool,
    robot_model: str,
    saturated_fraction: float = 0.0,
    filter_active_fraction: float | None = None,
) -> bool:
    """Whether the formation error of a run cannot have depended on the leaders' motion.

    True for the ``exact`` follower law with exact measurements (``measured_exactly``:
    no sensing noise, delay or dropout) and ``"double_integrator"`` robots when no limit
    ever bound (``saturated_fraction`` 0) and no safety filter changed a command
    (``filter_active_fraction`` 0 or None: no filter): the run is then the ideal model's,
    whose error dynamics do not depend on the leaders at all, so every leader controller
    gives the same error trajectory and only the run's length changes its mean.
    """
    if follower_law != "exact" or not measured_exactly:
        return False
    if robot_model != "double_integrator":
        return False
    return saturated_fraction == 0 and not filter_active_fraction


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """The ``metrics.json`` dictionary of a run (the README's keys first, then extras).

    Definitions: ``min_clearance`` and ``min_inter_robot_distance`` over all logged
    samples; ``collision`` (robot–obstacle) and ``robot_contact`` (robot–robot) from
    every simulated step's swept motion, with their smallest clearance and gap
    (``min_clearance_all_steps``, ``min_inter_robot_distance_all_steps``; the keys
    ``collision_all_steps`` and ``robot_overlap`` repeat the two flags) and the end time
    of the first step in contact (``first_collision_t``, ``first_robot_contact_t``, s);
    ``success`` = goal reached and settled with neither contact; how the run ended
    (:func:`run_end_flags`) and its failure classes (``failure``: the names of
    :func:`failure_classes`, comma-separated, empty on success);
    formation error = mean over followers of ‖δp_f,i‖, averaged (``mean_formation_error``)
    and maximised (``max_formation_error``) over samples with t ≥ ``metrics.settle_time``,
    and its root mean square over followers and those samples (``formation_error_rms``,
    ``sqrt(mean ‖δp_f,i‖²)``: √2 times the RMS per coordinate);
    ``path_length`` is the distance the leader centroid travelled (the APF path's own
    length is ``apf_path_length``); deformation = 1 − s_par·s_perp (area lost);
    ``jerk_rms`` from the logged velocities (:func:`jerk_rms`); ``mission_heading_deg`` is
    the heading of the straight start → goal line; the robots' and filter's metrics
    (:func:`robot_metrics`); path progress and the final window's motion
    (:func:`progress_metrics`); ``formation_error_leader_independent``
    (:func:`leader_independent_error`).
    """
    st = result.settings
    nl = result.graph.n_leaders
    t = result.t
    min_clear = float(result.min_clearance.min(initial=math.inf))  # logged per sample
    gaps = sample_robot_gaps(result)
    settle = t >= st.settle_time
    err = result.formation_error
    centroid = result.positions[:, :nl].mean(axis=1)
    rates = theta_rate(t, result.theta)
    theta_deg = np.degrees(np.unwrap(result.theta))
    deformation = 1.0 - result.s_par * result.s_perp
    goal = np.asarray(st.goal, dtype=float)
    heading = math.atan2(*(goal - np.asarray(st.start, dtype=float))[::-1])
    bounds = st.scale_bounds
    collision, robot_contact = contacts(result)
    metrics: dict[str, Any] = {
        "scenario": st.name,
        "controller": result.controller,
        "reached_goal": bool(result.reached_goal),
        "collision": bool(collision),
        "blocked": bool(result.blocked),
        "success": bool(result.reached_goal and not collision and not robot_contact),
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
        "follower_law": st.follower_law,
        "t_end": float(t[-1]),
        "steps": int(result.steps),
        "loop_steps_per_s": (
            float(result.steps / result.loop_wall_time_s) if result.loop_wall_time_s > 0 else None
        ),
        # every simulated step's swept motion, not only the logged samples
        "min_clearance_all_steps": _finite(result.min_clearance_all_steps),
        "collision_all_steps": bool(collision),
        "min_inter_robot_distance_all_steps": _finite(result.min_robot_gap_all_steps),
        "robot_overlap": bool(robot_contact),
        "first_collision_t": result.first_collision_t,
        "first_robot_contact_t": result.first_robot_contact_t,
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
        "k_dmax": st.k_dmax,
        "s_par_min": float(result.s_par.min()),
        "s_par_max": float(result.s_par.max()),
        "s_perp_min": float(result.s_perp.min()),
        "s_perp_max": float(result.s_perp.max()),
        "mission_heading_deg": math.degrees(heading),
        "s_bound_min": bounds[0],
        "s_bound_max": bounds[1],
        "jerk_rms": jerk_rms(t, result.velocities),
    }
    metrics.update(robot_metrics(result))
    metrics.update(progress_metrics(result))
    metrics.update(run_end_flags(metrics))
    metrics.update(ran_out_cause(metrics))
    metrics["failure"] = ",".join(failure_classes(metrics))
    metrics["formation_error_leader_independent"] = leader_independent_error(
        st.follower_law, st.measured_exactly, result.robots.model,
        metrics["saturated_fraction"], metrics.get("filter_active_fraction"),
    )  # fmt: skip
    metrics.update(result.controller_stats)
    return metrics


def robot_metrics(result: SimResult) -> dict[str, Any]:
    """The robots' limits and the safety filter: ``max_speed`` (m/s), ``max_acceleration``
    (m/s², applied), ``saturated_fraction`` (robot-steps whose applied acceleration
    differs from the command), ``robot_contact`` (robots closer than 0 edge to edge at
    any step), ``control_effort`` (∑ over robots of ∫‖a‖² dt, m²/s³), ``max_omega``
    (rad/s, unicycles) and, with the filter, ``filter_active_fraction``,
    ``filter_time_ms``, ``filter_infeasible_steps``, ``no_escape_steps`` (steps in which
    some robot had no verified backup) and the first such step's
    ``first_no_escape_time`` (s), ``first_no_escape_robot`` and
    ``first_no_escape_threat`` (None when there is none)."""
    ps = result.plant_stats
    out: dict[str, Any] = {
        "robot_model": result.robots.model,
        "max_speed": ps.max_speed,
        "max_acceleration": ps.max_acceleration,
        "saturated_fraction": ps.saturated / ps.robot_steps if ps.robot_steps else 0.0,
        "robot_contact": contacts(result)[1],
        "control_effort": ps.effort,
    }
    if result.robots.model == "unicycle":
        out["max_omega"] = ps.max_omega
    fs = result.filter_stats
    if fs is not None:
        out["filter_active_fraction"] = fs.get("filter_active_fraction")
        out["filter_time_ms"] = fs.get("filter_time_ms")
        out["filter_infeasible_steps"] = fs.get("filter_infeasible_steps")
        for key in ("no_escape_steps", "first_no_escape_time", "first_no_escape_robot",
                    "first_no_escape_threat"):  # fmt: skip
            out[key] = fs.get(key)
    return out


FAILURE_CLASSES = ("collision", "robot_contact", "blocked", "stalled", "diverged", "timeout")
"""The ways a run can fail, each a boolean of ``metrics.json`` and ``runs.csv``: contact
with an obstacle or between robots at some step, blocked (the controller or the planner
gave up), stalled or timed out (ran to ``control.t_max``, see :func:`run_end_flags`),
diverged. A run may fail in more than one way (e.g. a contact and a timeout)."""


def run_end_flags(metrics: dict[str, Any]) -> dict[str, bool]:
    """How a run that did not reach the goal ran out of time.

    ``timeout``: it ran to ``control.t_max`` (goal not reached, not blocked, not
    diverged) while its path index still advanced in the final window (or its path was
    finished and the formation did not settle); ``stalled``: it ran to ``t_max`` with
    its path unfinished and the path index not advancing over the final window
    (``path_progress`` < 1, ``final_path_advance_m`` ≤ 0).

    Parameters
    ----------
    metrics
        Has ``reached_goal``, ``blocked``, ``diverged``, ``path_progress`` and
        ``final_path_advance_m`` (m; None for a run too short to have a window).
    """
    ran_out = is_stall(metrics)
    advance = metrics.get("final_path_advance_m")
    held = advance is not None and advance <= 0.0 and metrics.get("path_progress", 1.0) < 1.0
    return {"stalled": bool(ran_out and held), "timeout": bool(ran_out and not held)}


def ran_out_cause(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """``stall_cause``: for a run that ran out of time, the name of its cause
    (:func:`~formation_opt.sim.stall.stall_cause`), else None; and its ``reason``, which
    then begins with the failure class and the cause and says the quantities behind it
    (:func:`~formation_opt.sim.stall.stall_detail`), e.g. ``stalled: held by the safety
    filter (over the last 60 s the path index advanced 0.0 m, …); goal not reached
    within control.t_max = 400 s``.

    Parameters
    ----------
    metrics
        Has the keys of :func:`run_end_flags` and its result, the progress metrics
        (:func:`progress_metrics`) and ``reason``.
    """
    if not is_stall(metrics):
        return {"stall_cause": None}
    cause = stall_cause(metrics)
    if cause == NOT_MEASURED:
        return {"stall_cause": None}
    label = "stalled" if metrics["stalled"] else "timeout"
    detail = stall_detail(metrics)
    reason = f"{label}: {cause}" + (f" ({detail})" if detail else "")
    if metrics.get("reason"):
        reason += f"; {metrics['reason']}"
    return {"stall_cause": cause, "reason": reason}


def failure_classes(metrics: Mapping[str, Any]) -> list[str]:
    """The names of :data:`FAILURE_CLASSES` whose flag is true in ``metrics`` (a
    ``metrics.json`` dictionary or a ``runs.csv`` row), in that order."""
    return [name for name in FAILURE_CLASSES if metrics.get(name)]


def exit_status(metrics: Mapping[str, Any]) -> int:
    """The CLI's exit status for a finished run: 0 on ``success`` (goal reached and
    settled, no contact with an obstacle or between robots at any simulated step), 1 if
    the mission failed."""
    return 0 if metrics["success"] else 1


def _range_text(lo: Any, hi: Any) -> str:
    return "–" if lo is None or hi is None else f"[{lo:.3f}, {hi:.3f}]"


def summary_line(m: dict[str, Any]) -> str:
    """One line a person reads: OK/FAILED (:func:`exit_status`), goal, collision,
    blocked, robot contact, error, clearance, scale and the failure classes.

    Missing values are said in words (goal not reached: the time the run ended; no
    formation error when the run ended before ``settle_time``; no clearance without
    obstacles); non-uniform runs give the ranges of both scales."""
    status = "OK" if exit_status(m) == 0 else "FAILED"
    failed = failure_classes(m)
    if m["reached_goal"] and m.get("time_to_goal") is not None:
        goal = f"goal reached in {m['time_to_goal']:.2f} s"
    else:
        t_end = m.get("t_end")
        goal = "goal NOT reached" + ("" if t_end is None else f" (run ended at {t_end:.2f} s)")
    err = m.get("mean_formation_error")
    err_text = (
        f"mean formation error {err:.4f} m"
        if err is not None
        else "no formation error (the run ended before metrics.settle_time)"
    )
    clear = m.get("min_clearance")
    clear_text = f"min clearance {clear:.3f} m" if clear is not None else "no obstacles"
    par = (m.get("s_par_min"), m.get("s_par_max"))
    perp = (m.get("s_perp_min"), m.get("s_perp_max"))
    if None not in par and None not in perp and par != perp:
        scale = f"s_par in {_range_text(*par)}, s_perp in {_range_text(*perp)}"
    else:
        scale = f"s in {_range_text(m.get('scale_min'), m.get('scale_max'))}"
    return (
        f"{status}  {m['scenario']}/{m['controller']}: {goal}, "
        f"collision {m['collision']}, blocked {m['blocked']}, "
        f"robot contact {m.get('robot_contact', False)}, "
        f"{err_text}, {clear_text}, {scale}"
        + (f"; failed: {', '.join(failed)}" if failed else "")
        + (f"  ({m['reason']})" if m.get("reason") else "")
    )
