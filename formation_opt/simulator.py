"""Fixed-step closed-loop simulation: scenario + controller → :class:`SimResult`.

Each step at time ``t = k h``: the controller turns the measured state into leader
targets, then :func:`~formation_opt.dynamics.plant_step` moves every robot. The run
stops when the controller reports itself blocked, or when
:class:`~formation_opt.goal.GoalMonitor` ends it: the formation has settled at the goal
(goal reached), it diverged, or ``control.t_max`` is reached.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from formation_opt.apf import ApfPath
from formation_opt.controllers.base import ControlContext, Controller
from formation_opt.dynamics import (
    FollowerLaw,
    formation_error,
    make_follower_law,
    min_clearance,
    min_robot_gap,
    plant_step,
)
from formation_opt.errors import ScenarioError
from formation_opt.formation import FormationGraph
from formation_opt.goal import GoalMonitor
from formation_opt.sample_log import SampleLog
from formation_opt.scenario import Scenario

log = logging.getLogger(__name__)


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
        ``(K,)`` (m); clearance per contract (robot radius included).
    """

    scenario: Scenario
    controller: str
    graph: FormationGraph
    law: FollowerLaw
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
    min_clearance: np.ndarray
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

    @property
    def time_to_goal(self) -> float | None:
        """Time the goal was reached (s), or None."""
        return float(self.t[-1]) if self.reached_goal else None


def initial_positions(scenario: Scenario, graph: FormationGraph) -> np.ndarray:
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
    centres, radii = scenario.obstacle_arrays()
    fs = scenario.mission.followers_start
    if not isinstance(fs, str):
        p[nl:] = np.asarray(fs, dtype=float)
        if not _clear(p, centres, radii, radius):
            raise ScenarioError(
                "mission.followers_start", "robots overlap each other or an obstacle"
            )
        return p
    rng = np.random.default_rng(scenario.seed)
    spread = scenario.mission.followers_spread
    for _ in range(1000):
        p[nl:] = slots[nl:] + rng.uniform(-spread, spread, size=(graph.n_followers, 2))
        if _clear(p, centres, radii, radius):
            return p
    raise ScenarioError(
        "mission.followers_spread",
        "no random follower start clear of obstacles and robots in 1000 draws; reduce it "
        "or give mission.followers_start",
    )


def _clear(p: np.ndarray, centres: np.ndarray, radii: np.ndarray, radius: float) -> bool:
    if min_robot_gap(p, radius) < 0.1:
        return False
    return len(radii) == 0 or min_clearance(p, centres, radii, radius) > 0.1


def simulate(scenario: Scenario, controller: Controller) -> SimResult:
    """Run ``scenario`` with ``controller`` to the goal, a block, divergence or t_max.

    Parameters
    ----------
    scenario
        A validated scenario.
    controller
        A fresh controller (it is reset here).

    Returns
    -------
    SimResult
        Never raises for a failed mission: ``reached_goal``, ``blocked``, ``diverged``
        and ``reason`` say what happened.
    """
    wall0 = time.perf_counter()
    cs = scenario.control
    graph = FormationGraph.from_settings(scenario.formation)
    law = make_follower_law(graph, cs.follower_law, cs.d_gains, (cs.kp, cs.kv))
    centres, radii = scenario.obstacle_arrays()
    path = controller.plan(scenario)
    controller.reset(ControlContext(scenario, graph, path, centres, radii))

    n, nl = graph.n_robots, graph.n_leaders
    h = cs.dt
    every = cs.log_every
    logs = SampleLog(n, nl)

    p = initial_positions(scenario, graph)
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    lff, lfl = np.ascontiguousarray(graph.l_ff), np.ascontiguousarray(graph.l_fl)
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
        cmd = controller.command(t, p, v)
        err = formation_error(p, nl, gmap)
        clear = min_clearance(p, centres, radii, robot_radius)
        worst_clear = min(worst_clear, clear)
        worst_gap = min(worst_gap, min_robot_gap(p, robot_radius))
        if k % every == 0:
            logs.record(t, p, v, a[:nl], cmd, err, clear)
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
        plant_step(p, v, a, cmd.targets, nl, lff, lfl, law.gain, law.ff_leaders,
                   law.ff_followers, law.impulse, cs.kp, cs.kv, cs.kj, h)  # fmt: skip
        k += 1
    loop_time = time.perf_counter() - loop0
    if k % every != 0:  # always keep the final state
        logs.record(t, p, v, a[:nl], cmd, err, clear)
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
    )
