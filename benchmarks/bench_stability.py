"""Seconds of the stability report for growing grid formations (prints figures; not a
timed test).

    python benchmarks/bench_stability.py [--sizes 7 50 200] [--cli]

For each N: a scenario with :func:`formation_opt.formations.grid_formation` (N robots,
free field, the default gains and dt = 0.02 s), then

- ``analyse`` — :func:`analysis.stability.analyse_scenario` (every loop: poles, dt scan,
  settling, H∞ gain, delay margin, noise gain);
- ``report`` — :func:`analysis.report.write_stability_report` (the above plus the gain
  regions, the dt sweep, the figures and the files), i.e. what ``formation-opt
  stability`` does after loading;
- with ``--cli``, ``cli`` — the console script ``formation-opt stability FILE`` end to
  end in a fresh process (imports included).

Each after one warm-up (imports, numba's cache) in the same process. The BLAS thread
count matters on a loaded machine: compare with ``OPENBLAS_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tomli_w

from analysis.report import write_stability_report
from analysis.stability import analyse_scenario
from formation_opt.formations import grid_formation
from formation_opt.scenario import scenario_from_dict


def grid_scenario_data(n: int) -> dict:
    """A free-field scenario of ``n`` robots in :func:`grid_formation`."""
    return {
        "name": f"grid{n}",
        "formation": grid_formation(n).as_table(),
        "mission": {"start": [0.0, 0.0], "goal": [40.0, 0.0]},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[7, 50, 200])
    parser.add_argument("--cli", action="store_true", help="also time the console script")
    args = parser.parse_args()
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"stability report on grid formations (OPENBLAS_NUM_THREADS={threads})")
    print(f"{'N':>5} {'analyse (s)':>12} {'report (s)':>11}" + (f" {'cli (s)':>8}" if args.cli else ""))
    write_stability_report(scenario_from_dict(grid_scenario_data(7)), Path(tempfile.mkdtemp()))
    for n in args.sizes:
        scenario = scenario_from_dict(grid_scenario_data(n))
        t0 = time.perf_counter()
        analyse_scenario(scenario)
        t_analyse = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            write_stability_report(scenario, Path(tmp) / "report")
            t_report = time.perf_counter() - t0
            line = f"{n:>5} {t_analyse:>12.2f} {t_report:>11.2f}"
            if args.cli:
                path = Path(tmp) / f"grid{n}.toml"
                path.write_text(tomli_w.dumps(grid_scenario_data(n)))
                exe = Path(sys.executable).parent / "formation-opt"
                t0 = time.perf_counter()
                proc = subprocess.run([str(exe), "stability", str(path), "--out",
                                       str(Path(tmp) / "cli")], capture_output=True, text=True)  # fmt: skip
                t_cli = time.perf_counter() - t0
                line += f" {t_cli:>8.2f}" + ("" if proc.returncode in (0, 1) else " (failed)")
        print(line, flush=True)


if __name__ == "__main__":
    main()
