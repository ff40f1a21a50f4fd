"""Seconds of the stability report for growing grid formations (prints figures; not a
timed test).

    python benchmarks/bench_stability.py [--sizes 7 50 200] [--cli]

For each N: a scenario with :func:`formation_opt.core.catalogue.grid_formation` (N robots,
free field, the default gains and dt = 0.02 s), then

- ``analyse`` — :func:`analysis.stability.analyse_scenario` (every loop: poles, dt scan,
  settling, H∞ gain, delay margin, noise gain);
- ``report`` — :func:`analysis.stability_report.write_stability_report` (the above plus the gain
  regions, the dt sweep, the figures and the files), i.e. what ``formation-opt
  stability`` does after loading;
- with ``--cli``, ``cli`` — the console script ``formation-opt stability FILE`` end to
  end in a fresh process (imports included).

Each after one warm-up (imports, numba's cache) in the same process. Wall-clock seconds,
and in brackets the CPU seconds the process used (the figure that other sessions on a
shared machine disturb least). The analysis and the report run on one BLAS thread
whatever ``OPENBLAS_NUM_THREADS`` says (:func:`formation_opt.core.blas.one_blas_thread`).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tomli_w

from analysis.stability import analyse_scenario
from analysis.stability_report import write_stability_report
from formation_opt.core.catalogue import grid_formation
from formation_opt.scenario.schema import scenario_from_dict


def grid_scenario_data(n: int) -> dict:
    """A free-field scenario of ``n`` robots in :func:`grid_formation`."""
    return {
        "name": f"grid{n}",
        "formation": grid_formation(n).as_table(),
        "mission": {"start": [0.0, 0.0], "goal": [40.0, 0.0]},
    }


def timed(fn) -> tuple[float, float]:
    """Wall-clock and CPU seconds of ``fn()`` (CPU: this process and its children)."""

    def cpu() -> float:
        own = resource.getrusage(resource.RUSAGE_SELF)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

    w0, c0 = time.perf_counter(), cpu()
    fn()
    return time.perf_counter() - w0, cpu() - c0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[7, 50, 200])
    parser.add_argument("--cli", action="store_true", help="also time the console script")
    args = parser.parse_args()
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"stability report on grid formations (OPENBLAS_NUM_THREADS={threads}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")  # fmt: skip
    head = f"{'N':>5} {'analyse s (cpu)':>16} {'report s (cpu)':>16}"
    print(head + (f" {'cli s (cpu)':>16}" if args.cli else ""))
    write_stability_report(scenario_from_dict(grid_scenario_data(7)), Path(tempfile.mkdtemp()))
    for n in args.sizes:
        scenario = scenario_from_dict(grid_scenario_data(n))
        cells = [timed(lambda: analyse_scenario(scenario))]  # noqa: B023
        with tempfile.TemporaryDirectory() as tmp:
            cells.append(timed(lambda: write_stability_report(scenario, Path(tmp) / "r")))  # noqa: B023
            if args.cli:
                path = Path(tmp) / f"grid{n}.toml"
                path.write_text(tomli_w.dumps(grid_scenario_data(n)))
                exe = Path(sys.executable).parent / "formation-opt"
                cmd = [str(exe), "stability", str(path), "--out", str(Path(tmp) / "cli")]
                cells.append(timed(lambda: subprocess.run(cmd, capture_output=True, check=False)))  # noqa: B023
        print(f"{n:>5} " + " ".join(f"{w:>8.2f} ({c:>5.2f})" for w, c in cells), flush=True)


if __name__ == "__main__":
    main()
