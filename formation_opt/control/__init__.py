"""Leader controllers: each turns the measured state into leader targets through the
affine parameters (θ, s_par, s_perp) and one shared interface, :class:`Controller`."""

from formation_opt.control.base import Command, Controller, ControllerStatus
from formation_opt.control.heuristic import HeuristicController

#: Controller names of the command line and the studies.
CONTROLLERS = ("heuristic", "mpc")

__all__ = ["CONTROLLERS", "Command", "Controller", "ControllerStatus", "HeuristicController"]
