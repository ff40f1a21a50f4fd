"""From a validated scenario to the core objects: the one place where the file's tables
meet the array API (:class:`~formation_opt.core.formation.Formation`,
:class:`~formation_opt.geometry.obstacles.Obstacles`, the controllers and the follower law).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from formation_opt.control import CONTROLLERS
from formation_opt.control.base import Controller
from formation_opt.core.formation import Formation
from formation_opt.core.settings import HeuristicSettings, MpcSettings, PlannerSettings
from formation_opt.geometry.obstacles import Obstacles
from formation_opt.scenario.schema import Scenario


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
    if name == "control_period":
        return scenario.affine.control_period or scenario.control.dt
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
    return {n: _lookup(scenario, n) for n in names}


def make_controller(scenario: Scenario, name: str) -> Controller:
    """A controller named ``"heuristic"`` or ``"mpc"`` for ``scenario`` (its path
    planned).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    if name == "heuristic":
        from formation_opt.control.heuristic import HeuristicController as cls
    else:
        from formation_opt.control.mpc import MpcController as cls  # casadi/osqp cost
    return cls(
        formation_of(scenario), obstacles_of(scenario), scenario.mission.start,
        scenario.mission.goal, **controller_settings(scenario, name),
    )  # fmt: skip
