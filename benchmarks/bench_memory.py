"""Peak memory (RSS) of whole runs (not a timed test: prints a table).

    python benchmarks/bench_memory.py [--plots] [--only obstacles|robots|long]

Each case is one ``formation-opt run`` (heuristic, outputs written) in its own process;
its peak resident set size is read with ``resource.getrusage(RUSAGE_CHILDREN)`` after it
exits. Cases:

- ``obstacles``: the paper formation through 10,000 random circular obstacles, run to
  ``t_max = 100`` s (K = 5001 samples);
- ``robots``: a 1000-robot grid formation, 10 s (K = 501 samples);
- ``long``: the paper scenario with ``t_max = 1.9e6`` s (it ends at the goal, ~105 s).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from formation_opt.core.catalogue import grid_formation, paper_formation
from formation_opt.scenario.schema import load_scenario, scenario_from_dict


def obstacle_field(n: int = 10_000, seed: int = 0) -> dict:
    """The paper formation from (0, 0) towards (2000, 0) through ``n`` circles of radius
    0.5–1.5 m scattered over a 2 km × 1 km field (none near the start or the goal)."""
    rng = np.random.default_rng(seed)
    start, goal = np.array([0.0, 0.0]), np.array([2000.0, 0.0])
    obstacles = []
    while len(obstacles) < n:
        c = rng.uniform([-100.0, -500.0], [2100.0, 500.0])
        if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) > 30.0:
            obstacles.append(
                {"center": c.round(3).tolist(), "radius": float(rng.uniform(0.5, 1.5))}
            )
    return {
        "name": f"field{n}",
        "formation": paper_formation().as_table(),
        "mission": {"start": start.tolist(), "goal": goal.tolist()},
        "obstacles": obstacles,
        "control": {"t_max": 100.0},
    }


def robot_grid(n: int = 1000) -> dict:
    """A ``n``-robot grid formation in free space, 10 s."""
    return {
        "name": f"grid{n}",
        "formation": grid_formation(n).as_table(),
        "mission": {"start": [0.0, 0.0], "goal": [200.0, 0.0], "followers_spread": 1.0},
        "control": {"t_max": 10.0},
    }


def long_paper() -> dict:
    return load_scenario("paper", ["control.t_max=1.9e6", "name=paper-long"]).to_dict()


CASES = {"obstacles": obstacle_field, "robots": robot_grid, "long": long_paper}


def peak_rss_mb(args: list[str]) -> tuple[float, float, int]:
    """Peak RSS (MB) and wall time (s) of one child process, and its exit status."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB, max over children
    if proc.returncode not in (0, 1):
        print(proc.stderr, file=sys.stderr)
    if after <= before:
        print("  (peak not above an earlier case's: run cases one by one with --only)")
    return after / 1024, wall, proc.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plots", action="store_true", help="also write the PNG figures")
    ap.add_argument("--only", choices=sorted(CASES), help="one case")
    opts = ap.parse_args()
    print(
        f"{'case':10s} {'N':>5s} {'M':>6s} {'K':>6s} {'peak RSS (MB)':>14s} {'wall (s)':>9s}  status"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name in [opts.only] if opts.only else list(CASES):
            sc = scenario_from_dict(CASES[name]())
            path = Path(tmp) / f"{name}.toml"
            path.write_text(sc.to_toml())
            out = Path(tmp) / f"{name}-out"
            cmd = [sys.executable, "-m", "formation_opt", "run", str(path), "--out", str(out)]
            rss, wall, code = peak_rss_mb(cmd + ([] if opts.plots else ["--no-plots"]))
            k = sum(1 for _ in open(out / "params.csv")) - 1 if (out / "params.csv").exists() else 0
            print(f"{name:10s} {sc.n_robots:5d} {len(sc.obstacles):6d} {k:6d} {rss:14.0f} "
                  f"{wall:9.1f}  exit {code}")  # fmt: skip


if __name__ == "__main__":
    main()
