"""Leader controllers: each turns the measured state into leader targets through the
affine parameters (θ, s_par, s_perp) and one shared interface, :class:`Controller`.

The classes are imported on first use (the heuristic controller's planners load scipy)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from formation_opt.core.lazy import lazy_exports

if TYPE_CHECKING:
    from formation_opt.control.base import Command, Controller, ControllerStatus
    from formation_opt.control.heuristic import HeuristicController

#: Controller names of the command line and the studies.
CONTROLLERS = ("heuristic", "mpc")

_EXPORTS = {
    "Command": "formation_opt.control.base",
    "Controller": "formation_opt.control.base",
    "ControllerStatus": "formation_opt.control.base",
    "HeuristicController": "formation_opt.control.heuristic",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "CONTROLLERS",
    "Command",
    "Controller",
    "ControllerStatus",
    "HeuristicController",
]
