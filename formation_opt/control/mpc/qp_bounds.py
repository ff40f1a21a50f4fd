"""The bounds of a QP step's variable and rate rows, in one compiled kernel
(:meth:`~formation_opt.control.mpc.qp.QpLayout.build`)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def box_and_rate_bounds(lv: np.ndarray, uv: np.ndarray, zl: np.ndarray, n_scale: int,
                        theta_trust: float, s_min: float, s_max: float, bound: np.ndarray,
                        window: np.ndarray, applied: np.ndarray, first_rate: bool,
                        soft: bool, rate_lim: np.ndarray, n_var: int) -> None:  # fmt: skip
    """Write the bounds of the variable rows, the slack rows and the rate rows into
    ``lv`` and ``uv`` (in place, offsets from the linearisation point; the rows after
    them get ``uv = inf``).

    Parameters
    ----------
    lv, uv
        ``(n_rows,)`` lower and upper bounds of the QP's rows.
    zl
        ``(H, nvk)`` linearisation point z̄ (θ (rad), scale(s), α, β (m)).
    n_scale
        Number of scale variables per step.
    theta_trust
        Half-width (rad) of θ_k's box about θ̄_k.
    s_min, s_max
        Scale bounds.
    bound
        ``(2,)`` bounds of |α| and |β| (m).
    window
        ``(nvk,)`` step 0's rate windows about ``applied`` (φ-scaled; rad, 1, m).
    applied
        ``(nvk,)`` the applied command in the frame of step 0.
    first_rate
        Whether step 0's rate windows apply.
    soft
        Whether the slack variables are free (else pinned to zero).
    rate_lim
        ``(nvk,)`` the largest change of each variable between two horizon steps.
    n_var
        Number of variables (the H·nvk of z, then the H − 1 slacks).
    """
    h, nvk = zl.shape
    for k in range(h):
        for v in range(nvk):
            if v == 0:
                lo, hi = zl[k, 0] - theta_trust, zl[k, 0] + theta_trust
            elif v <= n_scale:
                lo, hi = s_min, s_max
            else:
                lo, hi = -bound[v - nvk + 2], bound[v - nvk + 2]
            if k == 0 and first_rate:
                lo = max(lo, applied[v] - window[v])
                hi = min(hi, applied[v] + window[v])
            lv[k * nvk + v] = lo - zl[k, v]
            uv[k * nvk + v] = hi - zl[k, v]
    nz = h * nvk
    for r in range(nz, n_var):
        lv[r] = 0.0
        uv[r] = np.inf if soft else 0.0
    r = n_var
    for v in range(nvk):
        for k in range(h - 1):
            d = zl[k + 1, v] - zl[k, v]
            lv[r] = -rate_lim[v] - d
            uv[r] = rate_lim[v] - d
            r += 1
    for j in range(r, uv.shape[0]):
        uv[j] = np.inf
