"""Your own robot loop at 10 Hz: MPC leaders, the distributed follower law on each
follower, and (optionally) the safety filter between the commands and the robots.

The "robots" here are a plain double-integrator plant integrated at 100 Hz; replace
``read_state`` / ``send_accelerations`` with your robots' interface. No scenario file and
no output files are involved: only arrays.

Run: ``python examples/robot_loop.py [--heuristic] [--filter] [--rate HZ]``
"""

from __future__ import annotations

import argparse

import numpy as np

import formation_opt as fo


def main(rate_hz: float = 10.0, heuristic: bool = False, use_filter: bool = False) -> float:
    """Drive the paper's formation past two obstacles; returns the arrival time (s)."""
    formation = fo.Formation.paper(robot_radius=0.5)
    obstacles = fo.Obstacles(circles=[((40.0, 32.0), 2.0), ((55.0, 40.0), 2.5)])
    start, goal = (17.0, 10.0), (80.0, 70.0)
    leaders = fo.HeuristicController if heuristic else fo.MpcController
    ctl = leaders(formation, obstacles, start=start, goal=goal, s_min=0.6)
    law = fo.FollowerLaw(formation, kp=0.5, kv=3.0, kind="delayed")
    safety = None
    if use_filter:
        safety = fo.SafetyFilter(robot_radius=0.5, a_max=3.0, v_max=2.0, separation=0.1)

    n, nl = formation.n_robots, formation.n_leaders
    offsets = formation.nominal - formation.nominal[:nl].mean(axis=0)
    p = np.asarray(start) + offsets  # robots start in nominal shape about the start
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    kj, tau = 5.0, 0.1  # leaders: velocity k_j (target − p), reached with lag tau (1/s, s)
    dt_plant, t, t_next = 0.01, 0.0, 0.0
    cmd = None
    while t < 300.0:
        if t >= t_next - 1e-9:  # the control loop, at rate_hz
            cmd = ctl.step(t, p, v)
            if cmd.blocked:
                raise RuntimeError(f"controller blocked: {cmd.reason}")
            if cmd.done and formation.formation_error(p) < 0.05:
                return t
            t_next += 1.0 / rate_hz
        # leaders: the paper's single-integrator law as a velocity command with a lag
        a_cmd = np.empty((n, 2))
        a_cmd[:nl] = (kj * (cmd.targets - p[:nl]) - v[:nl]) / tau
        # followers: each runs its own law from its neighbours' states
        for i in range(nl, n):
            a_cmd[i] = law.acceleration_of(i, p, v, a)
        if safety is not None:
            a_cmd = safety.filter(p, v, a_cmd, obstacles, t=t)
        v = v + dt_plant * a_cmd
        p = p + dt_plant * v
        a = a_cmd
        t += dt_plant
    raise RuntimeError("goal not reached within 300 s")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=10.0, help="control rate (Hz)")
    ap.add_argument("--heuristic", action="store_true", help="the paper's rule for the leaders")
    ap.add_argument("--filter", action="store_true", help="CBF safety filter on every robot")
    args = ap.parse_args()
    print(f"goal reached at t = {main(args.rate, args.heuristic, args.filter):.1f} s")
