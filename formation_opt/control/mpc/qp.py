"""The fixed-structure QP of one controller step.

Decision variables, per horizon step k = 0..H−1 (k = 0 is the command applied now):
``θ_k`` (rad), one scale ``s_k`` (uniform) or ``a_k, b_k`` (= s_par, s_perp, the
formation's own axes; ``affine.scaling = "nonuniform"``), and the centroid shift
``α_k, β_k`` (m) along / across the path. The QP is written in offsets Δz = z − z̄
from the linearisation point z̄ (the previous solution; the applied command at k = 0),
so every row is of order one: in absolute world coordinates OSQP's tolerances showed
up as centimetre violations.

.. math::

    \\min_{Δz}\\; \\tfrac12 Δz^T P Δz + q^T Δz \\quad \\text{s.t.}\\quad l ≤ A Δz ≤ u

Rows of A, in order:

1. bounds of every variable: s_min ≤ s ≤ s_max; |α|, |β| ≤ tube (or the step's
   ``StepState.shift_bound``); θ_k within
   ``theta_trust`` of θ̄_k; at k = 0 also the rate windows |θ_0 − θ_applied| ≤ φ θ̇_max dt,
   |s_0 − s_applied| ≤ φ ṡ_max dt and |α_0 − α_applied|, |β_0 − β_applied| ≤ φ v_shift dt
   (φ ∈ [0, 1]: the lag governor's throttle, ``StepState.throttle``);
2. rotation rate |θ_{k+1} − θ_k| ≤ θ̇_max h;
3. scale rate |s_{k+1} − s_k| ≤ ṡ_max h, per scale;
3b. shift rate |α_{k+1} − α_k|, |β_{k+1} − β_k| ≤ v_shift h;
4. clearance, every robot × its ``obstacle_slots`` nearest candidate obstacles
   (circles, moving circles at their predicted positions, convex polygons) × step
   (:mod:`~formation_opt.control.mpc.model`); at k = 0 tightened by a bound on the
   linearisation error that is proportional to |Δθ_0| (two rows, ±Δθ_0; the second
   copy of step 0's rows comes last, after the envelope rows), so the exact targets of
   an accepted point keep ``robot_radius + margin + lag_allowance`` and staying put is
   never made infeasible by the tightening;
5. optional envelope rule, centroid clearance ≥ s·k_dmax, per scale × slot × step.

Soft predictions: the clearance (and envelope) rows of the predicted steps k ≥ 1 carry
a slack e_k ≥ 0 (one per step, shared by its rows) with the exact penalty
``w_soft · e_k + w_soft·SOFT_QUADRATIC·e_k²``; step 0's rows, the command actually applied,
stay hard (and are verified exactly on the returned point). A prediction linearised far
from where the formation will be (tangent half-planes of circles the rear robots have not
reached yet) can be infeasible although the true problem is not; hard predictions made
the whole QP infeasible, and the formation stopped at the corridor exit. The linear
penalty slows OSQP (ADMM) down by two orders of magnitude, so the controller first solves
with the slack pinned to zero (``StepState.soft = False``) and frees it only when that
fails. With ``StepState.hard_moving`` the rows against moving circles keep no slack
(the slack's coefficient in them is zero) while those against static obstacles stay
soft.

Empty obstacle slots keep their place with zero coefficients and ``l = −inf``: the
sparsity pattern never changes, so one OSQP object serves the whole run.

Cost (weights are ``affine.w_*``): Σ_k w_heading (θ_k − θ_ref,k)² + w_scale Σ (s − s_ref,k)²
+ w_shift (α² + β²) + w_dtheta (θ_k − θ_{k−1})² + w_dscale Σ (s_k − s_{k−1})²
+ w_dshift ((α_k − α_{k−1})² + (β_k − β_{k−1})²), with θ_{−1}, s_{−1}, α_{−1}, β_{−1}
the applied command (α_{−1}, β_{−1}: ``StepState.shift_prev`` if given). s_ref,k is ``StepState.scale_ref`` (1 unless given). The Hessian P is constant for a run;
only q, A's values, l and u change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from formation_opt.control.mpc.model import RowModel, clearance_coefficients, clearance_rows
from formation_opt.control.mpc.qp_bounds import box_and_rate_bounds
from formation_opt.core.settings import MpcSettings

#: Quadratic weight of the slack relative to its linear penalty (1/m).
SOFT_QUADRATIC = 0.01
#: Extra clearance (m) the QP rows demand beyond robot_radius + margin, so that solver
#: tolerance never eats into the margin.
QP_BACKOFF = 1e-3

_NO_VERTICES = np.zeros((0, 2))
_NO_START = np.zeros(1, dtype=np.int64)
_NO_IDS = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class QpDerived:
    """The quantities of a run's QP that are not settings themselves: derived from the
    formation (the settings are read under their own names,
    :class:`~formation_opt.core.settings.MpcSettings`)."""

    n_robots: int
    """Number of robots N."""
    need: float
    """Clearance every target must keep from an obstacle edge, centre to edge (m)."""
    k_dmax: float
    """Envelope gain of the centroid clearance rule (m per unit scale)."""

    @classmethod
    def of(
        cls, settings: MpcSettings, n_robots: int, robot_radius: float, k_dmax: float
    ) -> QpDerived:
        """The derived quantities: ``need = robot_radius + margin + lag_allowance`` (m),
        for ``n_robots`` robots of ``robot_radius`` (m) and the envelope gain ``k_dmax``
        (m)."""
        need = robot_radius + settings.margin + settings.lag_allowance
        return cls(n_robots=n_robots, need=need, k_dmax=k_dmax)


@dataclass
class StepState:
    """What one step's QP depends on.

    Attributes
    ----------
    lin
        ``(H, nvk)`` linearisation point z̄ (absolute values; row 0 = applied command).
    preview, tangents
        ``(H, 2)`` path points P_k (m) and unit tangents t_k.
    theta_ref
        ``(H,)`` heading references (rad, unwrapped).
    applied
        ``(nvk,)`` the command applied at the previous step (θ, scale(s), α, β in the
        frame of step 0).
    centres, radii
        Candidate circles ``(M, 2)``, ``(M,)`` (m; centres at the time the obstacle
        data refer to, moving circles' radii inflated).
    first_rate
        Whether the k = 0 rate windows apply (False only for a free initial solve).
    short
        Only step 0's clearance / envelope rows are active (fallback).
    """

    lin: np.ndarray
    preview: np.ndarray
    tangents: np.ndarray
    theta_ref: np.ndarray
    applied: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    first_rate: bool = True
    short: bool = False
    scale_ref: np.ndarray | None = None
    """``(H, n_scale)`` scale references of the cost (default 1): the formation's
    look-ahead scale profile along the path
    (:func:`~formation_opt.control.mpc.geometry.scale_reference`)."""
    soft: bool = True
    """The predicted steps' clearance rows are soft (slack free); False pins the slack
    to zero (hard predictions: the controller's first attempt, fast for OSQP)."""
    throttle: float = 1.0
    """φ ∈ [0, 1]: scales step 0's rate windows (the lag governor of the controller)."""
    velocities: np.ndarray | None = None
    """``(M, 2)`` velocities of the candidate circles (m/s); None: all static."""
    ahead: np.ndarray | None = None
    """``(H,)`` time of every step after the time the circle centres refer to (s)."""
    poly_vertices: np.ndarray | None = None
    """Packed convex polygons (m), as in :class:`~formation_opt.geometry.obstacles.Obstacles`
    (with ``poly_start``); None: none."""
    poly_start: np.ndarray | None = None
    poly_ids: np.ndarray | None = None
    """``(Q,)`` candidate polygons (indices into the pack); None: none."""
    shift_bound: np.ndarray | None = None
    """``(2,)`` bounds of |α| and |β| at every step (m); None: ``tube``."""
    home: np.ndarray | None = None
    """``(2,)`` the path point the controller measures its shift from (m); None: the
    preview's step 0 (the QP itself does not use it)."""
    shift_prev: np.ndarray | None = None
    """``(2,)`` α_{−1}, β_{−1} of the cost's shift-change term (m, frame of step 0);
    None: the applied command's (``applied[-2:]``, about which step 0's rate window
    lies in any case)."""
    hard_moving: bool = False
    """The predicted steps' rows against moving circles stay hard (no slack) even when
    ``soft``: the formation only goes on along the path if no moving circle is predicted
    to come too near over the horizon."""


@dataclass
class QpData:
    """One step's QP in offsets: ``min ½ΔᵀPΔ + qᵀΔ, l ≤ AΔ ≤ u``.

    ``a_coo`` holds A's values in the layout's COO order, ``a_csc`` the same values in
    CSC order (OSQP's ``Ax``).
    """

    q: np.ndarray
    a_coo: np.ndarray
    a_csc: np.ndarray
    l: np.ndarray  # noqa: E741 (the QP literature name of the lower bounds)
    u: np.ndarray
    z_lin: np.ndarray
    """Flattened linearisation point: the solution is ``z_lin + Δ``."""


class QpLayout:
    """Fixed sparsity, cost and row bookkeeping of the QP for one run.

    Parameters
    ----------
    settings
        The controller settings (horizon, rates, bounds, weights, slots, scaling).
    derived
        The run's derived quantities (robots, clearance, envelope gain).
    offsets
        ``(N, 2)`` nominal offsets of all robots from the leader centroid (m).
    rows
        The clearance-row model (:func:`~formation_opt.control.mpc.row_models.row_model`).
    """

    def __init__(
        self,
        settings: MpcSettings,
        derived: QpDerived,
        offsets: np.ndarray,
        rows: RowModel = clearance_rows,
    ) -> None:
        self.settings = settings
        self.derived = derived
        self.rows = rows
        cfg = settings
        self.offsets = np.ascontiguousarray(offsets, dtype=float)
        h = cfg.horizon
        self.n_scale = 2 if cfg.scaling == "nonuniform" else 1
        self.nvk = 3 + self.n_scale
        self.n_z = h * self.nvk
        self.n_soft = h - 1
        self.n_var = self.n_z + self.n_soft
        self.i_soft = self.n_z + np.arange(self.n_soft)
        base = np.arange(h) * self.nvk
        self.i_theta = base
        self.i_scale = [base + 1 + j for j in range(self.n_scale)]
        self.i_alpha = base + self.nvk - 2
        self.i_beta = base + self.nvk - 1
        # the linearisation error of step 0's targets per robot, per unit |Δθ_0| (m/rad;
        # × φ with the throttle): |x(z̄+Δ) − x̄ − JΔ| ≤ ‖r_i‖ (0.51 s_max Δθ² + |Δθ| |Δs|)
        # ≤ ‖r_i‖ (0.51 s_max w_θ + w_s) |Δθ| within the windows w
        dth = cfg.theta_rate_max * cfg.control_period
        ds = cfg.s_rate_max * cfg.control_period
        rn = np.linalg.norm(self.offsets, axis=1)
        self.lin_err0 = rn * (0.51 * cfg.s_max * dth + ds)
        # step 0's full rate windows (θ, scales, α, β) and the rate limits per horizon step
        self.window = np.r_[
            dth, np.full(self.n_scale, ds), np.full(2, cfg.shift_rate_max * cfg.control_period)
        ]
        self.rate_lim = (
            cfg.horizon_dt
            * np.r_[
                cfg.theta_rate_max,
                np.full(self.n_scale, cfg.s_rate_max),
                np.full(2, cfg.shift_rate_max),
            ]
        )
        self._tube2 = np.full(2, cfg.tube)
        self._build_pattern()
        self._build_cost()

    # -- structure -----------------------------------------------------------------
    def _build_pattern(self) -> None:
        cfg, h, sl = self.settings, self.settings.horizon, self.settings.obstacle_slots
        n = self.derived.n_robots
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        r0 = 0

        def add(r: np.ndarray, c: np.ndarray) -> None:
            rows.append(np.asarray(r).ravel())
            cols.append(np.asarray(c).ravel())

        add(np.arange(self.n_var), np.arange(self.n_var))
        r0 = self.n_var
        k1 = np.arange(1, h)
        for ivar in [self.i_theta, *self.i_scale, self.i_alpha, self.i_beta]:
            rr = r0 + np.arange(h - 1)
            add(np.repeat(rr, 2), np.column_stack([ivar[k1], ivar[k1 - 1]]))
            r0 += h - 1
        self.rate_values = np.tile([1.0, -1.0], (3 + self.n_scale) * (h - 1))
        # clearance rows: (k, i, slot) row-major, columns θ, scales, α, β of step k
        self.r_clear = r0
        n_clear = h * n * sl
        kk = np.repeat(np.arange(h), n * sl)
        ccols = np.column_stack(
            [
                self.i_theta[kk],
                *[isc[kk] for isc in self.i_scale],
                self.i_alpha[kk],
                self.i_beta[kk],
            ]
        )
        add(np.repeat(r0 + np.arange(n_clear), self.nvk), ccols)
        soft_rows = [r0 + np.flatnonzero(kk > 0)]
        soft_cols = [self.i_soft[kk[kk > 0] - 1]]
        r0 += n_clear
        self.n_clear = n_clear
        # envelope rows: (k, slot, scale) row-major, columns α, β, scale
        self.r_env = r0
        self.n_env = h * sl * self.n_scale if cfg.envelope else 0
        if self.n_env:
            ke = np.repeat(np.arange(h), sl * self.n_scale)
            je = np.tile(np.arange(self.n_scale), h * sl)
            scol = np.array(self.i_scale)[je, ke]
            ecols = np.column_stack([self.i_alpha[ke], self.i_beta[ke], scol])
            add(np.repeat(r0 + np.arange(self.n_env), 3), ecols)
            soft_rows.append(r0 + np.flatnonzero(ke > 0))
            soft_cols.append(self.i_soft[ke[ke > 0] - 1])
            r0 += self.n_env
        # step 0's clearance rows once more: the two rows carry ∓c|Δθ_0| (see build)
        self.n_mirror = n * sl
        add(np.repeat(r0 + np.arange(self.n_mirror), self.nvk), ccols[: self.n_mirror])
        r0 += self.n_mirror
        # slack of the predicted steps (k ≥ 1) in their clearance / envelope rows
        add(np.concatenate(soft_rows), np.concatenate(soft_cols))
        n_soft_nz = sum(len(r) for r in soft_rows)
        self.n_rows = r0
        self.coo_rows = np.concatenate(rows)
        self.coo_cols = np.concatenate(cols)
        nnz = len(self.coo_rows)
        probe = sp.coo_matrix(
            (np.arange(1, nnz + 1, dtype=float), (self.coo_rows, self.coo_cols)),
            shape=(self.n_rows, self.n_var),
        ).tocsc()
        self.csc_perm = probe.data.astype(np.int64) - 1
        self.csc_indices = probe.indices.copy()
        self.csc_indptr = probe.indptr.copy()
        self._a_coo = np.zeros(nnz)
        self._a_coo[: self.n_var] = 1.0
        self._a_coo[self.n_var : self.n_var + len(self.rate_values)] = self.rate_values
        self._clear_off = self.n_var + len(self.rate_values)
        self._env_off = self._clear_off + n_clear * self.nvk
        self._mirror_off = self._env_off + self.n_env * 3
        self._soft_off = nnz - n_soft_nz
        assert self._soft_off == self._mirror_off + self.n_mirror * self.nvk
        self._a_coo[self._soft_off :] = 1.0

    def _build_cost(self) -> None:
        cfg, h = self.settings, self.settings.horizon
        terms: list[tuple[dict[int, float], float]] = []  # (row of L, weight)
        self.y_heading: list[int] = []
        self.y_scale_one: list[int] = []
        self.y_first: dict[str, int] = {}
        for k in range(h):
            self.y_heading.append(len(terms))
            terms.append(({self.i_theta[k]: 1.0}, cfg.w_heading))
            for isc in self.i_scale:
                self.y_scale_one.append(len(terms))
                terms.append(({isc[k]: 1.0}, cfg.w_scale))
            terms.append(({self.i_alpha[k]: 1.0}, cfg.w_shift))
            terms.append(({self.i_beta[k]: 1.0}, cfg.w_shift))
            smooth = [("theta", self.i_theta, cfg.w_dtheta)]
            smooth += [(f"s{j}", isc, cfg.w_dscale) for j, isc in enumerate(self.i_scale)]
            smooth += [("alpha", self.i_alpha, cfg.w_dshift), ("beta", self.i_beta, cfg.w_dshift)]
            for key, idx, w in smooth:
                if k == 0:
                    self.y_first[key] = len(terms)
                    terms.append(({idx[0]: 1.0}, w))
                else:
                    terms.append(({idx[k]: 1.0, idx[k - 1]: -1.0}, w))
        lmat = np.zeros((len(terms), self.n_var))  # slack columns stay zero
        wvec = np.zeros(len(terms))
        for j, (row, w) in enumerate(terms):
            for c, v in row.items():
                lmat[j, c] = v
            wvec[j] = w
        q2 = lmat.T @ (wvec[:, None] * lmat)
        # tiny regularisation keeps P positive definite when a weight is zero (DAQP)
        self.p_dense = 2.0 * q2 + 1e-9 * np.eye(self.n_var)
        # slack: linear exact penalty (in q) plus a small quadratic term
        self.p_dense[self.i_soft, self.i_soft] += 2.0 * SOFT_QUADRATIC * cfg.w_soft
        self.q_soft = cfg.w_soft
        self.p_upper = sp.triu(sp.csc_matrix(self.p_dense), format="csc")
        # where the applied command (θ, scales) and the previous shift enter y
        first = self.y_first
        self._y_applied = np.array([first["theta"], *(first[f"s{j}"] for j in range(self.n_scale))])
        self._y_shift = np.array([first["alpha"], first["beta"]])
        self.m_lin = 2.0 * lmat.T * wvec[None, :]
        self._i_heading = np.array(self.y_heading)  # the index lists as arrays (for build)
        self._i_scale_one = np.array(self.y_scale_one)
        self.n_terms = len(terms)

    # -- per step --------------------------------------------------------------------
    def to_lin5(self, z: np.ndarray) -> np.ndarray:
        """``(H, nvk)`` → ``(H, 5)`` with a = b = s for uniform scaling."""
        if self.n_scale == 2:
            return np.ascontiguousarray(z)
        out = np.empty((z.shape[0], 5))
        out[:, :2] = z[:, :2]
        out[:, 2:] = z[:, 1:]
        return out

    def build(self, st: StepState) -> QpData:
        """The QP data of one step (see module docstring)."""
        cfg = self.settings
        zl = np.ascontiguousarray(st.lin, dtype=float)
        zf = np.zeros(self.n_var)
        zf[: self.n_z] = zl.ravel()
        # cost: q = P z̄ − 2 Lᵀ W y
        y = np.zeros(self.n_terms)
        y[self._i_heading] = st.theta_ref
        y[self._i_scale_one] = 1.0 if st.scale_ref is None else st.scale_ref.ravel()
        y[self._y_applied] = st.applied[: 1 + self.n_scale]
        y[self._y_shift] = st.applied[-2:] if st.shift_prev is None else st.shift_prev
        q = self.p_dense @ zf - self.m_lin @ y
        q[self.n_z :] += self.q_soft  # the slack columns (i_soft) come last
        # l and u in row order: bounds, slack bounds, rates, clearance, envelope, mirror
        rc, re = self.r_clear, self.r_env
        lv = np.empty(self.n_rows)
        uv = np.empty(self.n_rows)
        bound = self._tube2 if st.shift_bound is None else st.shift_bound
        box_and_rate_bounds(
            lv, uv, zl, self.n_scale, cfg.theta_trust, cfg.s_min, cfg.s_max, bound,
            st.throttle * self.window, st.applied, st.first_rate, st.soft, self.rate_lim,
            self.n_var,
        )  # fmt: skip
        # clearance
        lin5 = self.to_lin5(zl)
        grad, slack, valid, moving = self._rows(st, lin5, self.offsets)
        a = self._a_coo.copy()
        lc = clearance_coefficients(
            a, grad, slack, valid, moving, self.nvk, self.derived.need + QP_BACKOFF,
            self.lin_err0 * st.throttle, st.short, st.hard_moving, self._clear_off,
            self._mirror_off, self._soft_off,
        )  # fmt: skip
        m = self.n_mirror
        lv[rc:re] = lc
        if self.n_env:
            le, ae, env_moving = self._envelope(st, zl, lin5)
            a[self._env_off : self._mirror_off] = ae
            if st.hard_moving and not st.short:
                first = self._soft_off + self.n_clear - self.n_mirror
                a[first:][env_moving[1:].ravel()] = 0.0
            lv[re : re + self.n_env] = le
        lv[re + self.n_env :] = lc[:m]
        return QpData(q, a, a.take(self.csc_perm), lv, uv, zf)

    def _rows(
        self, st: StepState, lin5: np.ndarray, offsets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The clearance rows of the step (the layout's row model)."""
        vel = st.velocities
        if vel is None:
            vel = np.zeros((len(st.radii), 2))
        ahead = np.zeros(len(lin5)) if st.ahead is None else st.ahead
        if st.poly_ids is None or st.poly_vertices is None or st.poly_start is None:
            polygons = (_NO_VERTICES, _NO_START, _NO_IDS)
        else:
            polygons = (st.poly_vertices, st.poly_start, st.poly_ids)
        return self.rows(
            lin5, st.preview, st.tangents, offsets, st.centres, st.radii, vel, ahead,
            *polygons, self.settings.obstacle_slots,
        )  # fmt: skip

    def _envelope(
        self, st: StepState, zl: np.ndarray, lin5: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        slots, k_dmax = self.settings.obstacle_slots, self.derived.k_dmax
        # centroid only: (H, 1, slots, ·)
        grad, slack, valid, moving = self._rows(st, lin5, np.zeros((1, 2)))
        ns = self.n_scale
        g = np.repeat(grad[:, 0], ns, axis=1)  # (H, slots*ns, 5)
        sl = np.repeat(slack[:, 0], ns, axis=1)
        ok = np.repeat(valid[:, 0], ns, axis=1)
        mv = np.repeat(moving[:, 0], ns, axis=1)
        if st.short:
            ok[1:] = False
        sbar = np.tile(zl[:, 1 : 1 + ns], (1, slots))  # (H, slots*ns)
        coef = np.stack([g[..., 3], g[..., 4], np.full(sl.shape, -k_dmax)], axis=-1)
        coef *= ok[..., None]
        low = np.where(ok, k_dmax * sbar + QP_BACKOFF - sl, -np.inf)
        return low.ravel(), coef.ravel(), mv

    # -- checks ----------------------------------------------------------------------
    def matrix(self, data: QpData) -> sp.csc_matrix:
        """A of ``data`` as a sparse matrix."""
        return sp.csc_matrix(
            (data.a_csc, self.csc_indices, self.csc_indptr), shape=(self.n_rows, self.n_var)
        )

    def violation(self, data: QpData, dz: np.ndarray) -> float:
        """Largest violation of ``l ≤ A Δz ≤ u`` at ``dz`` (units of the rows)."""
        ax = self.matrix(data) @ dz
        with np.errstate(invalid="ignore"):
            v = np.maximum(data.l - ax, ax - data.u)
        return float(np.max(v, initial=0.0))

    def unflatten(self, z: np.ndarray) -> np.ndarray:
        """Flat solution → ``(H, nvk)`` (the slack variables dropped)."""
        return z[: self.n_z].reshape(self.settings.horizon, self.nvk)
