"""The analysis of a 50-robot grid: the modal reduction and the sparse responses give the
closed-form answers, and the noise gain agrees with a simulation (the 200-robot timing is
in benchmarks/bench_stability.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.stability import analyse_scenario
from formation_opt.control.dynamics import exact_law_dt_limit
from formation_opt.core.catalogue import grid_formation
from formation_opt.scenario.schema import scenario_from_dict
from tests.test_analysis_sensing import simulate_delayed


@pytest.fixture(scope="module")
def grid50():
    sc = scenario_from_dict({
        "name": "grid50",
        "formation": grid_formation(50).as_table(),
        "mission": {"start": [0.0, 0.0], "goal": [40.0, 0.0]},
    })  # fmt: skip
    return analyse_scenario(sc)


def test_grid50_poles_limits_and_d(grid50):
    a = grid50
    nf = a.graph.n_followers
    assert a.stable and nf == 47
    kp, kv, h = 0.5, 3.0, 0.02
    exact = a.loop("follower_exact", "discrete")
    roots = np.roots([1.0, -(2 - h * kv - h * h * kp), 1 - h * kv])
    assert len(exact.poles) == 2 * nf
    for root in roots:  # each root N_f times, exactly
        assert np.sum(np.abs(exact.poles - root) < 1e-12) == nf
    assert exact.max_stable_dt == pytest.approx(exact_law_dt_limit(kp, kv), rel=1e-6)
    cont = a.loop("follower_exact", "continuous")
    assert np.allclose(np.sort(np.unique(np.round(cont.poles.real, 9))),
                       np.sort(np.roots([1.0, kv, kp]).real))  # fmt: skip
    # a D exists (L_ff is unit lower triangular) and is I
    assert a.d_used is not None and np.allclose(a.d_used, 1.0)
    # the delayed law's Jacobi matrix is nilpotent: its fast poles are all at z = 0
    delayed = a.loop("follower_delayed", "discrete")
    assert np.sum(np.abs(delayed.poles) < 1e-12) == nf


def test_grid50_settling_gains_and_delay(grid50):
    a = grid50
    for lp in a.loops:
        assert lp.stable, lp.name
        assert lp.settling_time_s is not None and lp.settling_time_s > 0
    # exact law: the formation error does not see the leaders; each follower's push
    # response settles like λ² + k_v λ + k_p (slowest pole −0.177 1/s: about 22.5 s)
    assert a.loop("follower_exact", "continuous").settling_time_s == pytest.approx(22.5, abs=0.2)
    assert a.loop("follower_exact", "discrete").leader_accel_to_error["hinf"] == 0.0
    nff = a.loop("follower_no_feedforward_with_D", "continuous").leader_accel_to_error
    assert nff["hinf"] >= nff["dc"] > 0
    for name in ("follower_exact", "follower_delayed", "follower_no_feedforward_with_D"):
        margin = a.loop(name, "discrete").delay_margin
        assert margin.capped and math.isclose(margin.seconds, 2.0)  # no follower cycles


def test_grid50_noise_gain_matches_simulation(grid50):
    a = grid50
    lp = a.loop("follower_exact", "discrete")
    law = a.laws["follower_exact"]
    burn, keep, chains = 3000, 3000, 60
    rng = np.random.default_rng(3)
    noise = rng.normal(size=(burn + keep, chains, a.graph.n_robots))
    p = simulate_delayed(a.graph, law, burn + keep, 0, np.zeros(a.graph.n_followers), noise,
                         chains)  # fmt: skip
    assert float(np.sqrt(np.mean(p[burn:] ** 2))) == pytest.approx(lp.noise.rms, rel=0.05)
