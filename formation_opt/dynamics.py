"""Robot dynamics and their integration: single-integrator leaders, double-integrator
followers under one of three distributed laws (algorithm.md §2, §4).

Every law is written in one form, with the follower block of the signed Laplacian:

.. math::

    e = L_{ff} p_f + L_{fl} p_l, \\qquad \\dot e = L_{ff} v_f + L_{fl} v_l, \\qquad
    a_f = F_l a_l + F_f a_f^{-} - M (k_p e + k_v \\dot e)

=================  ===================  ================================  ==============
law                M                    feedforward F_l, F_f              note
=================  ===================  ================================  ==============
``exact``          L_ff⁻¹               −L_ff⁻¹ L_fl, 0                   loop solved
``delayed``        Λ⁻¹ (Λ = diag L_ff)  −Λ⁻¹ L_fl, −Λ⁻¹ (L_ff − Λ)        last step's a_f
``no_feedforward`` D                    0, 0                              D stabilising
=================  ===================  ================================  ==============

Integration at step h (the simulator's, and what :mod:`analysis` models):

- leaders: ``v_l[k] = −k_j (p_l[k] − p_l^tar[k])``, ``p_l[k+1] = p_l[k] + h v_l[k]``
  (explicit Euler); their measured acceleration is ``a_l[k] = (v_l[k] − v_l[k−1]) / h``
  (the leaders start at rest);
- followers: semi-implicit Euler, ``v_f[k+1] = v_f[k] + h a_f[k]``,
  ``p_f[k+1] = p_f[k] + h v_f[k+1]``. For ``exact`` the feedforward is applied as the
  velocity jump it is (``v⁺ = v_f + h F_l a_l``) before ``ė`` is evaluated, which makes
  the discrete error dynamics exactly ``δv[k+1] = (1 − h k_v) δv[k] − h k_p δp[k]``,
  ``δp[k+1] = δp[k] + h δv[k+1]`` whatever the leaders do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from formation_opt.formation import FormationGraph
from formation_opt.stabilize import d_for_step, gain_scaled_d, stabilising_d

LAWS = ("exact", "delayed", "no_feedforward")


@dataclass(frozen=True)
class FollowerLaw:
    """The matrices of one follower law (see the module docstring).

    Attributes
    ----------
    name
        ``"exact"``, ``"delayed"`` or ``"no_feedforward"``.
    gain
        M ``(N_f, N_f)``.
    ff_leaders
        F_l ``(N_f, N_l)``.
    ff_followers
        F_f ``(N_f, N_f)``.
    impulse
        Apply the feedforward as a velocity jump before the feedback (``exact``).
    d_gains
        Diagonal of D for ``no_feedforward`` (else ``None``).
    """

    name: str
    gain: np.ndarray
    ff_leaders: np.ndarray
    ff_followers: np.ndarray
    impulse: bool
    d_gains: np.ndarray | None = None


def make_follower_law(
    graph: FormationGraph,
    name: str,
    d_gains: np.ndarray | list | None = None,
    gains: tuple[float, float] | None = None,
    dt: float | None = None,
) -> FollowerLaw:
    """Build the matrices of follower law ``name`` for ``graph``.

    Parameters
    ----------
    graph
        The formation graph.
    name
        One of :data:`LAWS`.
    d_gains
        D for ``no_feedforward``; default :func:`~formation_opt.stabilize.stabilising_d`.
    gains
        ``(k_p, k_v)``: a constructed D is scaled up if these gains need it
        (:func:`~formation_opt.stabilize.gain_scaled_d`).
    dt
        Step h (s): with ``gains``, a constructed D is then chosen so the *discrete* loop
        is stable at this step (:func:`~formation_opt.stabilize.d_for_step`).
    """
    lff, lfl = graph.l_ff, graph.l_fl
    nf = graph.n_followers
    zeros = np.zeros((nf, nf))
    if name == "exact":
        inv = np.linalg.inv(lff)
        return FollowerLaw(name, inv, -inv @ lfl, zeros, True)
    if name == "delayed":
        lam_inv = np.diag(1.0 / np.diag(lff))
        return FollowerLaw(
            name, lam_inv, -lam_inv @ lfl, -lam_inv @ (lff - np.diag(np.diag(lff))), False
        )
    if name == "no_feedforward":
        if d_gains is not None:
            d = np.asarray(d_gains, dtype=float)
        else:
            d = stabilising_d(lff)
            if gains is not None:
                d = gain_scaled_d(d, lff, *gains)
                if dt is not None:
                    d = d_for_step(d, lff, *gains, dt).d
        return FollowerLaw(name, np.diag(d), np.zeros_like(lfl), zeros, False, d)
    raise ValueError(f"follower law must be one of {LAWS}, got {name!r}")


@numba.njit(cache=True, fastmath=False)
def plant_step(
    p: np.ndarray,
    v: np.ndarray,
    a_prev: np.ndarray,
    targets: np.ndarray,
    n_leaders: int,
    lff: np.ndarray,
    lfl: np.ndarray,
    gain: np.ndarray,
    ff_l: np.ndarray,
    ff_f: np.ndarray,
    impulse: bool,
    kp: float,
    kv: float,
    kj: float,
    h: float,
) -> None:
    """Advance all robots one step in place (integration: module docstring).

    Parameters
    ----------
    p, v
        ``(N, 2)`` positions (m) and velocities (m/s), updated in place; on entry the
        leader rows of ``v`` hold last step's leader velocity, on exit this step's.
    a_prev
        ``(N, 2)`` last step's accelerations (m/s²; leader rows measured, follower rows
        applied), overwritten with this step's.
    targets
        ``(N_l, 2)`` leader targets p_l^tar (m).
    n_leaders
        N_l.
    lff, lfl
        Blocks L_ff ``(N_f, N_f)`` and L_fl ``(N_f, N_l)`` of the signed Laplacian.
    gain, ff_l, ff_f, impulse
        The law's M, F_l, F_f and impulse flag (:class:`FollowerLaw`).
    kp, kv, kj
        Gains k_p (1/s²), k_v (1/s), k_j (1/s).
    h
        Step (s).
    """
    n = p.shape[0]
    nf = n - n_leaders
    vl = np.empty((n_leaders, 2))
    al = np.empty((n_leaders, 2))
    for j in range(n_leaders):
        for d in range(2):
            vl[j, d] = -kj * (p[j, d] - targets[j, d])
            al[j, d] = (vl[j, d] - v[j, d]) / h
    ff = np.zeros((nf, 2))
    for i in range(nf):
        for d in range(2):
            acc = 0.0
            for j in range(n_leaders):
                acc += ff_l[i, j] * al[j, d]
            for j in range(nf):
                acc += ff_f[i, j] * a_prev[n_leaders + j, d]
            ff[i, d] = acc
    vplus = np.empty((nf, 2))
    for i in range(nf):
        for d in range(2):
            vplus[i, d] = v[n_leaders + i, d] + (h * ff[i, d] if impulse else 0.0)
    err = np.zeros((nf, 2))
    for i in range(nf):
        for d in range(2):
            e = 0.0
            de = 0.0
            for j in range(nf):
                e += lff[i, j] * p[n_leaders + j, d]
                de += lff[i, j] * vplus[j, d]
            for j in range(n_leaders):
                e += lfl[i, j] * p[j, d]
                de += lfl[i, j] * vl[j, d]
            err[i, d] = kp * e + kv * de
    for i in range(nf):
        for d in range(2):
            fb = 0.0
            for j in range(nf):
                fb -= gain[i, j] * err[j, d]
            a = ff[i, d] + fb
            a_prev[n_leaders + i, d] = a
            v[n_leaders + i, d] += h * a
            p[n_leaders + i, d] += h * v[n_leaders + i, d]
    for j in range(n_leaders):
        for d in range(2):
            a_prev[j, d] = al[j, d]
            v[j, d] = vl[j, d]
            p[j, d] += h * vl[j, d]


@numba.njit(cache=True)
def formation_error(p: np.ndarray, n_leaders: int, target_map: np.ndarray) -> float:
    """Mean over followers of ‖p_f,i − (G p_l)_i‖ (m)."""
    nf = p.shape[0] - n_leaders
    total = 0.0
    for i in range(nf):
        ex = p[n_leaders + i, 0]
        ey = p[n_leaders + i, 1]
        for j in range(n_leaders):
            ex -= target_map[i, j] * p[j, 0]
            ey -= target_map[i, j] * p[j, 1]
        total += np.sqrt(ex * ex + ey * ey)
    return total / nf


@numba.njit(cache=True)
def min_clearance(
    p: np.ndarray, centres: np.ndarray, radii: np.ndarray, robot_radius: float
) -> float:
    """min over robots and obstacles of ‖p_i − c_o‖ − R_o − robot_radius (m); inf if none."""
    best = np.inf
    for i in range(p.shape[0]):
        for o in range(centres.shape[0]):
            dx = p[i, 0] - centres[o, 0]
            dy = p[i, 1] - centres[o, 1]
            c = np.sqrt(dx * dx + dy * dy) - radii[o] - robot_radius
            if c < best:
                best = c
    return best


@numba.njit(cache=True)
def min_robot_gap(p: np.ndarray, robot_radius: float) -> float:
    """min over pairs i < j of ‖p_i − p_j‖ − 2·robot_radius (m)."""
    best = np.inf
    for i in range(p.shape[0]):
        for j in range(i + 1, p.shape[0]):
            dx = p[i, 0] - p[j, 0]
            dy = p[i, 1] - p[j, 1]
            g = np.sqrt(dx * dx + dy * dy) - 2.0 * robot_radius
            if g < best:
                best = g
    return best


# -- closed-form step limits (also the stability report's cross-checks) ---------------
def exact_law_dt_limit(kp: float, kv: float) -> float | None:
    """Largest stable step (s) of the exact law under semi-implicit Euler: the Jury
    conditions of ``z² − (2 − h k_v − h² k_p) z + (1 − h k_v)`` are ``h k_v < 2`` and
    ``h² k_p + 2 h k_v < 4``. None when k_p ≤ 0 or k_v ≤ 0 (unstable at every step)."""
    if kp <= 0 or kv <= 0:
        return None
    return min(2.0 / kv, (-kv + math.sqrt(kv * kv + 4.0 * kp)) / kp)


def leader_dt_limit(kj: float) -> float | None:
    """Largest stable explicit-Euler step (s) of the leader loop, ``2 / k_j``."""
    return 2.0 / kj if kj > 0 else None


def step_warnings(kp: float, kv: float, kj: float, dt: float, law: str) -> list[str]:
    """Warnings when ``dt`` is beyond a closed-form stable step: the leader loop always,
    the follower loop for the ``exact`` law (the others: ``formation-opt stability``)."""
    out = []
    lim = leader_dt_limit(kj)
    if lim is None or dt >= lim:
        out.append(
            f"control.dt = {dt:g} s is not below the leader loop's stable step 2/k_j = "
            f"{'none' if lim is None else f'{lim:g} s'}: the leaders will diverge"
        )
    lim = exact_law_dt_limit(kp, kv)
    if law == "exact" and (lim is None or dt >= lim):
        out.append(
            f"control.dt = {dt:g} s is not below the exact follower law's stable step "
            f"{'(none: k_p, k_v must be > 0)' if lim is None else f'{lim:.4g} s'}: the "
            "formation error will grow"
        )
    return out
