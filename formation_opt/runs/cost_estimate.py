"""A rough estimate, made before a run starts, of what the optimised controller's QPs
will cost, so that a valid but very expensive scenario (a long horizon, many robots or
obstacle slots) is announced instead of silently running many times slower than real
time.

The estimate is the dense work ``n² m`` of one QP (``n`` variables, ``m`` constraint
rows, from the controller's own QP layout) times :data:`SECONDS_PER_WORK`. It is an
order of magnitude, not a promise: OSQP usually solves well below it, and the exact
re-solves of the hard steps (DAQP, dense) are what it models.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_opt.scenario.schema import Scenario

#: Seconds of one QP solve per unit of dense work n²·m, measured on one core of the
#: development machine: the paper scenario at ``affine.horizon = 80`` (n = 399,
#: m = 2416, n²m = 3.9e8) took 0.27 s per solve on average (40 s for 15 simulated s).
SECONDS_PER_WORK = 6.9e-10


@dataclass(frozen=True)
class QpCost:
    """Estimated cost of an mpc run.

    Attributes
    ----------
    n_var, n_rows
        Variables and constraint rows of one QP.
    seconds_per_solve
        Estimated wall time of one solve (s).
    solves_per_second
        QP solves per simulated second (1 / control period).
    """

    n_var: int
    n_rows: int
    seconds_per_solve: float
    solves_per_second: float

    @property
    def realtime_factor(self) -> float:
        """Estimated wall time per simulated second (> 1: slower than real time)."""
        return self.seconds_per_solve * self.solves_per_second


def mpc_cost(scenario: Scenario) -> QpCost:
    """The estimated QP cost of running ``scenario`` with the mpc controller."""
    from formation_opt.control.mpc.qp import QpDerived, QpLayout
    from formation_opt.core.affine import formation_offsets, max_reach
    from formation_opt.core.settings import MpcSettings, settings_from_keywords
    from formation_opt.scenario.build import controller_settings

    settings = settings_from_keywords(MpcSettings, controller_settings(scenario, "mpc"))
    offsets = formation_offsets(np.asarray(scenario.formation.nominal), scenario.n_leaders)
    k_dmax = scenario.affine.k_dmax or max_reach(offsets)
    derived = QpDerived.of(settings, scenario.n_robots, scenario.formation.robot_radius, k_dmax)
    layout = QpLayout(settings, derived, offsets)
    work = float(layout.n_var) ** 2 * layout.n_rows
    period = scenario.affine.control_period
    return QpCost(layout.n_var, layout.n_rows, work * SECONDS_PER_WORK, 1.0 / period)


def cost_warnings(scenario: Scenario, controller: str) -> list[str]:
    """A warning when ``controller`` on ``scenario`` is estimated to run slower than real
    time (only the mpc controller solves QPs)."""
    if controller != "mpc":
        return []
    cost = mpc_cost(scenario)
    if cost.realtime_factor <= 1.0:
        return []
    a = scenario.affine
    minutes = cost.realtime_factor * scenario.control.t_max / 60.0
    return [
        f"affine.horizon = {a.horizon} with {scenario.n_robots} robots and "
        f"affine.obstacle_slots = {a.obstacle_slots} gives QPs of {cost.n_var} variables "
        f"and {cost.n_rows} rows, ~{cost.seconds_per_solve:.2g} s per solve every "
        f"{1.0 / cost.solves_per_second:g} s: estimated {cost.realtime_factor:.2g}x slower "
        f"than real time (up to ~{minutes:.3g} min for control.t_max = "
        f"{scenario.control.t_max:g} s); lower affine.horizon or raise affine.control_period"
    ]
