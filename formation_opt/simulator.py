"""Fixed-step closed-loop simulation: scenario + controller → :class:`SimResult`.

Each step at time ``t = k h``: the controller turns the measured state into leader
targets, then :func:`~formation_opt.dynamics.plant_step` moves every robot. The run
stops when the path is done, the leader centroid is within ``mission.goal_tolerance`` of
the goal and the formation error is below ``mission.formation_tolerance`` (goal
reached); when the controller reports itself blocked; when a robot diverges; or at
``control.t_max``.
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
    law = make_follower_law(graph, cs.follower_law, cs.d_gains, (cs.kp, cs.kv), cs.dt)
    centres, radii = scenario.obstacle_arrays()
    path = controller.plan(scenario)
    controller.reset(ControlContext(scenario, graph, path, centres, radii))

    n, nl = graph.n_robots, graph.n_leaders
    h = cs.dt
    n_steps = int(np.floor(cs.t_max / h + 1e-9))
    every = cs.log_every
    n_log = n_steps // every + 2
    logs = _Logs(n_log, n, nl)

    p = initial_positions(scenario, graph)
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    lff, lfl = np.ascontiguousarray(graph.l_ff), np.ascontiguousarray(graph.l_fl)
    gmap = np.ascontiguousarray(graph.target_map)
    path_end = path.points[-1]  # the goal, when the planner reached it
    tol_goal, tol_err = scenario.mission.goal_tolerance, scenario.mission.formation_tolerance
    start = np.asarray(scenario.mission.start, dtype=float)
    robot_radius = scenario.formation.robot_radius
    limit = cs.divergence_limit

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
        if (
            controller.path_done
            and err <= tol_err
            and np.hypot(*(p[:nl].mean(axis=0) - path_end)) <= tol_goal
        ):
            reached = path.reached  # else: at the end of a path that stops short
            break
        if not np.isfinite(err) or np.abs(p - start).max() > limit:
            diverged = True
            reason = f"diverged at t = {t:.2f} s (a robot left the ±{limit:g} m box)"
            break
        if k >= n_steps:
            if not reason:
                reason = f"goal not reached within control.t_max = {cs.t_max:g} s"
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


class _Logs:
    """Preallocated sample buffers."""

    def __init__(self, size: int, n: int, nl: int) -> None:
        self.k = 0
        self.t = np.empty(size)
        self.positions = np.empty((size, n, 2))
        self.velocities = np.empty((size, n, 2))
        self.leader_accel = np.empty((size, nl, 2))
        self.params = np.empty((size, 4))  # theta, s_par, s_perp, path_index
        self.centroid_target = np.empty((size, 2))
        self.err = np.empty(size)
        self.clear = np.empty(size)

    def record(self, t, p, v, al, cmd, err, clear) -> None:
        k = self.k
        self.t[k] = t
        self.positions[k] = p
        self.velocities[k] = v
        self.leader_accel[k] = al
        self.params[k] = (cmd.theta, cmd.s_par, cmd.s_perp, cmd.path_index)
        self.centroid_target[k] = cmd.centroid_target
        self.err[k] = err
        self.clear[k] = clear
        self.k += 1

    def arrays(self) -> dict[str, np.ndarray]:
        k = self.k
        return {
            "t": self.t[:k].copy(),
            "positions": self.positions[:k].copy(),
            "velocities": self.velocities[:k].copy(),
            "leader_accel": self.leader_accel[:k].copy(),
            "theta": self.params[:k, 0].copy(),
            "s_par": self.params[:k, 1].copy(),
            "s_perp": self.params[:k, 2].copy(),
            "path_index": self.params[:k, 3].astype(int),
            "centroid_target": self.centroid_target[:k].copy(),
            "formation_error": self.err[:k].copy(),
            "min_clearance": self.clear[:k].copy(),
        }
