"""The controller's model: where the targets are, and their derivatives.

One horizon step k has the decision variables ``z_k = (θ_k, a_k, b_k, α_k, β_k)``:
rotation (rad), scale along / across the formation's own x axis (uniform: a = b = s),
and the centroid shift (m) along the path tangent t_k and its normal n_k. Robot i's
target is

.. math::

    x_{k,i} = P_k + α_k t_k + β_k n_k + R(θ_k)\\,\\mathrm{diag}(a_k, b_k)\\, r_i .

A circle obstacle (centre c, radius R) becomes the half-plane tangent at the point of
the (inflated) circle nearest to the linearisation point x̄ (unit normal
``ν = (x̄ − c)/‖x̄ − c‖``): ``ν·(x − c) ≥ R + robot_radius + margin``. The half-plane lies
outside the circle, so a point satisfying it is collision-free (convex inner
approximation). Linearised in z about z̄ the row is
``ν·J Δz ≥ R + need − ‖x̄ − c‖``.

:func:`casadi_row_function` is the reference model (CasADi symbolics and automatic
derivatives; also used by the IPOPT baseline). The loop evaluates the same formulas with
the compiled kernel :func:`clearance_rows`, because a mapped CasADi ``SX`` function
costs ≈ 0.27 ms for the 210 rows at N = 7 (≈ 1.8 ms at N = 50), more than the whole
step budget; ``tests/test_mpc_model.py`` checks the two agree.
"""

from __future__ import annotations

import math

import casadi as ca
import numba
import numpy as np

#: Added under the square root of a distance so its derivative stays finite (m²).
_DIST_EPS = 1e-12


def casadi_target(
    z: ca.SX | ca.MX, centre: ca.SX | ca.MX, tangent: ca.SX | ca.MX, offset: ca.SX | ca.MX
) -> ca.SX | ca.MX:
    """Symbolic target ``x(z)`` of one robot (see module docstring)."""
    th, a, b, al, be = z[0], z[1], z[2], z[3], z[4]
    normal = ca.vertcat(-tangent[1], tangent[0])
    c, s = ca.cos(th), ca.sin(th)
    vx, vy = a * offset[0], b * offset[1]
    return centre + al * tangent + be * normal + ca.vertcat(c * vx - s * vy, s * vx + c * vy)


def casadi_row_function() -> ca.Function:
    """CasADi ``Function`` ``(z̄ (5), geometry (9)) -> (gradient (5), slack)`` of one
    clearance row, geometry = ``(P (2), t (2), r (2), c (2), R)``; slack = ‖x̄ − c‖ − R."""
    z = ca.SX.sym("z", 5)
    geo = ca.SX.sym("geo", 9)
    x = casadi_target(z, geo[0:2], geo[2:4], geo[4:6])
    d = x - geo[6:8]
    dist = ca.sqrt(ca.dot(d, d) + _DIST_EPS)
    grad = ca.mtimes((d / dist).T, ca.jacobian(x, z)).T
    return ca.Function("clearance_row", [z, geo], [grad, dist - geo[8]])


@numba.njit(cache=True)
def targets_horizon(lin: np.ndarray, preview: np.ndarray, tangents: np.ndarray,
                    offsets: np.ndarray) -> np.ndarray:  # fmt: skip
    """Targets ``(H, N, 2)`` (m) at the points ``lin (H, 5)`` of z."""
    h, n = lin.shape[0], offsets.shape[0]
    out = np.empty((h, n, 2))
    for k in range(h):
        th, a, b, al, be = lin[k, 0], lin[k, 1], lin[k, 2], lin[k, 3], lin[k, 4]
        c, s = math.cos(th), math.sin(th)
        tx, ty = tangents[k, 0], tangents[k, 1]
        bx = preview[k, 0] + al * tx - be * ty
        by = preview[k, 1] + al * ty + be * tx
        for i in range(n):
            vx, vy = a * offsets[i, 0], b * offsets[i, 1]
            out[k, i, 0] = bx + c * vx - s * vy
            out[k, i, 1] = by + s * vx + c * vy
    return out


@numba.njit(cache=True)
def clearance_rows(lin: np.ndarray, preview: np.ndarray, tangents: np.ndarray,
                   offsets: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                   slots: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Linearised clearance rows of every robot against its ``slots`` nearest obstacles.

    Parameters
    ----------
    lin
        ``(H, 5)`` linearisation point z̄ per step.
    preview, tangents
        ``(H, 2)`` path point P_k (m) and unit tangent t_k per step.
    offsets
        ``(N, 2)`` nominal offsets r_i (m).
    centres, radii
        Candidate obstacles ``(M, 2)``, ``(M,)`` (m).
    slots
        Rows per robot and step.

    Returns
    -------
    grad, slack, valid
        ``(H, N, slots, 5)`` ν·∂x/∂z, ``(H, N, slots)`` ‖x̄ − c‖ − R (m) and whether the
        slot holds an obstacle (fewer than ``slots`` candidates leave empty slots).
    """
    h, n, m = lin.shape[0], offsets.shape[0], radii.shape[0]
    grad = np.zeros((h, n, slots, 5))
    slack = np.zeros((h, n, slots))
    valid = np.zeros((h, n, slots), dtype=np.bool_)
    dist = np.empty(m)
    taken = np.zeros(m, dtype=np.bool_)
    for k in range(h):
        th, a, b, al, be = lin[k, 0], lin[k, 1], lin[k, 2], lin[k, 3], lin[k, 4]
        c, s = math.cos(th), math.sin(th)
        tx, ty = tangents[k, 0], tangents[k, 1]
        bx = preview[k, 0] + al * tx - be * ty
        by = preview[k, 1] + al * ty + be * tx
        for i in range(n):
            rx, ry = offsets[i, 0], offsets[i, 1]
            vx, vy = a * rx, b * ry
            x = bx + c * vx - s * vy
            y = by + s * vx + c * vy
            # columns of ∂x/∂z: θ, a, b, α, β
            jx0, jy0 = -s * vx - c * vy, c * vx - s * vy
            jx1, jy1 = c * rx, s * rx
            jx2, jy2 = -s * ry, c * ry
            for o in range(m):
                dist[o] = math.hypot(x - centres[o, 0], y - centres[o, 1]) - radii[o]
                taken[o] = False
            for q in range(min(slots, m)):
                best = -1
                for o in range(m):
                    if not taken[o] and (best < 0 or dist[o] < dist[best]):
                        best = o
                taken[best] = True
                dx, dy = x - centres[best, 0], y - centres[best, 1]
                nd = math.sqrt(dx * dx + dy * dy + _DIST_EPS)
                nx, ny = dx / nd, dy / nd
                grad[k, i, q, 0] = nx * jx0 + ny * jy0
                grad[k, i, q, 1] = nx * jx1 + ny * jy1
                grad[k, i, q, 2] = nx * jx2 + ny * jy2
                grad[k, i, q, 3] = nx * tx + ny * ty
                grad[k, i, q, 4] = -nx * ty + ny * tx
                slack[k, i, q] = nd - radii[best]
                valid[k, i, q] = True
    return grad, slack, valid
