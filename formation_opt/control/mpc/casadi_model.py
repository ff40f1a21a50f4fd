"""The optimised controller's model in CasADi: the reference the compiled kernels of
:mod:`~formation_opt.control.mpc.model` are checked against (the targets and the
gradient and value of one clearance row, of a circle or of a polygon; see that module's
docstring for the maths).
"""

from __future__ import annotations

import casadi as ca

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


def casadi_halfplane_row_function() -> ca.Function:
    """CasADi ``Function`` ``(z̄ (5), geometry (10)) -> (gradient (5), value)`` of one
    polygon row, geometry = ``(P (2), t (2), r (2), q (2), ν (2))`` with q the
    polygon's point nearest to x̄ and ν its outward unit normal there; value =
    ν·(x̄ − q), the signed distance."""
    z = ca.SX.sym("z", 5)
    geo = ca.SX.sym("geo", 10)
    x = casadi_target(z, geo[0:2], geo[2:4], geo[4:6])
    nu = geo[8:10]
    value = ca.dot(nu, x - geo[6:8])
    grad = ca.gradient(value, z)
    return ca.Function("halfplane_row", [z, geo], [grad, value])
