""":class:`MpcController`: the affine parameters from a receding-horizon QP.

The path is planned for the formation at ``s_min``. Every call of
:meth:`~MpcController.step` (any rate: everything follows the elapsed time) runs the
parts in turn: the lag governor (:mod:`.lag`); between two solves, one verified step
towards the accepted solution (:mod:`.track`); every ``control_period`` (the same
times whatever the call rate, :meth:`~MpcController._solve_on`), a solve: the
progress along the path (:mod:`.path_progress`), the step's state (:mod:`.step_state`),
the ladder of QP attempts (:mod:`.attempts`, :mod:`.moving`) tried until a point passes
every check (:mod:`.solve`, :mod:`.verify`), else the last safe targets held; then the
block timer (:mod:`.block_timer`). Its plan of the leaders' targets in time (what
:meth:`~MpcController.reference` samples) is the applied command, the accepted solution
and its horizon (:mod:`.plan`), changed on the same grid. It is blocked at once when no
path exists for the formation at ``s_min``, or when the start shape is not safe from a
static obstacle.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable

import numpy as np

from formation_opt.control.base import Command, Controller, ControllerStatus
from formation_opt.control.mpc.attempts import static_ladder
from formation_opt.control.mpc.backends import make_backend
from formation_opt.control.mpc.block_timer import BlockTimer
from formation_opt.control.mpc.kernels import compile_kernels
from formation_opt.control.mpc.lag import lag_measures, throttle
from formation_opt.control.mpc.moving import MovingGuard, NearOnce
from formation_opt.control.mpc.obstacle_state import ObstacleState
from formation_opt.control.mpc.path_progress import PathProgress
from formation_opt.control.mpc.plan import MIN_PACE, Horizon, horizon_targets, mpc_plan
from formation_opt.control.mpc.qp import QpDerived, QpLayout, StepState
from formation_opt.control.mpc.row_models import row_model
from formation_opt.control.mpc.solve import AttemptRunner
from formation_opt.control.mpc.stats import MpcCounters
from formation_opt.control.mpc.step_state import StepStates
from formation_opt.control.mpc.track import TIME_EPS, CommandTrack, fraction
from formation_opt.control.mpc.verify import (
    TargetWatch,
    VerifiedCommand,
    Verifier,
    start_command,
    unsafe_start,
)
from formation_opt.control.reference import LeaderPlan
from formation_opt.core.affine import formation_offsets, leader_centroid, max_reach
from formation_opt.core.settings import MpcSettings
from formation_opt.planning.apf import ApfPath
from formation_opt.planning.formation_path import plan_for_formation

log = logging.getLogger(__name__)


class MpcController(Controller):
    """Receding-horizon QP choice of θ, s (or s_par, s_perp) and a centroid shift.

    Parameters are those of :class:`~formation_opt.control.base.Controller`; the
    settings are :class:`~formation_opt.core.settings.MpcSettings`.

    Attributes
    ----------
    offsets
        ``(N, 2)`` nominal offsets of the robots from the leader centroid (m).
    layout
        The run's QP layout (:class:`~formation_opt.control.mpc.qp.QpLayout`).
    """

    name = "mpc"
    settings_class = MpcSettings

    def _plan(self) -> tuple[ApfPath, str]:
        a = self.settings
        self.offsets = formation_offsets(self.formation.nominal, self.formation.n_leaders)
        return plan_for_formation(
            self.start, self.goal, self.obstacles, self.offsets, a.s_min, a.s_max,
            self.formation.robot_radius, a.margin + a.lag_allowance, a.planning,
        )  # fmt: skip

    def _setup(self) -> None:
        """Build the parts, the QP layout and the persistent solver for this run."""
        a, f = self.settings, self.formation
        self._scene = sc = ObstacleState(a.obstacle_velocity)
        sc.observe(self.obstacles)
        k_dmax = a.k_dmax if a.k_dmax is not None else max_reach(self.offsets)
        derived = QpDerived.of(a, f.n_robots, f.robot_radius, k_dmax)
        self.layout = lay = QpLayout(a, derived, self.offsets, row_model(a.model))
        backend = make_backend(a.qp_solver, lay, a.qp_eps, a.qp_max_iter, a.qp_rescue)
        compile_kernels()
        self._path = PathProgress(self.path.points, a.planning.step)
        self._states = StepStates(lay, self._path, sc, self.offsets)
        self._moving = MovingGuard(lay, self._path, sc, self.offsets, self._states.reach)
        self._verifier = Verifier(lay, sc, self.offsets)
        s0 = min(max(1.0, a.s_min), a.s_max)  # nominal shape, or the bound nearest to it
        start = start_command(self._path.points[0].copy(), self.offsets, s0, lay.n_scale, sc)
        self._counters = MpcCounters()
        self._track = CommandTrack(start, self._verifier, sc, self._counters)
        self._timer = BlockTimer(a.block_time)
        self._horizon: Horizon | None = None  # the accepted solution's predicted steps
        # (goal time (s), plan) of the goal last reached on the solve grid
        self._anchor: tuple[float, LeaderPlan] | None = None
        # the last call interval (s); before the first call, the one expected
        self._interval = a.dt or a.control_period
        self._paused = False  # the last call held the targets (lag governor)
        self._watch = TargetWatch(sc, lay.derived.need)
        self._runner = AttemptRunner(lay, backend, self._states, self._track, self._verifier,
                                     self._moving, self._counters)  # fmt: skip
        if unsafe := unsafe_start(start, f.robot_radius, a.margin):
            self._block(unsafe)

    def _obstacles_changed(self) -> None:
        """Take in ``self.obstacles`` (a static change: a new scale reference)."""
        if self._scene.observe(self.obstacles):
            self._states.refresh_scale_reference(self._track.applied.theta)

    # -- one call -------------------------------------------------------------------
    def _command(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> Command:
        """Leader targets for the measured ``positions`` (see module docstring)."""
        t0 = time.perf_counter()
        a, app, sc, n = self.settings, self._track.applied, self._scene, self._counters
        first = self._t_last is None
        elapsed = self._interval if first else t - self._t_last
        self._interval = elapsed  # the next call is expected as far away
        clear, hold = app.clearances, a.control_period  # hold: how long a command stays (s)
        if sc.has_moving:
            hold = max(a.control_period, elapsed)
            # the targets' clearance with the moving circles where they are now
            clear = np.minimum(app.static_clearances, sc.moving_clearance(app.targets, t, 0.0))
        f = self.formation
        lag = lag_measures(positions, app, clear, f.robot_radius, a.margin, f.n_leaders)
        n.track(lag, t >= a.settle_time)
        solved = self._paused = False
        if not self._status.blocked:
            if not self.path.reached:
                self._block(f"no passage for the formation at s_min: {self.path.reason}")
            elif elapsed > TIME_EPS or first:
                phi = throttle(lag.slack, a.lag_allowance)
                n.throttled_steps += phi < 1.0
                solved = self._step(t, elapsed, hold, phi)
        n.time_call((time.perf_counter() - t0) * 1e3, solved)
        now = self._track.applied  # a command applied in this call was verified in it
        return self._result(positions, clear if now is app else now.clearances)

    def _step(self, t: float, elapsed: float, hold: float, phi: float) -> bool:
        """One call's move of the command (module docstring); whether it solved."""
        first, tr, t_prev = self._t_last is None, self._track, t - elapsed
        near = NearOnce(self._moving, tr, t)
        solve: tuple[float, bool] | None = (elapsed, first)  # (elapsed, first) of a solve
        if phi <= 0.0 and not first and not near():
            # the governor stops the targets: hold them (no QP; the plan stays valid,
            # and the interpolation towards it pauses)
            tr.t_goal += elapsed
            self._timer.record(t, advanced=False, waiting=True)
            self._paused, solve = True, None
        elif t_prev < tr.t_goal - TIME_EPS:
            # between two solves: one verified step towards the accepted solution; the
            # progress it makes was booked when the solution was accepted
            solve = None
            if t < tr.t_goal - TIME_EPS:
                if not tr.advance(fraction(elapsed, tr.t_goal - t_prev), t, hold) and near():
                    solve = (elapsed, False)
            elif tr.advance(1.0, t, hold):
                if t - tr.t_goal > TIME_EPS:
                    # the call came after the solution's time: solve on from that time,
                    # so no elapsed time is lost between solves
                    solve = (t - tr.t_goal, False)
            elif near():
                solve = (elapsed, False)
        if solve is not None:
            self._solve_on(t, *solve, hold, phi, near)
        path, timer = self._path, self._timer
        if timer.blocked(t, path.done, functools.partial(self._runner.passes_static, hold=hold)):
            n, why = self._counters.qp_failures, self._verifier.last_failure
            self._block(timer.reason(t, path.sigma, path.length, path.index, n, why))
        return solve is not None

    def _solve_on(
        self, t: float, elapsed: float, first: bool, hold: float, phi: float,
        near: Callable[[], bool],
    ) -> None:  # fmt: skip
        """Solve for the interval of ``elapsed`` s that ends at the call's time ``t``
        (s), and ahead:

        - an interval of ``n >= 2`` whole control periods or more is ``n`` solves, each
          for an ``n``-th of it, in turn (each at least a period: their times chain);
          a shorter interval is one solve;
        - when the last one reaches its goal now and the next call is due (by this
          interval) two or more periods away, one more solve for the period ahead,
          applied at a later call.

        So the solves, and the times the plan changes, fall every period whatever the
        call rate."""
        period, tr = self.settings.control_period, self._track
        if first:  # the first solve covers at most one period (``dt`` sets the look-ahead)
            elapsed = min(elapsed, period)
        n = 1 if first else max(_whole_periods(elapsed, period), 1)
        for k in range(n - 1, 0, -1):  # the earlier parts, each solved at its end
            self._solve(t - k * elapsed / n, elapsed / n, False, hold, phi, near)
        self._solve(t, elapsed / n, first, hold, phi, near)
        reached = tr.goal is not None and abs(t - tr.t_goal) <= TIME_EPS
        if reached and _whole_periods(self._interval, period) >= 2:
            self._anchor_reached(t)  # before the solve ahead replaces goal and horizon
            self._solve(t, 0.0, False, hold, phi, near)

    def _solve(
        self, t: float, elapsed: float, first: bool, hold: float, phi: float,
        near: Callable[[], bool],
    ) -> None:  # fmt: skip
        """Solve for the command at the end of the interval that started ``elapsed``
        seconds ago and lasts ``span`` = max(control_period, elapsed), at most
        horizon_dt; apply the share of it that ``elapsed`` covers."""
        a, tr, path, n = self.settings, self._track, self._path, self._counters
        span = min(max(a.control_period, elapsed), a.horizon_dt)
        t_cmd = t - elapsed + span  # when the solved command applies
        new = path.sigma if first else min(path.sigma + phi * a.speed * span, path.length)
        # with a moving circle near, φ throttles the progress only (module docstring)
        windows = (1.0 if near() else phi) * span / a.control_period
        st = None if near() else self._runner.state(new, windows, span, t_cmd, hold)
        watch = near() or st.hard_moving
        if watch:  # a moving circle may come: go on to safe stops only, or wait
            ladder = self._moving.ladder(tr.applied, t, new, t_cmd, span, hold)
            n.advance_refused += ladder.refused
            n.no_escape_steps += ladder.no_escape
        else:
            ladder = static_ladder(new, path.sigma)
        at, accepted = self._runner.run(ladder, st, new, path.sigma, windows, span, t_cmd, hold)
        advanced = accepted is not None and at.sigma > path.sigma
        self._timer.stall = None
        if watch and not advanced and new > path.sigma:
            n.moving_waits += 1
            self._timer.stall = (new, windows, span, t_cmd)
        if accepted is None:
            n.held_steps += 1
            tr.prev = self._horizon = None
            n.held_unsafe_steps += self._moving.unsafe_hold(tr.applied.targets, t_cmd, hold)
            return
        tr.accept(accepted[1])
        if elapsed > TIME_EPS:  # else solved ahead: applied at a later call
            tr.advance(fraction(elapsed, span), t, hold)
        n.fallback_steps += at.step0_only
        tr.prev = None if at.step0_only else accepted[0]
        self._horizon = None
        if tr.prev is not None and phi >= MIN_PACE:
            nl = self.formation.n_leaders
            x = horizon_targets(tr.prev, self._runner.accepted_state, self.offsets[:nl],
                                a.s_min, a.s_max)  # fmt: skip
            self._horizon = Horizon(t_cmd + self._states.ahead[1:] / phi, x)
        self._timer.record(t, advanced=advanced, waiting=phi < 1.0)
        path.move_to(at.sigma)

    def _result(self, positions: np.ndarray, clear: np.ndarray) -> Command:
        """The command of the applied targets, their clearances ``clear (N,)`` (m) at the
        call's time."""
        app, st, nl = self._track.applied, self._status, self.formation.n_leaders
        done = self._done_at(*leader_centroid(positions, nl))  # Controller._done, compiled
        s_par, s_perp = float(app.scales[0]), float(app.scales[-1])
        was = self._watch.active
        warning = self._watch.warning(app, clear) if not st.blocked else ""
        if warning and not was:
            log.warning("mpc: %s", warning)
        return Command(app.targets[:nl].copy(), app.centre.copy(), float(app.theta), s_par,
                       s_perp, done, st.blocked, st.reason, int(self._path.index),
                       warning)  # fmt: skip

    def _plan_from(self, t: float, cmd: Command) -> LeaderPlan:
        """The plan after the call at ``t`` (s) (:mod:`.plan`): held while the targets
        are held (the lag governor, a dropped goal) or the controller is blocked. On the
        solve grid, the plan of the goal last reached until the next goal's time, then
        the next goal's plan; off it (a re-solve, a resumed governor), refitted at
        ``t``."""
        tr = self._track
        if self._paused or self._status.blocked or tr.goal is None or tr.t_goal == -math.inf:
            self._anchor = None
            return LeaderPlan.held(t, cmd.targets)
        if t >= tr.t_goal - TIME_EPS:  # the goal is reached: its plan from now on
            return self._anchor_reached(t)
        period = self.settings.control_period
        if self._anchor is None or abs(tr.t_goal - self._anchor[0] - period) > 1e-6:
            self._anchor = None
            return self._plan_now(t)
        goal = tr.goal.targets[: self.formation.n_leaders]
        later = mpc_plan(tr.t_goal, goal, None, tr.t_goal, self._kept_horizon())
        return self._anchor[1].then(tr.t_goal, later)

    def _anchor_reached(self, t: float) -> LeaderPlan:
        """Anchor the plan at the goal reached at ``t`` (s) and return it."""
        plan = self._plan_now(t)
        self._anchor = (self._track.t_goal, plan)
        return plan

    def _kept_horizon(self) -> Horizon | None:
        """The accepted solution's predicted steps, if the plan keeps them."""
        return None if self._track.prev is None else self._horizon

    def _plan_now(self, t: float) -> LeaderPlan:
        """The plan from the applied command at ``t`` (s) towards the goal and horizon."""
        tr, nl = self._track, self.formation.n_leaders
        return mpc_plan(t, tr.applied.targets[:nl], tr.goal.targets[:nl], tr.t_goal,
                        self._kept_horizon())  # fmt: skip

    def _block(self, reason: str) -> None:
        log.warning("mpc blocked: %s", reason)
        self._status = ControllerStatus(True, reason)

    # -- reporting ------------------------------------------------------------------
    @property
    def path_done(self) -> bool:
        """True once the centre is at the end of the path."""
        return self._path.done

    @property
    def applied(self) -> VerifiedCommand:
        """The command applied now, with the targets of all N robots and their exact
        clearances (a frozen record, replaced at every move)."""
        return self._track.applied

    @property
    def arc_length(self) -> float:
        """Arc length of the path the centre has reached (m)."""
        return self._path.sigma

    @property
    def obstacle_velocities(self) -> np.ndarray:
        """``(M, 2)`` velocities of the circles as the controller knows them (m/s; given,
        or estimated with ``obstacle_velocity = "estimated"``)."""
        return self._scene.velocities.copy()

    def step_state(self, sigma: float | None = None) -> StepState:
        """The QP state of a solve from the applied command with the centre at arc
        length ``sigma`` (m; default: the one reached) over one ``control_period`` from
        the obstacles' time (``layout.build`` makes it a QP: for inspecting the QP)."""
        a, sigma = self.settings, self._path.sigma if sigma is None else sigma
        return self._runner.state(sigma, 1.0, a.control_period, self._scene.time,
                                  a.control_period)  # fmt: skip

    def stats(self) -> dict:
        """``solve_time_ms`` (median, p99, max over the steps that solve the QP: data
        build, solve and checks), ``step_time_ms`` (the same over every controller step),
        ``qp_steps``, ``qp_failures`` and diagnostics
        (:meth:`~formation_opt.control.mpc.stats.MpcCounters.summary`; with moving
        circles also ``moving_wait_steps``, ``give_way_steps``, ``no_escape_steps`` and
        ``held_unsafe_steps``)."""
        period, solver = self.settings.control_period, self._runner.backend.name
        return self._counters.summary(period, solver, self.layout, self.path_planner,
                                      self._status.reason, self._scene.saw_moving)  # fmt: skip


def _whole_periods(seconds: float, period: float) -> int:
    """How many whole ``period`` s fit in ``seconds`` (a relative 1e-6 short counts)."""
    return int(seconds / period + 1e-6)
