"""The optimised controller's model in CasADi, and the QP rows built from it
(``affine.model = "casadi"``).

The targets, and the value and gradient of one clearance row of a circle or of a
polygon, are CasADi ``Function`` s (symbolics and automatic derivatives; see
:mod:`~formation_opt.control.mpc.model` for the maths). :class:`CasadiRows` evaluates
them for every robot, step and candidate obstacle and keeps each robot's ``slots``
nearest: the same rows as the compiled kernel
:func:`~formation_opt.control.mpc.model.clearance_rows`, from the symbolic model. A
change of the model written here (a different target map or clearance function)
changes the rows of the QP when this model is selected.

This module imports CasADi; nothing imports it unless ``model = "casadi"`` is chosen
(:func:`~formation_opt.control.mpc.row_models.row_model`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from formation_opt.control.mpc.model import RowArrays, candidate_contacts

#: Added under the square root of a distance so its derivative stays finite (m²).
_DIST_EPS = 1e-12


def casadi_target(
    z: ca.SX | ca.MX, centre: ca.SX | ca.MX, tangent: ca.SX | ca.MX, offset: ca.SX | ca.MX
) -> ca.SX | ca.MX:
    """Symbolic target ``x(z)`` (m) of one robot: ``z = (θ, a, b, α, β)``, path point
    ``centre`` (m), unit ``tangent``, nominal ``offset`` (m)."""
    th, a, b, al, be = z[0], z[1], z[2], z[3], z[4]
    normal = ca.vertcat(-tangent[1], tangent[0])
    c, s = ca.cos(th), ca.sin(th)
    vx, vy = a * offset[0], b * offset[1]
    return centre + al * tangent + be * normal + ca.vertcat(c * vx - s * vy, s * vx + c * vy)


def casadi_target_function() -> ca.Function:
    """CasADi ``Function`` ``(z̄ (5), geometry (6)) -> x̄ (2)`` of one robot's target
    (m), geometry = ``(P (2), t (2), r (2))``."""
    z = ca.SX.sym("z", 5)
    geo = ca.SX.sym("geo", 6)
    x = casadi_target(z, geo[0:2], geo[2:4], geo[4:6])
    return ca.Function("target", [z, geo], [x])


def casadi_row_function() -> ca.Function:
    """CasADi ``Function`` ``(z̄ (5), geometry (9)) -> (gradient (5), slack)`` of one
    clearance row, geometry = ``(P (2), t (2), r (2), c (2), R)``; slack = ‖x̄ − c‖ − R
    (m)."""
    z = ca.SX.sym("z", 5)
    geo = ca.SX.sym("geo", 9)
    x = casadi_target(z, geo[0:2], geo[2:4], geo[4:6])
    d = x - geo[6:8]
    dist = ca.sqrt(ca.dot(d, d) + _DIST_EPS)
    grad = ca.mtimes((d / dist).T, ca.jacobian(x, z)).T
    return ca.Function("clearance_row", [z, geo], [grad, dist - geo[8]])


def casadi_halfplane_row_function() -> ca.Function:
    """CasADi ``Function`` ``(z̄ (5), geometry (10)) -> (gradient (5), value)`` of one
    polygon row, geometry = ``(P (2), t (2), r (2), q (2), ν (2))`` with q the
    polygon's point nearest to x̄ and ν its outward unit normal there; value =
    ν·(x̄ − q) (m), the signed distance."""
    z = ca.SX.sym("z", 5)
    geo = ca.SX.sym("geo", 10)
    x = casadi_target(z, geo[0:2], geo[2:4], geo[4:6])
    nu = geo[8:10]
    value = ca.dot(nu, x - geo[6:8])
    grad = ca.gradient(value, z)
    return ca.Function("halfplane_row", [z, geo], [grad, value])


def _evaluate(fun: ca.Function, z: np.ndarray, geo: np.ndarray) -> tuple[np.ndarray, ...]:
    """``fun`` at every row of ``z (K, 5)`` and ``geo (K, ·)`` (one call, the columns
    evaluated in parallel): its outputs as ``(K, ·)`` arrays."""
    out = fun(z.T, geo.T)
    outs = out if isinstance(out, tuple | list) else (out,)
    return tuple(np.asarray(o).T for o in outs)


class CasadiRows:
    """The clearance rows of one QP step from the CasADi model: a drop-in for
    :func:`~formation_opt.control.mpc.model.clearance_rows` (same arguments, same
    results).

    Per robot and step: the circle rows (:func:`casadi_row_function`, every candidate
    circle at its position at the step's time) and the polygon rows
    (:func:`casadi_halfplane_row_function` at the polygon's point nearest to the target
    of :func:`casadi_target_function`). The candidates are ranked by their signed
    distance from that target (the geometric query
    :func:`~formation_opt.control.mpc.model.candidate_contacts`, also the compiled
    kernel's ranking); the ``slots`` nearest fill the slots in increasing order (ties:
    circles first, then by index).
    """

    def __init__(self) -> None:
        self.target = casadi_target_function()
        self.circle = casadi_row_function()
        self.plane = casadi_halfplane_row_function()

    def __call__(self, lin: np.ndarray, preview: np.ndarray, tangents: np.ndarray,
                 offsets: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                 velocities: np.ndarray, ahead: np.ndarray, poly_vertices: np.ndarray,
                 poly_start: np.ndarray, poly_ids: np.ndarray, slots: int) -> RowArrays:  # fmt: skip
        """Rows of every robot against its ``slots`` nearest obstacles; arguments and
        results as in :func:`~formation_opt.control.mpc.model.clearance_rows`."""
        h, n, m, nq = lin.shape[0], offsets.shape[0], radii.shape[0], poly_ids.shape[0]
        total = m + nq
        grad = np.zeros((h, n, slots, 5))
        slack = np.zeros((h, n, slots))
        valid = np.zeros((h, n, slots), dtype=np.bool_)
        moving = np.zeros((h, n, slots), dtype=np.bool_)
        if total == 0:
            return grad, slack, valid, moving
        # one row per (k, i): z̄_k and (P_k, t_k, r_i); the targets x̄ rank the candidates
        z = np.repeat(lin, n, axis=0)
        robot = np.column_stack(
            [
                np.repeat(preview, n, axis=0),
                np.repeat(tangents, n, axis=0),
                np.tile(offsets, (h, 1)),
            ]
        )
        (x,) = _evaluate(self.target, z, robot)
        at = centres[None, :, :] + ahead[:, None, None] * velocities[None, :, :]  # (H, M, 2)
        at = np.ascontiguousarray(np.repeat(at, n, axis=0))  # (H·N, M, 2)
        dist, contact = candidate_contacts(
            np.ascontiguousarray(x), at, radii, poly_vertices, poly_start, poly_ids
        )
        grads, values = [], []
        if m:  # (k, i, o): circle o where it is at step k
            geo = np.column_stack(
                [np.repeat(robot, m, axis=0), at.reshape(-1, 2), np.tile(radii, h * n)]
            )
            g, v = _evaluate(self.circle, np.repeat(z, m, axis=0), geo)
            grads.append(g.reshape(h * n, m, 5))
            values.append(v.reshape(h * n, m))
        if nq:  # (k, i, p): the separating half-plane at polygon p's nearest point
            geo = np.column_stack([np.repeat(robot, nq, axis=0), contact.reshape(-1, 4)])
            g, v = _evaluate(self.plane, np.repeat(z, nq, axis=0), geo)
            grads.append(g.reshape(h * n, nq, 5))
            values.append(v.reshape(h * n, nq))
        g_all = np.concatenate(grads, axis=1)
        v_all = np.concatenate(values, axis=1)
        used = min(slots, total)
        order = np.argsort(dist, axis=1, kind="stable")[:, :used]
        rows = np.arange(h * n)[:, None]
        grad[:, :, :used] = g_all[rows, order].reshape(h, n, used, 5)
        slack[:, :, :used] = v_all[rows, order].reshape(h, n, used)
        valid[:, :, :used] = True
        is_moving = np.r_[np.any(velocities != 0.0, axis=1), np.zeros(nq, dtype=np.bool_)]
        moving[:, :, :used] = is_moving[order].reshape(h, n, used)
        return grad, slack, valid, moving
