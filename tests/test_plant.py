"""The simulated robots: limits never exceeded, the general plant equal to the ideal one
without limits, unicycles, and the safety filter inside the closed loop."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_opt.control.dynamics import make_follower_law
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import (
    formation_of,
    initial_positions,
    make_controller,
    obstacles_of,
)
from formation_opt.scenario.schema import load_scenario, scenario_from_dict
from formation_opt.sim.metrics import compute_metrics
from formation_opt.sim.plant import Plant, RobotModel


def _plant(robots: RobotModel, law: str = "exact"):
    sc = load_scenario("paper")
    f = formation_of(sc)
    m = make_follower_law(f, law, None, (0.5, 3.0))
    p0 = initial_positions(sc, f, obstacles_of(sc))
    return Plant(f, m, (0.5, 3.0, 5.0), 0.02, robots, None, obstacles_of(sc), p0), f


@pytest.mark.parametrize("law", ["exact", "delayed", "no_feedforward"])
def test_general_plant_equals_the_ideal_one_without_binding_limits(law):
    """Limits far beyond anything reached take the general path (law, limit,
    integrate) and give the ideal plant's trajectory."""
    ideal, _ = _plant(RobotModel(), law)
    big, _ = _plant(RobotModel(v_max=1e9, a_max=1e12), law)
    assert ideal.ideal and not big.ideal
    rng = np.random.default_rng(2)
    targets = ideal.p[:3] + rng.normal(size=(3, 2))
    for k in range(300):
        if k % 50 == 0:
            targets = targets + rng.normal(size=(3, 2))
        ideal.step(k * 0.02, targets)
        big.step(k * 0.02, targets)
    np.testing.assert_allclose(big.p, ideal.p, atol=1e-9)
    np.testing.assert_allclose(big.v, ideal.v, atol=1e-9)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.floats(0.2, 3.0),
    st.floats(0.2, 5.0),
    st.sampled_from(["exact", "delayed", "no_feedforward"]),
    st.integers(0, 10_000),
)
def test_speed_and_acceleration_limits_are_never_exceeded(v_max, a_max, law, seed):
    """Random target jumps (the paper's heuristic jumps θ by 49° at once): every step's
    speed and applied acceleration stay within the limits, for every robot."""
    plant, _ = _plant(RobotModel(v_max=v_max, a_max=a_max), law)
    rng = np.random.default_rng(seed)
    targets = plant.p[:3].copy()
    for k in range(150):
        if k % 20 == 0:
            targets = targets + rng.normal(scale=10.0, size=(3, 2))
        plant.step(k * 0.02, targets)
        assert np.linalg.norm(plant.v, axis=1).max() <= v_max * (1 + 1e-9)
        assert np.linalg.norm(plant.a, axis=1).max() <= a_max * (1 + 1e-9)


def test_unicycles_keep_their_limits_and_reach_the_goal():
    sc = load_scenario("corridor").with_overrides(
        [
            'robots.model="unicycle"',
            "robots.v_max=2.0",
            "robots.a_max=3.0",
            "robots.omega_max=1.5",
        ]
    )
    r = simulate(sc, make_controller(sc, "mpc"))
    m = compute_metrics(r)
    assert m["reached_goal"] and not m["collision_all_steps"] and not m["robot_contact"]
    assert m["max_omega"] <= 1.5 + 1e-9
    assert m["max_speed"] <= 2.0 + 1e-9
    assert r.headings is not None and np.ptp(r.headings) > 0.1  # they really turned


def _crossing(filter_name: str):
    """Four followers start in each other's slots: they must cross the formation."""
    base = load_scenario("paper").to_dict()
    base["obstacles"] = []
    nominal = np.array(base["formation"]["nominal"])
    slots = nominal - nominal[:3].mean(axis=0)
    base["mission"] = {
        "start": [0.0, 0.0], "goal": [30.0, 0.0],
        "followers_start": slots[[6, 5, 4, 3]].tolist(),
    }  # fmt: skip
    base["robots"] = {"v_max": 2.0, "a_max": 3.0}
    base["safety"] = {"filter": filter_name, "separation": 0.1}
    base["control"]["t_max"] = 30.0
    sc = scenario_from_dict(json.loads(json.dumps(base)))
    return compute_metrics(simulate(sc, make_controller(sc, "heuristic")))


def test_filter_prevents_the_contacts_that_happen_without_it():
    """Crossing followers touch without the filter; with it they keep `separation`
    at every step, within the limits."""
    off = _crossing("none")
    assert off["robot_contact"] and off["min_inter_robot_distance_all_steps"] < 0
    on = _crossing("cbf")
    assert not on["robot_contact"]
    assert on["min_inter_robot_distance_all_steps"] >= 0.1 - 1e-9
    assert on["filter_active_fraction"] > 0 and on["filter_infeasible_steps"] == 0
    assert on["max_speed"] <= 2.0 + 1e-9 and on["max_acceleration"] <= 3.0 + 1e-9
    assert math.isfinite(on["filter_time_ms"]["median"])
