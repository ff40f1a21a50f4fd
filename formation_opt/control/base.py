"""The leader-controller interface shared by the heuristic and the optimised controller.

A controller is built from plain arrays — a :class:`~formation_opt.core.formation.Formation`,
the obstacles, the centroid's start and goal, and keyword settings named like the
scenario keys — and plans its centroid path once. Then :meth:`Controller.step` turns the
measured state at time ``t`` into leader targets, at whatever rate it is called: progress
follows the elapsed time, never the number of calls. The simulator, studies and a
user's own robot loop all call the same :meth:`~Controller.step`.

Each step also leaves the controller's current plan of the leaders' targets
(:class:`~formation_opt.control.reference.LeaderPlan`): :meth:`Controller.reference`
samples it at any time from that step on, so a robot loop faster than the controller
tracks a smooth reference between calls instead of a target that jumps at every call.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from formation_opt.control.reference import LeaderPlan, Reference
from formation_opt.core import checks
from formation_opt.core.formation import Formation
from formation_opt.core.settings import settings_from_keywords
from formation_opt.geometry.obstacles import check_obstacles
from formation_opt.planning.apf import ApfPath


@dataclass(frozen=True, slots=True)
class Command:
    """One step's command.

    Attributes
    ----------
    targets
        ``(N_l, 2)`` leader target positions p_l^tar (m).
    centroid
        ``(2,)`` the point the targets are placed about (m): the path point, plus any
        shift.
    theta
        Rotation θ (rad).
    s_par, s_perp
        Scale along / across the formation's own x axis (uniform: equal).
    done
        The path is finished and the measured leader centroid is within
        ``goal_tolerance`` of the goal.
    blocked
        The controller cannot go on (``reason`` says why).
    reason
        Why it is blocked (else ``""``).
    path_index
        Index of the current path point (0-based).
    target_velocities, target_accelerations
        ``(N_l, 2)`` the plan's leader velocities (m/s) and accelerations (m/s²) at the
        command's time (:meth:`Controller.reference`), sampled from ``plan`` when read
        (without a plan: the targets held, zero).
    warning
        Why the targets are not safe although the controller is not blocked (else
        ``""``): the optimised controller's targets keep less than the required
        clearance from an obstacle it knows of (one line, naming the robot).
    """

    targets: np.ndarray
    centroid: np.ndarray
    theta: float
    s_par: float
    s_perp: float
    done: bool
    blocked: bool
    reason: str
    path_index: int
    warning: str = ""
    """One line when the targets are not safe although not blocked (else ``""``)."""
    plan: LeaderPlan | None = field(default=None, repr=False, compare=False)
    """The controller's plan after this command (:meth:`Controller.step` sets it)."""
    time: float = 0.0
    """The command's time (s; :meth:`Controller.step` sets it)."""

    @property
    def target_velocities(self) -> np.ndarray:
        """``(N_l, 2)`` the plan's leader velocities at the command's time (m/s)."""
        return self._now().velocities

    @property
    def target_accelerations(self) -> np.ndarray:
        """``(N_l, 2)`` the plan's leader accelerations at the command's time (m/s²)."""
        return self._now().accelerations

    def _now(self) -> Reference:
        plan = LeaderPlan.held(self.time, self.targets) if self.plan is None else self.plan
        return plan.sample(self.time)


@dataclass
class ControllerStatus:
    """Whether the controller has given up, and why (``blocked``)."""

    blocked: bool = False
    reason: str = ""


def _point(name: str, value: Any) -> np.ndarray:
    p = np.array(checks.real_array(name, value, "(2,)"))
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: expected a finite (x, y) point in metres, got {value!r}")
    return p


class Controller(abc.ABC):
    """Base class of leader controllers.

    Parameters
    ----------
    formation
        The formation.
    obstacles
        The obstacles (:class:`~formation_opt.geometry.obstacles.Obstacles`); replace them at any
        time with :meth:`update_obstacles`.
    start, goal
        ``(2,)`` leader-centroid start and goal (m).
    **settings
        Keyword settings named like the scenario keys (:mod:`formation_opt.core.settings`),
        with the same defaults.

    Raises
    ------
    ValueError
        For a bad argument or an unknown or invalid setting (one line naming it).
    """

    #: Name used on the command line and in outputs.
    name: ClassVar[str] = "controller"
    #: The settings dataclass of this controller.
    settings_class: ClassVar[type]

    def __init__(self, formation: Formation, obstacles: Any, start: Any, goal: Any, **settings):
        if not isinstance(formation, Formation):
            raise ValueError(
                f"formation: expected a formation_opt.Formation, got {type(formation).__name__}"
            )
        self.formation = formation
        self.obstacles = check_obstacles(obstacles)
        self.start = _point("start", start)
        self.goal = _point("goal", goal)
        self.settings = settings_from_keywords(self.settings_class, settings)
        self._t_last: float | None = None
        self._leader_plan: LeaderPlan | None = None
        self._status = ControllerStatus()
        self.path, self.path_planner = self._plan()
        self._setup()

    # -- to implement ------------------------------------------------------------------
    @abc.abstractmethod
    def _plan(self) -> tuple[ApfPath, str]:
        """The centroid path and the planner's name."""

    @abc.abstractmethod
    def _setup(self) -> None:
        """Prepare for the first :meth:`step` (after planning)."""

    @abc.abstractmethod
    def _command(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> Command:
        """The command for validated inputs; ``self._t_last`` is the previous call's
        time (None at the first call)."""

    @property
    @abc.abstractmethod
    def path_done(self) -> bool:
        """Whether the command has reached the end of the path."""

    def _plan_from(self, t: float, cmd: Command) -> LeaderPlan:
        """The leaders' plan after the call at ``t`` (s) that gave ``cmd``; by default
        ``cmd.targets`` held (a controller with a plan in time overrides this)."""
        return LeaderPlan.held(t, cmd.targets)

    # -- public ------------------------------------------------------------------------
    def step(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> Command:
        """Leader targets for the state measured at time ``t``.

        Parameters
        ----------
        t
            Time (s); never smaller than the previous call's.
        positions, velocities
            ``(N, 2)`` measured positions (m) and velocities (m/s), leaders first.

        Raises
        ------
        ValueError
            For a wrong shape, a non-finite value, or ``t`` going backwards.

        Returns
        -------
        Command
            The command, with its time and the plan :meth:`reference` samples from now
            on (its ``target_velocities`` and ``target_accelerations`` at ``t``).
        """
        t = checks.time("t", t)
        if self._t_last is not None and t < self._t_last:
            raise ValueError(f"t: went backwards ({t:g} s after {self._t_last:g} s)")
        p = _state_array("positions", positions, self.formation.n_robots)
        v = _state_array("velocities", velocities, self.formation.n_robots)
        cmd = self._command(t, p, v)
        self._t_last = t
        self._leader_plan = plan = self._plan_from(t, cmd)
        # the command is frozen for its users; its plan and time are set here, once
        object.__setattr__(cmd, "plan", plan)
        object.__setattr__(cmd, "time", t)
        return cmd

    def reference(self, t: float) -> Reference:
        """The current plan of the leaders sampled at time ``t``: targets (m), velocities
        (m/s) and accelerations (m/s²), ``(N_l, 2)`` each, continuous in ``t`` until the
        next :meth:`step` replaces the plan.

        Parameters
        ----------
        t
            Time (s), not before the last :meth:`step`'s.

        Raises
        ------
        ValueError
            Before the first :meth:`step`, for a non-finite ``t``, or for ``t`` before
            the last step's time.
        """
        if self._leader_plan is None or self._t_last is None:
            raise ValueError("t: reference() needs a plan: call step() first")
        t = checks.time("t", t)
        if t < self._t_last:
            raise ValueError(f"t: {t:g} s is before the last step ({self._t_last:g} s)")
        return self._leader_plan.sample(t)

    def update_obstacles(self, obstacles: Any) -> None:
        """Replace the obstacles the controller avoids from the next :meth:`step` on (the
        planned path is kept); on a ``ValueError`` the previous obstacles stay.

        Circles given with their constant velocities need no update: both controllers
        move them to each step's time themselves (``update_obstacles(obs.at(t))`` gives
        the same commands, up to rounding). Update with what is measured when the
        velocities are not known (the MPC's ``obstacle_velocity = "estimated"`` takes
        them from successive updates), when the obstacles do not move at constant
        velocity, or when obstacles appear or disappear."""
        old, self.obstacles = self.obstacles, check_obstacles(obstacles)
        try:
            self._obstacles_changed()
        except ValueError:
            self.obstacles = old
            raise

    def _obstacles_changed(self) -> None:  # noqa: B027 (an optional hook)
        """Hook: refresh cached obstacle data."""

    @property
    def status(self) -> ControllerStatus:
        """Blocked or not (a controller that cannot go on sets ``blocked``)."""
        return self._status

    def stats(self) -> dict:
        """Controller-specific metrics for ``metrics.json`` (e.g. solve times)."""
        return {"path_planner": self.path_planner}

    def _done_at(self, cx: float, cy: float) -> bool:
        """``Command.done`` for the measured leader centroid ``(cx, cy)`` (m)."""
        if not (self.path.reached and self.path_done):
            return False
        return math.hypot(cx - self.goal[0], cy - self.goal[1]) <= self.settings.goal_tolerance


def _state_array(name: str, value: Any, n: int) -> np.ndarray:
    """A measured ``(n, 2)`` state as finite floats (a float64 array passes unconverted)."""
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (n, 2):
        if not checks.all_finite(value):
            raise ValueError(f"{name}: must be finite (no NaN or inf)")
        return value
    return checks.array(name, value, 2, rows=n)
