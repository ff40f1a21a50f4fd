"""Benchmark of the CBF safety filter (prints a table; not a timed test).

    python benchmarks/bench_filter.py [--steps 800] [--n 7,50]

Closed loop per case (:func:`crossing`): ``N`` robots (radius 0.5 m, ``v_max = 2 m/s``,
``a_max = 3 m/s²``, ``Δt = 0.02 s``) in two platoons (grids at 2.5 m, jittered) 20 m
apart at full speed towards each other, each robot's goal its mirror image beyond the
other platoon; the nominal command drives each robot at full speed to its goal. The
plant is :func:`~formation_opt.safety.robots.limit_acceleration` and the semi-implicit Euler
step. One warm-up run triggers numba's compilation (cached on disk afterwards).

Rows:

- ``centralized osqp`` / ``centralized daqp``: a whole ``filter`` call (checks, limits,
  rows, QP, give-back), over every call and over the calls that solved the joint QP (the
  others return the nominal command after the row check);
- ``qp only, persistent osqp`` / ``qp only, generated daqp``: the QP step inside those
  calls (:meth:`CentralQp.solve <formation_opt.safety.barriers.CentralQp.solve>`: update of the
  fixed-sparsity OSQP problem and warm-started solve; :meth:`GeneratedQp.solve
  <formation_opt.safety.barriers.GeneratedQp.solve>`: constraint generation with DAQP), each followed
  by ``qpsolvers.solve_qp`` with the ``osqp`` and with the ``daqp`` backend on the same
  QPs — the whole joint QP of each captured call (every finite pair row, every polygon
  face; :func:`joint_problem`), one fresh solve per call, matrices
  built beforehand and not timed, OSQP with the filter's OSQP settings and tolerance —
  and the ratio of the medians;
- ``decentralized``: a whole ``filter`` call divided by ``N`` (the compiled per-robot
  QPs in one call), and ``filter_robot`` (one robot's QP through the Python API, what a
  robot calls on board) on states recorded from the run, alone and backup-verified
  against the committed backups recorded with them;
- ``paper field``: :func:`paper_field`, the paper's formation (``N = 7``; else
  :meth:`Formation.grid <formation_opt.core.formation.Formation.grid>`) among the paper
  scenario's 8 circles, centralised (DAQP) and decentralised: a whole ``filter`` call
  over the calls in which no constraint was active (the command returned unchanged),
  beside the median ``qp only, generated daqp`` step of the crossing case of the same
  ``N`` measured in the same run, and their ratio;
- ``ring``: :func:`ring`, ``N`` robots on a circle at full speed towards the antipodal
  point (all meet in the middle), decentralised and centralised (DAQP): a whole
  ``filter`` call (decentralised: all N robots' filters, and that divided by N), the
  smallest edge-to-edge gap and the braking robot-steps.
- ``backups``: the cost of the backup verification (every filter above verifies its
  commands; ``backups=False`` is the barrier QP alone): a whole centralised (DAQP)
  ``filter`` call with and without backups on the crossing case (threats within reach
  at most calls), on :func:`spread` (nothing within any robot's reach: the command
  returned after one verification of each committed backup) and on :func:`pursuit` (a
  circle at 1.5 m/s runs through the formation: the library is searched), each beside
  the median ``qp only, generated daqp`` step of the same ``N`` in the same run.

Times are CPU time of this process (``time.process_time``), which a shared machine
inflates much less than wall time; the wall-time median of each whole call is printed
beside it. Compare figures measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from formation_opt.safety import barriers as cbf
from formation_opt.safety.filter import OSQP_EPS, SafetyFilter
from formation_opt.safety.robots import limit_acceleration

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


def ring(n: int, spacing: float = 2.5, seed: int = 1):
    """``n`` robots on a circle (about ``spacing`` apart, jittered) at full speed towards
    the antipodal point, their goal: they all meet in the middle."""
    rng = np.random.default_rng(seed)
    radius = n * spacing / (2 * np.pi)
    ang = 2 * np.pi * np.arange(n) / n + 0.1 * rng.standard_normal(n) / n
    p = radius * np.column_stack([np.cos(ang), np.sin(ang)])
    return p, -p / radius * V_MAX, -p


def paper_field(n: int, seed: int = 1):
    """The paper's formation (``n = 7``) or a grid formation of ``n`` robots (2.5 m apart)
    at the paper scenario's start, facing its goal and moving towards it at full speed;
    each robot's goal is its place in the formation around the scenario's goal. Returns
    ``(positions, velocities, goals, obstacles)``."""
    from formation_opt.core.formation import Formation
    from formation_opt.scenario.build import obstacles_of
    from formation_opt.scenario.schema import load_scenario

    scenario = load_scenario("paper")
    form = Formation.paper() if n == 7 else Formation.grid(n, 2.5)
    start, goal = np.asarray(scenario.mission.start), np.asarray(scenario.mission.goal)
    u = (goal - start) / np.linalg.norm(goal - start)
    rot = np.array([[u[0], -u[1]], [u[1], u[0]]])
    offsets = (np.asarray(form.nominal) - np.mean(form.nominal, axis=0)) @ rot.T
    return start + offsets, np.tile(V_MAX * u, (n, 1)), goal + offsets, obstacles_of(scenario)


def spread(n: int, seed: int = 1):
    """``n`` robots 40 m apart on a grid, each at 1 m/s towards a goal 30 m ahead:
    nothing is ever within a robot's reach."""
    rng = np.random.default_rng(seed)
    cols = max(1, int(np.ceil(np.sqrt(n))))
    k = np.arange(n)
    p = 40.0 * np.column_stack([k % cols, k // cols]).astype(float)
    u = rng.normal(size=(n, 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return p, u, p + 30.0 * u


def pursuit(n: int, seed: int = 1):
    """The paper field's robots (:func:`paper_field`) at rest on their goals and a circle
    (r 1 m) at 1.5 m/s aimed at their centroid from 12 m away."""
    from formation_opt.geometry.obstacles import Obstacles

    p, _v, _goals, _obs = paper_field(n, seed)
    centre = p.mean(axis=0)
    start = (centre[0] - 12.0, centre[1] + 0.3)
    obs = Obstacles(circles=[(start, 1.0)], circle_velocities=[(1.5, 0.0)])
    return p, np.zeros_like(p), p.copy(), obs


def nominal(p, v, goals):
    d = goals - p
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    v_want = d / np.maximum(dist, 1e-9) * np.minimum(V_MAX, 2.0 * dist)
    return 10.0 * (v_want - v)


def closed_loop(flt: SafetyFilter, n: int, steps: int, record=None, case=crossing,
                changed=None):  # fmt: skip
    """Run ``case`` (its obstacles, if it returns any, given to the filter); returns the
    smallest edge-to-edge gap (m), per-call flags of QP solves and the CPU time of each
    ``filter`` call (s). ``record``: list to append each call's arguments to;
    ``changed``: list to append whether each call solved a QP or changed a command."""
    p, v, goals, *rest = case(n)
    obs = rest[0] if rest else None
    iu = np.triu_indices(n, 1)
    gap, solved, cpu = np.inf, [], []
    for _ in range(steps):
        a_nom = nominal(p, v, goals)
        if record is not None:
            record.append((p.copy(), v.copy(), a_nom.copy(), flt._committed.copy(),
                           flt._hold.copy()))  # fmt: skip
        before = flt._qp_solves
        c0 = time.process_time()
        a_safe = flt.filter(p, v, a_nom, obs)
        cpu.append(time.process_time() - c0)
        a = limit_acceleration(v, a_safe, A_MAX, V_MAX, DT)
        solved.append(flt._qp_solves > before)
        if changed is not None:
            changed.append(solved[-1] or bool(flt.last_active.any()))
        v = v + DT * a
        p = p + DT * v
        gap = min(gap, float((np.linalg.norm(p[:, None] - p[None], axis=2)[iu] - 2 * R).min()))
    return gap, np.array(solved), np.array(cpu)


class _Capture:
    """Wraps the solve of the centralised QP class ``cls`` to time it (CPU) and keep the
    arguments of each call (the rows of that step's QP)."""

    def __init__(self, cls) -> None:
        self.cls = cls
        self.times: list[float] = []
        self.iterations: list[int] = []
        self.problems: list[tuple] = []
        self._orig = cls.solve

    def __enter__(self):
        cap = self

        def solve(qp, *args):
            t0 = time.process_time()
            x = cap._orig(qp, *args)
            cap.times.append(time.process_time() - t0)
            cap.iterations.append(qp.iterations)
            cap.problems.append(tuple(np.copy(a) for a in args))
            return x

        self.cls.solve = solve
        return self

    def __exit__(self, *exc) -> None:
        self.cls.solve = self._orig


#: qpsolvers backends the QP step is compared with, and their settings: OSQP with the
#: filter's own OSQP settings and tolerance, DAQP with its defaults.
BACKENDS = {
    "osqp": dict(eps_abs=OSQP_EPS, eps_rel=OSQP_EPS, polishing=False, rho=1.0,
                 adaptive_rho=False, scaling=0, verbose=False),
    "daqp": {},
}  # fmt: skip


def joint_problem(a_nom, pn, pb, on, ob, speed_coef, speed_upper, pinned, pin_value,
                  involved, poly_x, poly_y, a_bound, backoff):  # fmt: skip
    """The whole centralised QP of one call in dense form (every finite pair row, every
    polygon face), built by the filter's own dense assembly, for timing other solvers on it.

    Returns
    -------
    robots : numpy.ndarray
        The robots that take part; the variables are their accelerations in this order.
    f, a, upper, lower, sense
        ``min ½‖x‖² + fᵀx`` subject to ``a x <= upper`` on the rows with ``sense == 0``
        and ``a x == upper`` on those with ``sense == 5`` (``lower`` is ``-1e30`` on the
        inequality rows).
    """
    robots = np.flatnonzero(involved)
    label = np.where(involved, 0, -1)
    work = pb != cbf.FREE
    pwork = np.ones((a_nom.shape[0], poly_x.shape[0]), dtype=bool)
    pair_i, pair_j = (v.astype(np.int64) for v in np.triu_indices(a_nom.shape[0], 1))
    cold = (np.zeros(pb.shape[0], dtype=bool), np.zeros(pwork.shape, dtype=bool),
            np.zeros(ob.shape, dtype=bool), np.zeros(a_nom.shape[0], dtype=bool))  # fmt: skip
    return (robots, *cbf._dense_problem(robots, label, work, pwork, pair_i, pair_j, pn, pb, on,
                                    ob, speed_coef, speed_upper, pinned, pin_value, a_nom,
                                    poly_x, poly_y, a_bound, backoff, cold))  # fmt: skip


def qpsolvers_times(flt: SafetyFilter, problems, backend: str, limit: int = 1000):
    """CPU time of ``qpsolvers.solve_qp(..., solver=backend)`` on the whole joint QP of
    each captured call (:func:`joint_problem`: every finite pair row,
    every face), one fresh solve per call; the matrices are built beforehand and not
    timed (sparse CSC for OSQP, dense for DAQP)."""
    import qpsolvers
    import scipy.sparse as sp

    out = []
    for args in problems[:limit]:
        _robots, f, a, upper, _lower, sense = joint_problem(
            *args, flt._poly_x, flt._poly_y, flt.a_bound, flt._backoff
        )
        ineq = sense == 0
        if backend == "osqp":
            mats = (sp.identity(f.size, format="csc"), sp.csc_matrix(a[ineq]),
                    sp.csc_matrix(a[~ineq]) if (~ineq).any() else None)  # fmt: skip
        else:
            mats = (np.identity(f.size), a[ineq], a[~ineq] if (~ineq).any() else None)
        t0 = time.process_time()
        qpsolvers.solve_qp(mats[0], f, mats[1], upper[ineq], mats[2],
                           upper[~ineq] if mats[2] is not None else None, solver=backend,
                           **BACKENDS[backend])  # fmt: skip
        out.append(time.process_time() - t0)
    return out


def ms(values) -> str:
    t = np.asarray(values) * 1e3
    if t.size == 0:
        return f"{'–':>8s} {'–':>8s}"
    return f"{np.median(t):8.3f} {np.percentile(t, 99):8.3f}"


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
    load = os.getloadavg()[0]
    print(f"load average {load:.1f} on {os.cpu_count()} cores; times in ms, CPU time "
          "(wall time in brackets: inflated by the other processes)")  # fmt: skip
    print(f"{'case':40s} {'median':>8s} {'p99':>8s} {'wall med':>9s}   notes")
    for n in sizes:
        for solver in ("osqp", "daqp"):
            flt = make("centralized", solver)
            qp_class = cbf.CentralQp if solver == "osqp" else cbf.GeneratedQp
            with _Capture(qp_class) as cap:
                gap, solved, cpu = closed_loop(flt, n, args.steps)
            wall = flt._times.sample()  # every call, in order (they fit the reservoir)
            st = flt.stats()
            note = (f"min gap {gap:.3f} m, QP in {solved.mean():.0%} of calls, "
                    f"{st['qp_failures']} failures, "
                    f"{st['filter_infeasible_robot_steps']} braking robot-steps")  # fmt: skip
            label = f"N={n} centralized {solver}"
            print(f"{label + ', every call':40s} {ms(cpu)} ({np.median(wall) * 1e3:7.3f})   {note}")
            print(f"{label + ', QP calls':40s} {ms(cpu[solved])} "
                  f"({np.median(wall[solved]) * 1e3:7.3f})")  # fmt: skip
            what = "persistent osqp" if solver == "osqp" else "generated daqp"
            qp_alone = float(np.median(cap.times)) if cap.times else np.nan
            print(f"{f'N={n} qp only, {what}':40s} {ms(cap.times)}{'':12s}"
                  f"{np.median(cap.iterations):.0f} iterations (median), "
                  f"{max(cap.iterations)} max")  # fmt: skip
            for backend in BACKENDS:
                theirs = qpsolvers_times(flt, cap.problems, backend)
                ratio = np.median(theirs) / np.median(cap.times[: len(theirs)])
                print(f"{f'N={n}   qpsolvers {backend}, same QPs':40s} {ms(theirs)}{'':12s}"
                      f"{ratio:.1f}x the {what} step (median, {len(theirs)} QPs)")  # fmt: skip
        flt = make("decentralized")
        record: list = []
        gap, _, cpu = closed_loop(flt, n, args.steps, record)
        st = flt.stats()
        print(f"{f'N={n} decentralized, call / N':40s} {ms(cpu / n)}{'':12s}min gap "
              f"{gap:.3f} m, {st['filter_infeasible_robot_steps']} braking robot-steps")  # fmt: skip
        one, checked = [], []
        for k, (p, v, a_nom, u, hold) in enumerate(record[1:]):
            i = k % n
            c0 = time.process_time()
            flt.filter_robot(i, p, v, a_nom[i])
            one.append(time.process_time() - c0)
            sent = (u, hold, np.full((n, 2), np.nan))
            c0 = time.process_time()
            flt.filter_robot(i, p, v, a_nom[i], backups=sent)
            checked.append(time.process_time() - c0)
        print(
            f"{f'N={n} decentralized, filter_robot':40s} {ms(one)}{'':12s}"
            "one robot, through the Python API"
        )
        print(
            f"{f'N={n} decentralized, filter_robot, backups':40s} {ms(checked)}{'':12s}"
            "the same, backup-verified against the committed backups of the run"
        )
        for mode in ("centralized", "decentralized"):
            flt = make(mode, "daqp")
            changed: list = []
            gap, _, cpu = closed_loop(flt, n, args.steps, case=paper_field, changed=changed)
            quiet = cpu[~np.array(changed)]
            ratio = f"{np.median(quiet) / qp_alone:.2f}x" if quiet.size else "–"
            print(f"{f'N={n} paper field, {mode}, quiet':40s} {ms(quiet)}{'':12s}"
                  f"{quiet.size} of {cpu.size} calls unchanged; {ratio} the qp only "
                  f"daqp step ({qp_alone * 1e3:.3f} ms); min gap {gap:.3f} m")  # fmt: skip
        for case in (crossing, spread, pursuit):
            row = {}
            for backups in (True, False):
                flt = SafetyFilter(R, A_MAX, V_MAX, dt=DT, solver="daqp", backups=backups)
                gap, _, cpu = closed_loop(flt, n, min(args.steps, 400), case=case)
                row[backups] = (cpu, gap, flt.stats()["no_escape_steps"])
            on, off = row[True][0], row[False][0]
            print(f"{f'N={n} backups, {case.__name__}, on':40s} {ms(on)}{'':12s}"
                  f"{np.median(on) / qp_alone:.2f}x the qp only daqp step "
                  f"({qp_alone * 1e3:.3f} ms); min gap {row[True][1]:.3f} m, "
                  f"{row[True][2]} no-escape steps")  # fmt: skip
            print(f"{f'N={n} backups, {case.__name__}, off':40s} {ms(off)}{'':12s}"
                  f"backups cost {1e3 * (np.median(on) - np.median(off)):.3f} ms (median); "
                  f"min gap {row[False][1]:.3f} m")  # fmt: skip
        for mode in ("decentralized", "centralized"):
            flt = make(mode, "daqp")
            gap, _, cpu = closed_loop(flt, n, args.steps, case=ring)
            st = flt.stats()
            each = (f"whole call (the N robots' filters; {np.median(cpu) / n * 1e3:.3f} ms "
                    "per robot), " if mode == "decentralized" else "")  # fmt: skip
            print(f"{f'N={n} ring, {mode}':40s} {ms(cpu)}{'':12s}{each}min gap {gap:.3f} m, "
                  f"{st['filter_infeasible_robot_steps']} braking robot-steps")  # fmt: skip


if __name__ == "__main__":
    main()
