"""Steps per second of the heuristic closed loop (not a timed test: prints figures).

    python benchmarks/bench_heuristic.py [--repeat 5]

Measures the simulation loop alone (``simulate``: controller + plant + logging, outputs
not written) on the paper scenario (N = 7) and on a 50-robot grid formation, after one
warm-up run that triggers numba's JIT (cached on disk after the first process).
Also prints the ratio to a plain-numpy reference loop measured in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from formation_opt.core.catalogue import grid_formation
from formation_opt.core.formation import Formation
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import make_controller
from formation_opt.scenario.random_field import FieldParams, random_scenario
from formation_opt.scenario.schema import load_scenario


def steps_per_second(scenario, repeat: int) -> tuple[float, int]:
    simulate(scenario, make_controller(scenario, "heuristic"))  # warm-up / JIT
    rates, steps = [], 0
    for _ in range(repeat):
        r = simulate(scenario, make_controller(scenario, "heuristic"))
        rates.append(r.steps / r.loop_wall_time_s)
        steps = r.steps
    return statistics.median(rates), steps


def numpy_reference(scenario, n_steps: int = 20000) -> float:
    """A plain numpy loop of the same per-step work (heuristic + exact law + logging)."""
    g = Formation.from_settings(scenario.formation)
    nl, n = g.n_leaders, g.n_robots
    gm, off = g.target_map, g.nominal_leader_offsets
    centres, radii = scenario.obstacle_arrays()
    p = np.zeros((n, 2))
    p[:nl] = off
    v = np.zeros((n, 2))
    vl_prev = np.zeros((nl, 2))
    log = np.empty((n_steps, n, 2))
    h, kp, kv, kj = 0.02, 0.5, 3.0, 5.0
    target = np.array([50.0, 50.0])
    t0 = time.perf_counter()
    for k in range(n_steps):
        cm = p[:nl].mean(axis=0)
        d = target - cm
        theta = np.arctan2(d[1], d[0])
        dist = (np.linalg.norm(centres - cm, axis=1) - radii).min() if len(radii) else 99.0
        s = min(1.0, dist / 12.68)
        c, sn = np.cos(theta), np.sin(theta)
        tar = target + off @ (s * np.array([[c, -sn], [sn, c]])).T
        vl = -kj * (p[:nl] - tar)
        al = (vl - vl_prev) / h
        vplus = v[nl:] + h * gm @ al
        acc = gm @ al - kp * (p[nl:] - gm @ p[:nl]) - kv * (vplus - gm @ vl)
        v[nl:] += h * acc
        p[nl:] += h * v[nl:]
        p[:nl] += h * vl
        vl_prev = vl
        log[k] = p
    return n_steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    paper = load_scenario("paper")
    big = random_scenario(
        7,
        FieldParams(n_obstacles=(8, 8), endpoint_clearance=40.0, start=(10, 10), goal=(90, 90)),
        formation=grid_formation(50),
        name="grid50",
        base={"control": {"t_max": 200.0}},
    )
    print(
        f"{'scenario':10s} {'N':>3s} {'steps':>7s} {'steps/s':>10s} {'numpy ref':>10s} {'ratio':>6s}"
    )
    for sc in (paper, big):
        rate, steps = steps_per_second(sc, args.repeat)
        ref = numpy_reference(sc)
        print(
            f"{sc.name:10s} {sc.n_robots:3d} {steps:7d} {rate:10.0f} {ref:10.0f} {rate / ref:6.1f}"
        )


if __name__ == "__main__":
    main()
