"""Recompute a run's safety and limits from its CSVs alone (trajectory.csv, obstacles.csv,
scenario.toml), independently of metrics.json: robot-robot and robot-obstacle contact at
every logged sample, speed and acceleration (finite differences of the logged
velocities) against the scenario's limits.

Run: ``python benchmarks/acceptance.py [--controller mpc] [--set KEY=VALUE ...] SCENARIO ...``
runs each scenario with ``control.log_every = 1`` into a temporary folder and prints one
line per run; ``--random N --seed S --field static|moving|polygons|mixed`` adds the
study's random fields (the same scenarios as ``formation-opt study --random N --seed S
--field F``); ``--jobs J`` runs J at once; ``--dirs DIR ...`` checks finished runs
instead. A last line counts goal / blocked / other ends and failed checks. Exit status 1
if any check fails or a run ends neither at the goal nor blocked. ``--summary DIR`` also
writes those counts and extremes to ``DIR/summary.json`` (with the command line), the
file ``formation-opt report`` reads the acceptance page's numbers from.

Unicycles: their inputs ``(v, ω)`` are recovered exactly from consecutive logged poses
(the heading change and the arc's chord), so the checks are the robot's own speed,
tangential acceleration and turn rate, and the look-ahead point's acceleration (second
differences of its logged positions), each against the limits up to the CSV's rounding.

``--sweep KEY=V1,V2,...`` runs every scenario at each value of one key and ends with one
line per value (goal count, median time to goal): the sensitivity to that key. The
heuristic's index-advance distance on limited robots, for example::

    python benchmarks/acceptance.py --controller heuristic --set robots.v_max=1.5 \\
        --set robots.a_max=1.5 --sweep control.ptar_min=0.05,0.2,0.5,0.75,1.0 paper doorway
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from formation_opt.geometry.obstacles import Obstacles
from formation_opt.scenario.random_field import FieldParams, random_scenarios
from formation_opt.scenario.schema import load_scenario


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
        if obs.static().n_circles or obs.n_polygons:  # static obstacles: all samples at once
            clear = obs.static().min_clearance(xy.reshape(-1, 2), radius)
        still = np.all(moving == 0.0, axis=1)
        if not still.all():  # moving circles at every sample's time: centre(t) = c0 + v t
            c = centres0[~still][None] + t[:, None, None] * moving[~still][None]  # (K, M, 2)
            d = np.linalg.norm(xy[:, :, None, :] - c[:, None, :, :], axis=-1)  # (K, N, M)
            clear = min(clear, float((d - radii[~still] - radius).min()))
    if (out / "obstacles.csv").exists():  # the obstacles as recorded agree with the scenario
        with open(out / "obstacles.csv", newline="") as fh:
            ob_rows = [r for r in csv.DictReader(fh) if r["kind"] == "circle"]
        circle_ids = [k for k, o in enumerate(sc.obstacles) if o.is_circle]
        for r in ob_rows[: 10 * max(len(circle_ids), 1)]:
            j = circle_ids.index(int(r["obstacle"]))
            t_row = float(r["t"]) if r["t"] else 0.0  # empty: a static obstacle, written once
            expect = centres0[j] + moving[j] * t_row
            assert np.allclose([float(r["x"]), float(r["y"])], expect, atol=1e-6), r
    metrics = json.loads((out / "metrics.json").read_text())
    speed = np.linalg.norm(vel, axis=-1).max()
    dt = np.diff(t)
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=-1) / dt[:, None]
    unicycle = {}
    if sc.robots.model == "unicycle":
        heading = np.array([float(r["heading"]) for r in rows]).reshape(len(t), n)
        unicycle = unicycle_figures(xy, heading, float(np.median(dt)), sc.robots.lookahead)
    return {
        "scenario": sc.name, "samples": len(t), "min_robot_gap_m": float(gap),
        "min_clearance_m": float(clear), "max_speed": float(speed),
        "max_acceleration": float(acc.max()) if acc.size else 0.0,
        "v_max": sc.robots.v_max, "a_max": sc.robots.a_max,
        "unicycle": sc.robots.model == "unicycle", "reached_goal": metrics["reached_goal"],
        "blocked": metrics["blocked"], "max_omega": metrics.get("max_omega"),
        "omega_max": sc.robots.omega_max, "time_to_goal": metrics.get("time_to_goal"),
        **unicycle,
    }  # fmt: skip


#: Positions and headings in ``trajectory.csv`` are rounded to 10 significant digits:
#: within this of the truth below 1000 m (m, rad).
CSV_ROUNDING = 0.5e-6


def unicycle_figures(xy: np.ndarray, heading: np.ndarray, dt: float, lookahead: float) -> dict:
    """A unicycle run's largest speed, tangential acceleration, turn rate and look-ahead
    point acceleration, recovered from its logged axle centres ``xy`` ``(K, N, 2)`` and
    headings ``(K, N)`` at step ``dt`` (``log_every = 1``), and the rounding allowance of
    each (the CSV's rounding through the differences)."""
    dtheta = (np.diff(heading, axis=0) + np.pi) % (2 * np.pi) - np.pi
    omega = dtheta / dt
    mid = heading[:-1] + 0.5 * dtheta
    chord = np.diff(xy, axis=0)
    along = chord[..., 0] * np.cos(mid) + chord[..., 1] * np.sin(mid)
    v = along / (dt * np.sinc(0.5 * dtheta / np.pi))
    point = xy + lookahead * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    point_acc = np.linalg.norm(np.diff(point, 2, axis=0), axis=-1) / dt**2
    q = CSV_ROUNDING
    return {
        "axle_speed": float(np.abs(v).max(initial=0.0)),
        "tangential_acceleration": float((np.abs(np.diff(v, axis=0)) / dt).max(initial=0.0)),
        "turn_rate": float(np.abs(omega).max(initial=0.0)),
        "point_acceleration": float(point_acc.max(initial=0.0)),
        "allow_speed": 4 * q / dt, "allow_rate": 2 * q / dt, "allow_acc": 8 * q / dt**2,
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
    if r["unicycle"] and "turn_rate" in r:
        for key, limit, allow in (
            ("axle_speed", "v_max", "allow_speed"), ("turn_rate", "omega_max", "allow_rate"),
            ("tangential_acceleration", "a_max", "allow_acc"),
            ("point_acceleration", "a_max", "allow_acc"),
        ):  # fmt: skip
            if r[key] > r[limit] * (1 + 1e-9) + r[allow]:
                bad.append(f"{key.replace('_', ' ')} {r[key]:.6f} > {limit} {r[limit]}")
    if not r["unicycle"]:  # a unicycle's logged velocity is its look-ahead point's
        if r["max_speed"] > r["v_max"] * (1 + 1e-9):
            bad.append(f"speed {r['max_speed']:.6f} > v_max {r['v_max']}")
        if r["max_acceleration"] > r["a_max"] * (1 + 1e-9):
            bad.append(f"acceleration {r['max_acceleration']:.6f} > a_max {r['a_max']}")
    return bad


def _run_and_check(name: str, out: Path, controller: str, sets: list[str]) -> dict:
    """Run scenario ``name`` (a built-in or a file) into ``out`` at ``log_every = 1`` and
    return its recomputed figures; the bulky CSVs are deleted afterwards."""
    cmd = [
        sys.executable,
        "-m",
        "formation_opt",
        "run",
        name,
        "--controller",
        controller,
        "--no-plots",
        "--out",
        str(out),
        "--set",
        "control.log_every=1",
    ]
    cmd += [x for s in sets for x in ("--set", s)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if not (out / "metrics.json").exists():
        return {"scenario": Path(name).stem, "error": proc.stderr.strip()[-300:]}
    r = check_run(out)
    shutil.rmtree(out, ignore_errors=True)
    return r


def _end(r: dict) -> str:
    """How a recomputed run ended: ``goal``, ``blocked`` or ``NO GOAL``."""
    return "goal" if r["reached_goal"] else ("blocked" if r["blocked"] else "NO GOAL")


def _line(r: dict) -> tuple[str, list[str]]:
    if "error" in r:
        return f"FAIL {r['scenario']:16s} no run: {r['error']}", ["no run"]
    bad = verdict(r)
    end = _end(r)
    if end == "NO GOAL":
        bad = [*bad, "ended neither at the goal nor blocked"]
    text = (f"{'FAIL' if bad else 'ok  '} {r['scenario']:16s} {end:8s} gap "
            f"{r['min_robot_gap_m']:7.3f} m  clearance {r['min_clearance_m']:7.3f} m  speed "
            f"{r['max_speed']:.4f}/{r['v_max']:g}  accel {r['max_acceleration']:.4f}/"
            f"{r['a_max']:g}  {'; '.join(bad)}")  # fmt: skip
    return text, bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*")
    ap.add_argument("--controller", default="mpc")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--dirs", nargs="*", default=[])
    ap.add_argument("--random", type=int, default=0, help="number of random fields")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random fields")
    ap.add_argument("--field", default="static", help="kind of random field")
    ap.add_argument("--jobs", type=int, default=1, help="runs at once")
    ap.add_argument("--sweep", default=None, help="KEY=V1,V2,...: every run at each value")
    ap.add_argument("--summary", type=Path, default=None, help="write DIR/summary.json")
    args = ap.parse_args()
    key, values = None, [None]
    if args.sweep:
        key, _, listed = args.sweep.partition("=")
        values = [v.strip() for v in listed.split(",") if v.strip()]
        if not key or not values:
            ap.error(f"--sweep: expected KEY=V1,V2,..., got {args.sweep!r}")
    tmp = tempfile.TemporaryDirectory()
    names = list(args.scenarios)
    if args.random:
        for sc in random_scenarios(args.random, args.seed, FieldParams(field=args.field)):
            path = Path(tmp.name) / f"{sc.name}.toml"
            path.write_text(sc.to_toml())
            names.append(str(path))
    results = []
    for d in args.dirs:
        results.append(check_run(Path(d)))
        print(_line(results[-1])[0], flush=True)
    runs = [(name, value) for value in values for name in names]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = {
            pool.submit(
                _run_and_check, name, Path(tmp.name) / f"run-{k}", args.controller,
                [*args.sets, *([] if key is None else [f"{key}={value}"])],
            ): value
            for k, (name, value) in enumerate(runs)
        }  # fmt: skip
        for fut in as_completed(futures):
            results.append({**fut.result(), "sweep_value": futures[fut]})
            label = "" if key is None else f"[{key}={futures[fut]}] "
            print(label + _line(results[-1])[0], flush=True)
    t = totals(results)
    print(f"{t['runs']} runs: goal {t['goal']}, blocked {t['blocked']}, other {t['other']}; "
          f"failed checks {t['failed_checks']} (obstacle contact in "
          f"{t['obstacle_contact_runs']} runs, robot contact in {t['robot_contact_runs']}); "
          f"min robot gap {t['min_robot_gap_m']:.3f} m, min clearance "
          f"{t['min_clearance_m']:.3f} m")  # fmt: skip
    if key is not None:
        print(sweep_table(key, values, results))
    if args.summary is not None:
        args.summary.mkdir(parents=True, exist_ok=True)
        argv = sys.argv[1:]
        k = argv.index("--summary")
        t["command"] = "python benchmarks/acceptance.py " + " ".join(argv[:k] + argv[k + 2 :])
        if key is not None:
            t["sweep"] = sweep_rows(key, values, results)
        (args.summary / "summary.json").write_text(json.dumps(t, indent=1) + "\n")
    return 1 if t["failed_checks"] else 0


def totals(results: list[dict]) -> dict:
    """The counts and extremes over the recomputed runs: ends (goal, blocked, other),
    runs with a failed check, with an obstacle or a robot contact, the smallest robot
    gap and clearance (m), the largest speed and acceleration (m/s, m/s²; a unicycle's
    look-ahead point), the largest turn rate (rad/s, unicycles) and the limits; for at
    most :data:`PER_RUN_MAX` runs, ``per_run``: each run's end and :data:`PER_RUN`."""
    ok = [r for r in results if "error" not in r]
    goal = sum(bool(r.get("reached_goal")) for r in results)
    blocked = sum(bool(r.get("blocked")) and not r.get("reached_goal") for r in results)
    gaps = [r["min_robot_gap_m"] for r in ok]
    clears = [r["min_clearance_m"] for r in ok]

    def largest(key: str) -> float | None:
        values = [r[key] for r in ok if r.get(key) is not None]
        return max(values) if values else None

    return {
        "runs": len(results), "goal": goal, "blocked": blocked,
        "other": len(results) - goal - blocked,
        "failed_checks": sum(bool(_line(r)[1]) for r in results),
        "obstacle_contact_runs": sum(c < 0 for c in clears),
        "robot_contact_runs": sum(g < 0 for g in gaps),
        "min_robot_gap_m": min(gaps, default=float("inf")),
        "min_clearance_m": min(clears, default=float("inf")),
        "max_speed": largest("max_speed"), "max_acceleration": largest("max_acceleration"),
        "max_omega": largest("max_omega") if any(r.get("unicycle") for r in ok) else None,
        "v_max": largest("v_max"), "a_max": largest("a_max"),
        "per_run": [
            {"scenario": r["scenario"], "sweep_value": r.get("sweep_value"),
             "end": _end(r), **{k: r.get(k) for k in PER_RUN}}
            for r in sorted(ok, key=lambda r: (r["scenario"], str(r.get("sweep_value"))))
        ] if len(results) <= PER_RUN_MAX else [],
    }  # fmt: skip


#: Figures kept per run in the summary (of at most :data:`PER_RUN_MAX` runs).
PER_RUN = ("min_robot_gap_m", "min_clearance_m", "max_speed", "max_acceleration", "time_to_goal")
PER_RUN_MAX = 20


def sweep_rows(key: str, values: list[str], results: list[dict]) -> list[dict]:
    """Per swept value of ``key``: ``value``, ``runs``, ``goal`` (goals reached) and
    ``median_time_to_goal`` (s; None without a goal)."""
    rows = []
    for value in values:
        rs = [r for r in results if r.get("sweep_value") == value]
        times = [r["time_to_goal"] for r in rs if r.get("reached_goal")]
        rows.append({"key": key, "value": value, "runs": len(rs), "goal": len(times),
                     "median_time_to_goal": float(np.median(times)) if times else None})  # fmt: skip
    return rows


def sweep_table(key: str, values: list[str], results: list[dict]) -> str:
    """One line per swept value: runs, goals reached and the median time to goal (s)."""
    lines = [f"{key:>20s}  runs  goal  median time to goal"]
    for row in sweep_rows(key, values, results):
        t = row["median_time_to_goal"]
        median = "–" if t is None else f"{t:.1f} s"
        lines.append(f"{row['value']:>20s}  {row['runs']:4d}  {row['goal']:4d}  {median}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
