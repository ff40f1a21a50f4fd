"""A robot loop as a user writes it, at several controller rates: arrival time and
formation error per rate, with the leaders holding the last ``cmd.targets`` (zero-order
hold) or tracking ``ctl.reference(t)``.

The plant: double integrators at 100 Hz with ``v_max = 2 m/s``, ``a_max = 3 m/s²``
(semi-implicit Euler); the leaders run :class:`formation_opt.LeaderLaw` given the
formation (limited together, so that no robot's implied velocity or acceleration exceeds
``v_max`` or ``a_max``), each follower :meth:`formation_opt.FollowerLaw.acceleration_of`
(``kind="delayed"``); every robot's
command is limited as the robot would (:func:`~formation_opt.safety.robots.
limit_acceleration`). The controller is called every ``1 / rate`` s.

- ``hold``: the leaders track the last ``cmd.targets``; the followers are given the
  leaders' accelerations as finite differences of their measured velocities;
- ``reference``: the leaders track ``ctl.reference(t)`` sampled at every plant step; the
  followers are given the leaders' applied accelerations (each leader's
  :class:`~formation_opt.LeaderLaw` output: the plan's acceleration plus its correction,
  within the limits), as in the simulator.

The heuristic is given the robots' limits through its index-advance distance
(``ptar_min =`` :func:`formation_opt.limited_ptar_min`, the simulator's default for a
scenario with finite limits); the paper's 0.05 m stalls limited leaders at every path
point.

Arrival is the first call whose command says ``done``. The formation error is
``Formation.formation_error`` at every plant step from ``SETTLE`` s on (mean and max).

Each loop is flown with the leaders limited together (``LeaderLaw(..., formation=f)``)
and one by one (without it), for comparison.

Run: ``python benchmarks/bench_reference.py [--scenes paper,moving] [--controllers mpc]
[--leaders together,alone] [--out DIR]``; ``--out reports/robot-loop`` writes the
``summary.json`` whose numbers the README shows (``formation-opt report`` fills them in).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import formation_opt as fo
from formation_opt.core.atomic_files import write_json
from formation_opt.safety.robots import limit_acceleration

RATES = (5.0, 10.0, 50.0)
PLANT_DT = 0.01
V_MAX, A_MAX, KJ = 2.0, 3.0, 5.0
#: The formation error is measured from this time on (s).
SETTLE = 10.0


@dataclass(frozen=True)
class Scene:
    """A mission: the formation, the obstacles, the centroid's start and goal."""

    formation: fo.Formation
    obstacles: fo.Obstacles
    start: tuple[float, float]
    goal: tuple[float, float]
    t_max: float


@dataclass(frozen=True)
class Flight:
    """How one loop went."""

    arrival: float | None
    error_mean: float
    error_max: float
    min_clearance: float
    reason: str


def paper_scene() -> Scene:
    """The built-in ``paper`` scenario's formation, obstacles, start and goal."""
    from formation_opt.scenario.build import formation_of, obstacles_of

    sc = fo.load_scenario("paper")
    return Scene(formation_of(sc), obstacles_of(sc), tuple(sc.mission.start),
                 tuple(sc.mission.goal), 300.0)  # fmt: skip


def moving_scene() -> Scene:
    """The paper's formation on a field of static circles with three circles crossing
    the way at 0.3–0.5 m/s."""
    circles = [((35.0, 30.0), 3.0), ((60.0, 40.0), 3.5), ((45.0, 65.0), 3.0),
               ((30.0, 50.0), 2.0), ((70.0, 20.0), 2.5), ((62.0, 62.0), 2.0)]  # fmt: skip
    velocities = [(0.0, 0.0)] * 3 + [(0.4, 0.0), (0.0, 0.3), (-0.5, 0.0)]
    obstacles = fo.Obstacles(circles=circles, circle_velocities=velocities)
    return Scene(fo.Formation.paper(robot_radius=0.5), obstacles, (17.0, 10.0),
                 (80.0, 80.0), 300.0)  # fmt: skip


SCENES: dict[str, Callable[[], Scene]] = {"paper": paper_scene, "moving": moving_scene}


def fly(scene: Scene, controller: str, rate_hz: float, mode: str, together: bool = True) -> Flight:
    """One mission of the loop (module docstring) at ``rate_hz`` in ``mode``
    (``"hold"`` or ``"reference"``); ``together=False``: the leaders limited one by one
    (``LeaderLaw`` without the formation)."""
    f, obs = scene.formation, scene.obstacles
    if controller == "mpc":
        ctl = fo.MpcController(f, obs, start=scene.start, goal=scene.goal)
    else:
        ptar_min = fo.limited_ptar_min(V_MAX, A_MAX, KJ, fo.PlannerSettings().step)
        ctl = fo.HeuristicController(f, obs, start=scene.start, goal=scene.goal,
                                     ptar_min=ptar_min)  # fmt: skip
    law = fo.FollowerLaw(f, kp=0.5, kv=3.0, kind="delayed")
    lead = fo.LeaderLaw(kj=KJ, v_max=V_MAX, a_max=A_MAX, dt=PLANT_DT,
                        formation=f if together else None)  # fmt: skip
    n, nl = f.n_robots, f.n_leaders
    p = np.asarray(scene.start) + f.nominal - f.nominal[:nl].mean(axis=0)
    v, a = np.zeros((n, 2)), np.zeros((n, 2))
    v_prev = v.copy()
    zero = np.zeros((nl, 2))
    period, errors, worst = 1.0 / rate_hz, [], math.inf
    k_call, cmd = 0, None
    steps = round(scene.t_max / PLANT_DT)
    for k in range(steps):
        t = k * PLANT_DT
        if t >= k_call * period - 1e-9:  # the controller's call
            cmd = ctl.step(t, p, v)
            k_call += 1
            if cmd.blocked:
                return Flight(None, math.nan, math.nan, worst, cmd.reason)
            if cmd.done:
                e = np.asarray(errors)
                return Flight(t, float(e.mean()), float(e.max()), worst, "done")
        command = np.empty((n, 2))
        if mode == "reference":
            command[:nl] = lead.accelerations(p, v, ctl.reference(t))
            known_a = command[:nl]  # the leaders' applied accelerations
        else:
            command[:nl] = lead.accelerations(p, v, fo.Reference(t, cmd.targets, zero, zero))
            known_a = (v[:nl] - v_prev[:nl]) / PLANT_DT  # finite differences
        acc = a.copy()
        acc[:nl] = known_a
        for i in range(nl, n):
            command[i] = law.acceleration_of(i, p, v, acc)
        a = limit_acceleration(v, command, A_MAX, V_MAX, PLANT_DT)
        v_prev = v
        v = v + PLANT_DT * a
        p = p + PLANT_DT * v
        if t >= SETTLE:
            errors.append(f.formation_error(p))
        worst = min(worst, float(obs.at(t).clearance(p, f.robot_radius).min()))
    e = np.asarray(errors)
    return Flight(None, float(e.mean()), float(e.max()), worst, "t_max")


def spread(values: list[float | None]) -> float:
    """``(max − min) / min`` of arrival times or errors (inf if one is missing)."""
    if any(x is None for x in values):
        return math.inf
    return (max(values) - min(values)) / min(values)


def main(scenes: list[str], controllers: list[str], limits: list[str], out: Path | None) -> None:
    """Print one line per scene, controller, leader limits, mode and rate, and the
    spreads per mode; with ``out``, also write them to ``out/summary.json``."""
    print(f"{'scene':8} {'ctl':9} {'leaders':8} {'mode':9} {'Hz':>4} {'arrival s':>9} "
          f"{'err mean':>8} {'err max':>8} {'clear':>6} {'wall s':>6}")  # fmt: skip
    flights, spreads = [], []
    for name in scenes:
        scene = SCENES[name]()
        for c in controllers:
            for lim in limits:
                for mode in ("hold", "reference"):
                    row = {"scene": name, "controller": c, "leaders": lim, "mode": mode}
                    got = []
                    for rate in RATES:
                        w0 = time.perf_counter()
                        fl = fly(scene, c, rate, mode, together=lim == "together")
                        got.append(fl)
                        arr = "-" if fl.arrival is None else f"{fl.arrival:.2f}"
                        print(f"{name:8} {c:9} {lim:8} {mode:9} {rate:4.0f} {arr:>9} "
                              f"{fl.error_mean:8.4f} {fl.error_max:8.3f} "
                              f"{fl.min_clearance:6.2f} {time.perf_counter() - w0:6.1f}  "
                              f"{fl.reason}", flush=True)  # fmt: skip
                        flights.append({**row, "rate_hz": rate, "arrival_s": fl.arrival,
                                        "error_mean_mm": 1e3 * fl.error_mean,
                                        "error_max_m": fl.error_max,
                                        "min_clearance_m": fl.min_clearance,
                                        "reason": fl.reason})  # fmt: skip
                    arrival = spread([f.arrival for f in got])
                    error = spread([f.error_mean for f in got])
                    spreads.append({**row, "arrival_spread": arrival, "error_spread": error})
                    print(f"{name:8} {c:9} {lim:8} {mode:9} spread of arrival "
                          f"{100 * arrival:.1f} %, of mean error {100 * error:.1f} %")  # fmt: skip
    if out is not None:
        plant = {"dt_s": PLANT_DT, "v_max": V_MAX, "a_max": A_MAX, "kj": KJ,
                 "rates_hz": list(RATES), "error_from_s": SETTLE}  # fmt: skip
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "summary.json", {"plant": plant, "flights": flights, "spreads": spreads})
        print(f"written: {out / 'summary.json'}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="paper,moving")
    ap.add_argument("--controllers", default="mpc,heuristic")
    ap.add_argument(
        "--leaders",
        default="together,alone",
        help="together (LeaderLaw given the formation), alone (one by one)",
    )
    ap.add_argument("--out", type=Path, help="also write DIR/summary.json")
    args = ap.parse_args()
    main(args.scenes.split(","), args.controllers.split(","), args.leaders.split(","), args.out)
