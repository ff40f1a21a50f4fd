"""Leader controllers: each turns the measured state into leader targets through the
affine parameters (θ, s_par, s_perp) and one shared interface, :class:`Controller`."""

from formation_opt.controllers.base import ControlContext, Controller, LeaderCommand
from formation_opt.controllers.heuristic import HeuristicController

CONTROLLERS = ("heuristic", "mpc")


def make_controller(name: str) -> Controller:
    """A fresh controller by name (``"heuristic"`` or ``"mpc"``).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name == "heuristic":
        return HeuristicController()
    if name == "mpc":
        from formation_opt.controllers.mpc import MpcController  # casadi/osqp import cost

        return MpcController()
    raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {name!r}")


__all__ = [
    "CONTROLLERS",
    "ControlContext",
    "Controller",
    "HeuristicController",
    "LeaderCommand",
    "make_controller",
]
