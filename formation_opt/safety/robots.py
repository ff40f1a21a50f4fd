"""Robot models on plain arrays: differential-drive (unicycle) robots driven through a
look-ahead point, and the speed / acceleration limits of a double integrator.

Conventions: positions and velocities ``(N, 2)`` in m and m/s, poses ``(N, 3)`` as
``(x, y, heading)`` with the heading in radians, accelerations in m/s², time in s.

Unicycle and its look-ahead point
---------------------------------
A unicycle at ``(x, y, θ)`` with linear speed ``v`` and turn rate ``ω`` moves as
``ẋ = v cos θ``, ``ẏ = v sin θ``, ``θ̇ = ω``. The point ``ℓ`` ahead of the axle,

.. math::

    p_\\ell = \\begin{pmatrix} x + \\ell\\cos\\theta \\\\ y + \\ell\\sin\\theta \\end{pmatrix},
    \\qquad
    \\dot p_\\ell = \\underbrace{\\begin{pmatrix} \\cos\\theta & -\\ell\\sin\\theta \\\\
    \\sin\\theta & \\ell\\cos\\theta \\end{pmatrix}}_{R(\\theta)\\,\\mathrm{diag}(1,\\ \\ell)}
    \\begin{pmatrix} v \\\\ \\omega \\end{pmatrix},

moves like a single integrator: the matrix is invertible for ``ℓ > 0`` (the near-identity
diffeomorphism), so any velocity ``u`` of the point is produced exactly by

.. math::

    v = u_x\\cos\\theta + u_y\\sin\\theta, \\qquad
    \\omega = (-u_x\\sin\\theta + u_y\\cos\\theta) / \\ell .

The robot's disc stays within ``ℓ`` of the controlled point.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from formation_opt.core import checks


def lookahead_points(poses: np.ndarray, lookahead: float) -> np.ndarray:
    """The points ``lookahead`` ahead of each axle centre.

    Parameters
    ----------
    poses
        ``(N, 3)`` poses ``(x, y, heading)`` (m, m, rad).
    lookahead
        Distance ℓ > 0 ahead of the axle centre (m).

    Returns
    -------
    numpy.ndarray
        ``(N, 2)`` positions ``(x + ℓ cos θ, y + ℓ sin θ)`` (m).

    Raises
    ------
    ValueError
        For a wrong shape, a non-finite pose or ``lookahead <= 0``.
    """
    q = checks.array("poses", poses, 3)
    ell = checks.scalar("lookahead", lookahead, positive=True, allow_inf=False)
    return q[:, :2] + ell * np.column_stack([np.cos(q[:, 2]), np.sin(q[:, 2])])


def unicycle_command(
    poses: np.ndarray,
    velocity_command: np.ndarray,
    lookahead: float = 0.2,
    v_max: float = math.inf,
    omega_max: float = math.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular velocity that move each look-ahead point at the commanded
    velocity (near-identity diffeomorphism, see the module docstring).

    Saturation scales ``(v, ω)`` of a robot by one common factor

    .. math::

        \\sigma = \\min\\left(1,\\ \\frac{v_{max}}{|v|},\\ \\frac{\\omega_{max}}{|\\omega|}\\right),

    so that ``|v| <= v_max`` and ``|ω| <= omega_max`` while the look-ahead point still
    moves in the commanded direction (its velocity is linear in ``(v, ω)``), only slower.

    Parameters
    ----------
    poses
        ``(N, 3)`` poses ``(x, y, heading)`` (m, m, rad).
    velocity_command
        ``(N, 2)`` wanted velocity of each look-ahead point (m/s).
    lookahead
        Distance ℓ > 0 of the controlled point ahead of the axle (m).
    v_max
        Speed limit (m/s), > 0; ``inf`` for none. ``v`` may be negative (reversing).
    omega_max
        Turn-rate limit (rad/s), > 0; ``inf`` for none.

    Returns
    -------
    v : numpy.ndarray
        ``(N,)`` linear velocities (m/s).
    omega : numpy.ndarray
        ``(N,)`` angular velocities (rad/s).

    Raises
    ------
    ValueError
        For wrong shapes, non-finite values, ``lookahead <= 0`` or a limit ``<= 0``.
    """
    q = checks.array("poses", poses, 3)
    u = checks.array("velocity_command", velocity_command, 2, rows=q.shape[0])
    ell = checks.scalar("lookahead", lookahead, positive=True, allow_inf=False)
    vmax = checks.scalar("v_max", v_max, positive=True)
    wmax = checks.scalar("omega_max", omega_max, positive=True)
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    v = c * u[:, 0] + s * u[:, 1]
    omega = (-s * u[:, 0] + c * u[:, 1]) / ell
    with np.errstate(divide="ignore"):
        sigma = np.minimum(1.0, np.minimum(vmax / np.abs(v), wmax / np.abs(omega)))
    return v * sigma, omega * sigma


def unicycle_step(poses: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Poses after ``dt`` at constant ``(v, ω)``: the exact arc.

    .. math::

        \\begin{pmatrix} x^+ \\\\ y^+ \\end{pmatrix} =
        \\begin{pmatrix} x \\\\ y \\end{pmatrix} + v\\,\\Delta t\\,
        \\operatorname{sinc}\\!\\left(\\tfrac{\\omega\\Delta t}{2}\\right)
        \\begin{pmatrix} \\cos(\\theta + \\omega\\Delta t/2) \\\\
        \\sin(\\theta + \\omega\\Delta t/2) \\end{pmatrix}, \\qquad
        \\theta^+ = \\theta + \\omega\\,\\Delta t,

    with ``sinc(x) = sin(x)/x`` (``= 1`` at 0), which is the closed-form integral of the
    unicycle for constant inputs and is exact for straight lines (``ω = 0``) too. The
    returned heading is wrapped to ``[-π, π)``.

    Parameters
    ----------
    poses
        ``(N, 3)`` poses ``(x, y, heading)`` (m, m, rad).
    v
        ``(N,)`` linear velocities (m/s).
    omega
        ``(N,)`` angular velocities (rad/s).
    dt
        Step (s), > 0.

    Returns
    -------
    numpy.ndarray
        ``(N, 3)`` new poses.

    Raises
    ------
    ValueError
        For wrong shapes, non-finite values or ``dt <= 0``.
    """
    q = checks.array("poses", poses, 3)
    n = q.shape[0]
    vv = checks.vector("v", v, n)
    ww = checks.vector("omega", omega, n)
    h = checks.scalar("dt", dt, positive=True, allow_inf=False)
    half = 0.5 * ww * h
    mid = q[:, 2] + half
    dist = vv * h * np.sinc(half / np.pi)  # numpy's sinc is sin(πx)/(πx)
    out = np.empty_like(q)
    out[:, 0] = q[:, 0] + dist * np.cos(mid)
    out[:, 1] = q[:, 1] + dist * np.sin(mid)
    out[:, 2] = (q[:, 2] + ww * h + np.pi) % (2.0 * np.pi) - np.pi
    return out


def limit_acceleration(
    velocities: np.ndarray, accelerations: np.ndarray, a_max: float, v_max: float, dt: float
) -> np.ndarray:
    """The acceleration a double integrator actually applies under its limits.

    With the semi-implicit Euler step ``v⁺ = v + a Δt`` of the simulator, the applied
    acceleration is ``a = (w − v)/Δt``, where ``w`` is the velocity closest to the
    commanded ``v + sat(a_cmd) Δt`` in the set of velocities reachable within the limits,

    .. math::

        \\mathcal W = \\{w : \\|w\\| \\le v_{max}\\} \\cap
        \\{w : \\|w - v\\| \\le a_{max}\\Delta t\\}, \\qquad
        \\operatorname{sat}(a) = a\\,\\min\\left(1, \\frac{a_{max}}{\\|a\\|}\\right).

    Both limits are on norms, never per component. A command inside the limits is
    applied unchanged. When ``‖v‖ <= v_max`` (the normal case), ``w`` is simply the
    radial projection of ``v + sat(a) Δt`` onto the speed disc. When the robot is
    already faster than ``v_max + a_max Δt`` (the set is empty) it brakes at ``a_max``
    against its velocity.

    Parameters
    ----------
    velocities
        ``(N, 2)`` current velocities (m/s).
    accelerations
        ``(N, 2)`` commanded accelerations (m/s²).
    a_max
        Acceleration limit (m/s²), > 0; ``inf`` for none.
    v_max
        Speed limit (m/s), > 0; ``inf`` for none.
    dt
        Integration step (s), > 0.

    Returns
    -------
    numpy.ndarray
        ``(N, 2)`` applied accelerations: ``‖a‖ <= a_max`` and ``‖v + a Δt‖ <= v_max``
        (up to rounding) whenever ``‖v‖ <= v_max + a_max Δt``.

    Raises
    ------
    ValueError
        For wrong shapes, non-finite arrays, NaN or non-positive limits, or ``dt <= 0``.
    """
    v = checks.array("velocities", velocities, 2)
    a = checks.array("accelerations", accelerations, 2, rows=v.shape[0])
    amax = checks.scalar("a_max", a_max, positive=True)
    vmax = checks.scalar("v_max", v_max, positive=True)
    h = checks.scalar("dt", dt, positive=True, allow_inf=False)
    out = np.empty_like(a)
    limit_acceleration_into(v, a, amax, vmax, h, out)
    return out


def saturate_norm(x: np.ndarray, limit: float) -> np.ndarray:
    """Rows of ``x`` scaled down to norm ``limit`` where longer (direction kept).

    Parameters
    ----------
    x
        ``(N, 2)`` vectors.
    limit
        Largest norm (``inf`` for none).

    Returns
    -------
    numpy.ndarray
        A new ``(N, 2)`` array.
    """
    out = np.array(x, dtype=float)
    saturate_norm_into(out, float(limit))
    return out


@numba.njit(cache=True)
def _saturate(x, y, limit):
    norm = math.hypot(x, y)
    if norm > limit:
        return x * limit / norm, y * limit / norm
    return x, y


@numba.njit(cache=True)
def saturate_norm_into(x, limit):
    """:func:`saturate_norm` in place on an ``(N, 2)`` float array (compiled)."""
    for i in range(x.shape[0]):
        x[i, 0], x[i, 1] = _saturate(x[i, 0], x[i, 1], limit)


@numba.njit(cache=True)
def limit_acceleration_into(v, a, a_max, v_max, dt, out):
    """:func:`limit_acceleration` on validated arrays, written into ``out`` (compiled;
    the one implementation of the limits)."""
    rho = a_max * dt
    for i in range(v.shape[0]):
        ax, ay = _saturate(a[i, 0], a[i, 1], a_max)
        wx, wy = v[i, 0] + dt * ax, v[i, 1] + dt * ay
        speed = math.hypot(wx, wy)
        if speed > v_max:
            wx, wy = _reachable_velocity(v[i, 0], v[i, 1], wx, wy, speed, v_max, rho)
            ax, ay = (wx - v[i, 0]) / dt, (wy - v[i, 1]) / dt
        out[i, 0], out[i, 1] = ax, ay


@numba.njit(cache=True)
def _reachable_velocity(vx, vy, wx, wy, w_norm, vmax, rho):
    """The point of ``{‖x‖ <= vmax} ∩ {‖x − v‖ <= rho}`` closest to ``w`` (given
    ``‖w − v‖ <= rho`` and ``‖w‖ = w_norm > vmax``); ``v`` reduced by ``rho`` against its
    direction when the set is empty."""
    rx, ry = wx * vmax / w_norm, wy * vmax / w_norm
    if math.hypot(rx - vx, ry - vy) <= rho:
        return rx, ry  # projection onto the speed disc, inside the reachable disc
    d = math.hypot(vx, vy)  # > vmax here (else the radial point is reachable)
    ux, uy = vx / d, vy / d
    if d - rho >= vmax:
        return vx - rho * ux, vy - rho * uy  # empty set: brake as hard as allowed
    # the closest point is a corner of the lens: an intersection of the two circles
    x = (d * d + vmax * vmax - rho * rho) / (2.0 * d)
    y = math.sqrt(max(vmax * vmax - x * x, 0.0))
    c1x, c1y = x * ux - y * uy, x * uy + y * ux
    c2x, c2y = x * ux + y * uy, x * uy - y * ux
    if math.hypot(c1x - wx, c1y - wy) <= math.hypot(c2x - wx, c2y - wy):
        return c1x, c1y
    return c2x, c2y
