"""Fixed-step closed-loop simulation: scenario + controller → :class:`SimResult`.

Each step at time ``t = k h``: the controller's :meth:`~formation_opt.control.base.
Controller.step` (the same call a user's robot loop makes) turns the measured state
(:meth:`~formation_opt.sim.plant.Plant.measure`: the truth, or with ``[sensing]`` the noisy
measurements) into leader targets, then the plant (:class:`~formation_opt.sim.plant.Plant`)
moves every robot. Everything recorded is the true state. The run stops when the
controller reports itself blocked, or when :class:`~formation_opt.sim.goal.GoalMonitor` ends
it: the formation has settled at the goal (goal reached), it diverged, or
``control.t_max`` is reached.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from formation_opt.control.base import Controller
from formation_opt.control.dynamics import LawMatrices, formation_errors, make_follower_law
from formation_opt.core.errors import ScenarioError
from formation_opt.core.formation import Formation
from formation_opt.geometry.obstacles import Obstacles, min_clearance_kernel, min_robot_gap_kernel
from formation_opt.planning.apf import ApfPath
from formation_opt.safety.filter import SafetyFilter
from formation_opt.scenario.build import formation_of, obstacles_of
from formation_opt.scenario.schema import Scenario
from formation_opt.sim.goal import GoalMonitor
from formation_opt.sim.plant import Plant, PlantStats, RobotModel
from formation_opt.sim.sample_log import SampleLog
from formation_opt.sim.sensing import SensingModel

log = logging.getLogger(__name__)

#: The centralised filter's QP solver: DAQP (exact, dense) is faster than a persistent
#: OSQP on these small problems (``benchmarks/bench_filter.py``).
FILTER_SOLVER = "daqp"
#: Braking capacity the safety filter assumes when robots.a_max is inf (m/s²).
DEFAULT_FILTER_A_MAX = 3.0


@dataclass
class SimResult:
    """Everything a run produced, sampled every ``control.log_every`` steps.

    Attributes
    ----------
    t
        ``(K,)`` sample times (s).
    positions, velocities
        ``(K, N, 2)`` (m, m/s).
    leader_accel
        ``(K, N_l, 2)`` measured leader accelerations (m/s²).
    theta, s_par, s_perp
        ``(K,)`` commanded affine parameters (rad, -, -).
    centroid_target
        ``(K, 2)`` point the leader targets are placed about (m).
    path_index
        ``(K,)`` path index.
    formation_error, min_clearance
        ``(K,)`` (m); clearance edge to edge (robot radius included).
    formation_error_ms
        ``(K,)`` mean over followers of ‖δp_f,i‖² (m²).
    """

    scenario: Scenario
    controller: str
    graph: Formation
    law: LawMatrices
    path: ApfPath
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    leader_accel: np.ndarray
    theta: np.ndarray
    s_par: np.ndarray
    s_perp: np.ndarray
    centroid_target: np.ndarray
    path_index: np.ndarray
    formation_error: np.ndarray
    formation_error_ms: np.ndarray
    min_clearance: np.ndarray
    leaders_limited: np.ndarray
    filter_active: np.ndarray
    reached_goal: bool
    blocked: bool
    diverged: bool
    reason: str
    steps: int
    wall_time_s: float
    loop_wall_time_s: float = 0.0
    min_clearance_all_steps: float = np.inf
    min_robot_gap_all_steps: float = np.inf
    controller_stats: dict = field(default_factory=dict)
    plant_stats: PlantStats = field(default_factory=PlantStats)
    filter_stats: dict | None = None
    headings: np.ndarray | None = None
    """``(K, N)`` unicycle headings (rad), or None for double integrators."""

    @property
    def time_to_goal(self) -> float | None:
        """Time the goal was reached (s), or None."""
        return float(self.t[-1]) if self.reached_goal else None


def initial_positions(scenario: Scenario, graph: Formation) -> np.ndarray:
    """Start positions ``(N, 2)`` (m): leaders in nominal shape about ``mission.start``;
    followers as given, or (``"random"``) at their nominal slot plus a seeded uniform
    offset in ±``followers_spread``, redrawn until clear of obstacles and of each other.

    Raises
    ------
    ScenarioError
        When no clear random start is found, or a given start overlaps.
    """
    nl = graph.n_leaders
    start = np.asarray(scenario.mission.start, dtype=float)
    slots = start + graph.nominal - graph.nominal[:nl].mean(axis=0)
    p = slots.copy()
    radius = scenario.formation.robot_radius
    obstacles = obstacles_of(scenario)
    fs = scenario.mission.followers_start
    if not isinstance(fs, str):
        p[nl:] = np.asarray(fs, dtype=float)
        if not _clear(p, obstacles, radius):
            raise ScenarioError(
                "mission.followers_start", "robots overlap each other or an obstacle"
            )
        return p
    rng = np.random.default_rng(scenario.seed)
    spread = scenario.mission.followers_spread
    for _ in range(1000):
        p[nl:] = slots[nl:] + rng.uniform(-spread, spread, size=(graph.n_followers, 2))
        if _clear(p, obstacles, radius):
            return p
    raise ScenarioError(
        "mission.followers_spread",
        "no random follower start clear of obstacles and robots in 1000 draws; reduce it "
        "or give mission.followers_start",
    )


def _clear(p: np.ndarray, obstacles: Obstacles, radius: float) -> bool:
    """Robots at least 0.1 m apart and from every obstacle (at t = 0), edge to edge."""
    if min_robot_gap_kernel(p, radius) < 0.1:
        return False
    return obstacles.is_empty or obstacles.min_clearance(p, radius) > 0.1


def simulate(scenario: Scenario, controller: Controller) -> SimResult:
    """Run ``scenario`` with ``controller`` to the goal, a block, divergence or t_max.

    Parameters
    ----------
    scenario
        A validated scenario.
    controller
        A fresh controller for ``scenario``
        (:func:`~formation_opt.scenario.build.make_controller`).

    Returns
    -------
    SimResult
        Never raises for a failed mission: ``reached_goal``, ``blocked``, ``diverged``
        and ``reason`` say what happened.
    """
    wall0 = time.perf_counter()
    cs = scenario.control
    graph = formation_of(scenario)
    law = make_follower_law(graph, cs.follower_law, cs.d_gains, (cs.kp, cs.kv), cs.dt)
    obstacles = obstacles_of(scenario)
    centres0 = np.ascontiguousarray(obstacles.centres)
    radii = np.ascontiguousarray(obstacles.radii)
    velocities = np.ascontiguousarray(obstacles.velocities)
    poly_v, poly_s = obstacles.poly_vertices, obstacles.poly_start
    moving = not obstacles.is_static
    path = controller.path

    n, nl = graph.n_robots, graph.n_leaders
    h = cs.dt
    every = cs.log_every
    logs = SampleLog(n, nl)

    plant = make_plant(scenario, graph, law, obstacles, initial_positions(scenario, graph))
    p, v, a = plant.p, plant.v, plant.a
    gmap = np.ascontiguousarray(graph.target_map)
    goal = GoalMonitor(scenario, graph, law, path.points[-1])  # the path's end: the goal
    robot_radius = scenario.formation.robot_radius

    reached = diverged = False
    reason = "" if path.reached else path.reason
    worst_clear = worst_gap = np.inf
    k = 0
    loop0 = time.perf_counter()
    while True:
        t = k * h
        cmd = controller.step(t, *plant.measure())
        err, err_ms = formation_errors(p, nl, gmap)
        centres = centres0 + velocities * t if moving else centres0
        discs = plant.centres
        clear = min_clearance_kernel(discs, centres, radii, poly_v, poly_s, robot_radius)
        worst_clear = min(worst_clear, clear)
        worst_gap = min(worst_gap, min_robot_gap_kernel(discs, robot_radius))
        if k % every == 0:
            logs.record(t, discs, v, a[:nl], cmd, err, err_ms, clear, plant.headings,
                        plant.last_leaders_limited, plant.last_filter_active)  # fmt: skip
        status = controller.status
        if status.blocked:
            reason = status.reason
            break
        end = goal.check(k, t, p, v, err, controller.path_done)
        if end is not None:
            reached = end.reached and path.reached  # else: the end of a path that stops short
            diverged = end.diverged
            reason = end.reason if (diverged or not reason) else reason
            break
        plant.step(t, cmd.targets)
        p, v, a = plant.p, plant.v, plant.a
        k += 1
    loop_time = time.perf_counter() - loop0
    if k % every != 0:  # always keep the final state
        logs.record(t, plant.centres, v, a[:nl], cmd, err, err_ms, clear, plant.headings,
                    plant.last_leaders_limited, plant.last_filter_active)  # fmt: skip
    status = controller.status
    return SimResult(
        scenario=scenario,
        controller=controller.name,
        graph=graph,
        law=law,
        path=path,
        **logs.arrays(),
        reached_goal=reached,
        blocked=status.blocked or not path.reached,
        diverged=diverged,
        reason=reason,
        steps=k,
        wall_time_s=time.perf_counter() - wall0,
        loop_wall_time_s=loop_time,
        min_clearance_all_steps=float(worst_clear),
        min_robot_gap_all_steps=float(worst_gap),
        controller_stats=controller.stats(),
        plant_stats=plant.stats,
        filter_stats=plant.safety.stats() if plant.safety is not None else None,
    )


def make_plant(
    scenario: Scenario, graph: Formation, law: LawMatrices, obstacles: Obstacles,
    positions: np.ndarray,
) -> Plant:  # fmt: skip
    """The robots of ``scenario`` (``[robots]``, ``[safety]``, ``[sensing]``) at
    ``positions``."""
    r, sf = scenario.robots, scenario.safety
    cs = scenario.control
    model = RobotModel(r.model, r.v_max, r.a_max, r.omega_max, r.lookahead)
    safety = None
    if sf.filter == "cbf":
        # a unicycle's disc lies within `lookahead` of the point the filter acts on
        grow = r.lookahead if r.model == "unicycle" else 0.0
        a_max = r.a_max if math.isfinite(r.a_max) else DEFAULT_FILTER_A_MAX
        safety = SafetyFilter(
            scenario.formation.robot_radius + grow, a_max, r.v_max, sf.separation, sf.mode,
            sf.range, cs.dt, solver=FILTER_SOLVER,
        )  # fmt: skip
    sensing = SensingModel.from_scenario(scenario)
    return Plant(graph, law, (cs.kp, cs.kv, cs.kj), cs.dt, model, safety, obstacles, positions,
                 sensing if sensing.active else None)  # fmt: skip
