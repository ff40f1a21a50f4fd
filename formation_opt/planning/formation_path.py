"""Centroid path planning for a controller: the paper's APF, and the formation-aware
planner of the optimised controller (``docs/method.md``, "Path planning").

The formation-aware planner plans against the static obstacles inflated by the
formation's smallest half-width at ``s_min`` plus ``robot_radius`` and a clearance
(:func:`plan_inflation`), so the path never
threads a gap the formation cannot pass. ``planner = "auto"`` tries the APF first and
falls back to the grid shortest path of :mod:`formation_opt.planning.grid` when the APF
needed a local-minimum escape (its boundary following walks around narrow passages
instead of through them) or failed. Moving obstacles are left to the controllers.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from formation_opt.core.affine import min_half_width
from formation_opt.core.settings import PlannerSettings
from formation_opt.planning.apf import ApfPath, plan_path
from formation_opt.planning.grid import plan_grid_path

log = logging.getLogger(__name__)


def plan_inflation(offsets: np.ndarray, s_min: float, robot_radius: float, margin: float) -> float:
    """Obstacle inflation for planning the mpc path (m): the formation's smallest
    half-width at ``s_min`` plus ``robot_radius + margin``.

    A path planned against obstacles inflated by this never threads a gap that no
    formation within the scale bounds can pass.
    """
    return s_min * min_half_width(offsets) + robot_radius + margin


def plan_apf(start, goal, obstacles, settings: PlannerSettings) -> ApfPath:
    """The paper's APF path from ``start`` to ``goal`` (m) around the static obstacles."""
    return plan_path(start, goal, obstacles, settings)


def plan_for_formation(
    start,
    goal,
    obstacles,
    offsets: np.ndarray,
    s_min: float,
    s_max: float,
    robot_radius: float,
    clearance: float,
    settings: PlannerSettings,
) -> tuple[ApfPath, str]:
    """The formation-aware path and the planner that produced it (``"apf"`` or
    ``"grid"``).

    Parameters
    ----------
    start, goal
        ``(2,)`` centroid start and goal (m).
    obstacles
        The obstacles (only the static ones are planned around).
    offsets
        ``(N, 2)`` every robot's nominal offset from the leader centroid (m).
    s_min, s_max
        Scale bounds.
    robot_radius, clearance
        Robot radius and the clearance beyond it every robot must keep (m).
    settings
        Planner settings.
    """
    if settings.plan_inflate:
        inflate = plan_inflation(offsets, s_min, robot_radius, clearance)
        settings = dataclasses.replace(settings, inflate=settings.inflate + inflate)
    apf = None
    if settings.planner in ("auto", "apf"):
        apf = plan_path(start, goal, obstacles, settings)
        if settings.planner == "apf" or (apf.reached and apf.escapes == 0):
            return apf, "apf"
    hw = min_half_width(offsets)
    grid = plan_grid_path(
        start, goal, obstacles, settings.inflate, settings.step,
        resolution=settings.grid_resolution, centre_weight=settings.grid_centre_weight,
        clearance_pref=max((s_max - s_min) * hw, 1e-6),
    )  # fmt: skip
    if apf is not None:
        log.info(
            "formation path: APF %s (%d escapes); grid path %s",
            "reached the goal" if apf.reached else "failed", apf.escapes,
            "reached the goal" if grid.reached else f"failed ({grid.reason})",
        )  # fmt: skip
        if not grid.reached and apf.reached:
            return apf, "apf"
    return grid, "grid"
