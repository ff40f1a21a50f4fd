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

Unicycle limits
---------------
Over a step ``h`` at constant ``(v, ω)`` the look-ahead point moves by exactly
``h σ R(m) z`` with ``z = (v, ℓω)``, ``σ = sinc(ωh/2)`` and ``m = θ + ωh/2`` the
mid-step heading (:func:`unicycle_step`). With ``(v, ω)`` the last step's inputs and
``(v⁺, ω⁺)`` the next step's, the point's acceleration between the two steps is

.. math::

    a_\\ell = \\frac{\\lVert \\sigma^+ R(\\delta)\\, z^+ - \\sigma\\, z \\rVert}{h},
    \\qquad \\delta = \\frac{(\\omega + \\omega^+)\\,h}{2},

and holding ``(v⁺, ω⁺)`` for one more step gives ``2 σ⁺ |sin(ω⁺h/2)| ‖z⁺‖ / h``
(the turn of the point's velocity, about ``|ω⁺| ‖z⁺‖``). :func:`unicycle_command` with
a finite ``a_max`` picks ``(v⁺, ω⁺)`` with

- ``|v⁺| <= v_max`` and ``|ω⁺| <= omega_max``;
- tangential acceleration ``|v⁺ − v| / h <= a_max``;
- look-ahead point acceleration ``a_ℓ <= a_max``, and the same for holding ``(v⁺, ω⁺)``
  one more step.

Holding the last inputs meets all four whenever the last step met them (a robot at rest
does), so a choice always exists and the limits hold at every step by induction: the
wanted inputs are clipped to the boxes and, if a point limit is still broken, moved
back towards the held inputs (bisection) until none is. The last rule bounds the turn
rate at speed: ``|ω| ‖(v, ℓω)‖ <= a_max`` (about 1.5 rad/s at 1 m/s for
``a_max = 1.5``). :func:`unicycle_manoeuvre` rolls these limits forward to give the
motion a robot can still make (braking, braking while turning either way).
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
    *,
    a_max: float = math.inf,
    dt: float | None = None,
    current: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular velocity that move each look-ahead point at the commanded
    velocity (near-identity diffeomorphism, see the module docstring), within the limits.

    Saturation scales ``(v, ω)`` of a robot by one common factor

    .. math::

        \\sigma = \\min\\left(1,\\ \\frac{v_{max}}{|v|},\\ \\frac{\\omega_{max}}{|\\omega|}\\right),

    so that ``|v| <= v_max`` and ``|ω| <= omega_max`` while the look-ahead point still
    moves in the commanded direction (its velocity is linear in ``(v, ω)``), only slower.
    With a finite ``a_max`` the result also keeps the acceleration limits of the module
    docstring ("Unicycle limits") from the ``current`` inputs over a step ``dt``.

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
    a_max
        Acceleration limit (m/s²), > 0, of the robot along its heading and of its
        look-ahead point; ``inf`` for none.
    dt
        Step (s) over which the inputs are held; required with a finite ``a_max``.
    current
        ``(v, ω)``, each ``(N,)``: the inputs of the step before (m/s, rad/s); required
        with a finite ``a_max``. They must meet the limits themselves (inputs this
        function returned do; so do zeros).

    Returns
    -------
    v : numpy.ndarray
        ``(N,)`` linear velocities (m/s).
    omega : numpy.ndarray
        ``(N,)`` angular velocities (rad/s).

    Raises
    ------
    ValueError
        For wrong shapes, non-finite values, a command component beyond
        ``MAX_COORDINATE`` m/s, ``lookahead <= 0``, a limit ``<= 0``, or a finite ``a_max``
        without ``dt`` or ``current``.
    """
    q = checks.array("poses", poses, 3)
    u = checks.array("velocity_command", velocity_command, 2, rows=q.shape[0])
    if np.abs(u).max(initial=0.0) > checks.MAX_COORDINATE:
        raise ValueError(
            f"velocity_command: components must lie within ±{checks.MAX_COORDINATE:g} m/s"
        )
    ell = checks.scalar("lookahead", lookahead, positive=True, allow_inf=False)
    vmax = checks.scalar("v_max", v_max, positive=True)
    wmax = checks.scalar("omega_max", omega_max, positive=True)
    amax = checks.scalar("a_max", a_max, positive=True)
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    v = c * u[:, 0] + s * u[:, 1]
    omega = (-s * u[:, 0] + c * u[:, 1]) / ell
    with np.errstate(divide="ignore"):
        sigma = np.minimum(1.0, np.minimum(vmax / np.abs(v), wmax / np.abs(omega)))
    v, omega = v * sigma, omega * sigma
    if math.isinf(amax):
        return v, omega
    if dt is None or current is None:
        raise ValueError("a_max: a finite acceleration limit needs dt and current (v, omega)")
    h = checks.scalar("dt", dt, positive=True, allow_inf=False)
    v0 = checks.vector("current v", current[0], q.shape[0])
    w0 = checks.vector("current omega", current[1], q.shape[0])
    limit_unicycle_into(v0, w0, v, omega, vmax, amax, ell, h)
    return v, omega


def unicycle_point_acceleration(
    v: float, omega: float, v_next: float, omega_next: float, lookahead: float, dt: float
) -> float:
    """Acceleration of the look-ahead point between a step at ``(v, omega)`` and the next
    at ``(v_next, omega_next)``, each held for ``dt`` along its exact arc (module
    docstring, "Unicycle limits": ``‖σ⁺ R(δ) z⁺ − σ z‖ / h``).

    Parameters
    ----------
    v, omega
        Inputs of the first step (m/s, rad/s).
    v_next, omega_next
        Inputs of the second step (m/s, rad/s).
    lookahead
        Distance ℓ of the point ahead of the axle (m).
    dt
        Step h (s).

    Returns
    -------
    float
        The point's acceleration (m/s²): the second difference of its positions / h².
    """
    return _point_acceleration(v, omega, v_next, omega_next, lookahead, dt)


def braking_turn_rate(
    v: np.ndarray, a_max: float, lookahead: float, omega_max: float
) -> np.ndarray:
    """The turn rate ``ω_b`` at which the look-ahead point's turn uses half the
    acceleration budget at speed ``v``: ``ω_b ‖(v, ℓ ω_b)‖ = a_max / 2``,

    .. math::

        \\omega_b^2 = \\frac{\\sqrt{v^4 + \\ell^2 a_{max}^2} - v^2}{2 \\ell^2},

    capped at ``omega_max``: the other half is left for braking along the heading.

    Parameters
    ----------
    v
        ``(N,)`` linear speeds (m/s).
    a_max
        Acceleration limit (m/s²), finite.
    lookahead
        Distance ℓ of the point ahead of the axle (m).
    omega_max
        Turn-rate limit (rad/s).

    Returns
    -------
    numpy.ndarray
        ``(N,)`` turn rates ω_b ≥ 0 (rad/s).
    """
    v2 = np.asarray(v, dtype=float) ** 2
    ell2 = lookahead**2
    w2 = (np.sqrt(v2 * v2 + ell2 * a_max * a_max) - v2) / (2.0 * ell2)
    return np.minimum(np.sqrt(w2), omega_max)


@numba.njit(cache=True)
def _sinc(x):
    return 1.0 if x == 0.0 else math.sin(x) / x


@numba.njit(cache=True)
def _point_acceleration(v, w, v1, w1, ell, h):
    s0, s1 = _sinc(0.5 * w * h), _sinc(0.5 * w1 * h)
    d = 0.5 * (w + w1) * h
    cd, sd = math.cos(d), math.sin(d)
    zx, zy = s1 * v1, s1 * ell * w1
    return math.hypot(cd * zx - sd * zy - s0 * v, sd * zx + cd * zy - s0 * ell * w) / h


@numba.njit(cache=True)
def _within(v, w, v1, w1, amax, ell, h):
    """The point limits of the step ``(v, w) → (v1, w1)`` (module docstring)."""
    if _point_acceleration(v, w, v1, w1, ell, h) > amax:
        return False
    return _point_acceleration(v1, w1, v1, w1, ell, h) <= amax


#: Bisection steps towards the held inputs: the result is within 2⁻⁴⁰ of the boundary.
_BISECTIONS = 40


@numba.njit(cache=True)
def _towards(v, w, va, wa, vb, wb, a_max, ell, h):
    """The point farthest along the segment from the inputs ``(va, wa)`` (within the
    limits from ``(v, w)``) to ``(vb, wb)`` that is still within them (bisection)."""
    if _within(v, w, vb, wb, a_max, ell, h):
        return vb, wb
    lo, hi = 0.0, 1.0
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if _within(v, w, va + mid * (vb - va), wa + mid * (wb - wa), a_max, ell, h):
            lo = mid
        else:
            hi = mid
    return va + lo * (vb - va), wa + lo * (wb - wa)


@numba.njit(cache=True)
def limit_unicycle_into(v0, w0, v, w, v_max, a_max, ell, h):
    """Wanted inputs ``v``, ``w`` ``(N,)`` (already within ``v_max`` and ``omega_max``)
    limited in place to the acceleration limits from the last inputs ``v0``, ``w0``
    (module docstring, "Unicycle limits"; compiled).

    From the held inputs, the wanted ones clipped to the tangential box are approached
    along the straight segment, then the speed alone, then the turn rate alone, each as
    far as the point limits allow: every stage starts within the limits, so the result
    is."""
    dv = a_max * h
    for i in range(v.shape[0]):
        vc = min(max(v[i], v0[i] - dv), v0[i] + dv)
        vc = min(max(vc, -v_max), v_max)
        wc = w[i]
        a, b = _towards(v0[i], w0[i], v0[i], w0[i], vc, wc, a_max, ell, h)
        a, b = _towards(v0[i], w0[i], a, b, vc, b, a_max, ell, h)
        v[i], w[i] = _towards(v0[i], w0[i], a, b, a, wc, a_max, ell, h)


def unicycle_manoeuvre(
    poses: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    turn: float,
    steps: int,
    dt: float,
    lookahead: float,
    v_max: float,
    omega_max: float,
    a_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The motion of unicycles that brake to a stop while turning, within their limits:
    what a heading-aware backup manoeuvre can count on.

    Every step asks for ``(v, ω) = (0, turn · ω_b)`` — stop, and turn at ``turn``
    (between −1 and 1) times :func:`braking_turn_rate` ``ω_b``, the fastest turn that
    leaves half the point's acceleration budget to braking: ``0`` brakes straight, ``±1``
    brakes while turning left / right as hard as that allows — and applies what the limits of
    :func:`unicycle_command` (module docstring, "Unicycle limits") allow from the
    current inputs, along the exact arcs of :func:`unicycle_step`. This is the plant's
    own limiter, so the simulated robot can follow the result exactly.

    Parameters
    ----------
    poses
        ``(N, 3)`` poses ``(x, y, heading)`` now (m, m, rad).
    v, omega
        ``(N,)`` the inputs of the last step (m/s, rad/s), within the limits.
    turn
        Wanted turn rate as a share of :func:`braking_turn_rate`, in [−1, 1] (positive:
        left).
    steps
        Steps to roll forward, ≥ 1.
    dt
        Step (s), > 0.
    lookahead
        Distance ℓ of the controlled point ahead of the axle (m).
    v_max, omega_max, a_max
        Limits (m/s, rad/s, m/s²); finite ``omega_max`` and ``a_max``.

    Returns
    -------
    points : numpy.ndarray
        ``(steps + 1, N, 2)`` look-ahead points, now and after each step (m).
    inputs : numpy.ndarray
        ``(steps, N, 2)`` the applied ``(v, ω)`` of each step (m/s, rad/s).

    Raises
    ------
    ValueError
        For wrong shapes or values, ``turn`` outside [−1, 1], an infinite ``omega_max``
        or ``a_max``.
    """
    q = checks.array("poses", poses, 3)
    n = q.shape[0]
    lin = checks.vector("v", v, n).copy()
    ang = checks.vector("omega", omega, n).copy()
    share = float(turn) if isinstance(turn, int | float) and not isinstance(turn, bool) else None
    if share is None or not -1.0 <= share <= 1.0:
        raise ValueError(f"turn must lie in [-1, 1], got {share}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    wmax = checks.scalar("omega_max", omega_max, positive=True, allow_inf=False)
    amax = checks.scalar("a_max", a_max, positive=True, allow_inf=False)
    ell = checks.scalar("lookahead", lookahead, positive=True, allow_inf=False)
    vmax = checks.scalar("v_max", v_max, positive=True)
    h = checks.scalar("dt", dt, positive=True, allow_inf=False)
    points = np.empty((steps + 1, n, 2))
    inputs = np.empty((steps, n, 2))
    points[0] = lookahead_points(q, ell)
    for k in range(steps):
        want_v, want_w = np.zeros(n), share * braking_turn_rate(lin, amax, ell, wmax)
        limit_unicycle_into(lin, ang, want_v, want_w, vmax, amax, ell, h)
        lin, ang = want_v, want_w
        q = unicycle_step(q, lin, ang, h)
        points[k + 1] = lookahead_points(q, ell)
        inputs[k, :, 0], inputs[k, :, 1] = lin, ang
    return points, inputs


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


def limited_velocity(v: np.ndarray, a_cmd: np.ndarray, a_max: float, v_max: float,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The velocity after ``dt`` under the limited acceleration, and that acceleration.

    Parameters
    ----------
    v, a_cmd
        ``(N, 2)`` velocities (m/s) and commanded accelerations (m/s²).
    a_max, v_max, dt
        The limits (m/s², m/s; ``inf`` for none) and the step (s).

    Returns
    -------
    (v_next, applied)
        ``v + dt · applied`` with ``applied`` from :func:`limit_acceleration`, its speed
        within ``v_max`` exactly as computed (:func:`clamp_speed_into`).
    """
    applied = limit_acceleration(v, a_cmd, a_max, v_max, dt)
    v_next = v + dt * applied
    if math.isfinite(v_max):
        clamp_speed_into(v_next, v_max)
    return v_next, applied


@numba.njit(cache=True)
def clamp_speed_into(v, v_max):
    """Rows of ``v`` (``(N, 2)``, m/s) whose norm exceeds ``v_max`` in floating point
    (by rounding, after ``v + dt a``) scaled onto the disc, so that ``‖v‖ <= v_max``
    holds exactly as computed (compiled; in place)."""
    for i in range(v.shape[0]):
        norm = math.hypot(v[i, 0], v[i, 1])
        while norm > v_max:
            f = v_max / norm * (1.0 - 2.220446049250313e-16)
            v[i, 0] *= f
            v[i, 1] *= f
            norm = math.hypot(v[i, 0], v[i, 1])


@numba.njit(cache=True)
def limit_acceleration_into(v, a, a_max, v_max, dt, out):
    """:func:`limit_acceleration` on validated arrays, written into ``out`` (compiled;
    the one implementation of the limits)."""
    for i in range(v.shape[0]):
        out[i, 0], out[i, 1] = limit_one(v[i, 0], v[i, 1], a[i, 0], a[i, 1], a_max, v_max, dt)


@numba.njit(cache=True)
def limit_one(vx, vy, ax, ay, a_max, v_max, dt):
    """:func:`limit_acceleration` of one robot (velocity ``v``, command ``a``): the
    applied acceleration ``(ax, ay)`` (m/s², compiled)."""
    ax, ay = _saturate(ax, ay, a_max)
    wx, wy = vx + dt * ax, vy + dt * ay
    speed = math.hypot(wx, wy)
    if speed > v_max:
        wx, wy = _reachable_velocity(vx, vy, wx, wy, speed, v_max, a_max * dt)
        ax, ay = (wx - vx) / dt, (wy - vy) / dt
    return ax, ay


@numba.njit(cache=True)
def unicycle_point_step(x, y, heading, wx, wy, lookahead, v_max, omega_max, dt):
    """One step of a unicycle asked to move its look-ahead point at ``w`` (m/s):
    :func:`unicycle_command` (without ``a_max``) then the exact arc of
    :func:`unicycle_step` from the axle pose ``(x, y, heading)`` (m, m, rad); returns
    the new axle pose (heading not wrapped; compiled)."""
    c, s = math.cos(heading), math.sin(heading)
    lin = c * wx + s * wy
    omega = (-s * wx + c * wy) / lookahead
    sigma = 1.0
    if lin != 0.0:
        sigma = min(sigma, v_max / abs(lin))
    if omega != 0.0:
        sigma = min(sigma, omega_max / abs(omega))
    lin, omega = lin * sigma, omega * sigma
    half = 0.5 * omega * dt
    mid = heading + half
    dist = lin * dt * _sinc(half)
    return x + dist * math.cos(mid), y + dist * math.sin(mid), heading + omega * dt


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
