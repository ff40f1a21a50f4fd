"""Spectral radii of the simulator's two discrete loops, from the law matrices.

Leader loop (explicit Euler, :func:`~formation_opt.control.dynamics.plant_step`): the position
error to a fixed target is multiplied by ``1 − h k_j`` every step.

Follower loop (semi-implicit Euler, leaders at rest): with ``B = M L_ff`` and the
followers' feedforward ``F_f`` (:class:`~formation_opt.control.dynamics.LawMatrices`), the
tracking error ``δp = p_f − p_f*``, its rate ``δv`` and last step's acceleration ``a⁻``
evolve as

.. math::

    a = F_f a^{-} − B (k_p δp + k_v δv), \\qquad
    δv^{+} = δv + h a, \\qquad δp^{+} = δp + h δv^{+}.

For the three laws ``F_f`` is a polynomial in ``B`` (``0`` for ``exact`` and
``no_feedforward``, ``I − B`` for ``delayed``), so in a Schur basis of ``B`` the loop is
block triangular and its eigenvalues are those of one 3×3 matrix per eigenvalue μ of
``B``; any other ``F_f`` gets the full ``3 N_f`` matrix.

A loop is *stable* when its spectral radius is below ``1 − MARGIN``, *undamped* within
``MARGIN`` of 1 (errors neither grow nor decay, e.g. ``k_v = 0``) and *unstable* beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def _mode_matrices(mu: np.ndarray, f: np.ndarray, kp: float, kv: float, h: float) -> np.ndarray:
    """``(len(mu), 3, 3)`` step matrices of the state (δp, δv, a⁻) per eigenvalue μ of B,
    with feedforward coefficient ``f`` (see the module docstring)."""
    m = np.empty((len(mu), 3, 3), dtype=complex)
    vel = 1.0 - h * kv * mu
    m[:, 0] = np.stack([1.0 - h * h * kp * mu, h * vel, h * h * f], axis=-1)
    m[:, 1] = np.stack([-h * kp * mu, vel, h * f], axis=-1)
    m[:, 2] = np.stack([-kp * mu, -kv * mu, f], axis=-1)
    return m


def follower_loop_radius(
    law: LawMatrices, l_ff: np.ndarray, kp: float, kv: float, h: float
) -> float:
    """Spectral radius of the follower loop's step matrix (module docstring).

    Parameters
    ----------
    law
        The follower law (its ``gain`` M and ``ff_followers`` F_f are used).
    l_ff
        L_ff ``(N_f, N_f)``.
    kp, kv
        Gains k_p (1/s²) and k_v (1/s).
    h
        Step (s).
    """
    nf = l_ff.shape[0]
    eye = np.eye(nf)
    b = law.gain @ l_ff
    ff = law.ff_followers
    if law.name == "exact":  # B = L_ff⁻¹ L_ff = I
        mu = np.ones(1, dtype=complex)
        f = np.zeros(1, dtype=complex)
    elif not ff.any():
        mu = np.linalg.eigvals(b).astype(complex)
        f = np.zeros_like(mu)
    elif np.allclose(ff, eye - b, atol=1e-12, rtol=0.0):
        mu = np.linalg.eigvals(b).astype(complex)
        f = 1.0 - mu
    else:  # a feedforward not of that form: the full 3 N_f step matrix
        top = np.hstack([eye - h * h * kp * b, h * (eye - h * kv * b), h * h * ff])
        mid = np.hstack([-h * kp * b, eye - h * kv * b, h * ff])
        low = np.hstack([-kp * b, -kv * b, ff])
        return float(np.abs(np.linalg.eigvals(np.vstack([top, mid, low]))).max())
    return float(np.abs(np.linalg.eigvals(_mode_matrices(mu, f, kp, kv, h))).max())


def follower_loop(graph: Formation, law: LawMatrices, kp: float, kv: float, dt: float) -> LoopCheck:
    """The follower loop's check for ``graph`` under ``law`` at step ``dt``."""
    radius = follower_loop_radius(law, graph.l_ff, kp, kv, dt)
    return LoopCheck(f"follower loop ({law.name} law)", radius, _verdict(radius), dt)


def loop_checks(
    graph: Formation, law: LawMatrices, kp: float, kv: float, kj: float, dt: float
) -> list[LoopCheck]:
    """Both loops' checks, leader loop first."""
    return [leader_loop(kj, dt), follower_loop(graph, law, kp, kv, dt)]
