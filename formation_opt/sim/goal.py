"""When a run ends: settled at the goal, diverged, or out of time.

The goal is reached only when the formation has *settled* there: for
``mission.settle_hold`` seconds without a break, the path is done, the leader centroid
is within ``mission.goal_tolerance`` of the goal, the formation error (mean over
followers of ‖δp_f,i‖) is at most ``mission.formation_tolerance`` and its rate (mean
over followers of ‖v_f,i − v_f,i*‖, the followers' velocity relative to their targets'
``G v_l``) at most ``mission.rate_tolerance``. A run whose leader or follower loop is
not asymptotically stable (:mod:`formation_opt.sim.loops`) never counts as settled.

A run diverges when the formation error is not finite or exceeds ``control.error_limit``
(default: 10 × (formation radius + formation error at t = 0)), or a robot leaves the
box of ±``control.divergence_limit`` about the start.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba
import numpy as np

from formation_opt.control.dynamics import LawMatrices
from formation_opt.core.formation import Formation
from formation_opt.sim.loops import LoopCheck, loop_checks

log = logging.getLogger(__name__)

#: Default error limit: this many times (formation radius + initial formation error).
ERROR_LIMIT_FACTOR = 10.0


@dataclass(frozen=True)
class RunEnd:
    """How a run ended (``reached`` or ``diverged`` or out of time) and why."""

    reached: bool
    diverged: bool
    reason: str


def formation_radius(graph: Formation) -> float:
    """Largest distance of a nominal robot from the leaders' nominal centroid (m)."""
    centre = graph.nominal[: graph.n_leaders].mean(axis=0)
    return float(np.linalg.norm(graph.nominal - centre, axis=1).max())


@numba.njit(cache=True)
def max_offset(p: np.ndarray, start: np.ndarray) -> float:
    """Largest |p_i,d − start_d| over robots and coordinates (m)."""
    out = 0.0
    for i in range(p.shape[0]):
        for d in range(2):
            out = max(out, abs(p[i, d] - start[d]))
    return out


@dataclass(frozen=True)
class GoalSettings:
    """The end test's settings (the module docstring says how each is used).

    Attributes
    ----------
    start
        ``(2,)`` mission start (m): the centre of the divergence box.
    goal_tolerance
        Largest leader-centroid distance from the goal (m).
    formation_tolerance
        Largest formation error (m).
    rate_tolerance
        Largest formation error rate (m/s).
    settle_hold
        How long all of them must hold (s).
    divergence_limit
        Half-width of the box about the start the robots must stay in (m).
    error_limit
        Largest formation error before the run counts as diverged (m), or None for
        :data:`ERROR_LIMIT_FACTOR` × (formation radius + formation error at t = 0).
    dt
        Simulator step (s).
    t_max
        Longest simulated time (s).
    gains
        ``(k_p, k_v, k_j)`` of the loops checked for stability.
    """

    start: tuple[float, float]
    goal_tolerance: float
    formation_tolerance: float
    rate_tolerance: float
    settle_hold: float
    divergence_limit: float
    error_limit: float | None
    dt: float
    t_max: float
    gains: tuple[float, float, float]


class GoalMonitor:
    """Per-step end test of a run.

    Parameters
    ----------
    settings
        Tolerances, hold, limits, step, t_max and gains.
    graph, law
        The formation graph and the follower law the run uses.
    goal
        ``(2,)`` point the leader centroid must reach (m): the end of the path.
    """

    def __init__(
        self, settings: GoalSettings, graph: Formation, law: LawMatrices, goal: np.ndarray
    ) -> None:
        s = settings
        self.nl = graph.n_leaders
        self.target_map = np.ascontiguousarray(graph.target_map)
        self.goal = np.asarray(goal, dtype=float)
        self.start = np.asarray(s.start, dtype=float)
        self.tol_goal, self.tol_err, self.tol_rate = (
            s.goal_tolerance, s.formation_tolerance, s.rate_tolerance,
        )  # fmt: skip
        self.hold = s.settle_hold
        self.box = s.divergence_limit
        self.error_limit = s.error_limit
        self.radius = formation_radius(graph)
        self.h = s.dt
        self.n_steps = int(np.floor(s.t_max / s.dt + 1e-9))
        self.t_max = s.t_max
        kp, kv, kj = s.gains
        self.loops: list[LoopCheck] = loop_checks(graph, law, kp, kv, kj, s.dt)
        self.bad_loops = [c for c in self.loops if not c.stable]
        for c in self.bad_loops:
            log.warning("%s: the run cannot settle at the goal", c.describe())
        self.since: float | None = None

    def loop_note(self) -> str:
        """``"; the follower loop (...) is undamped ..."``, or ``""`` when all are stable."""
        return "".join(f"; {c.describe()}" for c in self.bad_loops)

    def rate(self, v: np.ndarray) -> float:
        """Mean over followers of ‖v_f,i − (G v_l)_i‖ (m/s)."""
        rel = v[self.nl :] - self.target_map @ v[: self.nl]
        return float(np.sqrt((rel * rel).sum(axis=1)).mean())

    def check(
        self, k: int, t: float, p: np.ndarray, v: np.ndarray, err: float, path_done: bool
    ) -> RunEnd | None:
        """The end of the run at step ``k`` (time ``t``, s), or None to go on.

        Parameters
        ----------
        k, t
            Step index and time (s).
        p, v
            ``(N, 2)`` positions (m) and velocities (m/s).
        err
            Formation error at this step (m).
        path_done
            Whether the controller has reached the end of its path.
        """
        if self.error_limit is None:  # first step: from the starting error
            self.error_limit = ERROR_LIMIT_FACTOR * (self.radius + max(float(err), 0.0))
        if not np.isfinite(err) or err > self.error_limit:
            return RunEnd(False, True, f"diverged at t = {t:.2f} s (formation error {err:.4g} m "
                          f"exceeds control.error_limit = {self.error_limit:.4g} m"
                          f"{self.loop_note()})")  # fmt: skip
        if max_offset(p, self.start) > self.box:
            return RunEnd(False, True, f"diverged at t = {t:.2f} s (a robot left the "
                          f"±{self.box:g} m box{self.loop_note()})")  # fmt: skip
        if self._at_goal(p, v, err, path_done):
            if self.since is None:
                self.since = t
            if t - self.since >= self.hold - 1e-9 and not self.bad_loops:
                return RunEnd(True, False, "")
        else:
            self.since = None
        if k >= self.n_steps:
            why = f"goal not reached within control.t_max = {self.t_max:g} s"
            if self.bad_loops:
                why += ": the formation cannot settle, " + "; ".join(
                    c.describe() for c in self.bad_loops
                )
            return RunEnd(False, False, why)
        return None

    def _at_goal(self, p: np.ndarray, v: np.ndarray, err: float, path_done: bool) -> bool:
        if not path_done or err > self.tol_err:
            return False
        if np.hypot(*(p[: self.nl].mean(axis=0) - self.goal)) > self.tol_goal:
            return False
        return self.rate(v) <= self.tol_rate
