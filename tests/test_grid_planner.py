"""Tests of the grid shortest-path planner (the mpc's fallback for narrow passages)."""

from __future__ import annotations

import math

import numpy as np

from formation_opt.core.affine import formation_offsets
from formation_opt.geometry.obstacles import Obstacles
from formation_opt.planning.apf import plan_path
from formation_opt.planning.formation_path import plan_inflation
from formation_opt.planning.grid import plan_grid_path, resample
from formation_opt.scenario.build import make_controller
from formation_opt.scenario.schema import load_scenario


def _inflation(sc):
    a = sc.affine
    off = formation_offsets(np.asarray(sc.formation.nominal), sc.n_leaders)
    return plan_inflation(off, a.s_min, sc.formation.robot_radius, a.margin + a.lag_allowance)


def test_corridor_path_goes_through_the_corridor():
    """The inflated corridor is a 0.4 m slot: the grid path runs through it, keeps the
    inflation (within the grid's resolution) and has the APF path's spacing."""
    sc = load_scenario("corridor")
    obs = Obstacles.from_arrays(*sc.obstacle_arrays())
    inflate = _inflation(sc)
    path = plan_grid_path(sc.mission.start, sc.mission.goal, obs, inflate, sc.apf.step)
    assert path.reached and path.reason == ""
    p = path.points
    np.testing.assert_allclose(p[0], sc.mission.start)
    np.testing.assert_allclose(p[-1], sc.mission.goal)
    inside = (p[:, 0] >= 38.0) & (p[:, 0] <= 66.0)
    assert np.abs(p[inside, 1]).max() < 0.2
    assert obs.clearance(p).min() >= inflate - 0.25 / math.sqrt(2)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    np.testing.assert_allclose(seg[:-1], sc.apf.step, rtol=1e-9)
    assert seg[-1] <= sc.apf.step + 1e-9
    assert path.length < 101.0  # the straight line is 100 m


def test_apf_stalls_where_the_grid_passes_and_auto_picks_the_grid():
    """The APF on the inflated corridor needs escapes (its narrow-passage local minimum);
    ``planner = "auto"`` then uses the grid path."""
    sc = load_scenario("corridor")
    obs = Obstacles.from_arrays(*sc.obstacle_arrays())
    settings = sc.apf.model_copy(update={"inflate": _inflation(sc)})
    apf = plan_path(sc.mission.start, sc.mission.goal, obs, settings)
    assert apf.escapes > 0 or not apf.reached
    c = make_controller(sc, "mpc")
    path, name = c.path, c.path_planner
    assert name == "grid" and path.reached


def test_no_passage_is_reported_unreachable():
    """The blocked ring: 2.2 m gaps, no formation within the bounds fits."""
    sc = load_scenario("blocked")
    obs = Obstacles.from_arrays(*sc.obstacle_arrays())
    path = plan_grid_path(sc.mission.start, sc.mission.goal, obs, _inflation(sc), 0.5)
    assert not path.reached and "unreachable" in path.reason
    path = make_controller(sc, "mpc").path
    assert not path.reached


def test_free_space_is_a_straight_line_and_bad_endpoints_are_refused():
    path = plan_grid_path((0.0, 0.0), (3.0, 4.0), Obstacles(), 1.0, 0.5)
    assert path.reached and len(path.points) == 11
    np.testing.assert_allclose(path.points[:, 1], path.points[:, 0] * 4 / 3)
    near = plan_grid_path((0.0, 0.0), (20.0, 0.0), Obstacles(circles=[((0.0, 2.5), 2.0)]), 1.0, 0.5)
    assert not near.reached and "start" in near.reason


def test_resample_keeps_both_ends():
    p = resample(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.3]]), 0.5)
    np.testing.assert_allclose(p[0], [0, 0])
    np.testing.assert_allclose(p[-1], [1.0, 1.3])
    assert len(p) == 6


def test_grid_path_goes_around_a_polygon_wall_keeping_the_inflation():
    """The wall is rasterised through its exact clearance: the path keeps ``inflate``
    (within the resolution) from its edges and its corners, and goes around its end."""
    wall = Obstacles(
        polygons=[[(14.0, -8.0), (16.0, -8.0), (16.0, 8.0), (14.0, 8.0)]],
        circles=[((15.0, -9.5), 2.0)],  # closes the lower way round
    )
    path = plan_grid_path((0.0, 0.0), (30.0, 0.0), wall, 1.5, 0.5)
    assert path.reached
    p = path.points
    assert wall.clearance(p).min() >= 1.5 - 0.25 / math.sqrt(2)
    crossing = p[(p[:, 0] > 13.0) & (p[:, 0] < 17.0)]
    assert len(crossing) and crossing[:, 1].min() > 8.0 + 1.5 - 0.25
    # the shortest way round is about 2 · hypot(15, 8 + 1.5) ≈ 35.5 m, not the 30 m line
    assert 35.0 < path.length < 38.0
    # four walls around the goal, overlapping at the corners: no way in
    box = [[(24, -6), (36, -6), (36, -5), (24, -5)], [(35, -6), (36, -6), (36, 6), (35, 6)],
           [(24, 5), (36, 5), (36, 6), (24, 6)], [(24, -6), (25, -6), (25, 6), (24, 6)]]  # fmt: skip
    enclosed = plan_grid_path((0.0, 0.0), (30.0, 0.0), Obstacles(polygons=box), 1.5, 0.5)
    assert not enclosed.reached and "unreachable" in enclosed.reason
