"""Heuristic vs optimised affine update rules, from simulation runs of one scenario.

For each run: the parameter signals θ, s and their rates, the leader accelerations they
cause, the formation error they excite. The error is then *explained* with the discrete
error-loop model of :mod:`analysis.models`: replaying the run's measured leader
accelerations ``a_l[k]`` and its initial formation error through the model reproduces
the observed error, split into

- the **free** response (the initial formation error decaying; zero input), and
- the **forced** response (zero initial error; driven by ``a_l``).

Leaders do not listen to followers, so a run's ``a_l`` is a valid input for *any*
follower law: the forced response under each law ("what if this run had used law X")
shows how strongly each update rule's leader motion excites each law.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass, field

import control
import numpy as np

from analysis.models import error_loop_matrices, follower_law
from formation_opt.core.formation import Formation
from formation_opt.sim.simulator import SimResult

log = logging.getLogger(__name__)

LAWS = ("exact", "delayed", "no_feedforward")


@dataclass
class RunComparison:
    """One run's signals, statistics and model replay.

    Attributes
    ----------
    label
        The name given to the run (e.g. ``"heuristic"``).
    stats
        JSON-ready numbers (units in the key names).
    t
        ``(K,)`` sample times (s).
    theta, scale
        ``(K,)`` θ (rad) and ``s_par`` (–).
    leader_accel_norm
        ``(K,)`` max over leaders of ‖a_l‖ (m/s²).
    error_observed
        ``(K,)`` formation error (m).
    error_model, error_free
        ``(K,)`` model replay (free + forced) and its free part (m), or None.
    error_forced
        ``{law: (K,)}`` forced part under each law (m).
    """

    label: str
    stats: dict
    t: np.ndarray
    theta: np.ndarray
    scale: np.ndarray
    leader_accel_norm: np.ndarray
    error_observed: np.ndarray
    error_model: np.ndarray | None = None
    error_free: np.ndarray | None = None
    error_forced: dict[str, np.ndarray] = field(default_factory=dict)


def _rate(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.zeros(0)
    return np.diff(x) / np.diff(t)


def _replay(result: SimResult, law_name: str, free: bool, forced: bool) -> np.ndarray:
    """Formation error (m) predicted by the discrete error loop for this run."""
    st = result.settings
    graph = result.graph
    nl = graph.n_leaders
    law = (
        result.law
        if law_name == st.follower_law
        else follower_law(graph, law_name, st.d_gains, (st.kp, st.kv), st.dt)
    )
    m = error_loop_matrices(graph, law, st.kp, st.kv, st.dt)
    sys = control.ss(m.a, m.b[:, :nl], m.c, m.d[:, :nl], st.dt)
    k = len(result.t)
    t = np.arange(k) * st.dt
    # a_l[k] is computed in step k and logged with sample k + 1
    accel = np.zeros((k, nl, 2))
    accel[:-1] = result.leader_accel[1:]
    dp0 = graph.tracking_errors(result.positions[0])
    dv0 = result.velocities[0, nl:] - graph.target_map @ result.velocities[0, :nl]
    out = np.zeros((k, graph.n_followers, 2))
    for c in range(2):
        x0 = np.zeros(m.a.shape[0])
        if free:
            nf = graph.n_followers
            x0[:nf], x0[nf : 2 * nf] = dp0[:, c], dv0[:, c]
        u = accel[:, :, c].T if forced else np.zeros((nl, k))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            resp = control.forced_response(sys, T=t, U=u, X0=x0)
        out[:, :, c] = np.asarray(resp.outputs).reshape(graph.n_followers, k).T
    return np.linalg.norm(out, axis=-1).mean(axis=-1)


def compare_run(label: str, result: SimResult) -> RunComparison:
    """Statistics and model replay of one run (see module docstring)."""
    st = result.settings
    t = result.t
    settle = st.settle_time
    theta = np.unwrap(result.theta)
    th_rate = _rate(theta, t)
    s_rate = _rate(result.s_par, t)
    acc = np.linalg.norm(result.leader_accel, axis=-1).max(axis=-1)
    err = result.formation_error
    late = t >= settle
    limit = st.theta_rate_max
    stats = {
        "controller": result.controller,
        "follower_law": st.follower_law,
        "duration_s": float(t[-1]) if len(t) else 0.0,
        "reached_goal": bool(result.reached_goal),
        "theta_min_deg": float(np.degrees(theta.min())),
        "theta_max_deg": float(np.degrees(theta.max())),
        "max_theta_rate_deg_s": float(np.degrees(np.abs(th_rate).max())) if th_rate.size else 0.0,
        "rms_theta_rate_deg_s": float(np.degrees(np.sqrt(np.mean(th_rate**2))))
        if th_rate.size
        else 0.0,
        # differencing θ samples adds ~1e-15 rad/s of roundoff: count real excess only
        "theta_rate_over_limit_samples": int(np.sum(np.abs(th_rate) > limit * (1 + 1e-9))),
        "theta_rate_limit_deg_s": float(np.degrees(limit)),
        "scale_min": float(result.s_par.min()),
        "scale_max": float(result.s_par.max()),
        "max_scale_rate_1_s": float(np.abs(s_rate).max()) if s_rate.size else 0.0,
        "max_leader_accel_m_s2": float(acc.max()),
        "rms_leader_accel_m_s2": float(np.sqrt(np.mean(acc**2))),
        "mean_formation_error_m": float(err[late].mean()) if late.any() else None,
        "max_formation_error_m": float(err.max()),
        "max_formation_error_after_settle_m": float(err[late].max()) if late.any() else None,
    }
    comp = RunComparison(label, stats, t, theta, result.s_par.copy(), acc, err.copy())
    uniform = len(t) > 1 and np.allclose(np.diff(t), st.dt, rtol=1e-6, atol=1e-12)
    if not uniform or st.log_every != 1:
        stats["model_replay"] = "skipped: needs a run logged every step (control.log_every = 1)"
        return comp
    law = st.follower_law
    try:
        comp.error_model = _replay(result, law, free=True, forced=True)
        comp.error_free = _replay(result, law, free=True, forced=False)
        for other in LAWS:
            comp.error_forced[other] = _replay(result, other, free=False, forced=True)
    except (ValueError, np.linalg.LinAlgError) as exc:  # e.g. no stabilising D
        stats["model_replay"] = f"skipped: {exc}"
        return comp
    finite = np.isfinite(comp.error_model)
    stats["model_replay"] = "done"
    stats["model_vs_observed_max_abs_m"] = (
        float(np.abs(comp.error_model - err)[finite].max()) if finite.any() else None
    )
    stats["free_response_max_m"] = float(comp.error_free.max())
    stats["forced_error_max_m"] = {k: _finite(v.max()) for k, v in comp.error_forced.items()}
    stats["forced_error_mean_after_settle_m"] = {
        k: _finite(v[late].mean()) if late.any() else None for k, v in comp.error_forced.items()
    }
    return comp


def _finite(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _same_formation(a: Formation, b: Formation) -> bool:
    """Same nominal shape, leaders, edges, weights and robot radius."""
    return (
        a.n_leaders == b.n_leaders
        and a.robot_radius == b.robot_radius
        and all(
            x.shape == y.shape and np.array_equal(x, y)
            for x, y in ((a.nominal, b.nominal), (a.edges, b.edges), (a.weights, b.weights))
        )
    )


def compare_runs(runs: dict[str, SimResult]) -> tuple[list[RunComparison], list[str]]:
    """Compare runs of the same scenario.

    Returns
    -------
    comparisons
        One :class:`RunComparison` per run, in the order given.
    warnings
        Sentences about settings that differ between the runs where they should not
        (graph, gains, dt, follower law, initial positions): the comparison is then not
        like for like.
    """
    if not runs:
        return [], []
    comps = [compare_run(label, r) for label, r in runs.items()]
    first = next(iter(runs.values()))
    notes: list[str] = []
    for label, r in runs.items():
        a, b = first.settings, r.settings
        for key in ("kp", "kv", "kj", "dt", "follower_law"):
            if getattr(a, key) != getattr(b, key):
                notes.append(f"run {label!r} differs in control.{key}")
        if not _same_formation(first.graph, r.graph):
            notes.append(f"run {label!r} has a different formation")
        if len(r.positions) and not np.allclose(first.positions[0], r.positions[0]):
            notes.append(f"run {label!r} starts from different positions")
    return comps, notes
