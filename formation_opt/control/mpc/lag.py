"""The lag governor: the targets slow down and stop while a robot lags so far behind
that it could come nearer than ``margin`` to an obstacle.

φ ∈ [0, 1] is the smallest, over robots i, of
``(C_i − robot_radius − margin − ‖p_i − x_i‖) / lag_allowance`` clipped to [0, 1], with
x_i the current target, C_i its exact clearance to the static obstacles and p_i the
measured robot; far from obstacles φ = 1. It scales the progress along the path and
step 0's rate windows (with a moving circle about, the progress only; and it never
holds the targets without a solve then: they must be free to give way).

Safety of the recorded robots: ``clearance(p_i) ≥ C_i − ‖p_i − x_i‖``, so every robot
keeps ``margin`` while its lag stays within ``lag_allowance``; the controller's
``stats()`` reports the worst lag (``max_robot_deviation_m``) and the smallest
``C_i − ‖p_i − x_i‖ − robot_radius`` seen (``min_lag_bound_clearance_m``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from formation_opt.control.mpc.verify import VerifiedCommand


class LagMeasures(NamedTuple):
    """One call's measures of the robots' lag behind their targets (m)."""

    min_bound: float
    """Smallest lower bound of a robot's clearance, C_i − ‖p_i − x_i‖ − robot_radius (m;
    C_i: the clearance to every obstacle; inf without robots)."""
    follower_deviation: float
    """Largest follower distance from its target (m; 0 without followers)."""
    robot_deviation: float
    """Largest robot distance from its target (m)."""
    slack: float
    """Smallest C_i − keep − ‖p_i − x_i‖ (m; C_i: the clearance to the static obstacles;
    inf without robots): what :func:`throttle` turns into φ."""


@numba.njit(cache=True)
def lag_kernel(positions: np.ndarray, targets: np.ndarray, clearances: np.ndarray,
                static_clearances: np.ndarray, radius: float, keep: float,
                n_leaders: int) -> tuple[float, float, float, float]:  # fmt: skip
    """The four :class:`LagMeasures` in one pass over the robots."""
    bound, followers, robots, slack = math.inf, 0.0, -math.inf, math.inf
    for i in range(positions.shape[0]):
        dx, dy = positions[i, 0] - targets[i, 0], positions[i, 1] - targets[i, 1]
        dev = math.sqrt(dx * dx + dy * dy)
        bound = min(bound, clearances[i] - dev - radius)
        slack = min(slack, static_clearances[i] - keep - dev)
        robots = max(robots, dev)
        if i >= n_leaders:
            followers = max(followers, dev)
    return bound, followers, robots, slack


def lag_measures(
    positions: np.ndarray, applied: VerifiedCommand, clearances: np.ndarray, radius: float,
    margin: float, n_leaders: int,
) -> LagMeasures:  # fmt: skip
    """The lag of the measured ``positions (N, 2)`` (m) behind the ``applied`` command's
    targets, whose clearances to every obstacle are ``clearances (N,)`` (m, centre to
    edge; with the moving circles where they are now), for robots of ``radius`` (m)
    that keep ``margin`` (m), the first ``n_leaders`` robots the leaders."""
    p = np.ascontiguousarray(positions, dtype=float)
    return LagMeasures(*lag_kernel(p, applied.targets, clearances, applied.static_clearances,
                                    float(radius), radius + margin, int(n_leaders)))  # fmt: skip


def throttle(slack: float, allowance: float) -> float:
    """The governor's φ from the smallest slack ``C_i − keep − ‖p_i − x_i‖`` over the
    robots (m; :attr:`LagMeasures.slack`) and ``lag_allowance`` (m; 0: φ = 1)."""
    if allowance <= 0.0:
        return 1.0
    return min(max(slack / allowance, 0.0), 1.0)
