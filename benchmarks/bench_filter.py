"""Benchmark of the CBF safety filter (prints a table; not a timed test).

    python benchmarks/bench_filter.py [--steps 800] [--n 7,50]

Closed loop per case: ``N`` robots (radius 0.5 m, ``v_max = 2 m/s``, ``a_max = 3 m/s²``,
``Δt = 0.02 s``) start on a circle (jittered, spacing about 2.5 m) at full speed towards
the antipodal point, so that they all meet in the middle; the nominal command drives each
robot at full speed to its goal. The plant is :func:`~formation_opt.robots.limit_acceleration`
and the semi-implicit Euler step. One warm-up run triggers numba's compilation (cached on
disk afterwards).

Rows:

- ``centralized osqp`` / ``centralized daqp``: wall time of a whole ``filter`` call
  (checks, limits, rows, QP, give-back), over every call and over the calls that solved
  the joint QP (the others return the nominal command after the row check);
- ``qp only, persistent osqp``: the QP step inside those calls (update of values and
  bounds, warm-started solve) against ``qpsolvers.solve_qp(..., solver="osqp")`` on the
  same QPs (captured from the run; ``G x <= h`` of the finite rows plus the identity rows
  as bounds, same tolerances), one fresh problem per call, and the ratio of medians;
- ``decentralized``: a whole ``filter`` call divided by ``N`` (the compiled per-robot
  QPs in one call), and ``filter_robot`` (one robot's QP through the Python API, what a
  robot calls on board) on states recorded from the run.

The machine is shared: compare figures measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formation_opt import cbf
from formation_opt.robots import limit_acceleration
from formation_opt.safety import SafetyFilter

R, V_MAX, A_MAX, DT = 0.5, 2.0, 3.0, 0.02


def crossing(n: int, seed: int = 1):
    """Two platoons of ``n/2`` robots (grids at 2.5 m, jittered) 20 m apart, at full
    speed towards each other; each robot's goal is its mirror image beyond the other."""
    rng = np.random.default_rng(seed)
    half = n // 2
    cols = max(1, int(np.ceil(np.sqrt(half))))
    k = np.arange(n)
    side = np.where(k < half, -1.0, 1.0)
    j = np.where(k < half, k, k - half)
    x = side * (10.0 + 2.5 * (j // cols))
    y = 2.5 * (j % cols - (cols - 1) / 2) + 0.25 * rng.standard_normal(n)
    p = np.column_stack([x, y])
    v = np.column_stack([-side * V_MAX, np.zeros(n)])
    return p, v, np.column_stack([-x, y])


def nominal(p, v, goals):
    d = goals - p
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    v_want = d / np.maximum(dist, 1e-9) * np.minimum(V_MAX, 2.0 * dist)
    return 10.0 * (v_want - v)


def closed_loop(flt: SafetyFilter, n: int, steps: int, record=None):
    """Run; returns the smallest edge-to-edge gap (m) and per-call flags of QP solves."""
    p, v, goals = crossing(n)
    iu = np.triu_indices(n, 1)
    gap, solved = np.inf, []
    for _ in range(steps):
        a_nom = nominal(p, v, goals)
        if record is not None:
            record.append((p.copy(), v.copy(), a_nom.copy()))
        before = flt.stats()["qp_solves"]
        a = limit_acceleration(v, flt.filter(p, v, a_nom), A_MAX, V_MAX, DT)
        solved.append(flt.stats()["qp_solves"] > before)
        v = v + DT * a
        p = p + DT * v
        gap = min(gap, float((np.linalg.norm(p[:, None] - p[None], axis=2)[iu] - 2 * R).min()))
    return gap, np.array(solved)


class _Capture:
    """Wraps ``CentralQp.solve`` to time it and keep each solved problem's data."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.iterations: list[int] = []
        self.problems: list[tuple] = []
        self._orig = cbf.CentralQp.solve

    def __enter__(self):
        cap = self

        def solve(qp, *args):
            t0 = time.perf_counter()
            x = cap._orig(qp, *args)
            cap.times.append(time.perf_counter() - t0)
            cap.iterations.append(qp.iterations)
            cap.problems.append((qp, -args[0].reshape(-1), qp.vals.copy(), qp.lower.copy(),
                                 qp.upper.copy()))  # fmt: skip
            return x

        cbf.CentralQp.solve = solve
        return self

    def __exit__(self, *exc) -> None:
        cbf.CentralQp.solve = self._orig


def qpsolvers_times(problems, limit: int = 300) -> list[float]:
    """Time ``qpsolvers.solve_qp(solver="osqp")`` on captured problems, per call."""
    import qpsolvers
    import scipy.sparse as sp

    out = []
    for qp, q, vals, lo, up in problems[:limit]:
        t0 = time.perf_counter()
        n_var = 2 * qp.n
        a = sp.csr_matrix((vals, (qp._rows, qp._cols)), shape=(qp.n_rows, n_var))
        rows = slice(0, qp.r_ident)
        fu = np.isfinite(up[rows])
        g = a[rows][fu]
        h = up[rows][fu]
        lb = np.where(np.isfinite(lo[qp.r_ident :]), lo[qp.r_ident :], -np.inf)
        ub = np.where(np.isfinite(up[qp.r_ident :]), up[qp.r_ident :], np.inf)
        qpsolvers.solve_qp(
            sp.identity(n_var, format="csc"), q, sp.csc_matrix(g), h, lb=lb, ub=ub,
            solver="osqp", eps_abs=qp.eps, eps_rel=qp.eps, polishing=False,
            adaptive_rho_interval=25, scaling=0, verbose=False,
        )  # fmt: skip
        out.append(time.perf_counter() - t0)
    return out


def ms(values) -> str:
    t = np.asarray(values) * 1e3
    if t.size == 0:
        return "        –        –"
    return f"{np.median(t):9.3f} {np.percentile(t, 99):8.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--n", default="7,50")
    args = ap.parse_args()
    sizes = [int(x) for x in args.n.split(",")]

    def make(mode, solver="osqp"):
        return SafetyFilter(R, A_MAX, V_MAX, mode=mode, dt=DT, solver=solver)

    closed_loop(make("centralized"), 4, 50)  # warm-up: compile
    closed_loop(make("decentralized"), 4, 50)
    print(f"{'case':40s} {'median ms':>9s} {'p99 ms':>8s}   notes")
    for n in sizes:
        for solver in ("osqp", "daqp"):
            flt = make("centralized", solver)
            with _Capture() as cap:
                gap, solved = closed_loop(flt, n, args.steps)
            t = np.asarray(flt._times)
            st = flt.stats()
            note = (f"min gap {gap:.3f} m, QP in {solved.mean():.0%} of calls, "
                    f"{st['qp_failures']} failures, {st['filter_infeasible_robot_steps']} "
                    "braking robot-steps")  # fmt: skip
            print(f"{f'N={n} centralized {solver}, every call':40s} {ms(t)}   {note}")
            print(f"{f'N={n} centralized {solver}, QP calls':40s} {ms(t[solved])}")
            if solver == "osqp":
                ours = cap.times
                theirs = qpsolvers_times(cap.problems)
                ratio = np.median(theirs) / np.median(ours[: len(theirs)])
                print(f"{f'N={n} qp only, persistent osqp':40s} {ms(ours)}   "
                      f"{np.median(cap.iterations):.0f} iterations (median), "
                      f"{max(cap.iterations)} max")  # fmt: skip
                print(f"{f'N={n} qp only, qpsolvers osqp per call':40s} {ms(theirs)}   "
                      f"{ratio:.1f}x slower (median, same {len(theirs)} QPs)")  # fmt: skip
        flt = make("decentralized")
        record: list = []
        gap, _ = closed_loop(flt, n, args.steps, record)
        t = np.asarray(flt._times) / n
        st = flt.stats()
        print(
            f"{f'N={n} decentralized, call / N':40s} {ms(t)}   min gap {gap:.3f} m, "
            f"{st['filter_infeasible_robot_steps']} braking robot-steps"
        )
        one = []
        for k, (p, v, a_nom) in enumerate(record):
            i = k % n
            t0 = time.perf_counter()
            flt.filter_robot(i, p, v, a_nom[i])
            one.append(time.perf_counter() - t0)
        print(f"{f'N={n} decentralized, filter_robot':40s} {ms(one)}   one robot, Python API")


if __name__ == "__main__":
    main()
