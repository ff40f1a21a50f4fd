"""Benchmark of one mpc controller step (data build + solve): persistent OSQP, DAQP and
qpsolvers' per-call OSQP on the same closed-loop scenarios, and the nonlinear problem
through CasADi ``nlpsol`` with IPOPT.

Run: ``python benchmarks/bench_mpc.py [--quick] [--obstacles]`` (prints three tables;
``--obstacles`` only table 3).

Table 1 replays a closed-loop mpc run per backend (``osqp+daqp`` is the default: OSQP
with the DAQP rescue; ``rescue`` counts the steps DAQP re-solved) (paper scenario at N = 7; a random
field with ``grid_formation(n)`` at N = 20, 50) and times the controller steps that solve
the QP (data build + solve + checks; with the default ``affine.control_period`` = 0.1 s
that is every 5th simulator step).

Table 3 (printed first): the paper scenario (8 static circles) and a
scene with 5 circles crossing the path at 0.5–1 m/s and 5 convex polygons (a doorway
wall, two shelves, a triangle), both N = 7, in the same run, through the array API from
the same plant loop of our own (leaders behind a velocity lag, followers on the
distributed law, the controller called every 0.02 s like the simulator; the moving scene
gets ``update_obstacles(obs.at(t))`` before every call, timed separately). Each case runs
``--repeat`` times (default 3), alternating; it reports the medians over the runs of
the median and p99 of the solving steps (``solve_time_ms``) and of the median of all
calls, the ratio of the solve medians to the static case (and per run), and that every
run reached the goal, with the smallest target clearance beyond what is required and
the smallest robot clearance (edge to edge).

Table 2 ("IPOPT"): during the OSQP run, every 10th step's QP is captured (up to 150);
the same problem — same variables, cost, bounds and rate rows — is solved by IPOPT with
the clearance rows *not* linearised: ``‖x_{k,i}(z) − c‖ − R ≥ need`` for the same
obstacle slots (rotation and scaling exact; the predicted steps' slack kept). The NLP is
built once per case (parametric CasADi ``SX``), so the time is IPOPT's alone; it is
compared with the OSQP controller step (build + solve) median of the same run.
"""

from __future__ import annotations

import argparse
import logging
import math
import time

import casadi as ca
import numpy as np

import formation_opt as fo
from formation_opt.control.mpc import MpcController
from formation_opt.control.mpc.casadi_model import casadi_target
from formation_opt.core.catalogue import grid_formation
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import make_controller, obstacles_of
from formation_opt.scenario.random_field import random_scenario
from formation_opt.scenario.schema import load_scenario

log = logging.getLogger(__name__)


def _case(sc, backends=("osqp", "daqp", "qpsolvers:osqp"), max_steps=1500):
    rows, captured = [], []
    for name in backends:
        s = sc.with_overrides(
            [f'affine.qp_solver="{name}"', f"control.t_max={max_steps * sc.control.dt}"]
        )
        c = make_controller(s, "mpc")
        if name == "osqp":
            _capture(c, captured)
        r = simulate(s, c)
        st = c.stats()
        rows.append((st["qp_solver"], st["solve_time_ms"]["median"],
                     st["solve_time_ms"]["p99"], st["solve_time_ms"]["max"],
                     st["qp_iterations"]["median"], st["qp_failures"], st["qp_rescues"],
                     r.steps))  # fmt: skip
    return rows, captured


def _capture(c: MpcController, out: list, every: int = 10, limit: int = 150) -> None:
    """Wrap the controller so that every ``every``-th built QP (state, data) is kept."""
    build = c.layout.build
    count = [0]

    def wrapped(st):
        data = build(st)
        count[0] += 1
        if count[0] % every == 0 and len(out) < limit and not st.short:
            out.append((st, data))
        return data

    c.layout.build = wrapped
    out.append(c)  # first entry: the controller (layout and offsets)


def targets_horizon(lin: np.ndarray, preview: np.ndarray, tangents: np.ndarray,
                    offsets: np.ndarray) -> np.ndarray:  # fmt: skip
    """Targets ``(H, N, 2)`` (m) at the points ``lin (H, 5)`` of z."""
    h, n = lin.shape[0], offsets.shape[0]
    out = np.empty((h, n, 2))
    for k in range(h):
        th, a, b, al, be = lin[k, 0], lin[k, 1], lin[k, 2], lin[k, 3], lin[k, 4]
        c, s = math.cos(th), math.sin(th)
        tx, ty = tangents[k, 0], tangents[k, 1]
        bx = preview[k, 0] + al * tx - be * ty
        by = preview[k, 1] + al * ty + be * tx
        for i in range(n):
            vx, vy = a * offsets[i, 0], b * offsets[i, 1]
            out[k, i, 0] = bx + c * vx - s * vy
            out[k, i, 1] = by + s * vx + c * vy
    return out


class IpoptBaseline:
    """The nonlinear step problem of a layout, built once (see module docstring)."""

    def __init__(self, c: MpcController) -> None:
        lay = self.lay = c.layout
        h, n, sl, nvk = (
            lay.settings.horizon,
            lay.derived.n_robots,
            lay.settings.obstacle_slots,
            lay.nvk,
        )
        self.n_lin_rows = lay.r_clear  # bounds are separate; rows n_var..r_clear are rates
        dz = ca.SX.sym("dz", lay.n_var)
        zlin = ca.SX.sym("zlin", lay.n_var)
        prev = ca.SX.sym("prev", h, 4)  # preview (2) and tangent (2) per step
        obs = ca.SX.sym("obs", h * n * sl, 3)  # centre (2), radius per clearance row
        z = zlin + dz
        a_rate = lay_matrix_rows(lay, lay.n_var, lay.r_clear)
        g = [ca.mtimes(ca.DM(a_rate), dz)]
        for k in range(h):
            zk = z[k * nvk : (k + 1) * nvk]
            z5 = ca.vertcat(zk[0], zk[1], zk[1], zk[2], zk[3]) if nvk == 4 else zk
            e = z[lay.i_soft[k - 1]] if k > 0 else 0
            for i in range(n):
                x = casadi_target(z5, prev[k, 0:2].T, prev[k, 2:4].T, ca.DM(c.offsets[i]))
                for q in range(sl):
                    r = (k * n + i) * sl + q
                    d = x - obs[r, 0:2].T
                    g.append(ca.sqrt(ca.dot(d, d) + 1e-12) - obs[r, 2] + e)
        self.pdm = ca.DM(lay.p_dense)
        qv = ca.SX.sym("q", lay.n_var)
        f = 0.5 * ca.mtimes([dz.T, self.pdm, dz]) + ca.dot(qv, dz)
        p = ca.vertcat(zlin, ca.vec(prev), ca.vec(obs), qv)
        self.solver = ca.nlpsol("step", "ipopt", {"x": dz, "p": p, "f": f, "g": ca.vertcat(*g)},
                                {"ipopt.print_level": 0, "print_time": False,
                                 "ipopt.sb": "yes", "ipopt.tol": 1e-6})  # fmt: skip
        self.c = c

    def solve(self, st, data) -> tuple[float, bool]:
        """IPOPT on the captured step; returns (seconds, success)."""
        lay = self.lay
        h, n, sl = lay.settings.horizon, lay.derived.n_robots, lay.settings.obstacle_slots
        lin5 = lay.to_lin5(st.lin)
        # the QP's obstacle slots: the `sl` nearest candidates of each robot at z̄

        tg = targets_horizon(lin5, st.preview, st.tangents, lay.offsets)
        obs = np.zeros((h * n * sl, 3))
        lbg_c = np.full(h * n * sl, -np.inf)
        m = len(st.radii)
        if m:
            d = np.linalg.norm(tg[:, :, None] - st.centres[None, None], axis=-1) - st.radii
            order = np.argsort(d, axis=-1)[:, :, :sl]
            for q in range(min(sl, m)):
                idx = order[:, :, q].ravel()
                rows = np.arange(h * n) * sl + q
                obs[rows, :2] = st.centres[idx]
                obs[rows, 2] = st.radii[idx]
                lbg_c[rows] = lay.derived.need
        obs[lbg_c == -np.inf, :2] = 1e6  # empty slots: far away, unconstrained
        p = np.r_[data.z_lin, np.column_stack([st.preview, st.tangents]).ravel(order="F"),
                  obs.ravel(order="F"), data.q]  # fmt: skip
        nr = lay.r_clear - lay.n_var
        lbg = np.r_[data.l[lay.n_var : lay.r_clear], lbg_c]
        ubg = np.r_[data.u[lay.n_var : lay.r_clear], np.full(h * n * sl, np.inf)]
        assert len(lbg) == nr + h * n * sl
        t0 = time.perf_counter()
        self.solver(x0=np.zeros(lay.n_var), p=p, lbx=data.l[: lay.n_var], ubx=data.u[: lay.n_var],
                    lbg=lbg, ubg=ubg)  # fmt: skip
        dt = time.perf_counter() - t0
        return dt, bool(self.solver.stats()["success"])


def lay_matrix_rows(lay, r0: int, r1: int) -> np.ndarray:
    """Dense rows ``r0:r1`` of A's (constant) pattern values: the rate rows."""
    a = np.zeros((lay.n_rows, lay.n_var))
    a[lay.coo_rows, lay.coo_cols] = lay._a_coo
    return a[r0:r1]


def obstacle_scene() -> tuple:
    """The paper formation among 5 moving circles and 5 convex polygons: ``(formation,
    obstacles, start, goal)``."""
    polygons = [
        [(30, 4.6), (32, 4.6), (32, 25), (30, 25)],  # a wall with a 9.2 m door
        [(30, -25), (32, -25), (32, -4.6), (30, -4.6)],
        [(50, 9), (65, 9), (65, 12), (50, 12)],  # shelves
        [(56, -12), (70, -12), (70, -8.5), (56, -8.5)],
        [(84, 7), (94, 7), (89, 13)],
    ]
    # (x where it crosses the path, time it is there (s), speed (m/s), up/down, radius)
    crossings = [(14, 16, 0.8, 1, 1.5), (42, 48, 0.6, -1, 2.0), (60, 62, 1.0, 1, 1.5),
                 (78, 80, 0.5, -1, 1.2), (98, 105, 0.9, 1, 2.0)]  # fmt: skip
    circles, velocities = [], []
    for x, t_cross, speed, sign, r in crossings:
        v = np.array([0.25 * speed, sign * speed])
        circles.append((tuple(np.array([x, 0.0]) - v * t_cross), r))
        velocities.append(v)
    obs = fo.Obstacles(circles=circles, polygons=polygons, circle_velocities=velocities)
    return fo.Formation.paper(), obs, (0.0, 0.0), (110.0, 0.0)


def own_loop(ctl, obs, moving: bool, t_max: float = 250.0, call_dt: float = 0.02) -> dict:
    """Drive ``ctl`` from a plant loop of our own at 100 Hz, calling it every
    ``call_dt`` s (``update_obstacles(obs.at(t))`` first when ``moving``); returns the
    controller's stats with the outcome, the smallest clearances and the median
    ``update_obstacles`` time."""
    f = ctl.formation
    nl, n = f.n_leaders, f.n_robots
    law = fo.FollowerLaw(f, kp=0.5, kv=3.0, kind="delayed")
    p = np.asarray(ctl.start) + f.nominal - f.nominal[:nl].mean(axis=0)
    v, a = np.zeros((n, 2)), np.zeros((n, 2))
    need = f.robot_radius + ctl.settings.margin + ctl.settings.lag_allowance
    dt, t, t_next = 0.01, 0.0, 0.0
    target_gap, robot_gap, update_s, done = math.inf, math.inf, [], False
    while t < t_max and not done:
        if t >= t_next - 1e-9:
            if moving:
                t0 = time.perf_counter()
                ctl.update_obstacles(obs.at(t))
                update_s.append(time.perf_counter() - t0)
            cmd = ctl.step(t, p, v)
            target_gap = min(target_gap, obs.at(t).min_clearance(ctl.applied.targets) - need)
            done = cmd.done or cmd.blocked
            t_next += call_dt
        acc = np.empty((n, 2))
        acc[:nl] = (5.0 * (cmd.targets - p[:nl]) - v[:nl]) / 0.1
        acc[nl:] = law.accelerations(p, v, a)
        v = v + dt * acc
        p = p + dt * v
        a, t = acc, t + dt
        robot_gap = min(robot_gap, obs.at(t).min_clearance(p, f.robot_radius))
    st = ctl.stats()
    st.update(reached=bool(cmd.done), t_end=t, target_gap=target_gap, robot_gap=robot_gap,
              update_ms=1e3 * float(np.median(update_s)) if update_s else 0.0)  # fmt: skip
    return st


def obstacle_table(repeat: int = 3) -> None:
    """Print table 3 (see module docstring): each case run ``repeat`` times, in
    alternation; the medians are those of the per-run medians."""
    sc = load_scenario("paper")
    f, obs, start, goal = obstacle_scene()
    runs: dict[str, list[dict]] = {"static": [], "mixed": []}
    for _ in range(repeat):
        runs["static"].append(own_loop(make_controller(sc, "mpc"), obstacles_of(sc), False))
        runs["mixed"].append(own_loop(fo.MpcController(f, obs, start, goal), obs, True))

    def med(rs, *keys):
        vals = []
        for r in rs:
            v = r
            for k in keys:
                v = v[k]
            vals.append(v)
        return float(np.median(vals))

    print(f"{'case (N = 7), ' + str(repeat) + ' runs':34} {'solve med ms':>12} {'p99 ms':>8} "
          f"{'step med ms':>11} {'ratio':>6} {'update ms':>9} {'goal':>5} {'t s':>6} "
          f"{'target gap':>10} {'robot gap':>9}")  # fmt: skip
    base = med(runs["static"], "solve_time_ms", "median")
    for label, rs in (("paper: 8 static circles", runs["static"]),
                      ("5 moving circles + 5 polygons", runs["mixed"])):  # fmt: skip
        solve = med(rs, "solve_time_ms", "median")
        print(f"{label:34} {solve:12.3f} {med(rs, 'solve_time_ms', 'p99'):8.3f} "
              f"{med(rs, 'step_time_ms', 'median'):11.3f} {solve / base:6.2f} "
              f"{med(rs, 'update_ms'):9.3f} {all(r['reached'] for r in rs)!s:>5} "
              f"{rs[0]['t_end']:6.1f} {min(r['target_gap'] for r in rs):10.3f} "
              f"{min(r['robot_gap'] for r in rs):9.3f}")  # fmt: skip
    ratios = [m["solve_time_ms"]["median"] / s_["solve_time_ms"]["median"]
              for m, s_ in zip(runs["mixed"], runs["static"], strict=True)]  # fmt: skip
    print(f"per-run ratios of the solve medians: {', '.join(f'{r:.2f}' for r in ratios)}")
    print()


def main() -> None:
    """Print the tables."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="N = 7 only")
    ap.add_argument("--obstacles", action="store_true", help="table 3 only")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case of table 3")
    args = ap.parse_args()
    obstacle_table(args.repeat)
    if args.obstacles:
        return
    cases = [("paper N=7", load_scenario("paper"))]
    if not args.quick:
        for n in (20, 50):
            cases.append((f"random N={n}", random_scenario(3, formation=grid_formation(n))))
    print(f"{'case':12} {'backend':16} {'median ms':>9} {'p99 ms':>8} {'max ms':>8} {'iters':>6} "
          f"{'fail':>5} {'rescue':>6} {'steps':>6}")  # fmt: skip
    ipopt_rows = []
    for label, sc in cases:
        rows, captured = _case(sc)
        for name, med, p99, mx, it, fail, resc, steps in rows:
            print(f"{label:12} {name:16} {med:9.3f} {p99:8.3f} {mx:8.3f} {it:6.0f} {fail:5d} "
                  f"{resc:6d} {steps:6d}")  # fmt: skip
        c, states = captured[0], captured[1:]
        if states and label.startswith(("paper", "random N=20")):
            base = IpoptBaseline(c)
            times, ok = zip(*(base.solve(st, d) for st, d in states), strict=True)
            ipopt_rows.append((label, 1e3 * np.median(times), 1e3 * np.percentile(times, 99),
                               sum(ok), len(ok), rows[0][1]))  # fmt: skip
    print()
    print(
        f"{'case':12} {'IPOPT med ms':>12} {'p99 ms':>8} {'success':>9} {'OSQP step ms':>12} {'ratio':>6}"
    )
    for label, med, p99, nok, nall, osqp in ipopt_rows:
        print(
            f"{label:12} {med:12.3f} {p99:8.3f} {nok:4d}/{nall:<4d} {osqp:12.3f} {med / osqp:6.1f}"
        )


if __name__ == "__main__":
    main()
