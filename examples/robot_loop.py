"""Your own robot loop: a 10 Hz formation controller over a 100 Hz plant. The leaders
track the controller's reference (``ctl.reference(t)``, sampled at every plant step)
with ``LeaderLaw``, limited together (``formation=``: no robot is asked for more than
its ``v_max`` and ``a_max``, since the followers have the leaders' limits); each
follower runs the distributed law on board with the accelerations the leaders apply,
and (optionally) the safety filter sits between the commands and the robots.

The "robots" here are double integrators integrated at 100 Hz with 2 m/s and 3 m/s²
limits; replace the three marked lines with your robots' interface (read the state,
send the accelerations). No scenario file and no output files are involved: only
arrays. With ``--filter`` the mission is also flown without the filter, and the example
prints what the filter cost: how many plant steps it changed a command in, and the
arrival time with and without it.

Run: ``python examples/robot_loop.py [--heuristic] [--filter] [--rate HZ]``
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

import formation_opt as fo
from formation_opt.safety.robots import limit_acceleration

PLANT_DT = 0.01  # the robots' (motor) loop, s
V_MAX, A_MAX = 2.0, 3.0  # the robots' limits, m/s and m/s²


@dataclass(frozen=True)
class Mission:
    """How a mission went."""

    arrival: float
    """When the controller said done (s)."""
    filtered_steps: int
    """Plant steps in which the safety filter changed at least one command."""
    steps: int
    """Plant steps flown."""


def fly(rate_hz: float = 10.0, heuristic: bool = False, use_filter: bool = False) -> Mission:
    """Drive the paper's formation past two obstacles.

    Parameters
    ----------
    rate_hz
        The controller's call rate (Hz); the plant runs at 1 / PLANT_DT.
    heuristic
        The paper's rule for the leaders instead of the MPC.
    use_filter
        The CBF safety filter on every robot's command (with the plant's step).

    Raises
    ------
    RuntimeError
        When the controller blocks or the goal is not reached within 300 s.
    """
    formation = fo.Formation.paper(robot_radius=0.5)
    obstacles = fo.Obstacles(circles=[((40.0, 32.0), 2.0), ((55.0, 40.0), 2.5)])
    start, goal = (17.0, 10.0), (80.0, 70.0)
    if heuristic:  # the paper's rule, told the robots' limits (its index-advance distance)
        ptar_min = fo.limited_ptar_min(V_MAX, A_MAX, 5.0, fo.PlannerSettings().step)
        ctl = fo.HeuristicController(formation, obstacles, start=start, goal=goal,
                                     s_min=0.6, ptar_min=ptar_min)  # fmt: skip
    else:
        ctl = fo.MpcController(formation, obstacles, start=start, goal=goal, s_min=0.6)
    follow = fo.FollowerLaw(formation, kp=0.5, kv=3.0, kind="delayed")
    lead = fo.LeaderLaw(kj=5.0, v_max=V_MAX, a_max=A_MAX, dt=PLANT_DT, formation=formation)
    safety = None
    if use_filter:  # the filter's barriers are discretised with the plant's step
        safety = fo.SafetyFilter(robot_radius=0.5, a_max=A_MAX, v_max=V_MAX,
                                 separation=0.1, dt=PLANT_DT)  # fmt: skip

    n, nl = formation.n_robots, formation.n_leaders
    offsets = formation.nominal - formation.nominal[:nl].mean(axis=0)
    p = np.asarray(start) + offsets  # robots start in nominal shape about the start
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    period, calls, filtered = 1.0 / rate_hz, 0, 0
    for k in range(round(300.0 / PLANT_DT)):
        t = k * PLANT_DT
        # (your robots) p, v = read_state()
        if t >= calls * period - 1e-9:  # the controller's loop, at rate_hz
            cmd = ctl.step(t, p, v)
            calls += 1
            if cmd.blocked:
                raise RuntimeError(f"controller blocked: {cmd.reason}")
            if cmd.done:
                return Mission(t, filtered, k)
        ref = ctl.reference(t)  # the plan between calls: targets, velocities, accelerations
        a_cmd = np.empty((n, 2))
        a_cmd[:nl] = lead.accelerations(p, v, ref)
        known = a.copy()  # what the followers know: the accelerations the leaders apply
        known[:nl] = a_cmd[:nl]  # and the followers' last ones
        for i in range(nl, n):  # each follower's own law, from its neighbours' rows
            a_cmd[i] = follow.acceleration_of(i, p, v, known)
        if safety is not None:
            a_cmd = safety.filter(p, v, a_cmd, obstacles, t=t)
            filtered += bool(safety.last_active.any())
        # (your robots) send_accelerations(a_cmd); here: the plant, within its limits
        a = limit_acceleration(v, a_cmd, A_MAX, V_MAX, PLANT_DT)
        v = v + PLANT_DT * a
        p = p + PLANT_DT * v
    raise RuntimeError("goal not reached within 300 s")


def main(rate_hz: float = 10.0, heuristic: bool = False, use_filter: bool = False) -> float:
    """Fly the mission, print the arrival time (and with the filter what it cost); returns
    the arrival time (s)."""
    run = fly(rate_hz, heuristic, use_filter)
    print(f"goal reached at t = {run.arrival:.1f} s")
    if use_filter:
        free = fly(rate_hz, heuristic, False)
        share = 100.0 * run.filtered_steps / run.steps
        print(f"the safety filter changed a command in {run.filtered_steps} of {run.steps} "
              f"plant steps ({share:.0f} %); without it: goal reached at t = "
              f"{free.arrival:.1f} s, so the filter cost {run.arrival - free.arrival:+.1f} s")  # fmt: skip
    return run.arrival


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=10.0, help="control rate (Hz)")
    ap.add_argument("--heuristic", action="store_true", help="the paper's rule for the leaders")
    ap.add_argument("--filter", action="store_true", help="CBF safety filter on every robot")
    args = ap.parse_args()
    main(args.rate, args.heuristic, args.filter)
