"""Artificial potential field path of the leader centroid (paper Sec. 3.2, Eqs. 15–22).

The path is the paper's fixed-length gradient walk ``p ← p + Δ f/‖f‖`` with
``f = k_att (q_goal − p) + Σ_o k_obs (1/ρ − 1/μ) ρ⁻² ∇ρ`` (ρ: distance to the obstacle's
edge, minus ``inflate``; μ: influence range). The same formula holds for circles and
convex polygons: ρ is measured to the nearest point of the edge and ∇ρ is the outward
unit normal there (:meth:`formation_opt.geometry.obstacles.Obstacles.nearest_points`). The path is
planned against the static obstacles only; moving circles are left to the controllers. Plain APF can stall in a local minimum or oscillate; the paper
ignores that. Here a stall is detected (net progress over a window of steps below a
fraction of the distance walked) and escaped by **boundary following**: the walk steps
along the tangent of the repulsive field (around the obstacles, on the side that first
turns toward the goal) until it is closer to the goal than where it stalled, then resumes
the gradient walk. Each further stall tries the other side. When the escape attempts are
used up, or the point budget runs out, the result says the goal is unreachable and why —
the planner never loops forever.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_opt.core.settings import PlannerSettings
from formation_opt.geometry.obstacles import Obstacles

#: ρ is clamped to this (m) so a point on or inside an edge gets a finite, huge push out.
RHO_FLOOR = 1e-3


@dataclass(frozen=True)
class ApfPath:
    """A planned centroid path.

    Attributes
    ----------
    points
        ``(K, 2)`` path points P_TAPE (m), starting at the start; ends at the goal when
        ``reached``.
    reached
        Whether the path ends at the goal.
    reason
        Why it did not reach the goal (empty when it did).
    escapes
        Number of local-minimum escapes that were needed.
    """

    points: np.ndarray
    reached: bool
    reason: str = ""
    escapes: int = 0

    @property
    def length(self) -> float:
        """Polyline length (m)."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())

    @property
    def arc_lengths(self) -> np.ndarray:
        """``(K,)`` arc length from the first point to each point along the polyline (m)."""
        return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(self.points, axis=0), axis=1))]


def apf_force(
    p: np.ndarray,
    goal: np.ndarray,
    obstacles: Obstacles,
    settings: PlannerSettings,
) -> tuple[np.ndarray, np.ndarray]:
    """Attractive and total repulsive force at ``p``.

    Parameters
    ----------
    p, goal
        ``(2,)`` position and goal (m).
    obstacles
        The obstacles (all of them, at their current positions); their edges are pushed
        out by ``settings.inflate``.
    settings
        Gains k_att, k_obs and influence μ.

    Returns
    -------
    (f_att, f_rep)
        Two ``(2,)`` vectors (Eqs. 16 and 18).
    """
    f_att = settings.k_att * (goal - p)
    if obstacles.is_empty:
        return f_att, np.zeros(2)
    _, normal, signed = obstacles.nearest_points(p[None], np.arange(len(obstacles)))
    rho = np.maximum(signed[0] - settings.inflate, RHO_FLOOR)
    active = rho <= settings.influence
    if not active.any():
        return f_att, np.zeros(2)
    grad = normal[0, active]
    r = rho[active]
    mag = settings.k_obs * (1.0 / r - 1.0 / settings.influence) / r**2
    return f_att, (mag[:, None] * grad).sum(axis=0)


def plan_path(
    start: np.ndarray | tuple[float, float],
    goal: np.ndarray | tuple[float, float],
    obstacles: Obstacles,
    settings: PlannerSettings,
) -> ApfPath:
    """Plan the centroid path from ``start`` to ``goal`` (m) with stall escapes.

    Parameters
    ----------
    start, goal
        ``(2,)`` positions (m).
    obstacles
        The obstacles; only their static part (:meth:`Obstacles.static`) is used.
    settings
        The scenario's ``[apf]`` table.

    Returns
    -------
    ApfPath
        Never raises for an unreachable goal: ``reached`` is False with a reason.
    """
    p = np.asarray(start, dtype=float).copy()
    q = np.asarray(goal, dtype=float)
    obstacles = obstacles.static()
    step = settings.step
    window = settings.stall_window
    points = [p.copy()]
    escapes = 0
    side = 0.0  # boundary-following side of the next escape: 0 = choose toward the goal
    since_escape = 0
    while len(points) < settings.max_points:
        if np.linalg.norm(q - p) <= step:
            points.append(q.copy())
            return ApfPath(np.array(points), True, "", escapes)
        f_att, f_rep = apf_force(p, q, obstacles, settings)
        f = f_att + f_rep
        norm = np.linalg.norm(f)
        stalled = norm < 1e-9
        since_escape += 1
        if not stalled and since_escape > window and len(points) > window:
            net = np.linalg.norm(points[-1] - points[-1 - window])
            stalled = net < settings.stall_progress * window * step
        if stalled:
            if escapes >= settings.escape_attempts:
                return ApfPath(
                    np.array(points),
                    False,
                    f"goal unreachable: the potential field stalls near "
                    f"({p[0]:.2f}, {p[1]:.2f}) after {escapes} escape attempts",
                    escapes,
                )
            escapes += 1
            if side == 0.0:
                side = _side_toward_goal(p, q, obstacles, settings)
            else:
                side = -side
            p = _follow_boundary(p, q, obstacles, settings, side, points)
            since_escape = 0
            continue
        p = p + step * f / norm
        points.append(p.copy())
    return ApfPath(
        np.array(points),
        False,
        f"goal unreachable: no path within apf.max_points = {settings.max_points} points",
        escapes,
    )


def _tangent(f_rep: np.ndarray, side: float) -> np.ndarray:
    t = np.array([-f_rep[1], f_rep[0]]) * side
    return t / np.linalg.norm(t)


def _side_toward_goal(p, q, obstacles, settings) -> float:
    _, f_rep = apf_force(p, q, obstacles, settings)
    if np.linalg.norm(f_rep) < 1e-12:
        return 1.0
    return 1.0 if _tangent(f_rep, 1.0) @ (q - p) >= 0 else -1.0


def _follow_boundary(p, q, obstacles, settings, side, points) -> np.ndarray:
    """Walk along the repulsive field's tangent until closer to the goal than at the
    stall (by a step) with the gradient pointing goal-ward again; append to ``points``."""
    step = settings.step
    best = np.linalg.norm(q - p) - step
    budget = min(settings.max_points - len(points), 50 * settings.stall_window)
    for _ in range(max(budget, 0)):
        f_att, f_rep = apf_force(p, q, obstacles, settings)
        if np.linalg.norm(f_rep) < 1e-9:
            direction = f_att / max(np.linalg.norm(f_att), 1e-12)
        else:
            direction = _tangent(f_rep, side)
        p = p + step * direction
        points.append(p.copy())
        f = f_att + f_rep
        if np.linalg.norm(q - p) < best and f @ (q - p) > 0:
            break
    return p
