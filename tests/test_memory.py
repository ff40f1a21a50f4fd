"""Memory of a run is O(K·N + M): metrics are reduced one sample at a time, and the
simulator's logs grow with the samples actually logged (not with t_max)."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from formation_opt.core.catalogue import grid_formation
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import make_controller
from formation_opt.sim.metrics import compute_metrics
from tests.conftest import make_scenario

MB = 2**20


def _peak(fn) -> tuple[object, int]:
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_metrics_of_many_obstacles_need_no_k_n_m_array():
    rng = np.random.default_rng(0)
    far = [{"center": [float(x), float(y)], "radius": 0.5}
           for x, y in rng.uniform(200, 400, size=(3000, 2))]  # fmt: skip
    sc = make_scenario(obstacles=far, control={"t_max": 20.0})
    result = simulate(sc, make_controller(sc, "heuristic"))
    k, n = result.positions.shape[:2]
    assert k * n * len(far) * 16 > 300 * MB  # what a (K, N, M, 2) array would take
    metrics, peak = _peak(lambda: compute_metrics(result))
    assert peak < 20 * MB
    assert metrics["min_clearance"] == pytest.approx(result.min_clearance.min(), abs=1e-12)


def test_metrics_of_many_robots_need_no_k_n2_array():
    sc = make_scenario(formation=grid_formation(400).as_table(),
                       mission={"followers_spread": 0.5}, control={"t_max": 2.0})  # fmt: skip
    result = simulate(sc, make_controller(sc, "heuristic"))
    k, n = result.positions.shape[:2]
    assert k * n * (n - 1) / 2 * 16 > 100 * MB  # what a (K, N², 2) array would take
    metrics, peak = _peak(lambda: compute_metrics(result))
    assert peak < 20 * MB
    brute = min(pdist(p).min() for p in result.positions) - 2 * 0.5
    assert metrics["min_inter_robot_distance"] == pytest.approx(brute, abs=1e-12)


def test_a_huge_t_max_allocates_only_what_is_logged():
    sc = make_scenario(control={"t_max": 1.9e6})  # 9.5e7 steps allowed, ~4,700 used
    result, peak = _peak(lambda: simulate(sc, make_controller(sc, "heuristic")))
    assert result.reached_goal
    assert peak < 50 * MB  # a preallocated log of t_max / dt samples would be ~10 GiB


def test_sample_log_grows_and_keeps_every_sample():
    from formation_opt.sim.sample_log import SampleLog

    class Cmd:
        theta, s_par, s_perp, path_index, centroid = 0.1, 0.9, 0.8, 3, (1.0, 2.0)

    log = SampleLog(n=4, nl=3, capacity=2)
    for k in range(37):
        p = np.full((4, 2), float(k))
        log.record(0.5 * k, p, -p, p[:3], Cmd, 0.01 * k, 1e-4 * k * k, 2.0 * k)
    a = log.arrays()
    assert log.capacity == 64
    assert a["t"].tolist() == [0.5 * k for k in range(37)]
    assert (a["positions"][:, 0, 0] == np.arange(37)).all()
    assert (a["velocities"][5] == -5.0).all() and a["path_index"].tolist() == [3] * 37
    assert a["min_clearance"][-1] == 72.0 and a["formation_error"][10] == pytest.approx(0.1)
    assert a["formation_error_ms"][10] == pytest.approx(0.01)
