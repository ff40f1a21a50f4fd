"""The paper's heuristic affine parameters (Sec. 3.3, Eqs. 23–34; algorithm.md §4–5).

Every step, with the measured leader centroid p_cm:

- the path index advances when ‖P(if) − p_cm‖ < p_tar,min (Eq. 24);
- θ = atan2 of P(if) − p_cm (held when that vector is shorter than p_tar,min);
- s = 1 if d ≥ k_dmax, else d / k_dmax, with d the distance from p_cm to the nearest
  obstacle edge (uniform: ``s_par = s_perp = s``; the paper's rule has no lower bound,
  ``affine.heuristic_bounds = true`` clips it to [s_min, s_max]);
- leader targets ``P(if) + R(θ) diag(s, s) (r_l − r̄_l)`` (absolute form of Eq. 25).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from formation_opt.controllers.base import (
    ControlContext,
    Controller,
    LeaderCommand,
    leader_targets,
)


@numba.njit(cache=True)
def heuristic_parameters(
    positions: np.ndarray,
    n_leaders: int,
    path: np.ndarray,
    index: int,
    theta: float,
    centres: np.ndarray,
    radii: np.ndarray,
    ptar_min: float,
    k_dmax: float,
    advance: bool,
) -> tuple[int, float, float]:
    """One step of the paper's rule.

    Parameters
    ----------
    positions
        ``(N, 2)`` measured positions (m), leaders first.
    n_leaders
        N_l.
    path
        ``(K, 2)`` path points (m).
    index, theta
        Current path index and rotation θ (rad).
    centres, radii
        Obstacles ``(M, 2)``, ``(M,)`` (m).
    ptar_min, k_dmax
        Index-advance distance and the scale rule's threshold (m).
    advance
        Whether the index may advance (False at t = 0, Eq. 24).

    Returns
    -------
    (index, theta, s)
        New path index, θ (rad) and the unclipped scale s = min(1, d / k_dmax).
    """
    cx = 0.0
    cy = 0.0
    for j in range(n_leaders):
        cx += positions[j, 0]
        cy += positions[j, 1]
    cx /= n_leaders
    cy /= n_leaders
    last = path.shape[0] - 1
    if advance and index < last and math.hypot(path[index, 0] - cx, path[index, 1] - cy) < ptar_min:
        index += 1
    dx = path[index, 0] - cx
    dy = path[index, 1] - cy
    if math.hypot(dx, dy) >= ptar_min:
        theta = math.atan2(dy, dx)
    d = np.inf
    for o in range(centres.shape[0]):
        c = math.hypot(cx - centres[o, 0], cy - centres[o, 1]) - radii[o]
        if c < d:
            d = c
    s = 1.0 if d >= k_dmax else max(d, 0.0) / k_dmax
    return index, theta, s


class HeuristicController(Controller):
    """The paper's update rules, faithfully (see module docstring)."""

    name = "heuristic"

    def reset(self, context: ControlContext) -> None:
        """Start at path index 0 with θ = 0, s = 1."""
        sc = context.scenario
        self._n_leaders = sc.n_leaders
        self._path = np.ascontiguousarray(context.path.points, dtype=float)
        self._offsets = context.graph.nominal_leader_offsets
        self._centres = np.ascontiguousarray(context.centres, dtype=float)
        self._radii = np.ascontiguousarray(context.radii, dtype=float)
        self._ptar_min = sc.control.ptar_min
        self._k_dmax = sc.k_dmax
        self._bounds = (sc.affine.s_min, sc.affine.s_max) if sc.affine.heuristic_bounds else None
        self._index = 0
        self._theta = 0.0

    def command(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> LeaderCommand:
        """Leader targets from the paper's rule for the measured ``positions``."""
        index, theta, s = heuristic_parameters(
            positions, self._n_leaders, self._path, self._index, self._theta,
            self._centres, self._radii, self._ptar_min, self._k_dmax, t > 0.0,
        )  # fmt: skip
        if self._bounds is not None:
            s = min(max(s, self._bounds[0]), self._bounds[1])
        self._index, self._theta = index, theta
        centre = self._path[index]
        targets = leader_targets(centre, self._offsets, theta, s, s)
        return LeaderCommand(targets, centre, theta, s, s, index)

    @property
    def path_done(self) -> bool:
        """True once the index is at the last path point."""
        return self._index == len(self._path) - 1
