"""The seeded random-field generator."""

from __future__ import annotations

import numpy as np

from formation_opt.core.catalogue import grid_formation
from formation_opt.scenario.random_field import FieldParams, random_scenario, random_scenarios


def test_same_seed_same_scenario_other_seed_other_scenario():
    assert random_scenario(5) == random_scenario(5)
    assert random_scenario(5).obstacles != random_scenario(6).obstacles


def test_obstacles_respect_gaps_and_endpoint_clearance():
    params = FieldParams(n_obstacles=(10, 10), min_gap=3.0, endpoint_clearance=12.0)
    for sc in random_scenarios(5, seed=11, params=params):
        c, r = sc.obstacle_arrays()
        assert 1 <= len(r) <= 10
        gaps = np.linalg.norm(c[:, None] - c[None], axis=-1) - r[:, None] - r[None]
        np.fill_diagonal(gaps, np.inf)
        assert gaps.min() >= 3.0
        for p in (sc.mission.start, sc.mission.goal):
            assert (np.linalg.norm(c - np.array(p), axis=1) - r).min() >= 12.0


def test_names_unique_and_formation_replaceable():
    scs = random_scenarios(4, seed=1, formation=grid_formation(12))
    assert len({s.name for s in scs}) == 4
    assert all(s.n_robots == 12 for s in scs)
