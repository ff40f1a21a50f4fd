"""formation-opt: obstacle avoidance of multi-robot affine formations.

Two layers:

- the **core** works on plain numpy arrays and small frozen settings, with no files:
  :class:`Formation`, :class:`Obstacles`, the planners, the leader controllers
  (:class:`HeuristicController`, :class:`MpcController`), the distributed
  :class:`FollowerLaw`, the :class:`SafetyFilter` and the robot models
  (:func:`unicycle_command`);
- the **application** reads scenario files (:func:`load_scenario`), builds the core
  objects from them (:func:`make_controller`), simulates, writes outputs and runs
  studies, through the same calls a user makes from a robot loop.

Data flows one way: scenario file → :class:`~formation_opt.scenario.schema.Scenario` → core
objects → :func:`~formation_opt.sim.simulator.simulate` → metrics, outputs, figures.
"""

from __future__ import annotations

from formation_opt.core.numba_cache import ensure_writable_cache

ensure_writable_cache()  # before any module defines a cached numba kernel

from typing import TYPE_CHECKING, Any  # noqa: E402

from formation_opt.control import Command, HeuristicController  # noqa: E402
from formation_opt.control.dynamics import FollowerLaw  # noqa: E402
from formation_opt.core.formation import Formation  # noqa: E402
from formation_opt.core.settings import HeuristicSettings, MpcSettings, PlannerSettings  # noqa: E402
from formation_opt.geometry.obstacles import Obstacles  # noqa: E402
from formation_opt.safety.robots import unicycle_command  # noqa: E402
from formation_opt.scenario.schema import Scenario, load_scenario  # noqa: E402

if TYPE_CHECKING:
    from formation_opt.control.mpc import MpcController
    from formation_opt.safety.filter import SafetyFilter

from formation_opt._version import __version__  # noqa: E402

#: Imported on first use: the optimised controller loads CasADi and the QP solvers.
_LAZY = {
    "MpcController": ("formation_opt.control.mpc", "MpcController"),
    "make_controller": ("formation_opt.scenario.build", "make_controller"),
    "SafetyFilter": ("formation_opt.safety.filter", "SafetyFilter"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'formation_opt' has no attribute {name!r}")


__all__ = [
    "Command",
    "FollowerLaw",
    "Formation",
    "HeuristicController",
    "HeuristicSettings",
    "MpcController",
    "MpcSettings",
    "Obstacles",
    "PlannerSettings",
    "SafetyFilter",
    "Scenario",
    "__version__",
    "load_scenario",
    "make_controller",
    "unicycle_command",
]
