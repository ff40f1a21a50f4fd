"""What one simulated run is made of: its runtime objects and its plain settings.

A :class:`RunObjects` is built once per run (by the application, from a scenario file);
:func:`formation_opt.sim.simulator.simulate` runs it, and the metrics and figures read
the :class:`RunSettings` the result carries. Nothing here reads scenario files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_opt.control.base import Controller
from formation_opt.control.dynamics import LawMatrices
from formation_opt.core.formation import Formation
from formation_opt.geometry.obstacles import Obstacles
from formation_opt.safety.filter import SafetyFilter
from formation_opt.sim.goal import GoalMonitor
from formation_opt.sim.plant import RobotModel
from formation_opt.sim.sensing import SensingModel


@dataclass(frozen=True)
class RunSettings:
    """The plain settings of one run that the simulator, the metrics and the figures read.

    Attributes
    ----------
    name
        Name of the run's scenario.
    seed
        Its random seed.
    dt
        Simulator step h (s).
    log_every
        A sample is logged every this many steps.
    follower_law
        Name of the followers' law (``"exact"``, ``"delayed"``, ``"no_feedforward"``).
    d_gains
        The law's given D gains, or None.
    kp, kv, kj
        Follower gains k_p (1/s²), k_v (1/s) and leader gain k_j (1/s).
    start, goal
        ``(2,)`` mission start and goal (m).
    settle_time
        Metrics count the formation error from this time on (s).
    k_dmax
        The scale rule's threshold (m).
    theta_rate_max
        The controllers' rotation rate limit (rad/s).
    scale_bounds
        ``(lower, upper)`` bounds the controller keeps every scale within (None: no
        bound on that side).
    measured_exactly
        No sensing noise, delay or dropout is configured.
    """

    name: str
    seed: int
    dt: float
    log_every: int
    follower_law: str
    d_gains: tuple[float, ...] | None
    kp: float
    kv: float
    kj: float
    start: tuple[float, float]
    goal: tuple[float, float]
    settle_time: float
    k_dmax: float
    theta_rate_max: float
    scale_bounds: tuple[float | None, float | None]
    measured_exactly: bool

    @property
    def gains(self) -> tuple[float, float, float]:
        """``(k_p, k_v, k_j)``."""
        return (self.kp, self.kv, self.kj)


@dataclass(frozen=True)
class RunObjects:
    """Everything one run needs, built once. The controller, the safety filter and the
    goal monitor keep state: a :class:`RunObjects` is simulated once.

    Attributes
    ----------
    settings
        The run's plain settings.
    formation
        The formation.
    law
        The follower law's matrices.
    obstacles
        The obstacles at t = 0.
    robots
        The robot model and limits.
    start_positions
        ``(N, 2)`` start positions of the robots' centres (m).
    controller
        A fresh leader controller, its path planned.
    goal
        The per-step end test.
    safety
        The safety filter, or None.
    sensing
        Imperfect sensing, or None when the robots measure and hear the truth.
    """

    settings: RunSettings
    formation: Formation
    law: LawMatrices
    obstacles: Obstacles
    robots: RobotModel
    start_positions: np.ndarray
    controller: Controller
    goal: GoalMonitor
    safety: SafetyFilter | None = None
    sensing: SensingModel | None = None
