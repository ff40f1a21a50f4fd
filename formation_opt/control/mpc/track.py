"""The applied command, and the accepted solution it moves towards between solves.

A solve's accepted step 0 is the *goal*, reached at the time it was solved for; the
calls in between move the applied command towards it linearly in time (every
intermediate command verified exactly), so every step stays within the rate limits.
"""

from __future__ import annotations

import math

import numpy as np

from formation_opt.control.mpc.obstacle_state import ObstacleState
from formation_opt.control.mpc.stats import MpcCounters
from formation_opt.control.mpc.verify import VerifiedCommand, Verifier

#: Two call times closer than this are the same instant (s).
TIME_EPS = 1e-9


def fraction(elapsed: float, remaining: float) -> float:
    """The share of the remaining change to apply after ``elapsed`` of ``remaining``
    seconds: exactly ``1 / n`` when ``remaining`` is ``n`` whole calls of ``elapsed``
    (a regularly called controller), else the time ratio."""
    if remaining <= elapsed + TIME_EPS:
        return 1.0
    n = remaining / elapsed
    if abs(n - round(n)) < 1e-6:
        return 1.0 / round(n)
    return elapsed / remaining


class CommandTrack:
    """The applied command and the solution it moves towards.

    Parameters
    ----------
    start
        The verified start command.
    verifier
        The exact checks of intermediate commands.
    scene
        The obstacles as the controller sees them.
    counters
        The run's counters (``interp_holds``: intermediate commands that failed).

    Attributes
    ----------
    applied
        The command applied now.
    goal
        The last accepted solution's step 0 (None before the first).
    t_goal
        When the applied command reaches ``goal`` (s; −inf: no goal to move to).
    prev
        ``(H, nvk)`` the last accepted solution, the next solve's linearisation point
        (None: linearise about the applied command).
    """

    def __init__(
        self, start: VerifiedCommand, verifier: Verifier, scene: ObstacleState,
        counters: MpcCounters,
    ) -> None:  # fmt: skip
        self._verifier, self._scene, self._counters = verifier, scene, counters
        self.applied = start
        self.goal: VerifiedCommand | None = None
        self.t_goal = -math.inf
        self.prev: np.ndarray | None = None

    def accept(self, goal: VerifiedCommand) -> None:
        """Take in an accepted ``goal``, to be reached at its time."""
        self.goal, self.t_goal = goal, goal.time

    def drop(self) -> None:
        """Forget the goal and the solution: the next solve starts from the applied
        command."""
        self.t_goal = -math.inf
        self.prev = None

    def advance(self, share: float, t: float, hold: float) -> bool:
        """Move the applied command ``share`` of the way towards the goal (1: the goal
        itself, already verified; again at the call time ``t`` (s) if that differs from
        the goal's time and a circle moves). An intermediate command is verified
        exactly (:meth:`Verifier.targets`, ``hold`` in s); if it fails, the applied
        command is kept, the goal and solution dropped, the failure counted, and False
        returned."""
        g, now = self.goal, self.applied
        theta, scales, shift, centre = g.theta, g.scales, g.shift, g.centre
        recheck = self._scene.has_moving and abs(t - g.time) > TIME_EPS
        if share >= 1.0 and not recheck:
            self.applied = g
            return True
        if share < 1.0:
            theta = now.theta + share * (theta - now.theta)
            scales = now.scales + share * (scales - now.scales)
            shift = now.shift + share * (shift - now.shift)
            centre = now.centre + share * (centre - now.centre)
        checked = self._verifier.targets(centre, theta, scales, t, hold)
        if checked is None:
            self.drop()
            self._counters.interp_holds += 1
            return False
        self.applied = VerifiedCommand(theta, scales, shift, centre, *checked, t)
        return True
