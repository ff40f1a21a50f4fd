"""Tests of the grid shortest-path planner (the mpc's fallback for narrow passages)."""

from __future__ import annotations

import math

import numpy as np

from formation_opt.affine import formation_offsets
from formation_opt.apf import plan_path
from formation_opt.build import make_controller
from formation_opt.grid_planner import clearance_field, plan_grid_path, resample
from formation_opt.planning import plan_inflation
from formation_opt.scenario import load_scenario


def _inflation(sc):
    a = sc.affine
    off = formation_offsets(np.asarray(sc.formation.nominal), sc.n_leaders)
    return plan_inflation(off, a.s_min, sc.formation.robot_radius, a.margin + a.lag_allowance)


def test_corridor_path_goes_through_the_corridor():
    """The inflated corridor is a 0.4 m slot: the grid path runs through it, keeps the
    inflation (within the grid's resolution) and has the APF path's spacing."""
    sc = load_scenario("corridor")
    c, r = sc.obstacle_arrays()
    inflate = _inflation(sc)
    path = plan_grid_path(sc.mission.start, sc.mission.goal, c, r, inflate, sc.apf.step)
    assert path.reached and path.reason == ""
    p = path.points
    np.testing.assert_allclose(p[0], sc.mission.start)
    np.testing.assert_allclose(p[-1], sc.mission.goal)
    inside = (p[:, 0] >= 38.0) & (p[:, 0] <= 66.0)
    assert np.abs(p[inside, 1]).max() < 0.2
    assert clearance_field(p, c, r).min() >= inflate - 0.25 / math.sqrt(2)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    np.testing.assert_allclose(seg[:-1], sc.apf.step, rtol=1e-9)
    assert seg[-1] <= sc.apf.step + 1e-9
    assert path.length < 101.0  # the straight line is 100 m


def test_apf_stalls_where_the_grid_passes_and_auto_picks_the_grid():
    """The APF on the inflated corridor needs escapes (its narrow-passage local minimum);
    ``planner = "auto"`` then uses the grid path."""
    sc = load_scenario("corridor")
    c, r = sc.obstacle_arrays()
    settings = sc.apf.model_copy(update={"inflate": _inflation(sc)})
    apf = plan_path(sc.mission.start, sc.mission.goal, c, r, settings)
    assert apf.escapes > 0 or not apf.reached
    c = make_controller(sc, "mpc")
    path, name = c.path, c.path_planner
    assert name == "grid" and path.reached


def test_no_passage_is_reported_unreachable():
    """The blocked ring: 2.2 m gaps, no formation within the bounds fits."""
    sc = load_scenario("blocked")
    c, r = sc.obstacle_arrays()
    path = plan_grid_path(sc.mission.start, sc.mission.goal, c, r, _inflation(sc), 0.5)
    assert not path.reached and "unreachable" in path.reason
    path = make_controller(sc, "mpc").path
    assert not path.reached


def test_free_space_is_a_straight_line_and_bad_endpoints_are_refused():
    path = plan_grid_path((0.0, 0.0), (3.0, 4.0), np.zeros((0, 2)), np.zeros(0), 1.0, 0.5)
    assert path.reached and len(path.points) == 11
    np.testing.assert_allclose(path.points[:, 1], path.points[:, 0] * 4 / 3)
    near = plan_grid_path(
        (0.0, 0.0), (20.0, 0.0), np.array([[0.0, 2.5]]), np.array([2.0]), 1.0, 0.5
    )
    assert not near.reached and "start" in near.reason


def test_resample_keeps_both_ends():
    p = resample(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.3]]), 0.5)
    np.testing.assert_allclose(p[0], [0, 0])
    np.testing.assert_allclose(p[-1], [1.0, 1.3])
    assert len(p) == 6
