"""The Python API as a user calls it, and the cost of evaluating the MPC's CasADi model.

Prints:

- ``MpcController.step`` on the paper scenario (N = 7) called from a plant loop of our
  own, every call timed with all its Python overhead: at 10 Hz (every call solves the
  QP) and at 50 Hz (one call in five solves);
- ``FollowerLaw.acceleration_of`` (one follower, delayed law);
- the clearance rows of one QP step (N = 7, horizon 10, 3 slots: 210 rows) through the
  compiled kernel, through the CasADi ``Function`` of the same model (mapped over the
  rows), and through CasADi's generated C compiled with the system compiler (if any):
  the choice of the kernel is made on these numbers (at most 10 % of a step).

Run: ``python benchmarks/bench_api.py``. Numbers vary on a shared machine: compare the
ratios within one run.
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import formation_opt as fo
from formation_opt.scenario.build import formation_of, make_controller
from formation_opt.scenario.schema import load_scenario


def _percentiles(ms: list[float]) -> str:
    a = np.asarray(ms)
    return f"median {np.median(a):.3f} ms, p99 {np.percentile(a, 99):.3f} ms (n = {len(a)})"


def mpc_step_times(rate_hz: float) -> tuple[list[float], list[float]]:
    """Wall times (ms) of every ``step`` call and of the calls that solved."""
    sc = load_scenario("paper")
    f = formation_of(sc)
    ctl = make_controller(sc, "mpc")
    law = fo.FollowerLaw(f, kind="delayed")
    nl, n = f.n_leaders, f.n_robots
    p = np.asarray(sc.mission.start) + f.nominal - f.nominal[:nl].mean(axis=0)
    v, a = np.zeros((n, 2)), np.zeros((n, 2))
    dt, t, t_next = 0.01, 0.0, 0.0
    every, solving = [], []
    while t < 60.0:
        if t >= t_next - 1e-9:
            before = ctl.stats()["qp_steps"]
            t0 = time.perf_counter()
            cmd = ctl.step(t, p, v)
            ms = (time.perf_counter() - t0) * 1e3
            every.append(ms)
            if ctl.stats()["qp_steps"] > before:
                solving.append(ms)
            t_next += 1.0 / rate_hz
        acc = np.empty((n, 2))
        acc[:nl] = (5.0 * (cmd.targets - p[:nl]) - v[:nl]) / 0.1
        acc[nl:] = law.accelerations(p, v, a)
        v, a = v + dt * acc, acc
        p = p + dt * v
        t += dt
    return every, solving


def follower_law_times(repeat: int = 20000) -> float:
    """Median wall time (µs) of one ``acceleration_of`` call."""
    f = fo.Formation.paper()
    law = fo.FollowerLaw(f, kind="delayed")
    rng = np.random.default_rng(0)
    p, v, a = rng.normal(size=(3, 7, 2))
    times = []
    for k in range(repeat):
        t0 = time.perf_counter()
        law.acceleration_of(3 + k % 4, p, v, a)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def row_model_times(repeat: int = 300) -> dict[str, float]:
    """Median wall time (ms) of the 210 clearance rows of one step, by evaluator."""
    import casadi as ca

    from formation_opt.control.mpc.casadi_model import casadi_row_function
    from formation_opt.control.mpc.model import clearance_rows

    rng = np.random.default_rng(1)
    h, n, slots = 10, 7, 3
    lin = np.column_stack(
        [rng.normal(size=h), rng.uniform(0.6, 1, (h, 2)), rng.normal(size=(h, 2)) * 0.2]
    )
    preview = np.cumsum(np.ones((h, 2)), axis=0)
    tang = np.tile([1.0, 0.0], (h, 1))
    offsets = fo.Formation.paper().nominal - fo.Formation.paper().nominal[:3].mean(axis=0)
    centres = rng.normal(size=(4, 2)) * 20
    radii = np.full(4, 2.0)
    # static circles, no polygons (the rows the CasADi circle model below evaluates)
    args = (lin, preview, tang, offsets, centres, radii, np.zeros((4, 2)), np.zeros(h),
            np.zeros((0, 2)), np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64), slots)  # fmt: skip
    clearance_rows(*args)  # compile
    out = {}
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        clearance_rows(*args)
        t.append(time.perf_counter() - t0)
    out["compiled kernel (numba)"] = statistics.median(t) * 1e3
    # the same rows through CasADi: one column of inputs per row
    rows = h * n * slots
    fun = casadi_row_function().map(rows)
    z = np.repeat(lin, n * slots, axis=0).T
    geo = np.zeros((9, rows))
    r = 0
    for k in range(h):
        for i in range(n):
            for s in range(slots):
                geo[:, r] = np.r_[preview[k], tang[k], offsets[i], centres[s], radii[s]]
                r += 1
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fun(z, geo)
        t.append(time.perf_counter() - t0)
    out["CasADi Function (mapped SX)"] = statistics.median(t) * 1e3
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler:
        import subprocess

        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / "rows.c"
            cg = ca.CodeGenerator(src.name, {"with_header": False})
            cg.add(fun)
            cg.generate(str(Path(tmp)) + "/")
            lib = Path(tmp) / "rows.so"
            subprocess.run([compiler, "-O2", "-fPIC", "-shared", str(src), "-o", str(lib)],
                           check=True)  # fmt: skip
            ext = ca.external(fun.name(), str(lib))
            t = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                ext(z, geo)
                t.append(time.perf_counter() - t0)
            out["CasADi generated C (-O2)"] = statistics.median(t) * 1e3
    return out


def main() -> None:
    for rate in (10.0, 50.0):
        every, solving = mpc_step_times(rate)
        print(f"MpcController.step at {rate:g} Hz, N = 7: every call {_percentiles(every)}")
        print(f"    calls that solve the QP: {_percentiles(solving)}")
    print(f"FollowerLaw.acceleration_of: median {follower_law_times():.1f} µs")
    _, solving = mpc_step_times(10.0)
    step = float(np.median(solving))
    print(f"clearance rows of one step (210 rows), against a {step:.3f} ms solving step:")
    for name, ms in row_model_times().items():
        print(f"    {name:30s} {ms:8.4f} ms = {100 * ms / step:5.1f} % of the step")


if __name__ == "__main__":
    main()
