"""The Python API as a user calls it, and the cost of each model of the MPC's rows.

Prints:

- ``MpcController.step`` on the paper scenario (N = 7) called from a plant loop of our
  own, every call timed with all its Python overhead: at 10 Hz (every call solves the
  QP) and at 50 Hz (one call in five solves), beside the QP solver alone (the
  backend's ``solve``) in the same calls and the rest of each call (the controller's
  own code);
- ``FollowerLaw.acceleration_of`` (one follower, delayed law);
- the per-step cost of each clearance-row model (``affine.model``): ``MpcController.step``
  at 10 Hz with each, and the rows of one QP build (N = 7, horizon 10, 3 slots: 210
  rows) through the compiled kernel and through the CasADi ``Function`` s
  (:class:`~formation_opt.control.mpc.casadi_model.CasadiRows`), on the arguments of
  every build of the paper run.

Run: ``python benchmarks/bench_api.py``. Numbers vary on a shared machine: compare the
ratios within one run.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

import formation_opt as fo
from formation_opt.scenario.build import formation_of, make_controller
from formation_opt.scenario.schema import load_scenario, scenario_from_dict


def _percentiles(ms: list[float]) -> str:
    a = np.asarray(ms)
    return f"median {np.median(a):.3f} ms, p99 {np.percentile(a, 99):.3f} ms (n = {len(a)})"


def mpc_step_times(
    rate_hz: float, model: str = "compiled"
) -> tuple[list[float], list[float], list[float]]:
    """Wall times (ms) of every ``step`` call, of the calls that solved, and of the QP
    solver alone in each call that solved (the backend's ``solve``: update, solve and
    any rescue; the sum over the call's attempts), with the clearance rows of ``model``
    (``affine.model``)."""
    base = load_scenario("paper").to_dict()
    sc = scenario_from_dict({**base, "affine": {**base["affine"], "model": model}})
    f = formation_of(sc)
    ctl = make_controller(sc, "mpc")
    solver_s = []
    backend = ctl._runner.backend  # the persistent solver of the run
    backend_solve = backend.solve

    def timed_solve(data):
        res = backend_solve(data)
        solver_s.append(res.solve_s)
        return res

    backend.solve = timed_solve
    law = fo.FollowerLaw(f, kind="delayed")
    nl, n = f.n_leaders, f.n_robots
    p = np.asarray(sc.mission.start) + f.nominal - f.nominal[:nl].mean(axis=0)
    v, a = np.zeros((n, 2)), np.zeros((n, 2))
    dt, t, t_next = 0.01, 0.0, 0.0
    every, solving, solver = [], [], []
    while t < 60.0:
        if t >= t_next - 1e-9:
            before = ctl.stats()["qp_steps"]
            solver_s.clear()
            t0 = time.perf_counter()
            cmd = ctl.step(t, p, v)
            ms = (time.perf_counter() - t0) * 1e3
            every.append(ms)
            if ctl.stats()["qp_steps"] > before:
                solving.append(ms)
                solver.append(sum(solver_s) * 1e3)
            t_next += 1.0 / rate_hz
        acc = np.empty((n, 2))
        acc[:nl] = (5.0 * (cmd.targets - p[:nl]) - v[:nl]) / 0.1
        acc[nl:] = law.accelerations(p, v, a)
        v, a = v + dt * acc, acc
        p = p + dt * v
        t += dt
    return every, solving, solver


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


def row_model_times(seconds: float = 30.0) -> dict[str, float]:
    """Median wall time (ms) of the clearance rows of one QP build, by row model, on
    the arguments of every build of the paper run's first ``seconds`` (10 Hz)."""
    from formation_opt.control.mpc.casadi_model import CasadiRows
    from formation_opt.control.mpc.model import clearance_rows

    sc = load_scenario("paper")
    ctl = make_controller(sc, "mpc")
    calls = []

    def recording_rows(*args):
        calls.append(args)
        return clearance_rows(*args)

    ctl.layout.rows = recording_rows
    f = formation_of(sc)
    p = np.asarray(sc.mission.start) + f.nominal - f.nominal[: f.n_leaders].mean(axis=0)
    for k in range(round(10 * seconds)):
        cmd = ctl.step(0.1 * k, p, np.zeros_like(p))
        p[: f.n_leaders] = cmd.targets  # leaders on their targets: the rows are under test
    out = {}
    for name, rows in (("compiled kernel (numba)", clearance_rows),
                       ("CasADi Functions (CasadiRows)", CasadiRows())):  # fmt: skip
        t = []
        for args in calls:
            t0 = time.perf_counter()
            rows(*args)
            t.append(time.perf_counter() - t0)
        out[name] = statistics.median(t) * 1e3
    return out


def main() -> None:
    for rate in (10.0, 50.0):
        every, solving, solver = mpc_step_times(rate)
        print(f"MpcController.step at {rate:g} Hz, N = 7: every call {_percentiles(every)}")
        print(f"    calls that solve the QP: {_percentiles(solving)}")
        print(f"    the QP solver alone in them: {_percentiles(solver)}")
        own = [call - qp for call, qp in zip(solving, solver, strict=True)]
        print(f"    the controller's own code in them (call - solver): {_percentiles(own)}")
    print(f"FollowerLaw.acceleration_of: median {follower_law_times():.1f} µs")
    steps = {}
    for model in ("compiled", "casadi"):
        _, solving, _ = mpc_step_times(10.0, model)
        steps[model] = float(np.median(solving))
        print(f"MpcController.step at 10 Hz, affine.model = {model!r}: {_percentiles(solving)}")
    step = steps["compiled"]
    print(f"clearance rows of one QP build (210 rows), against a {step:.3f} ms solving step:")
    for name, ms in row_model_times().items():
        print(f"    {name:30s} {ms:8.4f} ms = {100 * ms / step:5.1f} % of the step")


if __name__ == "__main__":
    main()
