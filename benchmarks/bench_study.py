"""Study throughput: wall time of N random scenarios × controllers with 1 and 2 workers,
and the 1000-scenario study (measured with --big, else extrapolated).

Run:  python benchmarks/bench_study.py [--n 100] [--controllers heuristic,mpc]
                                       [--workers 1 2] [--big 1000] [--measure-big]

Prints figures; it is not a timed test. Controllers that cannot be built here (e.g. mpc
before it lands) are dropped with a note, so the numbers say what they measured.
"""

from __future__ import annotations

import argparse
import importlib
import tempfile
import time
from pathlib import Path

from formation_opt.scenario.random_field import random_scenarios
from formation_opt.study import run_study
from formation_opt.study.engines import default_workers


def available(names: list[str]) -> list[str]:
    """The controllers that can be built in this environment."""
    ok = []
    for name in names:
        try:
            importlib.import_module(f"formation_opt.control.{name}")
        except Exception as exc:
            print(f"note: controller {name!r} unavailable ({type(exc).__name__}: {exc}); skipped")
        else:
            ok.append(name)
    return ok


def timed_study(
    n: int, seed: int, controllers: list[str], workers: int, keep: Path | None = None
) -> tuple[float, dict]:
    """Wall time (s) of one study, pool start-up included, and its per-controller rows;
    with ``keep``, the study's outputs (tables and figures) are written there."""
    scs = random_scenarios(n, seed)
    with tempfile.TemporaryDirectory() as tmp:
        out = keep or Path(tmp)
        t0 = time.perf_counter()
        summary = run_study(scs, controllers, out, workers=workers, progress=False,
                            figures=keep is not None)  # fmt: skip
        wall = time.perf_counter() - t0
    return wall, {s["controller"]: s for s in summary.per_controller}


def main() -> None:
    """Parse the arguments, run the studies and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--controllers", default="heuristic,mpc")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--big", type=int, default=1000)
    ap.add_argument("--measure-big", action="store_true", help="run the big study for real")
    ap.add_argument("--keep", type=Path, help="keep the last N-scenario study's outputs here")
    args = ap.parse_args()
    ctrls = available([c for c in args.controllers.split(",") if c])
    print(f"cores available: {default_workers()}; controllers: {', '.join(ctrls)}")
    # warm the numba on-disk cache so the first measurement does not pay compilation
    timed_study(2, args.seed + 1, ctrls, 1)
    walls: dict[int, float] = {}
    for w in args.workers:
        keep = args.keep if w == args.workers[-1] else None
        wall, per = timed_study(args.n, args.seed, ctrls, w, keep)
        walls[w] = wall
        rows = args.n * len(ctrls)
        print(f"{args.n} scenarios × {len(ctrls)} controllers, {w} worker(s): {wall:7.2f} s "
              f"({rows / wall:6.1f} runs/s)")  # fmt: skip
        for c, s in per.items():
            print(f"    {c:10s} success {s['success_rate']:.3f}  collision "
                  f"{s['collision_rate']:.3f}  errors {s['errors']}  median run "
                  f"{s['wall_time_s_median']:.3f} s")  # fmt: skip
    base = min(walls)
    for w, wall in walls.items():
        if w != base:
            print(f"speed-up {base}→{w} workers: {walls[base] / wall:.2f}× (target ≥ 1.7× for 1→2)")
    top = max(walls)
    est = walls[top] * args.big / args.n
    print(f"{args.big} × {len(ctrls)} extrapolated from {args.n} on {top} workers: {est:.0f} s "
          f"({est / 60:.1f} min; target ≤ 10 min on 2 cores)")  # fmt: skip
    if args.measure_big:
        wall, _ = timed_study(args.big, args.seed, ctrls, top)
        print(f"{args.big} × {len(ctrls)} measured on {top} workers: {wall:.0f} s "
              f"({wall / 60:.1f} min)")  # fmt: skip


if __name__ == "__main__":
    main()
