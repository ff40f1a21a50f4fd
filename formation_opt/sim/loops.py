"""Verdicts on the simulator's two discrete loops: stable, undamped or unstable.

Leader loop (explicit Euler, :func:`~formation_opt.control.dynamics.plant_step`): the
position error to a fixed target is multiplied by ``1 − h k_j`` every step. Follower
loop (semi-implicit Euler, leaders at rest): its spectral radius comes from the
stability analysis, :func:`analysis.modes.follower_loop_radius` (the loop's modal
blocks, the one implementation of the loop spectra).

A loop is *stable* when its spectral radius is below ``1 − MARGIN``, *undamped* within
``MARGIN`` of 1 (errors neither grow nor decay, e.g. ``k_v = 0``) and *unstable* beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.modes import follower_loop_radius
from formation_opt.control.dynamics import LawMatrices
from formation_opt.core.formation import Formation

#: Distance of a spectral radius from 1 within which a loop counts as undamped.
MARGIN = 1e-9


@dataclass(frozen=True)
class LoopCheck:
    """The verdict on one discrete loop.

    Attributes
    ----------
    name
        ``"leader loop"`` or ``"follower loop (<law> law)"``.
    spectral_radius
        Largest eigenvalue modulus of the loop's step matrix.
    verdict
        ``"stable"``, ``"undamped"`` or ``"unstable"``.
    dt
        The step (s) the verdict holds for.
    """

    name: str
    spectral_radius: float
    verdict: str
    dt: float

    @property
    def stable(self) -> bool:
        """Whether errors of this loop decay."""
        return self.verdict == "stable"

    def describe(self) -> str:
        """One phrase, e.g. ``the follower loop (exact law) is undamped at dt = 0.02 s
        (spectral radius 1)``."""
        return (
            f"the {self.name} is {self.verdict} at dt = {self.dt:g} s "
            f"(spectral radius {self.spectral_radius:.6g})"
        )


def _verdict(radius: float) -> str:
    if not np.isfinite(radius) or radius > 1.0 + MARGIN:
        return "unstable"
    return "undamped" if radius >= 1.0 - MARGIN else "stable"


def leader_loop(kj: float, dt: float) -> LoopCheck:
    """The leader loop's check: its step multiplier is ``1 − dt k_j``."""
    radius = abs(1.0 - dt * kj)
    return LoopCheck("leader loop", radius, _verdict(radius), dt)


def follower_loop(graph: Formation, law: LawMatrices, kp: float, kv: float, dt: float) -> LoopCheck:
    """The follower loop's check for ``graph`` under ``law`` at step ``dt``."""
    radius = follower_loop_radius(graph, law, kp, kv, dt)
    return LoopCheck(f"follower loop ({law.name} law)", radius, _verdict(radius), dt)


def loop_checks(
    graph: Formation, law: LawMatrices, kp: float, kv: float, kj: float, dt: float
) -> list[LoopCheck]:
    """Both loops' checks, leader loop first."""
    return [leader_loop(kj, dt), follower_loop(graph, law, kp, kv, dt)]
