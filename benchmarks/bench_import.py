"""Benchmark of the import time of ``formation_opt`` (prints a table; not a timed test).

    python benchmarks/bench_import.py [--repeat 10]

Each statement runs in ``repeat`` fresh interpreters (warm: the files and numba's
on-disk cache are in the page cache after the first); the time is measured inside the
child around the statement alone (``time.perf_counter``), so the interpreter's own
start-up is not counted (``-P``: the working directory is not on the module path, so
``PYTHONPATH`` chooses the package). Printed: the median and the largest, in seconds,
and the heavy modules the statement loaded. Compare figures measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

#: Statements timed, from the bare package to the names that load the heavy parts.
STATEMENTS = (
    "import formation_opt",
    "from formation_opt import Formation, Obstacles, FollowerLaw, unicycle_command",
    "from formation_opt import HeuristicController, SafetyFilter",
    "from formation_opt import load_scenario, make_controller",
    "from formation_opt import MpcController",
)
#: Modules reported when a statement loads them.
HEAVY = ("numba", "scipy", "scipy.sparse", "scipy.spatial", "scipy.stats", "pydantic",
         "matplotlib", "dask", "casadi", "osqp", "daqp", "typer", "tomli_w")  # fmt: skip

CHILD = """
import json, sys, time
t0 = time.perf_counter()
{statement}
t = time.perf_counter() - t0
print(json.dumps([t, [m for m in {heavy!r} if m in sys.modules]]))
"""


def time_statement(statement: str, repeat: int) -> tuple[np.ndarray, list[str]]:
    """Seconds the statement took in each of ``repeat`` fresh interpreters, and the heavy
    modules it loaded."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    code = CHILD.format(statement=statement, heavy=HEAVY)
    times, loaded = [], []
    for _ in range(repeat + 1):  # the first run warms the caches and is not counted
        out = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True,
                             env=env, check=True).stdout  # fmt: skip
        t, loaded = json.loads(out.splitlines()[-1])
        times.append(t)
    return np.asarray(times[1:]), loaded


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; seconds, "
          f"{args.repeat} fresh interpreters each")  # fmt: skip
    print(f"{'statement':80s} {'median':>7s} {'max':>7s}   loads")
    for statement in STATEMENTS:
        t, loaded = time_statement(statement, args.repeat)
        print(f"{statement:80s} {np.median(t):7.3f} {t.max():7.3f}   {', '.join(loaded) or '–'}")


if __name__ == "__main__":
    main()
