"""QP backends of the optimised controller, one small class each, same interface:
``solve(data) -> QpResult``.

- :class:`OsqpBackend`: ONE ``osqp.OSQP`` object per run; each step ``update()``s q, A's
  values, l and u (fixed sparsity) and warm-starts from Δz = 0 (the linearisation point
  is the previous solution) with the previous duals. ``adaptive_rho_interval`` is fixed
  so results do not depend on timing (studies need identical results on any worker).
- :class:`DaqpBackend`: DAQP's dense active-set solver called directly (rows of empty
  obstacle slots dropped); exact to machine precision.
- :class:`QpsolversBackend`: any qpsolvers backend through its per-call ``solve_qp``
  (sets the solver up on every call: for cross-checks and the benchmark).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from formation_opt.controllers.mpc.qp import QpData, QpLayout


class SolverNotFound(ValueError):
    """The requested QP backend is unknown or not installed."""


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
    """

    name = "osqp"

    def __init__(self, layout: QpLayout, eps: float = 1e-6, max_iter: int = 4000) -> None:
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
            "warm_starting": True,
            "adaptive_rho": True,
            "adaptive_rho_interval": 25,  # fixed: deterministic iterates
            "check_termination": 5,
            "verbose": False,
        }
        self._solver = None
        self._y: np.ndarray | None = None

    def solve(self, data: QpData) -> QpResult:
        """Update the persistent solver with ``data``, warm start and solve."""
        t0 = time.perf_counter()
        if self._solver is None:
            self._solver = self._osqp.OSQP()
            self._solver.setup(
                self.layout.p_upper, data.q, self.layout.matrix(data), data.l, data.u,
                **self.settings,
            )  # fmt: skip
        else:
            self._solver.update(q=data.q, l=data.l, u=data.u, Ax=data.a_csc)
            y = self._y if self._y is not None else np.zeros(self.layout.n_rows)
            self._solver.warm_start(x=np.zeros(self.layout.n_var), y=y)
        res = self._solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        ok = res.info.status_val == self._osqp.SolverStatus.OSQP_SOLVED
        if ok:
            self._y = np.asarray(res.y).copy()
        else:
            self._y = None  # no duals worth reusing: cold start next time
        dz = np.asarray(res.x).copy() if res.x is not None else None
        return QpResult(dz, ok, str(res.info.status), int(res.info.iter), dt)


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
        return QpResult(np.asarray(x).copy() if ok else None, ok, f"exitflag {flag}",
                        int(info.get("iterations", 0)), dt)  # fmt: skip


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
        import scipy.sparse as sp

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


def make_backend(name: str, layout: QpLayout, eps: float = 1e-6, max_iter: int = 4000):
    """The backend named ``name``: ``"osqp"``, ``"daqp"`` or ``"qpsolvers:NAME"``.

    Raises
    ------
    SolverNotFound
        For an unknown or uninstalled backend.
    """
    if name == "osqp":
        return OsqpBackend(layout, eps, max_iter)
    if name == "daqp":
        return DaqpBackend(layout, max_iter)
    if name.startswith("qpsolvers:"):
        return QpsolversBackend(layout, name.split(":", 1)[1])
    raise SolverNotFound(
        f"affine.qp_solver must be 'osqp', 'daqp' or 'qpsolvers:NAME', got {name!r}"
    )
