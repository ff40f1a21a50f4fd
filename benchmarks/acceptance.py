"""Recompute a run's safety and limits from its CSVs alone (trajectory.csv, obstacles.csv,
scenario.toml), independently of metrics.json: robot-robot and robot-obstacle contact at
every logged sample, speed and acceleration (finite differences of the logged
velocities) against the scenario's limits.

Run: ``python benchmarks/acceptance.py [--controller mpc] [--set KEY=VALUE ...] SCENARIO ...``
runs each scenario with ``control.log_every = 1`` into a temporary folder and prints one
line per run; ``--dirs DIR ...`` checks finished runs instead. Exit status 1 if any
check fails.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from formation_opt.obstacles import Obstacles
from formation_opt.scenario import load_scenario


def check_run(out: Path) -> dict:
    """The recomputed figures of the run in ``out``."""
    sc = load_scenario(out / "scenario.toml")
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    n = sc.n_robots
    t = np.array([float(r["t"]) for r in rows[::n]])
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows]).reshape(len(t), n, 2)
    vel = np.array([[float(r["vx"]), float(r["vy"])] for r in rows]).reshape(len(t), n, 2)
    radius = sc.formation.robot_radius
    iu, ju = np.triu_indices(n, 1)
    gap = (np.linalg.norm(xy[:, iu] - xy[:, ju], axis=-1) - 2 * radius).min()
    polys = sc.obstacle_polygons()
    centres0, radii = sc.obstacle_arrays()
    moving = sc.obstacle_velocities()
    clear = np.inf
    if len(radii) or polys:
        obs = Obstacles.from_arrays(centres0, radii, moving, polys)
        clear = min(obs.at(float(tk)).min_clearance(xy[k], radius) for k, tk in enumerate(t))
    if (out / "obstacles.csv").exists():  # the obstacles as recorded agree with the scenario
        with open(out / "obstacles.csv", newline="") as fh:
            ob_rows = [r for r in csv.DictReader(fh) if r["kind"] == "circle"]
        circle_ids = [k for k, o in enumerate(sc.obstacles) if o.is_circle]
        for r in ob_rows[: 10 * max(len(circle_ids), 1)]:
            j = circle_ids.index(int(r["obstacle"]))
            expect = centres0[j] + moving[j] * float(r["t"])
            assert np.allclose([float(r["x"]), float(r["y"])], expect, atol=1e-6), r
    metrics = json.loads((out / "metrics.json").read_text())
    speed = np.linalg.norm(vel, axis=-1).max()
    dt = np.diff(t)
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=-1) / dt[:, None]
    return {
        "scenario": sc.name, "samples": len(t), "min_robot_gap_m": float(gap),
        "min_clearance_m": float(clear), "max_speed": float(speed),
        "max_acceleration": float(acc.max()) if acc.size else 0.0,
        "v_max": sc.robots.v_max, "a_max": sc.robots.a_max,
        "unicycle": sc.robots.model == "unicycle", "reached_goal": metrics["reached_goal"],
        "blocked": metrics["blocked"], "max_omega": metrics.get("max_omega"),
        "omega_max": sc.robots.omega_max,
    }  # fmt: skip


def verdict(r: dict) -> list[str]:
    """The failed checks of a recomputed run (empty: all pass)."""
    bad = []
    if r["min_robot_gap_m"] < 0:
        bad.append(f"robot contact ({r['min_robot_gap_m']:.3f} m)")
    if r["min_clearance_m"] < 0:
        bad.append(f"obstacle contact ({r['min_clearance_m']:.3f} m)")
    if r["unicycle"] and r["max_omega"] > r["omega_max"] * (1 + 1e-9):
        bad.append(f"turn rate {r['max_omega']:.6f} > omega_max {r['omega_max']}")
    if not r["unicycle"]:  # a unicycle's logged velocity is its look-ahead point's
        if r["max_speed"] > r["v_max"] * (1 + 1e-9):
            bad.append(f"speed {r['max_speed']:.6f} > v_max {r['v_max']}")
        if r["max_acceleration"] > r["a_max"] * (1 + 1e-9):
            bad.append(f"acceleration {r['max_acceleration']:.6f} > a_max {r['a_max']}")
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*")
    ap.add_argument("--controller", default="mpc")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--dirs", nargs="*", default=[])
    args = ap.parse_args()
    dirs = [Path(d) for d in args.dirs]
    tmp = tempfile.TemporaryDirectory()
    for name in args.scenarios:
        out = Path(tmp.name) / Path(name).stem
        cmd = [sys.executable, "-m", "formation_opt", "run", name, "--controller",
               args.controller, "--no-plots", "--out", str(out), "--set",
               "control.log_every=1"] + [x for s in args.sets for x in ("--set", s)]  # fmt: skip
        subprocess.run(cmd, capture_output=True, text=True, check=False)
        dirs.append(out)
    failed = 0
    for d in dirs:
        r = check_run(d)
        bad = verdict(r)
        failed += bool(bad)
        end = "goal" if r["reached_goal"] else ("blocked" if r["blocked"] else "NO GOAL")
        print(f"{'FAIL' if bad else 'ok  '} {r['scenario']:12s} {end:8s} gap {r['min_robot_gap_m']:7.3f} m  "
              f"clearance {r['min_clearance_m']:7.3f} m  speed {r['max_speed']:.4f}/"
              f"{r['v_max']:g}  accel {r['max_acceleration']:.4f}/{r['a_max']:g}  "
              f"{'; '.join(bad)}")  # fmt: skip
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
