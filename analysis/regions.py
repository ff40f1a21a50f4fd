"""Stability and damping over grids of gains (k_p, k_v) and of the time step dt.

Each grid is one batched eigenvalue call: over the modal blocks of
:mod:`analysis.modes` (a few 2 × 2 or 3 × 3 blocks however many followers), or, for a
loop that does not reduce, over ``A0 + k_p A_p + k_v A_v`` (the follower error loop's A
is affine in (k_p, k_v) for a fixed dt, :mod:`analysis.models`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.models import check_dt, error_loop_matrices, leader_loop_matrices
from analysis.modes import loop_modes
from analysis.stability import follower_spec
from formation_opt.control.dynamics import FollowerLaw
from formation_opt.control.stabilize import STABILITY_TOL
from formation_opt.core.formation import Formation


@dataclass(frozen=True)
class GainRegion:
    """A (k_p, k_v) grid of one follower loop.

    Attributes
    ----------
    kp, kv
        ``(n_p,)``, ``(n_v,)`` grid axes (1/s², 1/s).
    measure
        ``(n_v, n_p)`` max Re(pole) (continuous, 1/s) or spectral radius (discrete).
    stable
        ``(n_v, n_p)`` bool.
    min_damping
        ``(n_v, n_p)`` smallest damping ratio of the poles (NaN where unstable).
    dt
        None (continuous) or the step (s).
    """

    kp: np.ndarray
    kv: np.ndarray
    measure: np.ndarray
    stable: np.ndarray
    min_damping: np.ndarray
    dt: float | None

    @property
    def stable_fraction(self) -> float:
        """Fraction of the grid that is stable."""
        return float(self.stable.mean())


def _damping(ev: np.ndarray, dt: float | None) -> np.ndarray:
    """Min damping ratio over the last axis of eigenvalues ``ev`` (z = 0 counts as 1)."""
    with np.errstate(all="ignore"):
        s = ev if dt is None else np.log(ev.astype(complex)) / dt
        zeta = -s.real / np.abs(s)
    zeta = np.where(np.isfinite(zeta), zeta, 1.0)
    return zeta.min(axis=-1)


def gain_region(
    graph: Formation,
    law: FollowerLaw,
    kp: np.ndarray,
    kv: np.ndarray,
    dt: float | None = None,
) -> GainRegion:
    """Stability and damping of the follower error loop over the grid ``kp × kv``.

    Parameters
    ----------
    graph, law
        The formation graph and the follower law.
    kp, kv
        Grid axes (1/s², 1/s); any finite values (negative ones are simply unstable).
    dt
        None for continuous time, else the step (s).
    """
    dt = check_dt(dt)
    kp, kv = np.asarray(kp, float), np.asarray(kv, float)
    modes = loop_modes(graph, law)
    if modes is not None:  # (n_v, n_p, q, s) eigenvalues, flattened to (n_v, n_p, q·s)
        ev = np.linalg.eigvals(modes.a(kp[None, :, None], kv[:, None, None], dt))
        ev = ev.reshape(len(kv), len(kp), -1)
    else:
        a0 = error_loop_matrices(graph, law, 0.0, 0.0, dt).a
        ap = error_loop_matrices(graph, law, 1.0, 0.0, dt).a - a0
        av = error_loop_matrices(graph, law, 0.0, 1.0, dt).a - a0
        ev = np.linalg.eigvals(a0 + kp[None, :, None, None] * ap + kv[:, None, None, None] * av)
    if dt is None:
        measure = ev.real.max(axis=-1)
        stable = measure < -STABILITY_TOL
    else:
        measure = np.abs(ev).max(axis=-1)
        stable = measure < 1.0 - STABILITY_TOL
    zeta = np.where(stable, _damping(ev, dt), np.nan)
    return GainRegion(kp, kv, measure, stable, zeta, dt)


def dt_sweep(
    graph: Formation,
    laws: dict[str, FollowerLaw],
    kp: float,
    kv: float,
    kj: float,
    dt: np.ndarray,
) -> dict[str, np.ndarray]:
    """Spectral radius of each discrete loop over the steps ``dt`` (s).

    Returns ``{loop name: (len(dt),) spectral radius}``, including ``"leader"``.
    """
    out: dict[str, np.ndarray] = {}
    for name, law in laws.items():
        out[name] = follower_spec(name, graph, law, kp, kv).measures(np.asarray(dt, float))
    out["leader"] = np.array(
        [np.abs(np.linalg.eigvals(leader_loop_matrices(graph.n_leaders, kj, h).a)).max()
         for h in dt]
    )  # fmt: skip
    return out


def default_gain_axes(kp: float, kv: float, points: int = 61) -> tuple[np.ndarray, np.ndarray]:
    """Grid axes that contain the scenario's gains with room around them (including
    slightly negative values, so the k_p = 0 and k_v = 0 boundaries show)."""
    top_p = max(2.0, 2.5 * abs(kp))
    top_v = max(6.0, 2.5 * abs(kv))
    lo_p = min(-0.1 * top_p, 1.2 * kp) if kp < 0 else -0.05 * top_p
    lo_v = min(-0.1 * top_v, 1.2 * kv) if kv < 0 else -0.05 * top_v
    return np.linspace(lo_p, top_p, points), np.linspace(lo_v, top_v, points)


def default_dt_axis(dt: float, points: int = 300) -> np.ndarray:
    """Log-spaced steps (s) from well below to well above ``dt``."""
    return np.geomspace(min(1e-3, dt / 10), max(2.0, 10 * dt) if math.isfinite(dt) else 2.0,
                        points)  # fmt: skip
