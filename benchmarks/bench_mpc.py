"""Benchmark of one mpc controller step (data build + solve): persistent OSQP, DAQP and
qpsolvers' per-call OSQP on the same closed-loop states.

Run: ``/work/venv/bin/python benchmarks/bench_mpc.py`` (prints a table). Each case
replays a closed-loop mpc run (paper scenario at N = 7; a random field with
``grid_formation(n)`` at N = 20, 50) and times the controller's step with each backend.
The IPOPT baseline is not implemented yet.
"""

from __future__ import annotations

import time

import numpy as np

from formation_opt.controllers.mpc import MpcController
from formation_opt.formations import grid_formation
from formation_opt.random_field import random_scenario
from formation_opt.scenario import load_scenario
from formation_opt.simulator import simulate


def _case(sc, backends=("osqp", "daqp", "qpsolvers:osqp"), max_steps=1500):
    rows = []
    for name in backends:
        s = sc.with_overrides([f'affine.qp_solver="{name}"', f"control.t_max={max_steps * sc.control.dt}"])
        c = MpcController()
        t0 = time.perf_counter()
        r = simulate(s, c)
        st = c.stats()
        rows.append((name, st["solve_time_ms"]["median"], float(np.percentile(c.step_ms, 99)),
                     st["qp_iterations"]["median"], st["qp_failures"], r.steps,
                     time.perf_counter() - t0))  # fmt: skip
    return rows


def main() -> None:
    """Print the table."""
    cases = [("paper N=7", load_scenario("paper"))]
    for n in (20, 50):
        cases.append((f"random N={n}", random_scenario(3, formation=grid_formation(n))))
    print(f"{'case':12} {'backend':16} {'median ms':>9} {'p99 ms':>8} {'iters':>6} {'fail':>5} {'steps':>6}")
    for label, sc in cases:
        for name, med, p99, it, fail, steps, _ in _case(sc):
            print(f"{label:12} {name:16} {med:9.3f} {p99:8.3f} {it:6.0f} {fail:5d} {steps:6d}")


if __name__ == "__main__":
    main()
