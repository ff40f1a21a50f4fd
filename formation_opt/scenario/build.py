"""From a validated scenario to the runtime objects: the one place where the file's
tables meet the array API (:class:`~formation_opt.core.formation.Formation`,
:class:`~formation_opt.geometry.obstacles.Obstacles`, the controllers, the follower law,
the robot model, the sensors, the safety filter and the goal monitor).

:func:`build_run` makes every object of one run once
(:class:`~formation_opt.sim.run_objects.RunObjects`); the simulator, the metrics and the
figures take those objects and never read the scenario.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

import numpy as np

from formation_opt.control import CONTROLLERS
from formation_opt.control.base import Controller
from formation_opt.control.dynamics import LawMatrices, make_follower_law
from formation_opt.core.errors import ScenarioError
from formation_opt.core.formation import Formation
from formation_opt.core.settings import HeuristicSettings, MpcSettings, PlannerSettings
from formation_opt.geometry.obstacles import Obstacles, min_robot_gap_kernel
from formation_opt.safety.filter import SafetyFilter
from formation_opt.safety.outrun import outrun_speed, unoutrunnable
from formation_opt.scenario.schema import Scenario
from formation_opt.sim.goal import GoalMonitor, GoalSettings
from formation_opt.sim.plant import RobotModel
from formation_opt.sim.run_objects import RunObjects, RunSettings
from formation_opt.sim.sensing import SensingModel

#: The centralised filter's QP solver: DAQP (exact, dense) is faster than a persistent
#: OSQP on these small problems (``benchmarks/bench_filter.py``).
FILTER_SOLVER = "daqp"
#: Edge-to-edge gap (m) robots start at from each other and from obstacles, at least.
START_GAP = 0.1
#: Braking capacity the safety filter assumes when robots.a_max is inf (m/s²).
DEFAULT_FILTER_A_MAX = 3.0

log = logging.getLogger(__name__)


def formation_of(scenario: Scenario) -> Formation:
    """The scenario's ``[formation]`` as a :class:`Formation`."""
    return Formation.from_settings(scenario.formation)


def obstacles_of(scenario: Scenario) -> Obstacles:
    """The scenario's ``[[obstacles]]`` as :class:`Obstacles` (at t = 0)."""
    centres, radii = scenario.obstacle_arrays()
    return Obstacles.from_arrays(
        centres, radii, scenario.obstacle_velocities(), scenario.obstacle_polygons()
    )


def _lookup(scenario: Scenario, name: str) -> Any:
    """The scenario value of setting ``name``: the first table that has the key."""
    for table in (
        scenario.affine, scenario.control, scenario.apf, scenario.mission, scenario.metrics,
    ):  # fmt: skip
        if name in type(table).model_fields:
            return getattr(table, name)
    raise KeyError(name)


def controller_settings(scenario: Scenario, name: str) -> dict[str, Any]:
    """The keyword settings of controller ``name`` from ``scenario`` (flat names)."""
    cls = {"heuristic": HeuristicSettings, "mpc": MpcSettings}[name]
    names = [f.name for f in dataclasses.fields(cls) if f.name != "planning"]
    names += [f.name for f in dataclasses.fields(PlannerSettings)]
    values = {n: _lookup(scenario, n) for n in names}
    if "ptar_min" in values:  # derived from the limits unless given
        values["ptar_min"] = scenario.ptar_min
    return values


def make_controller(scenario: Scenario, name: str) -> Controller:
    """A controller named ``"heuristic"`` or ``"mpc"`` for ``scenario`` (its path
    planned).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    return _controller(scenario, name, formation_of(scenario), obstacles_of(scenario))


def _controller(
    scenario: Scenario, name: str, formation: Formation, obstacles: Obstacles
) -> Controller:
    """:func:`make_controller` on an already built formation and obstacles."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    if name == "heuristic":
        from formation_opt.control.heuristic import HeuristicController as cls
    else:
        from formation_opt.control.mpc import MpcController as cls  # loads the QP solvers
    return cls(
        formation, obstacles, scenario.mission.start, scenario.mission.goal,
        **controller_settings(scenario, name),
    )  # fmt: skip


def follower_law_of(
    scenario: Scenario, formation: Formation, name: str | None = None
) -> LawMatrices:
    """The matrices of follower law ``name`` (default ``control.follower_law``) with the
    scenario's ``d_gains``, ``kp``, ``kv`` and ``dt``."""
    cs = scenario.control
    name = cs.follower_law if name is None else name
    return make_follower_law(formation, name, cs.d_gains, (cs.kp, cs.kv), cs.dt)


def robot_model_of(scenario: Scenario) -> RobotModel:
    """The scenario's ``[robots]`` as a :class:`RobotModel`."""
    r = scenario.robots
    return RobotModel(r.model, r.v_max, r.a_max, r.omega_max, r.lookahead)


def sensing_of(scenario: Scenario) -> SensingModel:
    """The scenario's ``[sensing]`` as a :class:`SensingModel` (delay in steps of
    ``control.dt``, the scenario's seed)."""
    s = scenario.sensing
    return SensingModel(s.position_noise, s.velocity_noise, scenario.delay_steps, s.dropout,
                        scenario.seed)  # fmt: skip


def safety_filter_of(scenario: Scenario) -> SafetyFilter | None:
    """The CBF filter of ``safety.filter = "cbf"`` (None otherwise): the ``[safety]``
    settings, the robot radius grown by ``robots.lookahead`` for unicycles (the filter
    acts on the look-ahead point, and the disc lies within ``lookahead`` of it; their
    backups are flown as unicycles within ``omega_max``), the
    braking capacity ``robots.a_max`` (:data:`DEFAULT_FILTER_A_MAX` when it is inf) and
    :data:`FILTER_SOLVER`."""
    r, sf = scenario.robots, scenario.safety
    if sf.filter != "cbf":
        return None
    unicycle = r.model == "unicycle"
    grow = r.lookahead if unicycle else 0.0
    a_max = r.a_max if math.isfinite(r.a_max) else DEFAULT_FILTER_A_MAX
    return SafetyFilter(
        scenario.formation.robot_radius + grow, a_max, r.v_max, sf.separation, sf.mode,
        sf.range, scenario.control.dt, solver=FILTER_SOLVER,
        lookahead=grow, omega_max=r.omega_max if unicycle else math.inf,
    )  # fmt: skip


def warn_unoutrunnable(scenario: Scenario, obstacles: Obstacles) -> np.ndarray:
    """Log one warning line naming the moving circles the robots cannot outrun
    (:func:`~formation_opt.safety.outrun.unoutrunnable` with ``robots.v_max``,
    ``robots.a_max`` and ``control.dt``); returns their indices."""
    r, dt = scenario.robots, scenario.control.dt
    fast = unoutrunnable(obstacles, r.v_max, r.a_max, dt)
    if len(fast):
        speeds = np.linalg.norm(obstacles.velocities[fast], axis=1)
        named = ", ".join(f"obstacle {k} ({s:.3g} m/s)" for k, s in zip(fast, speeds, strict=True))
        log.warning(
            "%s: at least as fast as the robots can flee, sqrt(v_max^2 - (a_max dt)^2) = "
            "%.3g m/s; no filter can keep the robots clear of it in every geometry",
            named, outrun_speed(r.v_max, r.a_max, dt),
        )  # fmt: skip
    return fast


def initial_positions(scenario: Scenario, graph: Formation, obstacles: Obstacles) -> np.ndarray:
    """Start positions ``(N, 2)`` (m): leaders in nominal shape about ``mission.start``;
    followers as given, or (``"random"``) at their nominal slot plus a seeded uniform
    offset in ±``followers_spread``, redrawn until clear of ``obstacles`` (at t = 0) and of
    each other (with the safety filter, :attr:`~formation_opt.scenario.schema.Scenario.
    start_spacing` apart, so the filter never starts with a pair it can only brake).

    Raises
    ------
    ScenarioError
        When no clear random start is found, or a given start overlaps.
    """
    nl = graph.n_leaders
    start = np.asarray(scenario.mission.start, dtype=float)
    slots = start + graph.nominal - graph.nominal[:nl].mean(axis=0)
    p = slots.copy()
    radius = graph.robot_radius
    gap = START_GAP
    if scenario.safety.filter == "cbf":  # inside the filter's allowance it could only brake
        gap = max(gap, scenario.start_spacing - 2 * radius)
    fs = scenario.mission.followers_start
    if not isinstance(fs, str):
        p[nl:] = np.asarray(fs, dtype=float)
        if not _clear(p, obstacles, radius, START_GAP):
            raise ScenarioError(
                "mission.followers_start", "robots overlap each other or an obstacle"
            )
        return p
    rng = np.random.default_rng(scenario.seed)
    spread = scenario.mission.followers_spread
    for _ in range(1000):
        p[nl:] = slots[nl:] + rng.uniform(-spread, spread, size=(graph.n_followers, 2))
        if _clear(p, obstacles, radius, gap):
            return p
    raise ScenarioError(
        "mission.followers_spread",
        "no random follower start clear of obstacles and robots in 1000 draws; reduce it "
        "or give mission.followers_start",
    )


def _clear(p: np.ndarray, obstacles: Obstacles, radius: float, gap: float) -> bool:
    """Robots at least ``gap`` apart and :data:`START_GAP` from every obstacle (at
    t = 0), edge to edge (m)."""
    if min_robot_gap_kernel(p, radius) < gap:
        return False
    return obstacles.is_empty or obstacles.min_clearance(p, radius) > START_GAP


def goal_monitor_of(
    scenario: Scenario, graph: Formation, law: LawMatrices, goal: np.ndarray
) -> GoalMonitor:
    """The end test of a run of ``scenario`` (``[mission]`` tolerances and hold,
    ``[control]`` limits, step, t_max and gains) for ``graph`` and ``law``, the leader
    centroid to reach ``goal`` ``(2,)`` (m)."""
    ms, cs = scenario.mission, scenario.control
    settings = GoalSettings(
        start=tuple(ms.start), goal_tolerance=ms.goal_tolerance,
        formation_tolerance=ms.formation_tolerance, rate_tolerance=ms.rate_tolerance,
        settle_hold=ms.settle_hold, divergence_limit=cs.divergence_limit,
        error_limit=cs.error_limit, dt=cs.dt, t_max=cs.t_max, gains=(cs.kp, cs.kv, cs.kj),
    )  # fmt: skip
    return GoalMonitor(settings, graph, law, goal)


def _scale_bounds(scenario: Scenario, controller: str) -> tuple[float | None, float | None]:
    """The bounds the controller keeps every scale within, by its construction: the mpc
    and the heuristic with ``affine.heuristic_bounds`` enforce [s_min, s_max]; the
    paper's rule s = min(1, d / k_dmax) only caps s at 1 (no lower bound: None)."""
    affine = scenario.affine
    if controller == "mpc" or affine.heuristic_bounds:
        return (float(affine.s_min), float(affine.s_max))
    return (None, 1.0)


def run_settings_of(
    scenario: Scenario, controller: str, follower_law: str | None = None
) -> RunSettings:
    """The plain settings of a run of ``scenario`` with the controller named
    ``controller`` and follower law ``follower_law`` (default ``control.follower_law``)."""
    cs, s = scenario.control, scenario.sensing
    return RunSettings(
        name=scenario.name, seed=scenario.seed, dt=cs.dt,
        log_every=cs.log_every,
        follower_law=cs.follower_law if follower_law is None else follower_law,
        d_gains=None if cs.d_gains is None else tuple(cs.d_gains),
        kp=cs.kp, kv=cs.kv, kj=cs.kj,
        start=tuple(scenario.mission.start), goal=tuple(scenario.mission.goal),
        settle_time=scenario.metrics.settle_time, k_dmax=scenario.k_dmax,
        theta_rate_max=scenario.affine.theta_rate_max,
        scale_bounds=_scale_bounds(scenario, controller),
        measured_exactly=not any(
            (s.position_noise, s.velocity_noise, s.delay, s.dropout)
        ),
    )  # fmt: skip


def build_run(
    scenario: Scenario, controller: str | Controller, follower_law: str | None = None
) -> RunObjects:
    """Every runtime object of one run of ``scenario``, each built once.

    Parameters
    ----------
    scenario
        A validated scenario.
    controller
        ``"heuristic"`` or ``"mpc"`` (built here on the run's formation and obstacles),
        or a fresh controller for ``scenario``.
    follower_law
        The followers' law to run instead of ``control.follower_law`` (None: that one).

    Returns
    -------
    RunObjects
        For one :func:`~formation_opt.sim.simulator.simulate` call.

    Raises
    ------
    ValueError
        For an unknown controller name.
    ScenarioError
        When the followers' start overlaps (:func:`initial_positions`), or
        ``sensing.delay`` exceeds ``control.t_max``.
    """
    if scenario.sensing.delay > scenario.control.t_max:
        raise ScenarioError(
            "sensing.delay",
            f"{scenario.sensing.delay:g} s must not exceed control.t_max = "
            f"{scenario.control.t_max:g} s in a run (no delayed state would ever arrive)",
        )
    formation = formation_of(scenario)
    obstacles = obstacles_of(scenario)
    warn_unoutrunnable(scenario, obstacles)
    if isinstance(controller, str):
        controller = _controller(scenario, controller, formation, obstacles)
    law = follower_law_of(scenario, formation, follower_law)
    sensing = sensing_of(scenario)
    return RunObjects(
        settings=run_settings_of(scenario, controller.name, law.name),
        formation=formation,
        law=law,
        obstacles=obstacles,
        robots=robot_model_of(scenario),
        start_positions=initial_positions(scenario, formation, obstacles),
        controller=controller,
        # the path's end: the goal
        goal=goal_monitor_of(scenario, formation, law, controller.path.points[-1]),
        safety=safety_filter_of(scenario),
        sensing=sensing if sensing.active else None,
    )
