"""Safety filter: control-barrier-function (CBF) quadratic programs on double-integrator
robots with bounded acceleration — braking-distance barriers (safety barrier
certificates, Wang, Ames & Egerstedt, IEEE T-RO 2017) — whose commands are
backup-verified ("Backups" below).

The robots integrate ``v⁺ = v + a Δt``, ``p⁺ = p + v⁺ Δt`` (semi-implicit Euler) with
``‖a‖ <= a_max`` and ``‖v‖ <= v_max``. The filter returns the accelerations closest to
the nominal ones that keep every pair of robots, and every robot and obstacle, at least
``separation`` apart edge to edge, and applies them only while a verified backup
remains.

Barrier
-------
Every contact (a pair of robots, or a robot and an obstacle) has the unit normal ``n``
pointing from the other body to the robot, the distance ``d`` from the robot's centre to
the other body (the other robot's centre; the obstacle's nearest point), the relative
velocity ``w = v − v_other`` (an obstacle point moves with its circle, a polygon is
static) and the braking deceleration ``β`` the barrier counts on. With the gap
``g = d − D`` to the closest allowed distance ``D`` (``2r + separation + δ`` for pairs,
``r + separation + δ`` for obstacles; ``r`` the robot radius, ``δ`` the discretisation
margin below), the barrier of every obstacle contact, and of every pair in the
centralised QP (the decentralised QP's pairs have their own, below), is

.. math::

    h = \\sqrt{2 \\beta g} + n^\\top w ,

the closing speed ``−nᵀw`` is at most the speed from which braking at ``β`` stops within
the gap; ``h >= 0`` needs ``g >= 0``. For pairs ``β = 2ψ a_b`` (both robots brake, so
``2β = 4ψ a_b``), for obstacles ``β = ψ a_b``, where ``a_b = a_max cos(π/M)`` is what the
acceleration polygon (below) guarantees in every direction and ``ψ`` is
``braking_fraction``: the barrier plans with that fraction of the braking capacity and
keeps the rest for the other contacts a robot may have at the same time (with ``ψ = 1``
seven robots converging on one point already leave each other no common solution). Since
``ḋ = nᵀw`` and ``d̈ = nᵀ(a − a_other) + wᵀ∇²d\\,w`` with ``∇²d ⪰ 0`` (the distance to a
point or a convex set is convex),

.. math::

    \\dot h \\ \\ge\\ \\frac{\\beta\\, n^\\top w}{\\sqrt{2 \\beta g}} + n^\\top (a - a_{other}),

and the filter imposes ``ḣ >= −α(h)`` through this lower bound, a row linear in the
accelerations:

.. math::

    -n^\\top (a - a_{other}) \\ \\le\\ b = \\alpha(h) +
        \\frac{\\beta\\, n^\\top w}{\\sqrt{2\\beta g}},
    \\qquad
    \\alpha(h) = \\operatorname{sign}(h)\\,
        \\min\\left(\\gamma |h|^3,\\ \\frac{\\lambda |h|}{\\Delta t}\\right).

The cubic class-K function is the paper's; the cap ``λ|h|/Δt`` (``λ = 1/2``) keeps one
sampled step from spending more than half of ``h``. The curvature term
``wᵀ∇²d w = (‖w‖² − (nᵀw)²)/d`` of the exact ``ḣ`` is left out on purpose: in the
sampled plant an acceleration moves the position by ``a Δt²``, twice the continuous
amount, so the credit it gives for sliding past a body lets robots creep into each other
by about ``(‖w‖Δt)²/(2d)`` per step; without it, sliding only ever opens the gap.

A pair's row holds both robots' accelerations in the centralised QP, which then decides
how they share the effort. An obstacle row is the robot's alone. A row whose ``b``
exceeds the largest possible ``−nᵀ(a − a_other)`` cannot bind and is relaxed to
``+inf``: every admissible acceleration has ``‖a‖ <= a_max``, so
``−nᵀ(a − a_other) <= 2 a_max`` for a pair (``a_max`` for an obstacle) and such a row
holds for every point of the feasible set; dropping it changes neither the feasible set
nor the optimum.

Decentralised pairs
-------------------
A robot on its own knows the others' positions and velocities, not their commands, so
its pair rows count on no other robot's acceleration. With ``c_i = −nᵀv_i`` (robot
``i``'s speed towards ``j``), ``c_j = nᵀv_j``, speeds ``s = ‖v‖`` and ``κ = ψ a_b``,
the pair's barrier (m) is

.. math::

    H = g - \\frac{c_i^+ s_i + c_j^+ s_j}{2\\kappa},

the gap less the distance each robot covers towards the other while braking along its
own velocity at ``κ`` (its stopping distance ``s²/(2κ)`` times the share ``c/s`` of its
motion that points at the other); ``H >= 0`` implies ``g >= 0``. A robot moving away
from the other adds nothing to the second term, so whatever it does (brake, turn) it
cannot lower ``H`` by more than its own motion raises ``g``. Over one sampled step the
centre distance is at least ``nᵀ(p_i⁺ − p_j⁺) = d − Δt(c_i' + c_j')`` (``c'`` the new
speeds towards each other; the distance is convex), so the change of ``H`` splits into
one part per robot, and robot ``i``'s row keeps its part at least ``−w_i Δt α(H)``:

.. math::

    \\Big(-\\Delta t\\, n + \\frac{\\nabla Q_i}{2\\kappa}\\Big)^\\top a_i \\ \\le\\
        w_i\\,\\alpha(H) - c_i - \\frac{\\max(-\\dot n^\\top v_i, 0)\\, s_i}{2\\kappa},

for a step after which ``i`` moves towards ``j``, with ``Q_i = c_i⁺ s_i`` to first
order (``∇Q_i = c_i v̂_i − s_i n``; when ``c_i <= 0`` the bound gains
``−c_i s_i/(2κΔt)``) and the turning of the normal ``ṅ = (I − nnᵀ)(v_i − v_j)/d``
counted where it raises ``c_i``; and ``−Δt nᵀa_i <= w_i α(H) − c_i + c_i⁺ s_i/(2κΔt)``
for a step after which it does not (``Q_i⁺ = 0``). ``Q_i⁺`` is the larger of the two
cases' values, so the step must satisfy both rows. The shares are
``w_i = (c_i⁺ + ε)/(c_i⁺ + c_j⁺ + 2ε)`` (``ε`` = :data:`formation_opt.safety.barriers.SHARE_SPEED`; ``j``'s share, from the same
data, is ``1 − w_i``) and ``α(H) = min(k, λ/Δt) H`` for ``H >= 0``, ``(λ/Δt) H``
below (``k`` = :data:`formation_opt.safety.barriers.PAIR_GAIN`; below the boundary the fastest recovery one step allows). Braking along its own velocity at any ``κ'`` in ``[κ, a_b]``
satisfies all of a robot's pair rows at once (to first order, when ``α(H) >= 0`` and
the normal does not turn against it): the left side is
``−c_i (κ'/κ + Δt κ'/s_i) <= −c_i``. So a robot squeezed between others, or behind one
that brakes, keeps the braking solution, and a robot that brakes because its rows admit
nothing (its obstacle rows, a state too fast for ``H``) breaks no assumption of its
neighbours' rows. The joint barrier ``h`` above would not do on its own: it lets both
robots push along ``n``, which a robot between two others, or braking for the one ahead,
cannot, and any split of its bound between the two then leaves such robots without a
solution and their braking breaks the split of the robots behind them. The terms left
out (second order in the step, the turning of ``n`` within it) are of order
``a_max Δt²`` per step, within the margin ``δ``.

Limits
------
``‖a‖ <= a_max`` is the inscribed regular ``M``-gon ``m_kᵀ a <= a_max cos(π/M)``,
``m_k = (cos 2πk/M, sin 2πk/M)``, ``M = 16`` (98 % of the radius). The speed limit is the
half-plane tangent to the speed circle along the current velocity, moved in so that it
lies inside the disc wherever one step of acceleration can take the velocity:

.. math::

    \\hat v^\\top (v + a\\,\\Delta t) \\ \\le\\ \\sqrt{v_{max}^2 - (a_{max}\\Delta t)^2} .

Discrete time
-------------
The rows are conditions on the continuous flow, applied for one step of the sampled
plant. In one dimension, braking keeps the sampled state inside ``h >= 0``: with closing
speed ``s >= 0``, ``s² <= 2βg`` and one step of braking at ``c``,

.. math::

    2\\beta g^+ - (s^+)^2 = (2\\beta g - s^2) + 2\\Delta t\\, s\\,(c - \\beta)
        + \\Delta t^2 c\\,(2\\beta - c) \\ \\ge\\ 0
    \\quad\\text{for } \\beta \\le c \\le 2\\beta

(full braking with ``ψ = 1/2`` is ``c = 2β``). Near the boundary a sampled step still
overshoots by a distance of order ``a_max Δt²``, so the margin ``δ = 2 a_max Δt²`` for
pairs and ``a_max Δt²`` for obstacles (2.4 mm and 1.2 mm at ``a_max = 3 m/s²``,
``Δt = 0.02 s``) is added to ``D``; the tests check, step by step, that no robot ever
comes closer than ``separation`` to a robot or an obstacle.

Infeasible steps
----------------
A robot closer to a body than ``D`` (e.g. started overlapping; in the decentralised QP,
closer to a robot than ``2r + separation``: a sampled step may end within the margin
``δ``, where ``H < 0`` pushes the pair back out) or whose rows admit no acceleration
(too fast for the gap left, conflicting rows) brakes at the largest deceleration,
``a = −v̂ min(a_max, ‖v‖/Δt)`` (it stops, it never reverses), never the unfiltered
command; each such robot-step is counted. When the centralised QP has no usable
solution, every robot solves its own (decentralised) QP instead.

Reach
-----
No row is dropped by count. The filter counts every obstacle within :meth:`SafetyFilter.
reach` of some robot: the distance beyond which a barrier row cannot bind (its bound
exceeds ``a_max``) and no backup can come within the allowed distance of it within the
horizon, from the largest robot and obstacle speeds of the call. The rays of the backups
that hold a velocity for ever run on beyond any reach: they are checked against the
other obstacles too (those sensed within ``range``, decentralised).

Backups
-------
A one-step filter cannot step aside: against a moving circle braking is not safe, and the
barrier rows of several contacts can leave no common solution. So every command is
*backup-verified* (the gatekeeper / backup-set family: Gurriet et al. 2018; Agrawal &
Panagou 2024; :mod:`formation_opt.safety.backup` has the kernels). Each robot keeps a
*committed backup*, a target velocity it reaches and holds, then brakes to rest from
(or holds for ever), verified over its whole course and after it against the obstacles'
constant-velocity prediction, the polygons and the other robots' committed backups. At every call, robot by
robot in index order,

1. the filtered command (the barrier QP's, above) is applied when some backup of the
   robot's library (its committed one first, brake, retreat and evasions from its worst
   threat, evenly spread directions) verifies from the state it leads to; that backup
   becomes the committed one;
2. otherwise the robot follows its committed backup (its hold time shortened by the
   step) if that still verifies, else a library backup that verifies from its current
   state: the first step of the backup is its command;
3. otherwise no escape is verified: the robot follows the option with the largest
   margin, and the robot, its threat (the body its committed backup fails against) and
   the time are recorded
   (:attr:`SafetyFilter.last_no_escape`, :attr:`SafetyFilter.last_threats`, the
   ``no_escape_*`` statistics) and the first such step is logged as one warning.

A robot verifies against the options the robots before it chose in this call and the
committed backups of the robots after it, which then verify against its choice: every
pair of chosen options is checked by the later robot of the pair. On the first call
(no backup committed yet) the robots first commit, in the same order, the first library
backup (the first tried: their current velocity) that verifies from their current state
against the obstacles and the earlier robots' committed ones, so that the step starts
from backups checked against each other. The decentralised form runs the same steps
with what a robot senses within ``range`` and the committed backups its neighbours
broadcast (the lower-numbered ones first, one message round per step);
:meth:`SafetyFilter.filter_robot` with ``backups`` is one robot's part of it.

Unicycles (``lookahead > 0``, the headings given): every option is flown as the plant
flies it (:func:`~formation_opt.safety.backup.unicycle_trajectory`), so a verified
backup is one the unicycle can follow within ``omega_max``.
By induction, while step 3 never happens and the obstacles keep the predicted velocities,
every robot always has a verified backup from its state: the trajectories of the sampled
plant stay ``separation`` apart over every step, within the discretisation bounds of
:mod:`formation_opt.safety.backup`. Obstacles beyond the reach, sensing noise and
obstacles that change velocity are outside this argument.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Literal

import numpy as np

from formation_opt.core import checks
from formation_opt.core.reservoir import Reservoir
from formation_opt.geometry.obstacles import check_obstacles
from formation_opt.safety import backup
from formation_opt.safety import barriers as cbf
from formation_opt.safety.outrun import outrun_speed, unoutrunnable
from formation_opt.safety.robots import limit_acceleration_into, saturate_norm, saturate_norm_into

log = logging.getLogger(__name__)

#: Fraction λ of the barrier value one sampled step may spend (cap of α).
STEP_FRACTION = 0.5
#: Sides M of the polygon that approximates ``‖a‖ <= a_max`` from inside.
POLYGON_SIDES = 16
#: Backup horizon T_b (s) by default (lengthened to ``2 v / A``, see :class:`SafetyFilter`).
BACKUP_HORIZON = 2.0
#: Sampling step h of the backups (s) by default.
BACKUP_STEP = 0.1
#: Backup speed (m/s) per m/s² of ``a_max`` when ``v_max`` is infinite.
BACKUP_SPEED_PER_ACCELERATION = 1.0
#: OSQP's absolute and relative tolerance.
OSQP_EPS = 1e-3
#: A centralised solution may exceed an exact row by this much (m/s²).
ROW_TOLERANCE = 1e-9
#: A command moved by more than this (m/s²) counts as changed by the filter.
ACTIVE_TOLERANCE = 1e-6


class SafetyFilter:
    """Backup-verified CBF safety filter for double-integrator robots (maths in the
    module docstring).

    Parameters
    ----------
    robot_radius
        Radius of every robot's disc (m), > 0.
    a_max
        Acceleration limit (m/s²), > 0 and finite (the barriers brake at it).
    v_max
        Speed limit (m/s), > 0; ``inf`` for none.
    separation
        Edge-to-edge gap kept between robots and between a robot and an obstacle (m),
        >= 0.
    mode
        ``"centralized"``: one QP with joint pair rows over the accelerations of the
        robots that have a row that can bind (no row constrains the others: they keep
        their nominal command limited to ``a_max`` and ``v_max``);
        ``"decentralized"``: each robot solves its own two-variable QP (exact, compiled)
        from the robots and obstacles within ``range``, with its own pair rows
        (decentralised pairs, above) — what a robot computes on board.
    range
        Sensing range of the decentralised mode (m; centre to centre for robots, centre
        to surface for obstacles), > 0; its barrier rows and backups count only what is
        within it. The centralised mode counts every robot and every obstacle within
        its reach (:meth:`reach`).
    dt
        Integration step of the plant (s), > 0.
    gamma
        Gain γ of the class-K function ``γ h³`` (s/m²), > 0.
    solver
        Centralised QP solver (default ``"daqp"``, the faster; the simulator uses it):
        ``"osqp"`` (one persistent problem of fixed sparsity,
        updated and warm-started every call: :class:`~formation_opt.safety.barriers.CentralQp`) or
        ``"daqp"`` (the same problem solved exactly by constraint generation on a working
        set carried over between calls, robots that no working-set row couples by the
        exact two-variable solver, the coupled ones by DAQP hot-started from its last
        active set: :class:`~formation_opt.safety.barriers.GeneratedQp`).
    braking_fraction
        ψ in ``(0, 1]``: share of the braking capacity a barrier plans with.
    backups
        Whether every command is backup-verified ("Backups" above); False: the barrier
        rows alone.
    backup_horizon
        Horizon T_b (s), > 0, over which a backup is simulated; lengthened to the time
        ``2 s_b / a_bound`` a robot takes to reverse at the backup speed ``s_b``, so that
        every backup holds its target velocity at the end of the horizon.
    backup_step
        Sampling step h (s) of the backups, > 0 and at most the horizon (for unicycles
        rounded to a whole number of steps ``dt``).
    lookahead
        0 (default): double-integrator robots. > 0 (m): unicycles driven through the
        point ``lookahead`` ahead of the axle (the positions and velocities given to
        :meth:`filter` are that point's, ``robot_radius`` already grown by
        ``lookahead``; :meth:`filter` then needs the headings): their backups are flown
        as the plant flies them, the limited command turned into ``(v, ω)`` within
        ``v_max`` and ``omega_max`` (:func:`~formation_opt.safety.robots.
        unicycle_command`, without its acceleration limiter) along the exact arcs
        (:func:`~formation_opt.safety.backup.unicycle_trajectory`).
    omega_max
        Turn-rate limit of the unicycles (rad/s), > 0; ``inf`` for none.

    Attributes
    ----------
    last_active
        ``(N,)`` bool: whose command the last call changed beyond what the limits alone
        change (a command inside the limits that satisfies the rows is returned as is).
    last_infeasible
        ``(N,)`` bool: who braked on the last call because no safe command existed.
    last_no_escape
        ``(N,)`` bool: for whom no backup verified on the last call (no escape).
    last_threats
        ``[(robot, threat), ...]`` of the last call's no-escape robots, the threat named
        ``"obstacle k"`` or ``"robot j"`` (the body that makes its committed backup
        fail).
    last_margin
        ``(N,)`` margin (m) of each robot's chosen option on the last call (``inf`` with
        nothing within reach, negative for no escape; NaN without backups).
    last_robot_backup, last_robot_no_escape, last_robot_threat
        Of the last backup-verified :meth:`filter_robot` call: the backup ``(target
        (2,) m/s, hold s)`` to commit and broadcast (None before any), whether no backup
        verified, and the threat (``"robot j"``, ``"obstacle k"`` or None).

    Raises
    ------
    ValueError
        For a NaN, out-of-range or otherwise invalid argument, naming it.
    """

    def __init__(
        self,
        robot_radius: float,
        a_max: float,
        v_max: float,
        separation: float = 0.1,
        mode: Literal["centralized", "decentralized"] = "centralized",
        range: float = 15.0,
        dt: float = 0.02,
        gamma: float = 1.0,
        solver: Literal["osqp", "daqp"] = "daqp",
        braking_fraction: float = 0.5,
        backups: bool = True,
        backup_horizon: float = BACKUP_HORIZON,
        backup_step: float = BACKUP_STEP,
        lookahead: float = 0.0,
        omega_max: float = math.inf,
    ) -> None:
        self.robot_radius = checks.scalar(
            "robot_radius", robot_radius, positive=True, allow_inf=False
        )
        self.a_max = checks.scalar("a_max", a_max, positive=True, allow_inf=False)
        self.v_max = checks.scalar("v_max", v_max, positive=True)
        self.separation = checks.scalar("separation", separation, allow_inf=False)
        if mode not in ("centralized", "decentralized"):
            raise ValueError(f"mode: must be 'centralized' or 'decentralized', got {mode!r}")
        self.mode = mode
        self.range = checks.scalar("range", range, positive=True)
        self.dt = checks.scalar("dt", dt, positive=True, allow_inf=False)
        self.gamma = checks.scalar("gamma", gamma, positive=True, allow_inf=False)
        if solver not in ("osqp", "daqp"):
            raise ValueError(f"solver: must be 'osqp' or 'daqp', got {solver!r}")
        self.solver = solver
        psi = checks.scalar("braking_fraction", braking_fraction, positive=True)
        if psi > 1.0:
            raise ValueError(f"braking_fraction: must be in (0, 1], got {psi}")
        self.braking_fraction = psi

        angles = 2.0 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
        self._poly_x, self._poly_y = np.cos(angles), np.sin(angles)
        #: Acceleration the polygon guarantees in every direction (m/s²).
        self.a_bound = self.a_max * math.cos(math.pi / POLYGON_SIDES)
        self.beta_pair = 2.0 * psi * self.a_bound
        self.beta_obstacle = psi * self.a_bound
        self.margin_pair = 2.0 * self.a_max * self.dt**2
        self.margin_obstacle = self.a_max * self.dt**2
        #: Closest allowed centre distances (m): robot to robot, robot to obstacle.
        self.d_pair = 2.0 * self.robot_radius + self.separation + self.margin_pair
        self.d_obstacle = self.robot_radius + self.separation + self.margin_obstacle
        #: Decentralised: centre distance below which a robot brakes (m), and the
        #: deceleration along its own velocity its pair barriers plan with (m/s²).
        self.d_overlap = 2.0 * self.robot_radius + self.separation
        self.kappa = psi * self.a_bound
        self.v_bound = outrun_speed(self.v_max, self.a_max, self.dt)
        self._cap = STEP_FRACTION / self.dt
        # subtracted from the centralised QP's barrier bounds (m/s²): twice OSQP's residual
        # tolerance eps (1 + ‖Ax‖), so that its solutions satisfy the exact rows; DAQP
        # solves the same tightened problem, so that both solvers solve one problem
        self._backoff = 2.0 * OSQP_EPS * (1.0 + 2.0 * self.a_max)
        self.backups = bool(backups)
        #: Speed s_b of the backups' target velocities (m/s).
        self.backup_speed = (
            self.v_bound if math.isfinite(self.v_bound)
            else BACKUP_SPEED_PER_ACCELERATION * self.a_max
        )  # fmt: skip
        step = checks.scalar("backup_step", backup_step, positive=True, allow_inf=False)
        horizon = checks.scalar("backup_horizon", backup_horizon, positive=True, allow_inf=False)
        if step > horizon:
            raise ValueError(f"backup_step: must be at most backup_horizon ({horizon}), got {step}")
        self.lookahead = checks.scalar("lookahead", lookahead, allow_inf=False)
        if self.lookahead < 0.0:
            raise ValueError(f"lookahead: must be >= 0 (0: double integrators), got {lookahead}")
        self.omega_max = checks.scalar("omega_max", omega_max, positive=True)
        if self.lookahead > 0.0:  # a unicycle's backups are flown step by step
            step = max(1, round(step / self.dt)) * self.dt
        #: ``(lookahead, a_max, v_max, omega_max)`` of the backups' robot model.
        self._robot = np.array([self.lookahead, self.a_max, self.v_max, self.omega_max])
        horizon = max(horizon, 2.0 * self.backup_speed / self.a_bound)
        samples = math.ceil(horizon / step - 1e-9)
        self.backup_step = step
        #: The backup horizon T_b used (s): a whole number of steps.
        self.backup_horizon = samples * step
        stop = math.ceil(self.backup_speed / self.a_bound / step - 1e-9)
        #: Sample times of an option (s from now): 0, Δt, then Δt + k h up to Δt + T_b
        #: and the time to stop from the backup speed.
        self.backup_times = np.concatenate([[0.0], self.dt + step * np.arange(samples + stop + 1)])
        self.reset()

    # ------------------------------------------------------------------ bookkeeping
    def reset(self) -> None:
        """Forget the statistics and the centralised solver (and its warm start)."""
        self._qp: cbf.CentralQp | cbf.GeneratedQp | None = None
        self._times = Reservoir()  # per-call wall time (s), bounded memory
        self._calls = 0
        self._robot_steps = 0
        self._active_steps = 0
        self._infeasible_steps = 0
        self._infeasible_robot_steps = 0
        self._qp_solves = 0
        self._qp_failures = 0
        self.last_active = np.zeros(0, dtype=bool)
        self.last_infeasible = np.zeros(0, dtype=bool)
        self.last_no_escape = np.zeros(0, dtype=bool)
        self.last_threats: list[tuple[int, str]] = []
        self.last_margin = np.zeros(0)
        self._committed, self._hold = np.zeros((0, 2)), np.zeros(0)
        self.last_robot_backup: tuple[np.ndarray, float] | None = None
        self.last_robot_no_escape = False
        self.last_robot_threat: str | None = None
        self._no_escape_steps = 0
        self._no_escape_robot_steps = 0
        self._first_no_escape: tuple[float, int, str] | None = None

    def stats(self) -> dict:
        """Statistics of the :meth:`filter` calls since construction or :meth:`reset`.

        Returns
        -------
        dict
            ``filter_time_ms``: ``median``, ``p99`` and ``max`` wall time of a call (ms);
            ``filter_infeasible_steps``: calls in which at least one robot braked;
            ``filter_infeasible_robot_steps``: robot-steps that braked;
            ``filter_active_fraction``: robot-steps whose command was changed / all
            robot-steps; ``filter_calls``; ``qp_solves``: centralised calls that solved
            the joint QP; ``qp_failures``: of those, the ones without a usable solution
            (the per-robot QPs were used); ``no_escape_steps``: calls in which some
            robot had no verified backup, ``no_escape_robot_steps``: such robot-steps,
            ``first_no_escape_time`` (s, the call's ``t``; None when none),
            ``first_no_escape_robot`` and ``first_no_escape_threat`` (None when none).
        """
        first = self._first_no_escape
        times = {k: 1e3 * v for k, v in self._times.spread().items()}
        return {
            "filter_time_ms": times,
            "filter_infeasible_steps": self._infeasible_steps,
            "filter_infeasible_robot_steps": self._infeasible_robot_steps,
            "filter_active_fraction": (
                self._active_steps / self._robot_steps if self._robot_steps else 0.0
            ),
            "filter_calls": self._calls,
            "qp_solves": self._qp_solves,
            "qp_failures": self._qp_failures,
            "no_escape_steps": self._no_escape_steps,
            "no_escape_robot_steps": self._no_escape_robot_steps,
            "first_no_escape_time": None if first is None else first[0],
            "first_no_escape_robot": None if first is None else first[1],
            "first_no_escape_threat": None if first is None else first[2],
        }

    def unoutrunnable(self, obs) -> np.ndarray:
        """The moving circles of ``obs`` at least as fast as ``v_bound``, the speed the
        robots hold in every direction
        (:func:`~formation_opt.safety.outrun.unoutrunnable`): no barrier or backup keeps
        a robot clear of them in every geometry.

        Parameters
        ----------
        obs
            :class:`~formation_opt.geometry.obstacles.Obstacles`, or None.

        Returns
        -------
        numpy.ndarray
            Sorted ``int64`` obstacle indices.
        """
        return unoutrunnable(obs, self.v_max, self.a_max, self.dt)

    # ------------------------------------------------------------------------ filter
    def filter(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        a_nominal: np.ndarray,
        obs=None,
        t: float = 0.0,
        *,
        headings: np.ndarray | None = None,
    ) -> np.ndarray:
        """Safe accelerations closest to ``a_nominal``.

        Parameters
        ----------
        positions
            ``(N, 2)`` robot centres (m).
        velocities
            ``(N, 2)`` robot velocities (m/s).
        a_nominal
            ``(N, 2)`` commanded accelerations (m/s²).
        obs
            :class:`~formation_opt.geometry.obstacles.Obstacles` (their state at time ``t`` is
            used), or ``None``.
        t
            Time (s).
        headings
            ``(N,)`` headings (rad) of unicycles (``lookahead > 0``; required then,
            ignored otherwise).

        Returns
        -------
        numpy.ndarray
            ``(N, 2)`` accelerations with ``‖a‖ <= a_max`` and ``‖v + a Δt‖ <= v_max``.
            A robot whose nominal command, limited to ``a_max`` and ``v_max``, satisfies
            all its rows gets that command when (with ``backups``) a backup verifies
            from the state it leads to; the robots without a verified escape are in
            :attr:`last_no_escape` and :attr:`last_threats`.

        Raises
        ------
        ValueError
            For wrong shapes or non-finite entries, naming the argument.
        """
        t0 = time.perf_counter()
        p = checks.array("positions", positions, 2)
        n = p.shape[0]
        v = checks.array("velocities", velocities, 2, rows=n)
        a_nom = checks.array("a_nominal", a_nominal, 2, rows=n)
        a_ref = np.empty((n, 2))
        if obs is not None:
            check_obstacles(obs, "obs")
        t = checks.time("t", t)
        theta = self._headings(headings, n)
        limit_acceleration_into(v, a_nom, self.a_max, self.v_max, self.dt, a_ref)
        now = None if obs is None or len(obs) == 0 else (obs if obs.is_static else obs.at(t))
        index = self._reachable(p, v, now)
        contacts = self._obstacle_contacts(p, now, index)
        out = np.empty((n, 2))
        infeasible = np.zeros(n, dtype=bool)
        active = np.zeros(n, dtype=bool)
        if self.mode == "decentralized":
            self._decentralised(p, v, a_nom, a_ref, contacts, out, infeasible, active)
        else:
            self._centralised(p, v, a_nom, a_ref, contacts, out, infeasible, active)
        saturate_norm_into(out, self.a_max)  # rounding guard
        if self.backups:
            self._verify(p, v, theta, out, now, index, float(t), active)
        else:
            self.last_no_escape, self.last_margin = np.zeros(n, dtype=bool), np.full(n, np.nan)
        self.last_active, self.last_infeasible = active, infeasible
        self._calls += 1
        self._robot_steps += n
        self._active_steps += np.count_nonzero(active)
        braked = np.count_nonzero(infeasible)
        self._infeasible_robot_steps += braked
        self._infeasible_steps += braked > 0
        self._times.add(time.perf_counter() - t0)
        return out

    def filter_robot(
        self,
        i: int,
        positions: np.ndarray,
        velocities: np.ndarray,
        a_nominal_i,
        obs=None,
        t: float = 0.0,
        *,
        backups: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        headings: np.ndarray | None = None,
    ) -> tuple[np.ndarray, bool]:
        """Robot ``i``'s own decentralised QP (what robot ``i`` computes on board),
        whatever ``mode`` is, backup-verified when ``backups`` are given; the statistics
        are not updated.

        Parameters
        ----------
        i
            The robot.
        positions, velocities
            ``(N, 2)`` as the robot senses them (m, m/s).
        a_nominal_i
            ``(2,)`` its commanded acceleration (m/s²).
        obs, t
            As for :meth:`filter`.
        backups
            ``(targets (N, 2) m/s, holds (N,) s, commands (N, 2) m/s²)``: the committed
            backups the robots broadcast (row ``i`` robot ``i``'s own, as
            :attr:`last_robot_backup` gave it): the robots numbered below ``i`` send the
            command they apply this step and the backup they chose (as
            :attr:`last_robot_backup`), the others their last backup and a NaN command
            (they follow it). Given, the QP's command is applied only when a backup verifies from
            the state it leads to against the obstacles and the neighbours within
            ``range`` ("Backups" above), else robot ``i`` follows its own committed
            backup or a fresh one; None: the QP alone.
        headings
            ``(N,)`` headings (rad) for unicycles (``lookahead > 0``; required with
            ``backups`` then).

        Returns
        -------
        a : numpy.ndarray
            ``(2,)`` its safe acceleration.
        infeasible : bool
            Whether it brakes because no safe command exists.

        Notes
        -----
        With ``backups``, :attr:`last_robot_backup` is the ``(target (2,), hold)`` to
        commit and broadcast, :attr:`last_robot_no_escape` whether no backup verified
        and :attr:`last_robot_threat` the body that sets the margin (``"robot j"``,
        ``"obstacle k"`` or None).
        """
        p = checks.array("positions", positions, 2)
        n = p.shape[0]
        if not (isinstance(i, int | np.integer) and 0 <= i < n):
            raise ValueError(f"i: must be a robot index in [0, {n}), got {i!r}")
        v = checks.array("velocities", velocities, 2, rows=n)
        a_i = checks.array("a_nominal_i", np.reshape(a_nominal_i, (1, -1)), 2, rows=1)
        t = checks.time("t", t)
        a_ref = np.empty((1, 2))
        limit_acceleration_into(v[i : i + 1], a_i, self.a_max, self.v_max, self.dt, a_ref)
        now = None if obs is None or len(obs) == 0 else (obs if obs.is_static else obs.at(t))
        index = self._reachable(p, v, now, decentralised=True)
        on, og, ov, use = self._obstacle_contacts(p, now, index, decentralised=True)
        size = 2 * n + og.shape[1] + POLYGON_SIDES + 1
        gx, gy, hb = np.empty(size), np.empty(size), np.empty(size)
        ax, ay, infeasible, _active = cbf.robot_qp(
            int(i), p, v, a_i[0, 0], a_i[0, 1], a_ref[0, 0], a_ref[0, 1], self.d_pair,
            self.d_overlap, self.kappa, on, og, ov, use, self.beta_obstacle, self.gamma,
            self._cap,
            self.a_max, self.a_bound, self._poly_x, self._poly_y, self.v_bound, self.dt,
            self.range, gx, gy, hb,
        )  # fmt: skip
        a = saturate_norm(np.array([[ax, ay]]), self.a_max)[0]
        if backups is None:
            return a, bool(infeasible)
        u = checks.array("backups targets", backups[0], 2, rows=n).copy()
        hold = np.array(backups[1], dtype=float).reshape(-1)
        if hold.shape != (n,) or np.isnan(hold).any() or (hold < 0.0).any():
            raise ValueError(f"backups holds: must be ({n},) values >= 0 (inf: for ever)")
        cmds = np.array(backups[2], dtype=float)
        if cmds.shape != (n, 2) or np.isinf(cmds).any():
            raise ValueError(f"backups commands: must be ({n}, 2), finite or NaN (none)")
        theta = self._headings(headings, n)
        centres, radii, cvel, verts, start, far = self._obstacle_arrays(now, index)
        ax, ay, ux, uy, left, verified, _margin, kind, which = backup.gatekeeper_robot(
            int(i), p, v, theta, self._robot, a, u, hold, cmds, self.backup_horizon,
            self.a_bound,
            self.dt, self.backup_times, self.backup_speed, self.range, centres, radii, cvel,
            verts, start, index, far, self.d_pair, self.d_obstacle,
        )  # fmt: skip
        self.last_robot_backup = (np.array([ux, uy]), float(left))
        self.last_robot_no_escape = not verified
        self.last_robot_threat = None if kind == backup.NO_THREAT else (
            f"{'robot' if kind == backup.ROBOT else 'obstacle'} {int(which)}"
        )  # fmt: skip
        return saturate_norm(np.array([[ax, ay]]), self.a_max)[0], bool(infeasible)

    # ------------------------------------------------------------------- internals
    def reach(self, speed: float, obstacle_speed: float) -> float:
        """Distance (m, centre to surface) within which an obstacle can matter to a robot:
        its barrier row can bind, or it can come within the allowed distance of one of
        the robot's backups within the horizon.

        Parameters
        ----------
        speed
            Largest robot speed (m/s), >= 0.
        obstacle_speed
            Largest obstacle speed (m/s), >= 0.

        Returns
        -------
        float
            The larger of the backups' reach ``D_obs + (s + s_o)(Δt + T_b) + 2 s Δt +
            A h²/8`` (``s`` the larger of ``speed + a_max Δt`` and the backup speed) and
            the barrier's: ``D_obs + r²/(2β)`` with ``r = max(2W, 2c/λ', 2 (c/γ)^{1/3})``,
            ``W = speed + obstacle_speed``, ``c = a_max + β/2`` and ``λ' = λ/Δt``: beyond
            it ``h >= r/2 >= W`` and ``b >= α(r/2) − β/2 >= a_max``, so the row cannot
            bind.
        """
        s = max(speed + self.a_max * self.dt, self.backup_speed)
        times = self.backup_times
        backup = (self.d_obstacle + (s + obstacle_speed) * times[-1] + 2.0 * s * self.dt
                  + self.a_bound * self.backup_step**2 / 8.0)  # fmt: skip
        beta = self.beta_obstacle
        c = self.a_max + 0.5 * beta
        r = max(2.0 * (speed + obstacle_speed), 2.0 * c / self._cap,
                2.0 * (c / self.gamma) ** (1.0 / 3.0))  # fmt: skip
        return max(backup, self.d_obstacle + r * r / (2.0 * beta))

    def _reachable(self, p: np.ndarray, v: np.ndarray, now, decentralised=None) -> np.ndarray:
        """Indices of the obstacles (``now``: at this call's time) within :meth:`reach`
        of some robot (decentralised: also within ``range``)."""
        if decentralised is None:
            decentralised = self.mode == "decentralized"
        if now is None or len(p) == 0:
            return np.zeros(0, dtype=np.int64)
        o_speed = float(np.sqrt((now.velocities**2).sum(axis=1)).max(initial=0.0))
        speed = float(np.sqrt((v**2).sum(axis=1)).max(initial=0.0))
        radius = self.reach(speed, o_speed)
        if decentralised:
            radius = min(radius, self.range + self.robot_radius)
        return now.near(p, radius)

    def _obstacle_contacts(self, p: np.ndarray, now, index: np.ndarray, decentralised=None):
        """Per-robot obstacle contacts ``(normals (N,K,2), gaps (N,K), velocities (N,K,2),
        use (N,K))`` (:func:`~formation_opt.safety.barriers.obstacle_contacts`) with the
        obstacles ``index`` of ``now``, used by the robots within ``range``
        (decentralised) or by every robot (centralised, whose ``K`` is the next power of
        two, so that the problem keeps its size while obstacles come and go)."""
        n = p.shape[0]
        if decentralised is None:
            decentralised = self.mode == "decentralized"
        k = len(index)
        if not decentralised and k:
            k = 1 << (k - 1).bit_length()
        on, og, ov = np.empty((n, k, 2)), np.empty((n, k)), np.empty((n, k, 2))
        use = np.empty((n, k), dtype=bool)
        if k:
            sensing = self.range if decentralised else math.inf
            cbf.obstacle_contacts(
                p, now.centres, now.radii, now.velocities, now.poly_vertices, now.poly_start,
                index, self.robot_radius, self.d_obstacle, sensing, on, og, ov, use,
            )  # fmt: skip
        return on, og, ov, use

    def _headings(self, headings, n: int) -> np.ndarray:
        """The unicycles' headings ``(N,)`` (rad), checked; zeros for double
        integrators."""
        if self.lookahead <= 0.0:
            return np.zeros(n)
        if headings is None:
            raise ValueError("headings: required for unicycles (lookahead > 0)")
        return checks.vector("headings", headings, n)

    @staticmethod
    def _obstacle_arrays(now, index: np.ndarray):
        """The kernels' obstacle arrays of ``now`` (circles' centres, radii and
        velocities, polygon vertices and starts) and the indices of those beyond the
        reach (not in ``index``)."""
        if now is None:
            return (np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)),
                    np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64))  # fmt: skip
        far = np.zeros(0, dtype=np.int64)
        if len(index) < len(now):  # for the endless backups' rays
            far = np.setdiff1d(np.arange(len(now)), index, assume_unique=True)
        return now.centres, now.radii, now.velocities, now.poly_vertices, now.poly_start, far

    def _verify(self, p, v, theta, out, now, index, t, active) -> None:
        """Backup-verify the commands ``out`` in place (:func:`~formation_opt.safety.
        backup.gatekeeper`), flag in ``active`` the robots whose command it replaced,
        and record the robots without escape."""
        n = p.shape[0]
        fresh = self._committed.shape[0] != n
        if fresh:  # the first backup tried: keep the current velocity (at most s_b)
            self._committed = saturate_norm(v, self.backup_speed)
            self._hold = np.zeros(n)
        centres, radii, cvel, verts, start, far = self._obstacle_arrays(now, index)
        cand = out.copy()
        no_escape = np.zeros(n, dtype=bool)
        kind = np.zeros(n, dtype=np.int64)
        which = np.zeros(n, dtype=np.int64)
        margin = np.empty(n)
        sensing = self.range if self.mode == "decentralized" else math.inf
        backup.gatekeeper(
            p, v, theta, self._robot, cand, self._committed, self._hold, fresh, self.backup_horizon, self.a_bound,
            self.dt, self.backup_times,
            self.backup_speed, sensing, centres, radii, cvel, verts, start, index, far,
            self.d_pair, self.d_obstacle, out, no_escape, kind, which, margin,
        )  # fmt: skip
        active |= np.abs(out - cand).max(axis=1, initial=0.0) > ACTIVE_TOLERANCE
        self.last_no_escape, self.last_margin = no_escape, margin
        self.last_threats = [
            (int(i), f"{'robot' if kind[i] == backup.ROBOT else 'obstacle'} {int(which[i])}")
            for i in np.flatnonzero(no_escape)
        ]
        if self.last_threats:
            self._no_escape_steps += 1
            self._no_escape_robot_steps += len(self.last_threats)
            if self._first_no_escape is None:
                robot, threat = self.last_threats[0]
                self._first_no_escape = (t, robot, threat)
                log.warning(
                    "safety filter: no verified escape for robot %d from %s at t = %.2f s "
                    "(margin %.3f m)",
                    robot,
                    threat,
                    t,
                    margin[robot],
                )

    def _decentralised(self, p, v, a_nom, a_ref, contacts, out, infeasible, active):
        on, og, ov, use = contacts
        cbf.decentralised(
            p, v, a_nom, a_ref, self.d_pair, self.d_overlap, self.kappa, on, og, ov, use,
            self.beta_obstacle, self.gamma, self._cap, self.a_max, self.a_bound,
            self._poly_x, self._poly_y, self.v_bound, self.dt, self.range, out, infeasible,
            active,
        )  # fmt: skip

    def _centralised(self, p, v, a_nom, a_ref, contacts, out, infeasible, active):
        n = p.shape[0]
        on, og, ov, use = contacts
        k = og.shape[1]
        overlap = np.zeros(n, dtype=bool)
        pn = np.empty((n * (n - 1) // 2, 2))
        pb = np.empty(n * (n - 1) // 2)
        ob = np.empty((n, k))
        binds = cbf.pair_rows(p, v, self.d_pair, self.beta_pair, self.gamma, self._cap,
                              2.0 * self.a_max, pn, pb, overlap)  # fmt: skip
        binds |= cbf.obstacle_rows(v, on, og, ov, use, self.beta_obstacle, self.gamma,
                                   self._cap, self.a_max, ob, overlap)  # fmt: skip
        if not overlap.any() and (not binds or cbf.all_rows_hold(a_ref, pn, pb, on, ob, 0.0)):
            out[:] = a_ref  # the limited nominal command is safe
            return
        pin = np.zeros((n, 2))
        for i in np.flatnonzero(overlap):
            pin[i] = cbf.brake(v[i, 0], v[i, 1], self.a_max, self.dt)
        if self._qp is None or self._qp.n != n or self._qp.k != k:  # new robots or obstacles
            if self.solver == "daqp":
                self._qp = cbf.GeneratedQp(n, k, self._poly_x, self._poly_y, self.a_bound,
                                           self._backoff)  # fmt: skip
            else:
                self._qp = cbf.CentralQp(n, k, self._poly_x, self._poly_y, self.a_bound,
                                         self._backoff, OSQP_EPS)  # fmt: skip
        coef, upper = np.empty((n, 2)), np.empty(n)
        cbf.speed_rows(v, self.a_max, self.dt, self.v_bound, coef, upper)
        self._qp_solves += 1
        involved = np.empty(n, dtype=bool)
        cbf.involved_robots(pb, ob, overlap, involved)
        x = self._qp.solve(a_nom, pn, pb, on, ob, coef, upper, overlap, pin, involved)
        if x is None or not cbf.all_rows_hold(x, pn, pb, on, ob, ROW_TOLERANCE):
            self._qp_failures += 1
            log.debug("centralised safety QP without a usable solution: per-robot QPs")
            self._decentralised(p, v, a_nom, a_ref, contacts, out, infeasible, active)
            return
        out[:] = x
        infeasible[:] = overlap
        cbf.give_back(out, a_ref, pn, pb, on, ob, overlap, ROW_TOLERANCE, ACTIVE_TOLERANCE,
                      active)  # fmt: skip
