""":class:`MpcController`: the affine parameters from a receding-horizon QP.

Planning: the centroid path is planned against obstacles inflated by the formation's
smallest half-width at ``s_min`` plus ``robot_radius + margin + lag_allowance``
(:func:`~formation_opt.planning.formation_path.plan_inflation`), so it never threads
a gap the formation cannot pass. ``affine.planner = "auto"`` uses the paper's APF on the
inflated obstacles, and falls back to the grid shortest path of
:mod:`formation_opt.planning.grid` when the APF needed a local-minimum escape (its
boundary following walks around narrow passages instead of through them) or failed.

Every call of :meth:`~MpcController.step` at time t (any rate: everything follows the
elapsed time):

1. **progress**: the centre moves *continuously* along the path, by arc length
   ``φ · speed · T`` per solve, T the time the solve covers (``control_period``, or the
   interval since the last call when that is longer, at most ``horizon_dt``; no
   path-point jumps: a jump of one path spacing in one
   control step needs a shape change far beyond the rate limits, which is what blocked
   the formation at the corridor exit);
2. **lag governor**: φ ∈ [0, 1] is the smallest, over robots i, of
   ``(C_i − robot_radius − margin − ‖p_i − x_i‖) / lag_allowance`` clipped to [0, 1],
   with x_i the current target, C_i its exact clearance and p_i the measured robot: the
   targets (progress and step 0's rate windows) slow down and stop while a robot lags so
   far behind that the recorded robot could come nearer than ``margin`` to an obstacle;
   far from obstacles φ = 1;
3. every ``control_period`` the horizon previews the path at ``speed`` (one step every ``horizon_dt``), obstacles
   that can matter within the horizon are selected, and the QP
   (:mod:`~formation_opt.control.mpc.qp`) is linearised about the previous solution
   (real-time iteration, shifted by one control step) and solved; between solves the
   command moves towards the accepted solution linearly in time, every intermediate
   command verified exactly;
4. the returned point is accepted only if the solver says optimal, every QP row holds
   within tolerance, and the exact (non-linearised) targets of all N robots keep
   ``robot_radius + margin + lag_allowance`` from every obstacle (and the envelope rule,
   if on);
5. the first solve has hard predictions (the slack of the predicted steps pinned to
   zero); if it fails, the predicted steps' clearance is made soft, then progress is
   dropped, then only step 0's obstacle rows are kept; if that fails too the last safe
   targets are held (``qp_failures`` counts failed solves, ``held_steps`` the steps
   held; with moving circles about, see below for the attempts, and
   ``held_unsafe_steps`` counts the held steps a moving circle, inflated by
   ``|v| · max(control_period, call interval)``, comes too near).

Safety of the recorded robots: ``clearance(p_i) ≥ C_i − ‖p_i − x_i‖``, so every robot
keeps ``margin`` while its lag stays within ``lag_allowance``; ``stats()`` reports the
worst lag (``max_robot_deviation_m``) and the smallest ``C_i − ‖p_i − x_i‖ −
robot_radius`` seen (``min_lag_bound_clearance_m``).

Obstacles (:mod:`~formation_opt.control.mpc.obstacle_state`): static circles and
convex polygons, and circles moving at constant velocity (given, or estimated from
successive ``update_obstacles`` calls: ``affine.obstacle_velocity``). A polygon's rows
are the separating half-planes at its nearest points (:mod:`.model`); a moving circle
enters horizon step k at its position at that step's time (step 0 is the command's
time, the end of the interval the solve covers; step k is k·horizon_dt later). Every
check of a command (the QP's returned point, every interpolated or held command) uses
the true distance to every obstacle, the moving circles where they are at the time the
command applies, inflated by ``|v| · max(control_period, call interval)`` for the time
it stays applied.

Moving circles (while one can come within reach of the formation, ``reach`` plus the
horizon's length of path, during ``stop_time`` = 2 · reach / speed):

- **safe stops**: a command is a safe stop when its targets keep ``need`` from every
  moving circle's swept disc over ``[T, T + stop_time]`` (T the command's time;
  :func:`~formation_opt.geometry.obstacles.swept_circle_signed_distance`): the formation could
  wait there. From a safe stop the formation only goes on to safe stops (first tested
  with the current shape moved along the path, with no QP if that fails), so it stops
  *before* the band a crossing circle will sweep rather than in it; from a command that
  is not one it goes on along a horizon whose moving rows (hard, the static ones soft)
  say it stays clear, as long as running on along the path at ``speed`` stays clear
  for ``stop_time``;
- **give way**: otherwise a circle may trap the formation on its path (two circles
  closing from both sides sweep the path ahead and behind). The give-way grid
  (:mod:`~formation_opt.control.mpc.give_way`: where the centre of the rigid
  formation can be over ``stop_time``, on and off the path, moving at up to
  ``GIVE_WAY_PACE · shift_rate_max`` per axis, and stay clear of every moving circle)
  then checks every attempt: the centres of its horizon must lie where some way on
  stays clear, so the formation never goes on, waits or backs off into a place it
  could not leave in time. It goes on first (or backs off first, when running back
  along the path stays clear and running on does not), then waits (the horizon
  previewed standing at the current path point, the moving circles' rows hard: shape,
  rotation and shift make room within the rate limits), then backs off (the centre
  going back along the path at ``speed``, moving rows hard), then steps off the path
  along the grid's *give-way plan* (the way that stays clear and keeps nearest the
  current path point; the horizon previewed along it, shifts within a cell of it;
  ``give_way_steps`` in ``stats()``). Where no way stays clear (``no_escape_steps``)
  the give-way plan comes first (the way that meets a circle latest) and nothing is
  checked. Last, unchecked: it waits with soft predictions, then with step 0's rows
  only. Back from giving way, the shift bound is the applied shift where that exceeds
  ``tube``, so the formation returns to its path within the rate limits; it goes on
  once the circle has passed;
- the lag governor throttles the progress only, not step 0's rate windows, and never
  holds the targets without a solve (they must be free to give way); its φ uses the
  clearance to the static obstacles;
- an interpolated command that fails its check is replaced by a solve at once;
- **blocked only for a static blockage**: when ``affine.block_time`` runs out and the
  last solve wanted to advance and could not while a moving circle was about, that
  step is solved once more without the moving circles (exact check against the static
  obstacles only); if it would have advanced, the formation is waiting for a moving
  circle: the timer starts again instead of blocking (``moving_wait_steps`` in
  ``stats()`` counts the stalled solves).

The run ends blocked when the centre has not advanced for ``affine.block_time`` (time
spent waiting for a moving circle excepted, as above), or at once when no path exists
for the formation at ``s_min`` (the planners report the goal unreachable against the
inflated static obstacles), or when the start shape is not safe from a static obstacle.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from formation_opt.control.base import Command, Controller, ControllerStatus
from formation_opt.control.mpc.backends import QpResult, make_backend
from formation_opt.control.mpc.geometry import reach, scale_profile, window_min
from formation_opt.control.mpc.give_way import (
    GiveWay,
    cost_to_go,
    free_cells,
    give_way,
    least_cost_way,
    near_points,
    plan_pad,
    viable_cells,
)
from formation_opt.control.mpc.model import (
    affine_points,
    clearance_coefficients,
    clearance_rows,
    gather_candidates,
    near_obstacles,
    path_preview,
    row_model,
    row_violation,
    shifted_plan,
)
from formation_opt.control.mpc.obstacle_state import ObstacleState
from formation_opt.control.mpc.qp import QpConfig, QpData, QpLayout, StepState
from formation_opt.core.affine import affine_image, formation_offsets, max_reach
from formation_opt.core.settings import MpcSettings
from formation_opt.geometry.obstacles import (
    clearance_kernel,
    swept_clearance_kernel,
    timed_clearance_kernel,
)
from formation_opt.planning.apf import ApfPath
from formation_opt.planning.formation_path import plan_for_formation

log = logging.getLogger(__name__)

#: A returned point whose QP rows are violated by more than this is rejected (m, rad).
ROW_TOLERANCE = 1e-5
#: Waiting for lagging robots counts as progress for at most this many block_time in a row.
WAIT_BLOCK_FACTOR = 3.0
#: Exact clearance tolerance of the accepted targets (m).
CLEARANCE_TOLERANCE = 1e-9
#: Sampling interval (s) of the runs along the path tested against moving circles.
RUN_STEP = 0.25


def _compile_kernels() -> None:
    """Call every compiled kernel once on tiny inputs (compiled or loaded from numba's
    cache outside the step timing)."""
    z2, o2, one = np.zeros((1, 2)), np.ones((1, 2)), np.ones(1)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    start = np.array([0, 3], dtype=np.int64)
    ids = np.zeros(1, dtype=np.int64)
    clearance_rows(np.zeros((1, 5)), z2, o2, z2, o2, one, z2, one, square, start, ids, 1)
    clearance_coefficients(np.zeros(8), np.zeros((1, 1, 1, 5)), one.reshape(1, 1, 1),
                           np.ones((1, 1, 1), dtype=np.bool_), np.zeros((1, 1, 1), dtype=np.bool_),
                           4, 1.0, one, False, False, 0, 4, 8)  # fmt: skip
    row_violation(one, np.zeros(1, dtype=np.int32), np.array([0, 1], dtype=np.int32), one,
                  one, one)  # fmt: skip
    clearance_kernel(z2, o2, one, square, start, 0.0)
    path_preview(np.array([0.0, 1.0]), np.array([[0.0, 0.0], [1.0, 0.0]]), one, 0.1, 0.0)
    near_obstacles(z2, o2, one, square, start, 1.0)
    gather_candidates(z2, o2, one, square, start, o2, one, one, o2, 1.0)
    swept_clearance_kernel(z2, o2, one, o2, 1.0)
    timed_clearance_kernel(z2, np.zeros(1), o2, one, o2)
    for nvk in (4, 5):
        shifted_plan(np.zeros((2, nvk)), np.zeros(nvk), 0.5, 0.6, 1.0, 1.0)
        shifted_plan(np.zeros((0, nvk)), np.zeros(nvk), 0.5, 0.6, 1.0, 1.0)
    affine_points(0.0, 0.0, z2, 0.0, 1.0, 1.0)
    free = free_cells(np.zeros(2), 1.0, 1, z2, np.zeros(2), o2, one, o2, 1.0, np.zeros(2))
    least_cost_way(cost_to_go(free, np.zeros((3, 3))), 1, 1)
    near_points(np.zeros(2), 1.0, 1, z2, 1.0)
    viable_cells(free)


@dataclass
class MpcCounters:
    """What the controller counts and measures over a run (reported by ``stats()``)."""

    step_ms: list[float] = field(default_factory=list)
    """Wall time of every call (ms)."""
    solve_ms: list[float] = field(default_factory=list)
    """Wall time of the calls that solved the QP (ms)."""
    iters: list[int] = field(default_factory=list)
    """Solver iterations of every solve."""
    qp_failures: int = 0
    """Solves whose point was not accepted."""
    rescues: int = 0
    """OSQP solves finished by the exact rescue."""
    held_steps: int = 0
    """Solving calls where every attempt failed (the last safe command held)."""
    advance_refused: int = 0
    """Failed attempts that wanted to advance along the path."""
    fallback_steps: int = 0
    """Accepted solves that needed the step-0-only fallback."""
    moving_waits: int = 0
    """Solves that wanted to advance and did not, with a moving circle about."""
    interp_holds: int = 0
    """Interpolated commands that failed their exact check (held instead)."""
    give_way_steps: int = 0
    """Accepted solves along a give-way plan."""
    no_escape_steps: int = 0
    """Solves where no way on stayed clear of the moving circles for ``stop_time``."""
    held_unsafe_steps: int = 0
    """Held steps whose targets a moving circle comes nearer than ``need`` to (the
    circle inflated by ``|v| · hold``, what it moves while the command stays applied)."""
    throttled_steps: int = 0
    """Calls at which the lag governor slowed the targets."""
    max_deviation: float = 0.0
    """Largest follower distance from its target after settle_time (m)."""
    max_robot_deviation: float = 0.0
    """Largest robot distance from its target after settle_time (m)."""
    min_lag_bound: float = math.inf
    """Smallest lower bound of a robot's clearance, C_i − ‖p_i − x_i‖ − radius (m)."""
    last_status: str = ""
    """Why the last failed solve failed."""


@dataclass(frozen=True)
class AcceptedCommand:
    """A verified command: θ (rad), scales, shift (m, world frame), centre (m), the
    targets ``(N, 2)`` of all robots with their exact clearances ``(N,)`` (m; to every
    obstacle, and to the static ones only) and the time (s) it was verified for."""

    theta: float
    scales: np.ndarray
    shift: np.ndarray
    centre: np.ndarray
    targets: np.ndarray
    clearances: np.ndarray
    static_clearances: np.ndarray
    time: float


#: Two call times closer than this are the same instant (s).
TIME_EPS = 1e-9
#: Speed of the give-way plan per axis, as a share of ``shift_rate_max`` (the QP follows
#: it with the rest).
GIVE_WAY_PACE = 0.8
#: Most cells (cells a side squared times time steps) of the give-way grid; a finer grid
#: is coarsened in time (and so in space).
GIVE_WAY_MAX_CELLS = 2_000_000


class Attempt(NamedTuple):
    """One QP attempt of a step: the centre at arc length ``sigma`` (m), the preview's
    ``pace`` along the path (1 forward, 0 standing, −1 back), only step 0's rows
    (``short``), soft predictions, the moving circles' rows hard, previewed along the
    give-way plan instead of the path (``give_way``), and whether its horizon must stay
    where the formation can still give way (``checked``)."""

    sigma: float
    pace: int
    short: bool
    soft: bool
    hard_moving: bool
    give_way: bool = False
    checked: bool = False


def _fraction(elapsed: float, remaining: float) -> float:
    """The share of the remaining change to apply after ``elapsed`` of ``remaining``
    seconds: exactly ``1 / n`` when ``remaining`` is ``n`` whole calls of ``elapsed``
    (a regularly called controller), else the time ratio."""
    if remaining <= elapsed + TIME_EPS:
        return 1.0
    n = remaining / elapsed
    if abs(n - round(n)) < 1e-6:
        return 1.0 / round(n)
    return elapsed / remaining


class MpcController(Controller):
    """Receding-horizon QP choice of θ, s (or s_par, s_perp) and a centroid shift.

    Parameters are those of :class:`~formation_opt.control.base.Controller`; the
    settings are :class:`~formation_opt.core.settings.MpcSettings`.
    """

    name = "mpc"
    settings_class = MpcSettings

    # -- planning -------------------------------------------------------------------
    def _plan(self) -> tuple[ApfPath, str]:
        a = self.settings
        self.offsets = formation_offsets(self.formation.nominal, self.formation.n_leaders)
        return plan_for_formation(
            self.start, self.goal, self.obstacles, self.offsets, a.s_min, a.s_max,
            self.formation.robot_radius, a.margin + a.lag_allowance, a.planning,
        )  # fmt: skip

    # -- set-up ---------------------------------------------------------------------
    def _setup(self) -> None:
        """Build the QP layout and the persistent solver for this run."""
        a = self.settings
        f = self.formation
        self._ready = False
        self.scene = ObstacleState(a.obstacle_velocity)
        self._saw_moving = False
        self._obstacles_changed()
        self.k_dmax = a.k_dmax if a.k_dmax is not None else max_reach(self.offsets)
        self.cfg = QpConfig.from_settings(a, f.n_robots, self.k_dmax, f.robot_radius)
        self.n_leaders = f.n_leaders
        self.layout = QpLayout(self.cfg, self.offsets, row_model(a.model))
        self.backend = make_backend(a.qp_solver, self.layout, a.qp_eps, a.qp_max_iter,
                                    a.qp_rescue)  # fmt: skip
        _compile_kernels()
        path = np.asarray(self.path.points, dtype=float)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        keep = np.r_[True, seg > 1e-12]
        self.path_points = np.ascontiguousarray(path[keep])
        self.arc = np.r_[0.0, np.cumsum(seg[seg > 1e-12])]
        self.length = float(self.arc[-1])
        self.speed = a.speed
        self.tan_d = max(a.planning.step, 1e-3)
        self.need0 = f.robot_radius + a.margin
        self.radius = f.robot_radius
        self.allowance = a.lag_allowance
        self.reach = reach(self.offsets, self.cfg.s_max, self.cfg.tube, self.cfg.need) + (
            self.cfg.s_rate * self.cfg.horizon_dt * self.cfg.horizon
        )
        self.settle = a.settle_time
        self.hold = self.cfg.period  # how long a command stays applied (s)
        self._preview_length = self.cfg.horizon * self.cfg.horizon_dt * self.speed  # (m)
        # a safe stop keeps clear of the moving circles this long (s): the time to move
        # twice the formation's reach at full speed
        self.stop_time = 2.0 * self.reach / self.speed
        self._run_times = RUN_STEP * np.arange(1, math.ceil(self.stop_time / RUN_STEP) + 1)
        self.theta = 0.0
        self._scale_profile()
        self._ready = True
        h = self.cfg.horizon
        self._step_ahead = np.arange(h) * self.cfg.horizon_dt * self.speed  # arc length ahead (m)
        self._ahead_steps = np.arange(h) * self.cfg.horizon_dt  # time of step k after step 0 (s)
        # applied command: θ, scale(s), world shift
        self.theta = 0.0
        s0 = min(max(1.0, a.s_min), a.s_max)  # nominal shape, or the bound nearest to it
        self.scales = np.full(self.layout.n_scale, s0)
        self.shift = np.zeros(2)
        self.sigma = 0.0
        self.index = 0
        self.centre = self.path_points[0].copy()
        self.targets_all = affine_image(self.centre, self.offsets, 0.0, s0, s0)
        # the start shape against the static obstacles (the moving ones it gives way to)
        self.target_clear = self.scene.static_clearance(self.targets_all)
        self.target_static = self.target_clear
        self.t_wait: float | None = None  # since when the lag governor has been waiting
        self.prev: np.ndarray | None = None  # (H, nvk) previous solution
        self._goal: AcceptedCommand | None = None  # the last accepted solution
        self._t_goal = -math.inf  # when the command reaches _goal (s)
        self._solving = False
        self.counters = MpcCounters()
        self._no_plan = np.zeros((0, self.layout.nvk))
        self.t_progress = 0.0
        self._near: bool | None = None  # _moving_near of this call, once computed
        self._stall: tuple | None = None  # the last solve's state if it stalled (moving)
        worst = int(np.argmin(self.target_clear)) if len(self.target_clear) else -1
        if worst >= 0 and self.target_clear[worst] - self.radius < a.margin:
            # the start command would be "the last safe targets" held on a failure: it
            # must be safe itself, or the controller could park a robot in an obstacle
            self._block(
                f"the start shape is not safe: robot {worst}'s target at "
                f"{np.round(self.targets_all[worst], 3).tolist()} keeps "
                f"{self.target_clear[worst] - self.radius:.3f} m < margin {a.margin:g} m "
                "from an obstacle; move the start"
            )

    def _scale_profile(self) -> None:
        """The cost's scale reference along the path: the largest scales at which the
        formation fits among the static obstacles at each path point
        (:func:`scale_profile`; recomputed when they change), minimised over the
        stretch of path the formation covers (its length behind and ahead of the centre,
        plus 1 m). The formation does not grow into every notch of a wall while part of
        it is still in a passage: a uniformly scaled formation that grows there cannot
        shrink again without pushing its rear robots forward into the next obstacle."""
        cfg = self.cfg
        tang = self.tangent(self.arc)
        nominal = min(cfg.s_max, max(1.0, cfg.s_min))  # never wish for more than s = 1
        sc = self.scene
        fit = scale_profile(
            self.path_points, tang, self.offsets, sc.static_centres, sc.static_radii,
            sc.poly_vertices, sc.poly_start, cfg.need + 1e-2, cfg.s_min, nominal,
            cfg.nonuniform,
        )  # fmt: skip
        ext = cfg.s_max * self.offsets[:, 0]
        self.scale_ref_profile = window_min(
            self.arc, fit, back=float(max(-ext.min(), 0.0)) + 1.0,
            front=float(max(ext.max(), 0.0)) + 1.0,
        )  # fmt: skip

    # -- path ------------------------------------------------------------------------
    def point(self, sigma: np.ndarray) -> np.ndarray:
        """Path points ``(K, 2)`` at arc lengths ``sigma (K,)`` (m), clipped to the path."""
        sg = np.clip(sigma, 0.0, self.length)
        return np.column_stack(
            [
                np.interp(sg, self.arc, self.path_points[:, 0]),
                np.interp(sg, self.arc, self.path_points[:, 1]),
            ]
        )

    def tangent(self, sigma: np.ndarray) -> np.ndarray:
        """Unit path tangents ``(K, 2)`` at ``sigma`` (central difference over ±apf.step)."""
        lo = np.clip(sigma - self.tan_d, 0.0, max(self.length - 2 * self.tan_d, 0.0))
        hi = np.clip(lo + 2 * self.tan_d, 0.0, self.length)
        d = self.point(hi) - self.point(lo)
        norm = np.linalg.norm(d, axis=1)
        fallback = np.array([math.cos(self.theta), math.sin(self.theta)])
        return np.where(norm[:, None] > 1e-9, d / np.maximum(norm, 1e-12)[:, None], fallback)

    # -- one step -------------------------------------------------------------------
    def _obstacles_changed(self) -> None:
        """Take in ``self.obstacles`` (velocities given or estimated, see
        :mod:`~formation_opt.control.mpc.obstacle_state`); a change of the static
        obstacles recomputes the scale profile."""
        changed = self.scene.observe(self.obstacles)
        self._saw_moving |= self.scene.has_moving
        if changed and self._ready:
            self._scale_profile()

    def _command(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> Command:
        """Leader targets for the measured ``positions`` (see module docstring)."""
        t0 = time.perf_counter()
        if self._t_last is None:
            elapsed = self.settings.dt or self.cfg.period
        else:
            elapsed = t - self._t_last
        dev = np.linalg.norm(positions - self.targets_all, axis=1)
        clear = self.target_clear
        self._near = None
        if self.scene.has_moving:
            self.hold = max(self.cfg.period, elapsed)
            # the targets' clearance with the moving circles where they are now
            clear = np.minimum(self.target_static, self.scene.moving_clearance(
                self.targets_all, t, 0.0))  # fmt: skip
        bound = clear - dev - self.radius  # lower bound of the robots' clearance
        self.counters.min_lag_bound = min(
            self.counters.min_lag_bound, float(bound.min(initial=math.inf))
        )
        if t >= self.settle:
            self.counters.max_deviation = max(
                self.counters.max_deviation, float(dev[self.n_leaders :].max(initial=0.0))
            )
            self.counters.max_robot_deviation = max(
                self.counters.max_robot_deviation, float(dev.max())
            )
        if not self._status.blocked:
            if not self.path.reached:
                self._block(f"no passage for the formation at s_min: {self.path.reason}")
            elif elapsed > TIME_EPS or self._t_last is None:
                self._step(t, elapsed, positions, self._throttle(dev))
        ms = (time.perf_counter() - t0) * 1e3
        self.counters.step_ms.append(ms)
        if self._solving:
            self.counters.solve_ms.append(ms)
            self._solving = False
        return self._result(positions)

    def _throttle(self, dev: np.ndarray) -> float:
        """The lag governor's φ (module docstring, item 2), from the targets' clearance
        to the static obstacles."""
        if self.allowance <= 0.0:
            return 1.0
        slack = float((self.target_static - self.need0 - dev).min(initial=math.inf))
        phi = min(max(slack / self.allowance, 0.0), 1.0)
        if phi < 1.0:
            self.counters.throttled_steps += 1
        return phi

    def _progress(self, t: float, advanced: bool, waiting: bool) -> None:
        """Book-keeping of ``affine.block_time``: progress is the centre advancing along
        the path; waiting for lagging robots (the governor throttling) also counts, but
        only for up to ``WAIT_BLOCK_FACTOR × block_time`` in a row (waiting for a moving
        circle: see :meth:`_step`)."""
        if advanced:
            self.t_progress, self.t_wait = t, None
        elif waiting:
            if self.t_wait is None:
                self.t_wait = t
            if t - self.t_wait <= WAIT_BLOCK_FACTOR * self.settings.block_time:
                self.t_progress = t
        else:
            self.t_wait = None

    def _moving_near(self, t: float) -> bool:
        """Whether a moving circle can come within reach of the formation (``reach``
        plus the horizon's length of path from the centre) during ``stop_time`` from
        ``t`` (computed once per call)."""
        if self._near is None:
            self._near = self.scene.has_moving and self.scene.moving_near(
                self.centre, self.reach + self._preview_length, t, self.stop_time
            )
        return self._near

    def _step(self, t: float, elapsed: float, positions: np.ndarray, phi: float) -> None:
        first = self._t_last is None
        t_prev = t - elapsed
        if phi <= 0.0 and not first and not self._moving_near(t):
            # the governor stops the targets: hold them (no QP; the plan stays valid,
            # and the interpolation towards it pauses)
            self._t_goal += elapsed
            self._progress(t, advanced=False, waiting=True)
        elif t_prev < self._t_goal - TIME_EPS:
            # between two solves: one verified step towards the accepted solution; the
            # progress it makes was booked when the solution was accepted
            if t < self._t_goal - TIME_EPS:
                fraction = _fraction(elapsed, self._t_goal - t_prev)
                if not self._advance(fraction, t) and self._moving_near(t):
                    self._solve_step(t, elapsed, positions, phi, False)
            elif self._advance(1.0, t):
                if t - self._t_goal > TIME_EPS:
                    # the call came after the solution's time: solve on from that time,
                    # so no elapsed time is lost between solves
                    self._solve_step(t, t - self._t_goal, positions, phi, False)
            elif self._moving_near(t):
                self._solve_step(t, elapsed, positions, phi, False)
        else:
            self._solve_step(t, elapsed, positions, phi, first)
        block_time = self.settings.block_time
        if not self.path_done and t - self.t_progress > block_time and self._stall is not None:
            # the last solve stalled with a moving circle about: blocked only if the same
            # step without the moving circles could not go on either
            if self._static_would_advance(*self._stall):
                self.t_progress = t
            self._stall = None
        if not self.path_done and t - self.t_progress > block_time:
            self._block(
                f"no progress for {block_time:g} s at arc length "
                f"{self.sigma:.2f} of {self.length:.2f} m (path index {self.index}, "
                f"t = {t:.2f} s; {self.counters.qp_failures} failed QP solves, last failure: "
                f"{self.counters.last_status or 'none'}): no safe formation within the bounds moves on "
                "along the path"
            )

    def _solve_step(
        self,
        t: float,
        elapsed: float,
        positions: np.ndarray,
        phi: float,
        first: bool,
    ) -> None:
        """Solve for the command at the end of the interval that started ``elapsed``
        seconds ago (at the previous call, or when the previous solution was reached)
        and lasts ``span`` = max(control_period, elapsed), at most horizon_dt; apply the
        share of it that ``elapsed`` covers."""
        self._solving = True
        span = min(max(self.cfg.period, elapsed), self.cfg.horizon_dt)
        t_cmd = t - elapsed + span  # when the solved command applies
        p_cm = positions[: self.n_leaders].mean(axis=0)
        moving_near = self._moving_near(t)
        new = self.sigma if first else min(self.sigma + phi * self.speed * span, self.length)
        # with a moving circle near, φ throttles the progress only (module docstring)
        windows = (1.0 if moving_near else phi) * span / self.cfg.period
        st = None if moving_near else self._state(new, p_cm, windows, span, t_cmd)
        watch = moving_near or st.hard_moving
        gate, grid = False, None
        if watch:  # a moving circle may come: go on to safe stops only, or wait
            attempts, gate, grid = self._moving_attempts(t, new, t_cmd, span)
        else:
            attempts = [Attempt(new, 1, False, False, False), Attempt(new, 1, False, True, False)]
            if new != self.sigma:
                attempts.append(Attempt(self.sigma, 1, False, True, False))
            attempts.append(Attempt(self.sigma, 1, True, True, False))
        accepted = None
        for j, at in enumerate(attempts):
            sigma, short = at.sigma, at.short
            if st is None or j > 0 or at.pace != 1 or sigma != new:
                st = self._state(sigma, p_cm, windows, span, t_cmd, pace=at.pace,
                                 plan=grid if at.give_way else None)  # fmt: skip
            st.short, st.soft, st.hard_moving = short, at.soft, at.hard_moving
            data = self.layout.build(st)
            res = self.backend.solve(data)
            self.counters.iters.append(res.iterations)
            self.counters.rescues += res.rescued
            accepted = self._accept(res, data, st, span, t_cmd, gate and sigma > self.sigma,
                                    grid if at.checked else None)  # fmt: skip
            if accepted is not None:
                if at.give_way:
                    self.counters.give_way_steps += 1
                break
            self.counters.qp_failures += 1
            if sigma > self.sigma:
                self.counters.advance_refused += 1
        advanced = accepted is not None and sigma > self.sigma
        self._stall = None
        if watch and not advanced and new > self.sigma:
            self.counters.moving_waits += 1
            self._stall = (new, p_cm, windows, span, t_cmd)
        if accepted is None:
            self.counters.held_steps += 1
            self.prev = None
            if self.scene.has_moving:
                mov = self.scene.moving_clearance(self.targets_all, t_cmd, self.hold)
                if mov.min(initial=math.inf) < self.cfg.need - CLEARANCE_TOLERANCE:
                    self.counters.held_unsafe_steps += 1
        else:
            self._t_goal = t_cmd
            self._advance(_fraction(elapsed, span), t)
            if short:
                self.counters.fallback_steps += 1
                self.prev = None
            else:
                self.prev = accepted
            self._progress(t, advanced=advanced, waiting=phi < 1.0)
            self.sigma = sigma
            self.index = int(np.searchsorted(self.arc, sigma + 1e-9, side="right") - 1)
            if sigma >= self.length:
                self.index = len(self.path_points) - 1

    def _moving_attempts(
        self, t: float, new: float, t_cmd: float, span: float
    ) -> tuple[list[Attempt], bool, GiveWay | None]:
        """The attempts of a step with a moving circle about (module docstring), whether
        an advancing solution must be a safe stop, and the give-way grid if one was
        needed.

        A command is a *safe stop* when its targets keep ``need`` from every moving
        circle for ``stop_time`` from the time it applies (the formation could wait
        there). Where the current command is one, the formation only goes on to safe
        stops (tried first with the current shape moved along the path: no QP when
        that fails). Where it is not, but running on along the path at ``speed`` stays
        clear for ``stop_time`` (:meth:`_clear_run`), it goes on along a horizon the
        moving circles' rows (hard) say is clear. Otherwise the give-way grid
        (:meth:`_give_way_grid`) decides: every attempt's horizon must stay where some
        way on stays clear (``checked``); going on first, or backing off first when
        running back stays clear; then waiting, backing off, and giving way along the
        grid's plan. Where no way stays clear, giving way comes first and nothing is
        checked. Last (never checked): waiting with soft predictions, then with step 0's
        rows only."""
        sg = self.sigma
        back = max(sg - self.speed * span, 0.0)

        def waits(check: bool) -> list[Attempt]:
            out = [Attempt(sg, 0, False, True, True, checked=check)]
            if back < sg:
                out.append(Attempt(back, -1, False, True, True, checked=check))
            return out

        last = [Attempt(sg, 0, False, True, False), Attempt(sg, 0, True, True, False)]
        if self._safe_stop(self.targets_all, t):
            if new == sg:
                return [*waits(False), *last], False, None
            step, _, _ = path_preview(self.arc, self.path_points, np.array([new, sg]),
                                      self.tan_d, self.theta)  # fmt: skip
            if not self._safe_stop(self.targets_all + (step[0] - step[1]), t_cmd):
                self.counters.advance_refused += 1
                return [*waits(False), *last], True, None
            on = [Attempt(new, 1, False, False, False), Attempt(new, 1, False, True, False)]
            return [*on, *waits(False), *last], True, None
        if new > sg and self._clear_run(1, t):
            on = [Attempt(new, 1, False, False, False), Attempt(new, 1, False, True, True)]
            return [*on, *waits(False), *last], False, None
        grid = self._give_way_grid(t_cmd - span)
        check = grid.viable(self.centre, grid.time)
        aside = Attempt(sg, 0, False, True, True, give_way=True, checked=check)
        if not check:  # no way stays clear: the one that runs into a circle latest, first
            self.counters.no_escape_steps += 1
            return [aside, *waits(False), *last], False, grid
        wait = [*waits(True), aside, *last]
        if new == sg:
            return wait, False, grid
        if back < sg and self._clear_run(-1, t):
            return [wait[1], wait[0], *wait[2:]], False, grid  # back off first
        on = [Attempt(new, 1, False, False, False, checked=True),
              Attempt(new, 1, False, True, True, checked=True)]  # fmt: skip
        return [*on, *wait], False, grid

    def _give_way_grid(self, t0: float) -> GiveWay:
        """Where the formation, rigid in its current shape, can be over ``stop_time``
        from ``t0`` (s) and stay clear of the moving circles
        (:mod:`~formation_opt.control.mpc.give_way`): a grid of ``reach`` (m) about
        the current centre, steps of ``horizon_dt`` (an integer multiple of it where the
        grid would have more than ``GIVE_WAY_MAX_CELLS`` cells), cells of what the
        centre covers in a step at ``GIVE_WAY_PACE · shift_rate_max``; home is the
        current path point. ``t0`` is the time the current command applies at: its
        centre is step 0."""
        cfg, sc = self.cfg, self.scene
        dt, cell, half, steps = self._give_way_size()
        centres, radii = sc.moving_at(t0, self.hold)
        velocities = sc.moving_velocities
        # only the circles that can come within the grid (plus the formation and the
        # grids' largest pad) in time
        span_t = (steps - 1) * dt
        rel = self.centre[None] - centres
        along = np.clip((rel * velocities).sum(axis=1) / np.maximum(
            (velocities**2).sum(axis=1), 1e-12), 0.0, span_t)  # fmt: skip
        closest = np.hypot(*(rel - velocities * along[:, None]).T) - radii
        shape = self.targets_all - self.centre
        pad = plan_pad(velocities, dt, cell)
        keep = closest <= math.sqrt(2.0) * half * cell + float(
            np.hypot(*shape.T).max(initial=0.0)) + cfg.need + pad  # fmt: skip
        small = affine_points(0.0, 0.0, self.offsets, self.theta, cfg.s_min, cfg.s_min)
        # the path within the grid's reach, every cell
        reach_m = math.sqrt(2.0) * half * cell
        near = np.arange(max(self.sigma - reach_m, 0.0), min(self.sigma + reach_m, self.length)
                         + cell, cell)  # fmt: skip
        return give_way(
            self.centre, t0, self.point(np.array([self.sigma]))[0], shape, small,
            (centres[keep], radii[keep], velocities[keep]),
            (sc.static_centres, sc.static_radii, sc.poly_vertices, sc.poly_start),
            self.point(near), cfg.tube, cfg.need, cell, half, dt, steps,
        )  # fmt: skip

    def _give_way_size(self) -> tuple[float, float, int, int]:
        """Time step (s), cell (m), half width (cells) and number of steps of the
        give-way grid: steps of ``m · horizon_dt`` with the smallest integer m ≥ 1 that
        keeps ``(2·half + 1)² · steps`` within ``GIVE_WAY_MAX_CELLS``."""
        m = 1
        while True:
            dt = m * self.cfg.horizon_dt
            cell = GIVE_WAY_PACE * self.cfg.shift_rate * dt
            half = math.ceil(self.reach / cell)
            steps = math.ceil(self.stop_time / dt) + 1
            if (2 * half + 1) ** 2 * steps <= GIVE_WAY_MAX_CELLS or steps <= 2:
                return dt, cell, half, steps
            m += 1

    def _clear_run(self, direction: int, t: float) -> bool:
        """Whether the current shape, run along the path at ``speed`` forwards
        (``direction = 1``) or backwards (−1) from time ``t`` (s), stays ``need`` clear
        of every moving circle for ``stop_time`` (sampled every ``RUN_STEP`` s, the
        circles inflated by what either can move in half a sample, and by the hold)."""
        taus = self._run_times
        sig = np.empty(len(taus) + 1)
        sig[0] = self.sigma
        sig[1:] = self.sigma + direction * self.speed * taus
        pts, _, _ = path_preview(self.arc, self.path_points, sig, self.tan_d, self.theta)
        moved = self.targets_all[None] + (pts[1:] - pts[0])[:, None, :]
        times = np.repeat(t + taus, len(self.targets_all))
        grow = self.hold + 0.5 * RUN_STEP
        clear = self.scene.timed_clearance(moved.reshape(-1, 2), times, grow)
        slack = self.cfg.need + 0.5 * RUN_STEP * self.speed
        return bool(clear.min(initial=math.inf) >= slack - CLEARANCE_TOLERANCE)

    def _safe_stop(self, targets: np.ndarray, t: float) -> bool:
        """Whether ``targets (N, 2)`` keep ``need`` from every moving circle during
        ``[t, t + stop_time]`` (s), the circles inflated by ``|v| · hold``."""
        clear = self.scene.swept_clearance(targets, t, self.stop_time, self.hold)
        return bool(clear.min(initial=math.inf) >= self.cfg.need - CLEARANCE_TOLERANCE)

    def _static_would_advance(
        self, sigma: float, p_cm: np.ndarray, windows: float, span: float, t_cmd: float
    ) -> bool:
        """Whether the step advancing to ``sigma`` would be accepted without the moving
        circles (soft predictions; exact check against the static obstacles only)."""
        st = self._state(sigma, p_cm, windows, span, t_cmd, with_moving=False)
        st.soft = True
        data = self.layout.build(st)
        res = self.backend.solve(data)
        return self._checked(res, data, st, span, t_cmd, static_only=True) is not None

    def _state(
        self,
        sigma: float,
        p_cm: np.ndarray,
        windows: float = 1.0,
        span: float | None = None,
        t_cmd: float | None = None,
        pace: int = 1,
        with_moving: bool = True,
        plan: GiveWay | None = None,
    ) -> StepState:
        """Preview, references, linearisation point and obstacles of the step with the
        centre at arc length ``sigma`` (m); ``windows`` scales step 0's rate windows
        (the lag governor's φ times span / control_period), ``span`` the time the step
        covers (s; default control_period), ``t_cmd`` the time step 0 applies at (s;
        default: the obstacles' time), ``pace`` the preview's speed along the path in
        units of ``speed`` (1: forward, 0: standing at ``sigma``, −1: going back),
        ``with_moving = False`` leaves the moving circles out, ``plan`` previews the
        horizon along a give-way plan instead (standing at ``sigma`` for the tangents
        and references; the applied shift measured from the plan's point at ``t_cmd``,
        so step 0's rate windows lie about the applied centre; shifts within the grid's
        ``cell`` of the plan, or the applied shift's where that is larger). The state's
        ``hard_moving`` says whether a moving circle is among its obstacles; its shift
        bound is ``tube``, or the applied shift's where that is larger (the formation
        comes back from giving way within the rate limits)."""
        span = self.cfg.period if span is None else span
        t_cmd = self.scene.time if t_cmd is None else t_cmd
        h = self.cfg.horizon
        sig = sigma + self._step_ahead if pace == 1 else sigma + pace * self._step_ahead
        # points, tangents and heading references (the path's tangent, unwrapped): the
        # compiled equivalent of point() / tangent() / _wrap_near
        preview, tang, ref = path_preview(self.arc, self.path_points, sig, self.tan_d, self.theta)
        home = preview[0].copy()
        shift = self.shift
        shift_prev = None
        if plan is not None:
            # the plan from where the applied command is (the grid's origin): the preview
            # follows it, and the applied shift is the applied centre's offset from the
            # plan's point at t_cmd, so step 0's rate windows stay about the applied
            # centre; the shift-change cost is about the plan (moving with it is free)
            preview = plan.plan(t_cmd + self._ahead_steps)
            shift = self.centre - preview[0]
            shift_prev = np.zeros(2)
        # applied command in the frame of step 0
        t0x, t0y = tang[0, 0], tang[0, 1]
        ns = self.layout.n_scale
        applied = np.empty(self.layout.nvk)
        applied[0] = self.theta
        applied[1 : 1 + ns] = self.scales
        applied[-2] = shift[0] * t0x + shift[1] * t0y
        applied[-1] = -shift[0] * t0y + shift[1] * t0x
        # the previous plan, one control step later (linear interpolation in time)
        prev = self.prev if self.prev is not None and h > 1 else self._no_plan
        if prev is self._no_plan and h > 1:
            prev = np.tile(applied, (h, 1))
        tube = self.cfg.tube
        bound = np.maximum(np.abs(applied[-2:]), tube)
        if plan is not None:  # close to the plan
            bound = np.maximum(np.abs(applied[-2:]), plan.cell)
        lin = shifted_plan(prev, applied, min(span / self.cfg.horizon_dt, 1.0),
                           self.cfg.s_min, self.cfg.s_max, float(bound.max()))  # fmt: skip
        if plan is not None:  # along the plan: linearised on it
            lin[1:, -2:] = 0.0
        np.clip(lin[:, -2:], -bound, bound, out=lin[:, -2:])
        sc = self.scene
        t_end = t_cmd + (h - 1) * self.cfg.horizon_dt
        far = self.reach + math.sqrt(2.0) * (float(bound.max()) - tube)
        cand = sc.candidates(preview, far, t_cmd, t_end, self.hold, with_moving)
        sref = np.column_stack([np.interp(sig, self.arc, col) for col in self.scale_ref_profile.T])
        return StepState(
            lin=lin, preview=preview, tangents=tang, theta_ref=ref, applied=applied,
            centres=cand.centres, radii=cand.radii, throttle=windows, scale_ref=sref,
            velocities=cand.velocities, ahead=self._ahead_steps,
            poly_vertices=sc.poly_vertices, poly_start=sc.poly_start,
            poly_ids=cand.poly_ids, hard_moving=cand.n_moving > 0, shift_bound=bound,
            home=home, shift_prev=shift_prev,
        )  # fmt: skip

    def _accept(
        self,
        res: QpResult,
        data: QpData,
        st: StepState,
        span: float,
        t_cmd: float,
        safe_stop: bool = False,
        grid: GiveWay | None = None,
    ) -> np.ndarray | None:
        """The solution ``(H, nvk)`` if it passes every check (:meth:`_checked`; with
        ``safe_stop`` its step 0 must be a safe stop, :meth:`_safe_stop`; with ``grid``
        the centres of its horizon must lie where the formation can still give way,
        :meth:`GiveWay.viable_at`); its step 0 becomes ``self._goal``. Else None."""
        checked = self._checked(res, data, st, span, t_cmd)
        if checked is None:
            return None
        if safe_stop and not self._safe_stop(checked[1].targets, t_cmd):
            self.counters.last_status = "no safe stop from a moving circle"
            return None
        if grid is not None:
            z = checked[0]
            tx, ty = st.tangents[:, 0], st.tangents[:, 1]
            al, be = z[:, -2], z[:, -1]
            centres = st.preview + np.column_stack([al * tx - be * ty, al * ty + be * tx])
            if not grid.viable_at(centres, t_cmd + self._ahead_steps):
                self.counters.last_status = "no way to give way to a moving circle from there"
                return None
        z, self._goal = checked
        return z

    def _checked(
        self,
        res: QpResult,
        data: QpData,
        st: StepState,
        span: float,
        t_cmd: float,
        static_only: bool = False,
    ) -> tuple[np.ndarray, AcceptedCommand] | None:
        """The solution ``(H, nvk)`` and its step 0 as a verified command for time
        ``t_cmd`` (s), if the solver succeeded, every QP row holds and the exact check
        passes (against the static obstacles only with ``static_only``); else None."""
        if not res.ok or res.dz is None or not np.all(np.isfinite(res.dz)):
            self.counters.last_status = res.status
            return None
        lay = self.layout
        if row_violation(data.a_csc, lay.csc_indices, lay.csc_indptr, res.dz, data.l,
                         data.u) > ROW_TOLERANCE:  # fmt: skip
            self.counters.last_status = f"{res.status}, rows violated"
            return None
        z = self.layout.unflatten(data.z_lin + res.dz)
        cfg, ns = self.cfg, self.layout.n_scale
        # project step 0 exactly into its windows (moves it by at most the tolerance)
        w_th, w_s = cfg.theta_rate * span, cfg.s_rate * span
        theta = min(max(float(z[0, 0]), self.theta - w_th), self.theta + w_th)
        scales = np.clip(z[0, 1 : 1 + ns], self.scales - w_s, self.scales + w_s)
        scales = np.clip(scales, cfg.s_min, cfg.s_max)
        bound = st.shift_bound if st.shift_bound is not None else np.full(2, cfg.tube)
        al = min(max(float(z[0, -2]), -bound[0]), bound[0])
        be = min(max(float(z[0, -1]), -bound[1]), bound[1])
        tx, ty = float(st.tangents[0, 0]), float(st.tangents[0, 1])
        centre = st.preview[0] + np.array([al * tx - be * ty, al * ty + be * tx])
        shift = centre - (st.preview[0] if st.home is None else st.home)
        checked = self._verified(centre, theta, scales, t_cmd, static_only)
        if checked is None:
            return None
        return z, AcceptedCommand(theta, scales, shift, centre, *checked, t_cmd)

    def _verified(
        self, centre: np.ndarray, theta: float, scales: np.ndarray, t: float,
        static_only: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:  # fmt: skip
        """All N targets ``(N, 2)`` of the command (centre (m), θ (rad), scale(s)) and
        their exact clearances ``(N,)`` (m) to every obstacle and to the static ones,
        the moving circles at time ``t`` (s) inflated by ``|v| · hold``; None if a
        target comes nearer than ``robot_radius + margin + lag_allowance`` to an
        obstacle edge (or the envelope rule, if on, fails). ``static_only`` leaves the
        moving circles out."""
        cfg, sc = self.cfg, self.scene
        s_par, s_perp = (float(scales[0]), float(scales[-1]))
        targets = affine_points(centre[0], centre[1], self.offsets, theta, s_par, s_perp)
        static = sc.static_clearance(targets)
        clear = static
        moving = sc.has_moving and not static_only
        if moving:
            clear = np.minimum(static, sc.moving_clearance(targets, t, self.hold))
        if clear.min(initial=math.inf) < cfg.need - CLEARANCE_TOLERANCE:
            self.counters.last_status = "exact clearance violated"
            return None
        if cfg.envelope:
            c = centre[None]
            d = float(sc.clearance(c, t, self.hold)[0] if moving else sc.static_clearance(c)[0])
            if d < cfg.k_dmax * max(s_par, s_perp) - 1e-6:
                self.counters.last_status = "envelope violated"
                return None
        return targets, clear, static

    def _advance(self, fraction: float, t: float) -> bool:
        """Move the command ``fraction`` of the way towards the last accepted solution
        (``self._goal``), so every step stays within the rate limits; ``fraction = 1``
        applies the solution itself (verified in ``_accept``; again at the call time
        ``t`` (s) if that differs from the time it was verified for and a circle
        moves). An intermediate command is verified exactly (:meth:`_verified`) and, if
        it fails, the current (verified) command is held and the next step solves anew.
        Returns whether the command moved."""
        g = self._goal
        theta, scales, shift, centre = g.theta, g.scales, g.shift, g.centre
        targets, clear, static = g.targets, g.clearances, g.static_clearances
        recheck = self.scene.has_moving and abs(t - g.time) > TIME_EPS
        if fraction < 1.0 or recheck:
            if fraction < 1.0:
                f = fraction
                theta = self.theta + f * (theta - self.theta)
                scales = self.scales + f * (scales - self.scales)
                shift = self.shift + f * (shift - self.shift)
                centre = self.centre + f * (centre - self.centre)
            checked = self._verified(centre, theta, scales, t)
            if checked is None:
                self._t_goal = -math.inf
                self.prev = None  # relinearise about the command actually held
                self.counters.interp_holds += 1
                return False
            targets, clear, static = checked
        self.theta, self.scales, self.shift = theta, scales, shift
        self.centre, self.targets_all, self.target_clear = centre, targets, clear
        self.target_static = static
        return True

    def _result(self, positions: np.ndarray) -> Command:
        nl = self.n_leaders
        s_par, s_perp = float(self.scales[0]), float(self.scales[-1])
        st = self._status
        return Command(
            self.targets_all[:nl].copy(), self.centre.copy(), float(self.theta), s_par,
            s_perp, self._done(positions), st.blocked, st.reason, int(self.index),
        )  # fmt: skip

    def _block(self, reason: str) -> None:
        log.warning("mpc blocked: %s", reason)
        self._status = ControllerStatus(True, reason)

    # -- reporting ------------------------------------------------------------------
    @property
    def path_done(self) -> bool:
        """True once the centre is at the end of the path."""
        return self.sigma >= self.length

    def stats(self) -> dict:
        """``solve_time_ms`` (median, p99, max over the steps that solve the QP: data
        build, solve and checks), ``step_time_ms`` (the same over every controller step,
        including the cheap steps between solves when ``affine.control_period`` is longer
        than ``control.dt``), ``qp_failures`` and diagnostics (with moving circles also
        ``moving_wait_steps``: solves that wanted to advance and did not, with a moving
        circle about; ``give_way_steps``, ``no_escape_steps`` and ``held_unsafe_steps``:
        see the module docstring)."""
        ms = np.asarray(self.counters.step_ms) if self.counters.step_ms else np.zeros(1)
        qs = np.asarray(self.counters.solve_ms) if self.counters.solve_ms else np.zeros(1)
        it = np.asarray(self.counters.iters) if self.counters.iters else np.zeros(1)
        out = {
            "solve_time_ms": {
                "median": float(np.median(qs)),
                "p99": float(np.percentile(qs, 99)),
                "max": float(qs.max()),
            },
            "step_time_ms": {
                "median": float(np.median(ms)),
                "p99": float(np.percentile(ms, 99)),
                "max": float(ms.max()),
            },
            "qp_steps": len(self.counters.solve_ms),
            "control_period_s": float(self.cfg.period),
            "interp_holds": int(self.counters.interp_holds),
            "qp_failures": int(self.counters.qp_failures),
            "qp_rescues": int(self.counters.rescues),
            "qp_advance_refused": int(self.counters.advance_refused),
            "qp_held_steps": int(self.counters.held_steps),
            "qp_fallback_steps": int(self.counters.fallback_steps),
            "qp_iterations": {"median": float(np.median(it)), "max": int(it.max())},
            "qp_solver": self.backend.name,
            "qp_variables": int(self.layout.n_var),
            "qp_rows": int(self.layout.n_rows),
            "max_follower_deviation_m": float(self.counters.max_deviation),
            "max_robot_deviation_m": float(self.counters.max_robot_deviation),
            "min_lag_bound_clearance_m": float(self.counters.min_lag_bound),
            "lag_throttled_steps": int(self.counters.throttled_steps),
            "path_planner": self.path_planner,
            "blocked_reason": self._status.reason,
        }
        if self._saw_moving:
            out["moving_wait_steps"] = int(self.counters.moving_waits)
            out["give_way_steps"] = int(self.counters.give_way_steps)
            out["no_escape_steps"] = int(self.counters.no_escape_steps)
            out["held_unsafe_steps"] = int(self.counters.held_unsafe_steps)
        return out
