"""APF planner: straight line in a free field, traps escaped or reported, never forever."""

from __future__ import annotations

import time

import numpy as np
import pytest

from formation_opt.geometry.obstacles import Obstacles
from formation_opt.planning.apf import apf_force, plan_path
from formation_opt.scenario.schema import ApfSettings

NONE = Obstacles()


def _circles(centres, radii) -> Obstacles:
    return Obstacles.from_arrays(centres, radii)


def _clearance(points, centres, radii):
    return (np.linalg.norm(points[:, None] - centres[None], axis=-1) - radii).min()


def test_free_field_is_a_straight_line_of_fixed_steps():
    path = plan_path((3.0, -2.0), (43.0, 28.0), NONE, ApfSettings())
    assert path.reached and path.escapes == 0
    pts = path.points
    direction = np.array([40.0, 30.0]) / 50.0
    offsets = (pts - pts[0]) @ np.array([-direction[1], direction[0]])
    assert np.abs(offsets).max() < 1e-9  # on the line
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert np.allclose(steps[:-1], 0.5)  # Δ = 0.5 except the last step onto the goal
    assert steps[-1] <= 0.5 + 1e-12
    assert np.allclose(pts[-1], (43.0, 28.0))
    assert path.length == pytest.approx(50.0)


def test_repulsion_points_away_from_obstacle_and_vanishes_beyond_influence():
    s = ApfSettings(influence=10.0)
    c, r = np.array([[10.0, 0.0]]), np.array([2.0])
    _, near = apf_force(np.array([5.0, 0.0]), np.array([0.0, 50.0]), _circles(c, r), s)
    assert near[0] < 0 and abs(near[1]) < 1e-12
    rho = 3.0
    assert np.linalg.norm(near) == pytest.approx(100 * (1 / rho - 1 / 10) / rho**2)
    _, far = apf_force(np.array([-5.0, 0.0]), np.array([0.0, 50.0]), _circles(c, r), s)
    assert np.allclose(far, 0.0)


def _u_trap():
    wall = [[30.0, y] for y in np.arange(-10, 10.1, 2)]
    arms = [[x, s * 10.0] for x in np.arange(20, 30, 2) for s in (-1, 1)]
    centres = np.array(wall + arms)
    return centres, np.full(len(centres), 1.2)


def test_u_trap_is_detected_and_escaped_in_bounded_time():
    centres, radii = _u_trap()
    settings = ApfSettings()
    # plain APF (no escape) stalls inside the U ...
    stuck = plan_path(
        (0.0, 0.0),
        (50.0, 0.0),
        _circles(centres, radii),
        settings.model_copy(update={"escape_attempts": 0}),
    )
    assert not stuck.reached and "stalls" in stuck.reason
    assert stuck.points[-1][0] < 30.0
    # ... and the boundary-following escape gets out and reaches the goal
    t0 = time.perf_counter()
    path = plan_path((0.0, 0.0), (50.0, 0.0), _circles(centres, radii), settings)
    assert time.perf_counter() - t0 < 5.0
    assert path.reached and path.escapes >= 1
    assert _clearance(path.points, centres, radii) > 0.0


def test_enclosed_goal_is_reported_unreachable_not_looped_forever():
    angles = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    centres = np.column_stack([50 + 8 * np.cos(angles), 8 * np.sin(angles)])
    radii = np.full(len(centres), 1.0)  # a closed ring of circles around the goal
    settings = ApfSettings(max_points=3000)
    t0 = time.perf_counter()
    path = plan_path((0.0, 0.0), (50.0, 0.0), _circles(centres, radii), settings)
    assert time.perf_counter() - t0 < 10.0
    assert not path.reached
    assert "unreachable" in path.reason
    assert len(path.points) <= settings.max_points


WALL = Obstacles(polygons=[[(14.0, -8.0), (16.0, -8.0), (16.0, 8.0), (14.0, 8.0)]])


def test_polygon_repulsion_is_the_circle_formula_on_the_edge_distance():
    """In front of an edge the push is along its outward normal with the circle's
    magnitude at the same edge distance; at a corner it points away from the corner."""
    s = ApfSettings(influence=10.0, inflate=0.5)
    _, f = apf_force(np.array([11.0, 2.0]), np.array([50.0, 0.0]), WALL, s)
    rho = 3.0 - 0.5
    assert f[0] < 0 and abs(f[1]) < 1e-12
    assert np.linalg.norm(f) == pytest.approx(100 * (1 / rho - 1 / 10) / rho**2)
    _, corner = apf_force(np.array([17.0, 9.0]), np.array([50.0, 0.0]), WALL, s)
    np.testing.assert_allclose(corner / np.linalg.norm(corner), [np.sqrt(0.5), np.sqrt(0.5)])
    circle = _circles(np.array([[15.0, 0.0]]), np.array([1.0]))
    _, fc = apf_force(np.array([11.0, 0.0]), np.array([50.0, 0.0]), circle, s)
    _, fp = apf_force(
        np.array([11.0, 0.0]),
        np.array([50.0, 0.0]),
        Obstacles(polygons=[[(14.0, -1.0), (16.0, -1.0), (16.0, 1.0), (14.0, 1.0)]]),
        s,
    )
    np.testing.assert_allclose(fp, fc)  # same edge distance 3 m, same normal


def test_path_goes_around_a_polygon_wall():
    """A 16 m wall across the straight line: plain APF stalls in front of it, the escape
    walks around its end, and the path never touches it."""
    stuck = plan_path(
        (0.0, 0.0), (30.0, 0.0), WALL, ApfSettings().model_copy(update={"escape_attempts": 0})
    )
    assert not stuck.reached and stuck.points[-1][0] < 14.0
    path = plan_path((0.0, 0.0), (30.0, 0.0), WALL, ApfSettings())
    assert path.reached and path.escapes >= 1
    assert WALL.clearance(path.points).min() > 0.0
    crossing = path.points[(path.points[:, 0] > 13.5) & (path.points[:, 0] < 16.5)]
    assert len(crossing) and np.abs(crossing[:, 1]).min() > 8.0


def test_moving_circles_are_not_planned_against():
    mover = Obstacles(circles=[((15.0, 0.0), 3.0)], circle_velocities=[(0.0, 1.0)])
    path = plan_path((0.0, 0.0), (30.0, 0.0), mover, ApfSettings())
    assert path.reached and np.abs(path.points[:, 1]).max() < 1e-9
