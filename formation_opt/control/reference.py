"""The leaders' reference between two controller calls: the current plan as a smooth
curve in time.

A controller's plan is a few knots — times ``t_0 < t_1 < …`` (s) and the leaders'
planned targets ``X_i`` ``(N_l, 2)`` (m) at each. :class:`LeaderPlan` passes a cubic
spline through them (C²: targets, velocities and accelerations are continuous in t):

- at the first knot the first segment is a parabola (the second derivative of the first
  two knots equal), so the plan's acceleration at the call time is not forced to zero;
- at the last knot the velocity is zero (clamped), and from then on the plan holds the
  last targets with zero velocity and acceleration: beyond its knots a controller has
  planned nothing, and holding what it planned last is the safe extrapolation.

One knot is a held plan (constant targets, zero velocity and acceleration).

A plan may hand over to a later one at a given time (:meth:`LeaderPlan.then`): what a
controller that has already solved for a later time plans from then on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

#: A sample this close before a hand-over time is the later plan's (s).
HANDOVER_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class Reference:
    """The leaders' plan sampled at one time.

    Attributes
    ----------
    t
        The time sampled (s).
    targets
        ``(N_l, 2)`` leader target positions (m).
    velocities
        ``(N_l, 2)`` their velocities (m/s).
    accelerations
        ``(N_l, 2)`` their accelerations (m/s²).
    """

    t: float
    targets: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


class LeaderPlan:
    """The leaders' plan through knots (module docstring). The spline is fitted on the
    first :meth:`sample`: a plan nobody samples costs nothing.

    Parameters
    ----------
    knots
        A function giving the knots: ``(m,)`` strictly increasing times (s), ``m >= 1``,
        and ``(m, N_l, 2)`` the leaders' targets at them (m).
    """

    __slots__ = ("_h", "_knots", "_moments", "_n", "_times", "_values")

    def __init__(self, knots: Callable[[], tuple[np.ndarray, np.ndarray]]) -> None:
        self._knots: Callable[[], tuple[np.ndarray, np.ndarray]] | None = knots
        self._times = self._values = self._h = self._moments = None
        self._n = 0

    @classmethod
    def through(cls, times: np.ndarray, targets: np.ndarray) -> LeaderPlan:
        """The plan through the knots ``times`` ``(m,)`` (s) and ``targets``
        ``(m, N_l, 2)`` (m)."""
        return cls(lambda: (times, targets))

    @classmethod
    def held(cls, t: float, targets: np.ndarray) -> LeaderPlan:
        """The plan that holds ``targets`` ``(N_l, 2)`` (m) from time ``t`` (s) on."""
        return cls(lambda: (np.array([t]), np.asarray(targets, dtype=float)[None]))

    def then(self, at: float, later: LeaderPlan) -> LeaderPlan:
        """This plan until time ``at`` (s), ``later`` from then on (both shared, not
        copied)."""
        return _HandOver(self, float(at), later)

    def _fit(self) -> None:
        """Take the knots and fit the spline (once)."""
        times, targets = self._knots()
        self._knots = None
        self._times = np.ascontiguousarray(times, dtype=float)
        values = np.ascontiguousarray(targets, dtype=float)
        self._n = values.shape[1]
        self._values = values.reshape(len(self._times), -1)
        if len(self._times) > 1:  # one knot: held, no spline
            self._h = np.diff(self._times)
            self._moments = _spline_moments(self._h, self._values)

    @property
    def times(self) -> np.ndarray:
        """``(m,)`` the knot times (s)."""
        if self._knots is not None:
            self._fit()
        return self._times.copy()

    def sample(self, t: float) -> Reference:
        """The plan at time ``t`` (s, not before the first knot; before it the first
        segment's polynomial is evaluated)."""
        if self._knots is not None:
            self._fit()
        shape = (self._n, 2)
        if self._moments is None:
            zero = np.zeros(shape)
            return Reference(float(t), self._values.reshape(shape).copy(), zero, zero.copy())
        x, v, a = _spline_at(self._times, self._h, self._values, self._moments, t)
        return Reference(float(t), x.reshape(shape), v.reshape(shape), a.reshape(shape))


class _HandOver(LeaderPlan):
    """One plan until a time, another from then on (:meth:`LeaderPlan.then`)."""

    __slots__ = ("_at", "_first", "_second")

    def __init__(self, first: LeaderPlan, at: float, second: LeaderPlan) -> None:
        self._first, self._at, self._second = first, at, second

    @property
    def times(self) -> np.ndarray:
        """``(m,)`` the knot times (s): the first plan's before the hand-over, then the
        second's."""
        first = self._first.times
        return np.concatenate((first[first < self._at], self._second.times))

    def sample(self, t: float) -> Reference:
        """The first plan at ``t`` (s) before the hand-over, the second from then on."""
        plan = self._second if t >= self._at - HANDOVER_EPS else self._first
        return plan.sample(t)


@numba.njit(cache=True)
def _spline_moments(h: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(m, d)`` second derivatives at the knots of the cubic spline through ``y``
    ``(m, d)`` with knot spacings ``h`` ``(m - 1,)``: equal second derivatives at the first
    two knots, zero first derivative at the last (module docstring); the tridiagonal
    system solved by elimination (it is diagonally dominant after the first row)."""
    m, d = y.shape
    out = np.zeros((m, d))
    if m == 1:
        return out
    diag, upper, rhs = np.empty(m), np.empty(m), np.empty((m, d))
    diag[0], upper[0] = 1.0, -1.0
    rhs[0] = 0.0
    for i in range(1, m):
        lower = h[i - 1] / 6.0
        if i < m - 1:
            b, upper[i] = (h[i - 1] + h[i]) / 3.0, h[i] / 6.0
            r = (y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]
        else:
            b, upper[i] = h[i - 1] / 3.0, 0.0
            r = -(y[i] - y[i - 1]) / h[i - 1]
        w = lower / diag[i - 1]
        diag[i] = b - w * upper[i - 1]
        rhs[i] = r - w * rhs[i - 1]
    out[m - 1] = rhs[m - 1] / diag[m - 1]
    for i in range(m - 2, -1, -1):
        out[i] = (rhs[i] - upper[i] * out[i + 1]) / diag[i]
    return out


@numba.njit(cache=True)
def _spline_at(
    times: np.ndarray, h: np.ndarray, y: np.ndarray, moments: np.ndarray, t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative ``(d,)`` each of the spline at ``t`` (s)."""
    m, d = y.shape
    if m == 1 or t >= times[m - 1]:
        return y[m - 1].copy(), np.zeros(d), np.zeros(d)
    i = min(max(np.searchsorted(times, t, side="right") - 1, 0), m - 2)
    hi, m0, m1, y0, y1 = h[i], moments[i], moments[i + 1], y[i], y[i + 1]
    left, right = times[i + 1] - t, t - times[i]
    c0, c1 = y0 / hi - m0 * hi / 6.0, y1 / hi - m1 * hi / 6.0
    x = (m0 * left**3 + m1 * right**3) / (6.0 * hi) + c0 * left + c1 * right
    v = (m1 * right**2 - m0 * left**2) / (2.0 * hi) + c1 - c0
    a = (m0 * left + m1 * right) / hi
    return x, v, a
