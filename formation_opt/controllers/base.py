"""The controller interface shared by the heuristic and the optimised controller.

The simulator, metrics and studies hold a :class:`Controller` and never ask which one.
A controller is set up once per run with :meth:`Controller.reset` and then asked for
leader targets every step with :meth:`Controller.command`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from formation_opt.apf import ApfPath, plan_path
from formation_opt.formation import FormationGraph
from formation_opt.obstacles import Obstacles
from formation_opt.scenario import Scenario


@dataclass(frozen=True)
class ControlContext:
    """What a controller knows about its run, fixed for the run.

    Attributes
    ----------
    scenario
        The validated scenario.
    graph
        Its formation graph.
    path
        The planned centroid path.
    centres, radii
        Obstacles ``(M, 2)``, ``(M,)`` (m).
    """

    scenario: Scenario
    graph: FormationGraph
    path: ApfPath
    centres: np.ndarray
    radii: np.ndarray


@dataclass(slots=True)
class LeaderCommand:
    """One step's command.

    Attributes
    ----------
    targets
        ``(N_l, 2)`` leader target positions p_l^tar (m).
    centroid_target
        ``(2,)`` the point the targets are placed about (m): P(if), plus any shift.
    theta
        Rotation θ (rad).
    s_par, s_perp
        Scale along / across the formation's own x axis (uniform: equal).
    path_index
        Current path index ``if`` (0-based).
    """

    targets: np.ndarray
    centroid_target: np.ndarray
    theta: float
    s_par: float
    s_perp: float
    path_index: int


@dataclass
class ControllerStatus:
    """Whether the controller has given up, and why (``blocked``)."""

    blocked: bool = False
    reason: str = ""


class Controller(abc.ABC):
    """Base class of leader controllers."""

    #: Name used on the command line and in outputs.
    name: str = "controller"

    def plan(self, scenario: Scenario) -> ApfPath:
        """Plan the centroid path for ``scenario`` (default: the paper's APF)."""
        obstacles = Obstacles.from_arrays(*scenario.obstacle_arrays())
        return plan_path(scenario.mission.start, scenario.mission.goal, obstacles, scenario.apf)

    @abc.abstractmethod
    def reset(self, context: ControlContext) -> None:
        """Prepare for a run (called once, before the first :meth:`command`)."""

    @abc.abstractmethod
    def command(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> LeaderCommand:
        """Leader targets for the measured state at time ``t`` (s).

        Parameters
        ----------
        t
            Time (s).
        positions, velocities
            ``(N, 2)`` measured positions (m) and velocities (m/s), leaders first.
        """

    @property
    @abc.abstractmethod
    def path_done(self) -> bool:
        """Whether the path index has reached the last path point."""

    @property
    def status(self) -> ControllerStatus:
        """Blocked or not (a controller that cannot go on sets ``blocked``)."""
        return ControllerStatus()

    def stats(self) -> dict:
        """Controller-specific metrics for ``metrics.json`` (e.g. solve times)."""
        return {}


def leader_targets(
    centre: np.ndarray,
    offsets: np.ndarray,
    theta: float,
    s_par: float,
    s_perp: float,
) -> np.ndarray:
    """``centre + R(θ) diag(s_par, s_perp) offsets`` for offsets ``(N_l, 2)`` (Eq. 25,
    absolute form)."""
    c, s = np.cos(theta), np.sin(theta)
    x = offsets[:, 0] * s_par
    y = offsets[:, 1] * s_perp
    return np.column_stack([centre[0] + c * x - s * y, centre[1] + s * x + c * y])
