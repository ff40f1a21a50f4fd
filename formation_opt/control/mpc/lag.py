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

import numpy as np


def throttle(
    static_clearances: np.ndarray, deviation: np.ndarray, keep: float, allowance: float
) -> float:
    """The governor's φ from the targets' clearances to the static obstacles ``(N,)``
    (m, centre to edge), the robots' distances from their targets ``(N,)`` (m), the
    clearance ``keep`` = robot_radius + margin (m) and ``lag_allowance`` (m; 0: φ = 1)."""
    if allowance <= 0.0:
        return 1.0
    slack = float((static_clearances - keep - deviation).min(initial=math.inf))
    return min(max(slack / allowance, 0.0), 1.0)
