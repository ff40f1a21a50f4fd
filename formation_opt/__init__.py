"""formation-opt: obstacle avoidance of multi-robot affine formations.

Two layers:

- the **core** works on plain numpy arrays and small frozen settings, with no files:
  :class:`Formation`, :class:`Obstacles`, the planners, the leader controllers
  (:class:`HeuristicController`, :class:`MpcController`), the distributed
  :class:`FollowerLaw`, the leaders' :class:`LeaderLaw` tracking a controller's
  :class:`Reference`, the :class:`SafetyFilter` and the robot models
  (:func:`unicycle_command`);
- the **application** reads scenario files (:func:`load_scenario`), builds the core
  objects from them (:func:`make_controller`), simulates, writes outputs and runs
  studies, through the same calls a user makes from a robot loop.

Data flows one way: scenario file → :class:`~formation_opt.scenario.schema.Scenario` → core
objects → :func:`~formation_opt.sim.simulator.simulate` → metrics, outputs, figures.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from formation_opt.core.lazy import lazy_exports
from formation_opt.core.numba_cache import ensure_writable_cache

ensure_writable_cache()  # before any module defines a cached numba kernel

if TYPE_CHECKING:
    from formation_opt.control.base import Command
    from formation_opt.control.dynamics import FollowerLaw
    from formation_opt.control.heuristic import HeuristicController
    from formation_opt.control.mpc.controller import MpcController
    from formation_opt.control.reference import Reference
    from formation_opt.core.formation import Formation
    from formation_opt.core.settings import (
        HeuristicSettings,
        MpcSettings,
        PlannerSettings,
        limited_ptar_min,
    )
    from formation_opt.geometry.obstacles import Obstacles
    from formation_opt.safety.filter import SafetyFilter
    from formation_opt.safety.robots import unicycle_command
    from formation_opt.scenario.build import make_controller
    from formation_opt.scenario.schema import Scenario, load_scenario
    from formation_opt.sim.leader_law import LeaderLaw

from formation_opt._version import __version__  # noqa: E402

#: Every name of the API, imported on first use: ``import formation_opt`` stays light
#: (no numba kernels, scipy, pydantic, CasADi or QP solvers until a name needs them).
_EXPORTS = {
    "Command": "formation_opt.control.base",
    "FollowerLaw": "formation_opt.control.dynamics",
    "Formation": "formation_opt.core.formation",
    "HeuristicController": "formation_opt.control.heuristic",
    "HeuristicSettings": "formation_opt.core.settings",
    "LeaderLaw": "formation_opt.sim.leader_law",
    "MpcController": "formation_opt.control.mpc.controller",
    "MpcSettings": "formation_opt.core.settings",
    "Obstacles": "formation_opt.geometry.obstacles",
    "PlannerSettings": "formation_opt.core.settings",
    "Reference": "formation_opt.control.reference",
    "SafetyFilter": "formation_opt.safety.filter",
    "Scenario": "formation_opt.scenario.schema",
    "load_scenario": "formation_opt.scenario.schema",
    "limited_ptar_min": "formation_opt.core.settings",
    "make_controller": "formation_opt.scenario.build",
    "unicycle_command": "formation_opt.safety.robots",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "Command",
    "FollowerLaw",
    "Formation",
    "HeuristicController",
    "HeuristicSettings",
    "LeaderLaw",
    "MpcController",
    "MpcSettings",
    "Obstacles",
    "PlannerSettings",
    "Reference",
    "SafetyFilter",
    "Scenario",
    "__version__",
    "limited_ptar_min",
    "load_scenario",
    "make_controller",
    "unicycle_command",
]
