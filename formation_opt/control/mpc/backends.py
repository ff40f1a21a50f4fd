"""QP backends of the optimised controller, one small class each, same interface:
``solve(data) -> QpResult``.

- :class:`OsqpBackend`: ONE ``osqp.OSQP`` object per run, set up once; each step
  updates q, A's values, l and u (fixed sparsity; the bounds clipped to OSQP's
  infinity, as its Python interface does) on the compiled solver directly, and
  warm-starts from Δz = 0 (the linearisation point is the previous solution) with the
  previous duals. ``adaptive_rho_interval`` is fixed
  so results do not depend on timing (studies need identical results on any worker).
  The rows are equilibrated here, not by OSQP (``scaling = 0``): every row of A and its
  bounds are divided by the row's largest |coefficient| (:func:`row_scales`). A's
  values change every step, and OSQP's own Ruiz equilibration is then recomputed on
  every ``update`` (about two thirds of its cost); one division per row keeps the
  iterations as few (median 5 on the paper run) and only the KKT refactorisation is
  left. Duals are returned and warm-started in the rows' own units.
  **Rescue** (``affine.qp_rescue = "daqp"``, the default): ADMM needs 400–2600
  iterations (2–10 ms at N = 7: the p99 spikes) on the steps where the
  rate-limit chain of the rotation is active over the horizon (the initial turn) and hits
  its limit on some N = 50 steps, while the median step takes 5 iterations. OSQP
  therefore runs with a low iteration limit (``affine.qp_max_iter``, default 50); a
  solve that ends unsolved (limit, inaccurate, infeasible) is re-solved exactly on the
  same data by DAQP, whose duals then warm-start OSQP's next step (instead of a cold
  start). Every returned point is verified by the controller whichever solver produced
  it; ``QpResult.rescued`` says which.
- :class:`DaqpBackend`: DAQP's dense active-set solver called directly (rows of empty
  obstacle slots dropped); exact to machine precision.
- :class:`QpsolversBackend`: any qpsolvers backend through its per-call ``solve_qp``
  (sets the solver up on every call: for cross-checks and the benchmark).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from formation_opt.control.mpc.qp import QpData, QpLayout
from formation_opt.core.errors import ScenarioError


class SolverNotFound(ScenarioError):
    """The requested QP backend (``affine.qp_solver``) is unknown or not installed: a
    user error (exit status 2), not a solver failure."""

    def __init__(self, rule: str) -> None:
        super().__init__("affine.qp_solver", rule)


@dataclass
class QpResult:
    """Outcome of one solve.

    Attributes
    ----------
    dz
        ``(n_var,)`` solution in offsets, or None.
    ok
        The solver reports an optimal solution.
    status
        The solver's status text.
    iterations
        Solver iterations.
    solve_s
        Wall time of the solver call (s).
    """

    dz: np.ndarray | None
    ok: bool
    status: str
    iterations: int
    solve_s: float
    y: np.ndarray | None = None
    """``(n_rows,)`` duals (OSQP sign convention: > 0 at an active upper bound), if known."""
    rescued: bool = False
    """The primary solver failed and the rescue solver produced ``dz``."""


@numba.njit(cache=True)
def row_scales(a_csc: np.ndarray, indices: np.ndarray, n_rows: int) -> np.ndarray:
    """``(n_rows,)`` equilibration factors of A in CSC form ``(a_csc, indices)``:
    1 / the row's largest |coefficient| (1 for a row of zeros: an empty obstacle
    slot)."""
    big = np.zeros(n_rows)
    for p in range(a_csc.shape[0]):
        v = abs(a_csc[p])
        if v > big[indices[p]]:
            big[indices[p]] = v
    out = np.empty(n_rows)
    for r in range(n_rows):
        out[r] = 1.0 / big[r] if big[r] > 0.0 else 1.0
    return out


#: OSQP's infinity: bounds beyond it are clipped to it, as OSQP's own interface does.
OSQP_INFTY = 1e30


@numba.njit(cache=True)
def scaled_rows(a_csc: np.ndarray, indices: np.ndarray, lo: np.ndarray, up: np.ndarray,
                e: np.ndarray, infinity: float = np.inf
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """A's CSC values and the bounds with row r multiplied by ``e[r]``, the bounds then
    clipped to ``±infinity`` (infinite bounds stay infinite by default; OSQP takes
    ``OSQP_INFTY`` for infinite)."""
    a = np.empty_like(a_csc)
    for p in range(a_csc.shape[0]):
        a[p] = a_csc[p] * e[indices[p]]
    lo_s = np.empty_like(lo)
    up_s = np.empty_like(up)
    for r in range(lo.shape[0]):
        lo_s[r] = max(lo[r] * e[r], -infinity)
        up_s[r] = min(up[r] * e[r], infinity)
    return a, lo_s, up_s


class OsqpBackend:
    """Persistent OSQP (see module docstring).

    Parameters
    ----------
    layout
        The run's QP layout.
    eps
        ``eps_abs`` = ``eps_rel``.
    max_iter
        Iteration limit.
    rescue
        Exact solver tried on the same data when OSQP ends unsolved (None: no rescue).
    """

    name = "osqp"

    def __init__(
        self,
        layout: QpLayout,
        eps: float = 1e-6,
        max_iter: int = 4000,
        rescue: DaqpBackend | None = None,
    ) -> None:
        import osqp

        self._osqp = osqp
        self.layout = layout
        self.settings = {
            "eps_abs": eps,
            "eps_rel": eps,
            "max_iter": max_iter,
            # polishing off: OSQP 1.1 prints "Polishing not needed" to stdout even with
            # verbose off, and library code must not print; the offsets formulation keeps
            # eps-level accuracy enough (rows are backed off by QP_BACKOFF)
            "polishing": False,
            "scaling": 0,  # rows equilibrated by row_scales (see module docstring)
            "warm_starting": True,
            "adaptive_rho": True,
            "adaptive_rho_interval": 25,  # fixed: deterministic iterates
            "check_termination": 5,
            "verbose": False,
        }
        self._solver = None
        self._wrapper = None
        self._y: np.ndarray | None = None
        self.rescue = rescue
        if rescue is not None:
            self.name = "osqp+daqp"
        self._solved = osqp.SolverStatus.OSQP_SOLVED
        self._zero_x = np.zeros(layout.n_var)
        self._zero_y = np.zeros(layout.n_rows)
        # compile (or load from numba's cache) the equilibration kernels now, not in a step
        e = row_scales(np.ones(1), np.zeros(1, dtype=np.int32), 1)
        scaled_rows(np.ones(1), np.zeros(1, dtype=np.int32), e, e, e, OSQP_INFTY)

    def solve(self, data: QpData) -> QpResult:
        """Update the persistent solver with ``data`` (rows equilibrated), warm start
        and solve."""
        t0 = time.perf_counter()
        lay = self.layout
        e = row_scales(data.a_csc, lay.csc_indices, lay.n_rows)
        a, lo, up = scaled_rows(data.a_csc, lay.csc_indices, data.l, data.u, e, OSQP_INFTY)
        if self._solver is None:
            wrapper = self._osqp.OSQP()
            a_mat = sp.csc_matrix((a, lay.csc_indices, lay.csc_indptr),
                                  shape=(lay.n_rows, lay.n_var))  # fmt: skip
            wrapper.setup(lay.p_upper, data.q, a_mat, lo, up, **self.settings)
            # the compiled solver itself: its update, warm start and solve calls skip
            # the interface's per-call checks and copies (the bounds are clipped above)
            self._wrapper, self._solver = wrapper, wrapper._solver
        else:
            self._solver.update_data_vec(q=data.q, l=lo, u=up)
            self._solver.update_data_mat(P_x=None, P_i=None, A_x=a, A_i=None)
            y = self._y / e if self._y is not None else self._zero_y
            self._solver.warm_start(self._zero_x, y)
        self._solver.solve()
        info = self._solver.info
        ok = info.status_val == self._solved
        iters = int(info.iter)
        if ok:
            self._y = np.array(self._solver.solution.y) * e
            dz = np.array(self._solver.solution.x)
            return QpResult(dz, True, "solved", iters, time.perf_counter() - t0, self._y)
        status = str(info.status)
        if self.rescue is not None:
            alt = self.rescue.solve(data)
            if alt.ok:
                self._y = alt.y  # exact duals: a good warm start for the next step
                return QpResult(alt.dz, True, f"osqp {status}; daqp rescue", iters,
                                time.perf_counter() - t0, alt.y, rescued=True)  # fmt: skip
            status = f"osqp {status}; daqp {alt.status}"
        self._y = None  # no duals worth reusing: cold start next time
        x = self._solver.solution.x
        dz = np.array(x) if x is not None else None
        return QpResult(dz, False, status, iters, time.perf_counter() - t0)


class DaqpBackend:
    """DAQP called directly, dense (see module docstring)."""

    name = "daqp"

    def __init__(self, layout: QpLayout, max_iter: int = 4000) -> None:
        import daqp

        self._daqp = daqp
        self.layout = layout
        self.max_iter = max_iter
        self._rows = layout.coo_rows
        self._cols = layout.coo_cols

    def solve(self, data: QpData) -> QpResult:
        """Solve ``data`` from scratch (active-set; no warm start needed at this size)."""
        lay = self.layout
        t0 = time.perf_counter()
        n = lay.n_var
        a = np.zeros((lay.n_rows, n))
        a[self._rows, self._cols] = data.a_coo
        keep = np.flatnonzero(np.isfinite(data.l[n:]) | np.isfinite(data.u[n:])) + n
        big = 1e30
        bu = np.minimum(np.r_[data.u[:n], data.u[keep]], big)
        bl = np.maximum(np.r_[data.l[:n], data.l[keep]], -big)
        sense = np.zeros(len(bu), dtype=np.int32)
        x, _f, flag, info = self._daqp.solve(
            lay.p_dense, data.q, np.ascontiguousarray(a[keep]), bu, bl, sense,
            iter_limit=self.max_iter,
        )  # fmt: skip
        dt = time.perf_counter() - t0
        ok = flag == 1
        y = None
        if ok and "lam" in info:
            lam = np.asarray(info["lam"])
            y = np.zeros(lay.n_rows)
            y[:n] = lam[:n]
            y[keep] = lam[n:]
        return QpResult(np.asarray(x).copy() if ok else None, ok, f"exitflag {flag}",
                        int(info.get("iterations", 0)), dt, y)  # fmt: skip


class QpsolversBackend:
    """Any qpsolvers backend, per call (see module docstring)."""

    def __init__(self, layout: QpLayout, solver: str) -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise SolverNotFound(
                f"qpsolvers backend {solver!r} is not installed (available: "
                f"{', '.join(qpsolvers.available_solvers)}); pip install qpsolvers[{solver}]"
            )
        self._qps = qpsolvers
        self.layout = layout
        self.solver = solver
        self.name = f"qpsolvers:{solver}"

    def solve(self, data: QpData) -> QpResult:
        """Convert ``l ≤ AΔ ≤ u`` into ``GΔ ≤ h`` plus bounds and call ``solve_qp``."""
        lay = self.layout
        t0 = time.perf_counter()
        n = lay.n_var
        a = lay.matrix(data).tocsr()[n:]
        lo, up = data.l[n:], data.u[n:]
        fu, fl = np.isfinite(up), np.isfinite(lo)
        g = sp.vstack([a[fu], -a[fl]], format="csc")
        hv = np.r_[up[fu], -lo[fl]]
        kwargs = {}
        if self.solver == "osqp":
            kwargs = {"eps_abs": 1e-6, "eps_rel": 1e-6, "polishing": False,
                      "adaptive_rho_interval": 25}  # fmt: skip
        x = self._qps.solve_qp(
            lay.p_upper + lay.p_upper.T - sp.diags(lay.p_upper.diagonal()), data.q, g, hv,
            lb=data.l[:n], ub=data.u[:n], solver=self.solver, **kwargs,
        )  # fmt: skip
        dt = time.perf_counter() - t0
        ok = x is not None
        return QpResult(np.asarray(x) if ok else None, ok, "found" if ok else "not found", 0, dt)


#: Iteration limit of the DAQP rescue (active-set iterations; far above what it needs).
RESCUE_MAX_ITER = 4000


def make_backend(
    name: str, layout: QpLayout, eps: float = 1e-6, max_iter: int = 4000, rescue: str = "none"
):
    """The backend named ``name``: ``"osqp"``, ``"daqp"`` or ``"qpsolvers:NAME"``;
    ``rescue = "daqp"`` gives OSQP an exact DAQP rescue (ignored by the other backends).

    Raises
    ------
    SolverNotFound
        For an unknown or uninstalled backend.
    """
    if name == "osqp":
        spare = DaqpBackend(layout, RESCUE_MAX_ITER) if rescue == "daqp" else None
        return OsqpBackend(layout, eps, max_iter, spare)
    if name == "daqp":
        return DaqpBackend(layout, max(max_iter, RESCUE_MAX_ITER))
    if name.startswith("qpsolvers:"):
        return QpsolversBackend(layout, name.split(":", 1)[1])
    raise SolverNotFound(f"must be 'osqp', 'daqp' or 'qpsolvers:NAME', got {name!r}")
