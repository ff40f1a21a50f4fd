"""The leaders' limited tracking law: the simulator's, and a robot loop's.

Leader ``j`` at ``p`` with velocity ``v`` tracks the reference ``(p^ref, v^ref, a^ref)``
(:class:`~formation_opt.control.reference.Reference`; a held target has zero velocity
and acceleration). It wants the velocity

.. math::

    v_j = v^{ref} + c, \\qquad c = -k_j (p - p^{ref}) \\min\\left(1,
        \\frac{\\sqrt{2 a_{max} \\|p - p^{ref}\\|}}{k_j \\|p - p^{ref}\\|}\\right),

the correction ``c`` no faster than the speed from which the leader can still stop at
the reference (no overshoot; no cap with ``a_max = inf``), approached with the time
constant ``tau``: the command is ``(v_j − v)/tau + a^ref``, and the applied acceleration
is that command within the limits over the step ``dt``
(:func:`~formation_opt.safety.robots.limit_acceleration`: ``‖a‖ <= a_max``, the next
speed ``<= v_max``).

The simulator's leaders run this law with ``tau = dt`` = its step: the wanted velocity
reached within one step (with a held target and no limits, the paper's
``v_l = −k_j (p_l − p_l^tar)``). The default ``tau = 0.1 s`` is a robot's velocity loop:
a target held between a controller's calls jumps at every call, and a one-step law turns
each jump into an acceleration spike that the followers' feed-forward carries; with
``tau`` a few steps long the leaders' accelerations stay smooth.

Given the ``formation``, the leaders are limited together, for followers with the
leaders' limits: each limit is one common factor for all leaders, chosen so that what
the leaders do asks of no robot more than it can do. With ``M = (I; G)`` ``(N, N_l)``,
``G = −L_ff⁻¹ L_fl`` the followers' target map (a follower's target is ``G p_L``: it
moves at ``G v_L`` and accelerates at ``G a_L``), the wanted velocities ``V`` ``(N_l, 2)``
and then the commands ``U = (V − v)/tau + a^ref`` are scaled:

.. math::

    V \\leftarrow \\mu V, \\quad \\mu = \\min\\left(1, \\frac{v_{max}}{\\max_i
        \\|(M V)_i\\|}\\right); \\qquad U \\leftarrow \\lambda U, \\quad \\lambda =
        \\min\\left(1, \\frac{a_{max}}{\\max_i \\|(M U)_i\\|}\\right).

The followers' targets are extrapolated from the leaders' (in the paper's formation a
follower's target moves up to ``max_i Σ_l |G_il|`` = 5 times as fast as the leaders when
the formation changes shape), so leaders limited one by one can ask the followers for
speeds and accelerations beyond their limits; the followers saturate, and the signed
weights of their law amplify the error. Limiting each leader on its own also bends the
shape of the leaders' own accelerations when some saturate and others do not. One
common factor keeps the shape; the formation changes shape no faster than its
slowest-placed robot can follow. The per-robot limits (:func:`~formation_opt.safety.
robots.limit_acceleration`) then apply as without a formation. The simulator's leaders
limit each leader on its own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formation_opt.core import checks
from formation_opt.core.formation import Formation
from formation_opt.safety.robots import limit_acceleration


class LeaderLaw:
    """The leaders' limited tracking law (module docstring).

    Parameters
    ----------
    kj
        Leader gain k_j (1/s), >= 0.
    v_max, a_max
        Speed (m/s) and acceleration (m/s²) limits, > 0; ``inf`` for none.
    dt
        The step the command is applied for (s), > 0: the robot loop's (the motor
        loop's) period.
    tau
        Time constant in which the wanted velocity is approached (s), ``>= dt``; None:
        ``dt`` (the simulator's law).
    formation
        The formation whose followers the leaders lead: the leaders' wanted velocities
        and commands are scaled together so that no robot's implied velocity or
        acceleration exceeds ``v_max`` or ``a_max`` (module docstring). None: each leader
        limited on its own (the simulator's law).

    Raises
    ------
    ValueError
        For a bad argument (one line naming it).
    """

    def __init__(
        self, kj: float = 5.0, v_max: float = math.inf, a_max: float = math.inf,
        dt: float = 0.01, tau: float | None = 0.1, formation: Formation | None = None,
    ) -> None:  # fmt: skip
        self.kj = checks.scalar("kj", kj, allow_inf=False)
        self.v_max = checks.scalar("v_max", v_max, positive=True)
        self.a_max = checks.scalar("a_max", a_max, positive=True)
        self.dt = checks.scalar("dt", dt, positive=True, allow_inf=False)
        self.tau = self.dt if tau is None else checks.scalar("tau", tau, allow_inf=False)
        if self.tau < self.dt:
            raise ValueError(f"tau: must be >= dt ({self.dt:g} s), got {self.tau:g}")
        if formation is not None and not isinstance(formation, Formation):
            raise ValueError(
                f"formation: must be a formation_opt.Formation or None, got "
                f"{type(formation).__name__}"
            )
        self.formation = formation
        self._implied = None
        if formation is not None:
            self._implied = np.vstack([np.eye(formation.n_leaders), formation.target_map])

    def accelerations(
        self, positions: np.ndarray, velocities: np.ndarray, ref: Any, wanted: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Every leader's applied acceleration ``(N_l, 2)`` (m/s²).

        Parameters
        ----------
        positions, velocities
            ``(N, 2)`` positions (m) and velocities (m/s), leaders first (``N >= N_l``;
            rows past the leaders are not read).
        ref
            The reference: ``targets`` (m), ``velocities`` (m/s) and ``accelerations``
            (m/s²), ``(N_l, 2)`` each (a :class:`~formation_opt.control.reference.
            Reference`).
        wanted
            Also return the commands before the limits (to count saturation).
        """
        tar = np.ascontiguousarray(ref.targets, dtype=float)
        nl = len(tar)
        p = np.ascontiguousarray(positions[:nl], dtype=float)
        v = np.ascontiguousarray(velocities[:nl], dtype=float)
        err = p - tar
        corr = -self.kj * err
        if math.isfinite(self.a_max):
            cap = np.sqrt(2.0 * self.a_max * np.sqrt((err**2).sum(axis=1)))
            speed = np.sqrt((corr**2).sum(axis=1))
            corr = corr * np.minimum(1.0, cap / np.maximum(speed, 1e-12))[:, None]
        velocity = ref.velocities + corr  # the wanted velocities
        command = (velocity - v) / self.tau + ref.accelerations
        shaped = command if self._implied is None else self._together(velocity, command, v, ref)
        applied = limit_acceleration(v, shaped, self.a_max, self.v_max, self.dt)
        return (applied, command) if wanted else applied

    def _together(
        self, velocity: np.ndarray, command: np.ndarray, v: np.ndarray, ref: Any
    ) -> np.ndarray:
        """The leaders' ``command`` ``(N_l, 2)`` (m/s²) for the wanted ``velocity``
        ``(N_l, 2)`` (m/s), limited together (module docstring): the wanted velocities
        scaled so that every robot's implied velocity is within ``v_max``, then the
        commands so that every robot's implied acceleration is within ``a_max``; ``v``
        the leaders' velocities (m/s)."""
        nl = self.formation.n_leaders
        if len(velocity) != nl:
            raise ValueError(
                f"ref: {len(velocity)} leader rows, the formation has {nl} leaders (a law "
                "with a formation limits all leaders together)"
            )
        top = self._largest_implied(velocity)
        if top > self.v_max:
            command = (velocity * (self.v_max / top) - v) / self.tau + ref.accelerations
        asked = self._largest_implied(command)
        return command * (self.a_max / asked) if asked > self.a_max else command

    def _largest_implied(self, leader_rows: np.ndarray) -> float:
        """The largest norm over all robots of ``M x``, ``x`` the leaders' ``(N_l, 2)``
        velocities or accelerations (what each robot is asked)."""
        return float(np.linalg.norm(self._implied @ leader_rows, axis=1).max())

    def acceleration_of(
        self, j: int, positions: np.ndarray, velocities: np.ndarray, ref: Any
    ) -> np.ndarray:
        """Leader ``j``'s applied acceleration ``(2,)`` (m/s²): :meth:`accelerations`
        on its own rows (what leader ``j`` runs on board); with a ``formation``, row ``j``
        of :meth:`accelerations` on every leader's rows (the common factor needs them).

        Raises
        ------
        ValueError
            For ``j`` not a leader's index.
        """
        nl = len(ref.targets)
        j = checks.index("j", j, 0, nl - 1, "a leader's index")
        if self._implied is not None:
            return self.accelerations(positions, velocities, ref)[j]
        row = _Row(ref, j)
        return self.accelerations(positions[j : j + 1], velocities[j : j + 1], row)[0]


class _Row:
    """Row ``j`` of a reference, as a one-leader reference."""

    __slots__ = ("accelerations", "targets", "velocities")

    def __init__(self, ref: Any, j: int) -> None:
        self.targets = np.asarray(ref.targets)[j : j + 1]
        self.velocities = np.asarray(ref.velocities)[j : j + 1]
        self.accelerations = np.asarray(ref.accelerations)[j : j + 1]
