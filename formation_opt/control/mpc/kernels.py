"""Warm-up of the optimised controller's compiled kernels."""

from __future__ import annotations

import numpy as np

from formation_opt.control.mpc.give_way import (
    cost_to_go,
    free_cells,
    least_cost_way,
    near_points,
    viable_cells,
)
from formation_opt.control.mpc.lag import lag_kernel
from formation_opt.control.mpc.model import (
    affine_points,
    clearance_coefficients,
    clearance_rows,
    gather_candidates,
    interp_scalar,
    near_obstacles,
    path_preview,
    row_violation,
    shifted_plan,
    targets_clearance,
)
from formation_opt.control.mpc.qp_bounds import box_and_rate_bounds
from formation_opt.core.affine import leader_centroid
from formation_opt.geometry.obstacles import (
    clearance_kernel,
    swept_circles_clearance_kernel,
    timed_clearance_kernel,
)


def compile_kernels() -> None:
    """Call every compiled kernel once on tiny inputs (compiled or loaded from numba's
    cache outside the step timing)."""
    z2, o2, one = np.zeros((1, 2)), np.ones((1, 2)), np.ones(1)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    start = np.array([0, 3], dtype=np.int64)
    ids = np.zeros(1, dtype=np.int64)
    clearance_rows(np.zeros((1, 5)), z2, o2, z2, o2, one, z2, one, square, start, ids, 1)
    clearance_coefficients(np.zeros(8), np.zeros((1, 1, 1, 5)), one.reshape(1, 1, 1),
                           np.ones((1, 1, 1), dtype=np.bool_), np.zeros((1, 1, 1), dtype=np.bool_),
                           4, 1.0, one, False, False, 0, 4, 8)  # fmt: skip
    two = np.zeros(2)
    box_and_rate_bounds(np.zeros(4), np.zeros(4), np.zeros((1, 2)), 0, 1.0, 0.5, 1.0, two,
                        two, two, True, True, two, 2)  # fmt: skip
    lag_kernel(z2, o2, one, one, 0.1, 0.2, 1)
    leader_centroid(z2, 1)
    row_violation(one, np.zeros(1, dtype=np.int32), np.array([0, 1], dtype=np.int32), one,
                  one, one)  # fmt: skip
    clearance_kernel(z2, o2, one, square, start, 0.0)
    interp_scalar(0.5, np.array([0.0, 1.0]), np.array([0.0, 2.0]))
    path_preview(np.array([0.0, 1.0]), np.array([[0.0, 0.0], [1.0, 0.0]]), one, 0.1, 0.0)
    near_obstacles(z2, o2, one, square, start, 1.0)
    gather_candidates(z2, o2, one, square, start, o2, one, one, o2, 1.0)
    swept_circles_clearance_kernel(z2, o2, one, o2, 1.0)
    timed_clearance_kernel(z2, np.zeros(1), o2, one, o2)
    for nvk in (4, 5):
        shifted_plan(np.zeros((2, nvk)), np.zeros(nvk), 0.5, 0.6, 1.0, np.ones(2))
        shifted_plan(np.zeros((0, nvk)), np.zeros(nvk), 0.5, 0.6, 1.0, np.ones(2))
    affine_points(0.0, 0.0, z2, 0.0, 1.0, 1.0)
    targets_clearance(0.0, 0.0, z2, 0.0, 1.0, 1.0, o2, one, square, start)
    free = free_cells(np.zeros(2), 1.0, 1, z2, np.zeros(2), o2, one, o2, 1.0, np.zeros(2))
    least_cost_way(cost_to_go(free, np.zeros((3, 3)), 1), 1, 1, 1)
    near_points(np.zeros(2), 1.0, 1, z2, 1.0)
    viable_cells(free, 1)
