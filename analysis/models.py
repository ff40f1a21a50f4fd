"""State-space models of the closed loops, built from a scenario (not hand-typed).

All models are for one coordinate (x and y are identical and decoupled). Notation of
:mod:`formation_opt.dynamics`: the follower law is
``a_f = F_l a_l + F_f a_f⁻ − M (k_p e + k_v ė)``, ``e = L_ff δp``, with the target map
``G = −L_ff⁻¹ L_fl`` and the formation (tracking) error ``δp = p_f − G p_l`` (m).

Follower error loop
-------------------
Inputs: the leaders' accelerations ``a_l`` (m/s², ``N_l``) and an acceleration
disturbance ``w`` added to every follower's acceleration (m/s², ``N_f``; it is there so
the loop has a step response even when ``a_l`` does not reach the error). Output: ``δp``
(m, ``N_f``).

*Continuous* (states ``δp, δv = δṗ``), with the neighbour-acceleration loop solved,
``K = (I − F_f)⁻¹ M L_ff``:

.. math::

    \\dot{δp} = δv, \\qquad
    \\dot{δv} = −K (k_p δp + k_v δv) + ((I − F_f)⁻¹ F_l − G) a_l + w

For ``exact`` and ``delayed`` ``K = I`` and the ``a_l`` term vanishes; for
``no_feedforward`` ``K = D L_ff`` and the ``a_l`` term is ``−G a_l``. ``delayed`` is
inherently discrete-time: its continuous model is the limit dt → 0 of its slow modes.

*Discrete*, at step h, exactly as :func:`~formation_opt.dynamics.plant_step`: with
``δv[k] = v_f[k] − G v_l[k−1]`` (the simulator's velocity array holds last step's
leader velocity), ``a_l[k] = (v_l[k] − v_l[k−1]) / h`` and ``ι = 1`` for the exact
law's velocity-jump feedforward (else 0),

.. math::

    ė[k] &= L_ff (δv[k] + h (ι F_l − G) a_l[k]) \\\\
    a[k] &= F_l a_l[k] + F_f a[k−1] − M (k_p L_ff δp[k] + k_v ė[k]) \\\\
    δv[k+1] &= δv[k] + h (a[k] + w[k] − G a_l[k]), \\qquad δp[k+1] = δp[k] + h δv[k+1]

(states ``δp, δv`` and, for ``delayed``, ``a⁻ = a[k−1]``).

Leader tracking loop
--------------------
``ṗ_l = −k_j (p_l − p_l^tar)``; discrete ``p_l[k+1] = (1 − h k_j) p_l[k] + h k_j
p_l^tar[k]`` (explicit Euler). Input ``p_l^tar`` (m), output ``p_l`` (m).

Whole plant
-----------
:func:`plant_step_matrices` is the one-step map of every array ``plant_step`` touches
(``p``, ``v``, ``a`` for all N robots), assembled from the same law matrices; the test
suite checks it against ``plant_step`` on random states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from formation_opt.dynamics import FollowerLaw, make_follower_law
from formation_opt.formation import FormationGraph

#: Names of the follower loops analysed, and the law each uses.
FOLLOWER_LOOPS = {
    "follower_exact": "exact",
    "follower_delayed": "delayed",
    "follower_no_feedforward_without_D": "no_feedforward",
    "follower_no_feedforward_with_D": "no_feedforward",
}


def check_dt(dt: float | None) -> float | None:
    """Return ``dt`` (s) if it is None (continuous time) or finite and positive.

    Raises
    ------
    ValueError
        ``"dt must be a finite time step > 0 s"``.
    """
    if dt is None:
        return None
    if not isinstance(dt, int | float | np.floating) or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite time step > 0 s, got {dt!r}")
    return float(dt)


def check_gain(name: str, value: float) -> float:
    """Return ``value`` if finite (negative gains are allowed: they are analysed and
    reported unstable), else raise ValueError naming the gain."""
    if not isinstance(value, int | float | np.floating) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def follower_law(graph: FormationGraph, law: str, d_gains=None) -> FollowerLaw:
    """The simulator's :class:`~formation_opt.dynamics.FollowerLaw` for ``law``.

    ``law`` may also be ``"no_feedforward_without_D"`` (D = I).
    """
    if law == "no_feedforward_without_D":
        return make_follower_law(graph, "no_feedforward", np.ones(graph.n_followers))
    return make_follower_law(graph, law, d_gains)


@dataclass(frozen=True)
class LoopMatrices:
    """``A, B, C, D`` of a loop with its signal names (see module docstring)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    dt: float | None

    def to_ss(self, name: str) -> control.StateSpace:
        """As a labelled python-control system (``dt=0`` for continuous time)."""
        return control.ss(
            self.a, self.b, self.c, self.d, 0 if self.dt is None else self.dt,
            states=self.states, inputs=self.inputs, outputs=self.outputs, name=name,
        )  # fmt: skip


def error_loop_matrices(
    graph: FormationGraph, law: FollowerLaw, kp: float, kv: float, dt: float | None = None
) -> LoopMatrices:
    """Matrices of the follower error loop (module docstring), one coordinate.

    Parameters
    ----------
    graph
        The formation graph (gives L_ff and G).
    law
        The follower law's matrices (:func:`follower_law`).
    kp, kv
        Follower gains k_p (1/s²), k_v (1/s).
    dt
        None for continuous time, else the integration step h (s).
    """
    kp, kv = check_gain("kp", kp), check_gain("kv", kv)
    h = check_dt(dt)
    nl, nf = graph.n_leaders, graph.n_followers
    lff, g = graph.l_ff, graph.target_map
    eye, zero = np.eye(nf), np.zeros((nf, nf))
    m, fl, ff = law.gain, law.ff_leaders, law.ff_followers
    ids = range(nl, nl + nf)
    inputs = [f"a_l[{j}]" for j in range(nl)] + [f"w[{i}]" for i in ids]
    outputs = [f"dp[{i}]" for i in ids]
    states = [f"dp[{i}]" for i in ids] + [f"dv[{i}]" for i in ids]
    if h is None:
        solve = np.linalg.inv(eye - ff)
        k = solve @ m @ lff
        b_al = solve @ fl - g
        b_al[np.abs(b_al) < 1e-12 * max(1.0, np.abs(g).max())] = 0.0
        a = np.block([[zero, eye], [-kp * k, -kv * k]])
        b = np.block([[np.zeros((nf, nl)), zero], [b_al, eye]])
    else:
        ml = m @ lff
        iota = 1.0 if law.impulse else 0.0
        # a[k] = Kp dp + Kv dv + Kl a_l + Kf a_prev
        kp_m, kv_m = -kp * ml, -kv * ml
        kl = fl - h * kv * ml @ (iota * fl - g)
        delayed = bool(np.any(ff != 0))
        # dv+ = dv + h (a + w - G a_l)
        dv_dp, dv_dv, dv_al, dv_w = h * kp_m, eye + h * kv_m, h * (kl - g), h * eye
        dv_al[np.abs(dv_al) < 1e-12 * h * max(1.0, np.abs(g).max())] = 0.0
        rows_dv = [dv_dp, dv_dv]
        rows_dp = [eye + h * dv_dp, h * dv_dv]
        if delayed:
            rows_dv.append(h * ff)
            rows_dp.append(h * h * ff)
            rows_a = [kp_m, kv_m, ff]
            states += [f"a_prev[{i}]" for i in ids]
        a = np.vstack([np.hstack(rows_dp), np.hstack(rows_dv)])
        b = np.vstack([np.hstack([h * dv_al, h * dv_w]), np.hstack([dv_al, dv_w])])
        if delayed:
            a = np.vstack([a, np.hstack(rows_a)])
            b = np.vstack([b, np.hstack([kl, zero])])
    n = a.shape[0]
    c = np.zeros((nf, n))
    c[:, :nf] = eye
    return LoopMatrices(a, b, c, np.zeros((nf, nl + nf)), states, inputs, outputs, h)


def error_loop(
    graph: FormationGraph,
    law: FollowerLaw,
    kp: float,
    kv: float,
    dt: float | None = None,
    name: str = "follower",
) -> control.StateSpace:
    """The follower error loop as a python-control system (see
    :func:`error_loop_matrices`)."""
    return error_loop_matrices(graph, law, kp, kv, dt).to_ss(name)


def leader_loop_matrices(n_leaders: int, kj: float, dt: float | None = None) -> LoopMatrices:
    """Matrices of the leader tracking loop, one coordinate: ``N_l`` decoupled single
    integrators under ``ṗ = −k_j (p − p^tar)`` (k_j in 1/s), explicit Euler at ``dt``."""
    kj = check_gain("kj", kj)
    h = check_dt(dt)
    eye = np.eye(n_leaders)
    if h is None:
        a, b = -kj * eye, kj * eye
    else:
        a, b = (1.0 - h * kj) * eye, h * kj * eye
    names = [f"p_l[{j}]" for j in range(n_leaders)]
    return LoopMatrices(
        a, b, eye.copy(), np.zeros_like(eye), names,
        [f"p_tar[{j}]" for j in range(n_leaders)], names, h,
    )  # fmt: skip


def leader_loop(n_leaders: int, kj: float, dt: float | None = None) -> control.StateSpace:
    """The leader tracking loop as a python-control system."""
    return leader_loop_matrices(n_leaders, kj, dt).to_ss("leader")


def plant_step_matrices(
    graph: FormationGraph, law: FollowerLaw, kp: float, kv: float, kj: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-step map of :func:`~formation_opt.dynamics.plant_step`, one coordinate.

    State ``z = [p (N), v (N), a (N)]`` as the simulator stores them (leader rows of
    ``v``: last step's leader velocity; of ``a``: last measured leader acceleration),
    input ``p_l^tar (N_l)``: ``z[k+1] = A z[k] + B p_l^tar[k]``.

    Each intermediate quantity of ``plant_step`` is a row block acting on
    ``[z; p_l^tar]``, composed in the same order as the simulator computes it.
    """
    h = check_dt(dt)
    if h is None:
        raise ValueError("plant_step_matrices needs a time step dt > 0 s")
    n, nl = graph.n_robots, graph.n_leaders
    cols = 3 * n + nl
    sel = np.eye(cols)
    p_l, p_f = sel[:nl], sel[nl:n]
    v_l, v_f = sel[n : n + nl], sel[n + nl : 2 * n]
    a_f = sel[2 * n + nl : 3 * n]
    tar = sel[3 * n :]
    vl = -kj * (p_l - tar)
    al = (vl - v_l) / h
    ff = law.ff_leaders @ al + law.ff_followers @ a_f
    vplus = v_f + (h * ff if law.impulse else 0.0)
    e = graph.l_ff @ p_f + graph.l_fl @ p_l
    de = graph.l_ff @ vplus + graph.l_fl @ vl
    acc = ff - law.gain @ (kp * e + kv * de)
    v_f_new = v_f + h * acc
    p_f_new = p_f + h * v_f_new
    p_l_new = p_l + h * vl
    full = np.vstack([p_l_new, p_f_new, vl, v_f_new, al, acc])
    return full[:, : 3 * n], full[:, 3 * n :]
