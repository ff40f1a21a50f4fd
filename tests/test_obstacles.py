"""Obstacle geometry: point–circle and point–polygon distances against shapely and brute
force, the compiled twins against the numpy references, input checks, motion, memory."""

from __future__ import annotations

import pickle
import tracemalloc

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from formation_opt.geometry import obstacles as obs_mod
from formation_opt.geometry.obstacles import (
    Obstacles,
    circle_nearest,
    circle_signed_distance,
    clearance_kernel,
    min_clearance_kernel,
    min_robot_gap_kernel,
    nearest_points_kernel,
    point_circle_signed_distance,
    point_polygon_nearest,
    point_polygon_signed_distance,
    polygon_nearest,
    polygon_signed_distance,
    swept_circle_signed_distance,
    swept_circles_clearance_kernel,
    timed_clearance_kernel,
)

SQUARE = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]


def _hull(pts: np.ndarray) -> np.ndarray | None:
    """Counter-clockwise convex hull of ``pts``, None when (nearly) degenerate."""
    try:
        hull = ConvexHull(pts)
    except Exception:  # qhull refuses flat sets
        return None
    if hull.volume < 1e-3:
        return None
    return pts[hull.vertices]


@st.composite
def convex_polygons(draw) -> np.ndarray:
    n = draw(st.integers(3, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-20, 20, 2)
    scale = rng.uniform(0.2, 8.0, 2)
    v = _hull(centre + scale * rng.standard_normal((n, 2)))
    if v is None:
        v = centre + np.array(SQUARE)
    return v


def _random_obstacles(
    rng, n_circles: int, n_polygons: int, span: float = 30.0, n_moving: int = 0
) -> Obstacles:
    circles = [((float(x), float(y)), float(r)) for x, y, r in zip(
        rng.uniform(-span, span, n_circles), rng.uniform(-span, span, n_circles),
        rng.uniform(0.2, 3.0, n_circles), strict=True)]  # fmt: skip
    polys = []
    while len(polys) < n_polygons:
        v = _hull(rng.uniform(-span, span, 2) + rng.uniform(0.3, 4.0) * rng.standard_normal((6, 2)))
        if v is not None:
            polys.append(v if rng.random() < 0.5 else v[::-1])
    vel = np.zeros((n_circles, 2))
    vel[:n_moving] = rng.uniform(-1, 1, (min(n_moving, n_circles), 2))
    return Obstacles(circles=circles, polygons=polys, circle_velocities=vel)


# -- point–polygon against shapely --------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(convex_polygons(), st.integers(0, 2**32 - 1))
def test_polygon_distance_and_nearest_point_match_shapely(verts, seed):
    rng = np.random.default_rng(seed)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    pts = rng.uniform(lo - 3, hi + 3, (25, 2))
    pts[:3] = verts[:3]  # on the boundary (vertices)
    pts[3] = 0.5 * (verts[0] + verts[1])  # on an edge
    pts[4] = verts.mean(axis=0)  # inside
    start = np.array([0, len(verts)])
    nearest, normal, signed = polygon_nearest(pts, verts, start)
    np.testing.assert_allclose(polygon_signed_distance(pts, verts, start), signed, atol=0)
    poly = shapely.Polygon(verts)
    for i, p in enumerate(pts):
        point = shapely.Point(p)
        d = poly.exterior.distance(point)
        inside = poly.contains(point)
        expected = -d if inside else d
        assert signed[i, 0] == pytest.approx(expected, abs=1e-9)
        q_ref = np.array(shapely.shortest_line(poly.exterior, point).coords[0])
        # the nearest point is on the boundary, at the distance, and (unless the nearest
        # point is not unique, as at the medial axis inside) equal to shapely's
        q = nearest[i, 0]
        assert poly.exterior.distance(shapely.Point(q)) < 1e-9
        assert np.linalg.norm(p - q) == pytest.approx(d, abs=1e-9)
        if not inside:
            np.testing.assert_allclose(q, q_ref, atol=1e-7)
        n = normal[i, 0]
        assert np.linalg.norm(n) == pytest.approx(1.0)
        np.testing.assert_allclose(q + signed[i, 0] * n, p, atol=1e-9)
        # outward: a small step along the normal from the nearest point is outside
        assert not poly.contains(shapely.Point(q + 1e-6 * n))


def test_polygon_normal_inside_points_out_of_its_nearest_edge():
    verts = np.array(SQUARE)
    q, n, d = polygon_nearest(np.array([[1.0, 0.4], [1.7, 1.0]]), verts, np.array([0, 4]))
    np.testing.assert_allclose(d[:, 0], [-0.4, -0.3])
    np.testing.assert_allclose(q[:, 0], [[1.0, 0.0], [2.0, 1.0]])
    np.testing.assert_allclose(n[:, 0], [[0.0, -1.0], [1.0, 0.0]])


def test_circle_nearest_point_and_normal():
    pts, c, r = np.array([[4.0, 4.0], [1.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([2.0])
    q, n, d = circle_nearest(pts[:, None], c[None], r[None])  # every (point, circle) pair
    np.testing.assert_array_equal(circle_signed_distance(pts[:, None], c[None], r[None]), d)
    q1, n1, d1 = circle_nearest(pts, c, r)  # point i with circle i (broadcast)
    np.testing.assert_array_equal(d1, d[:, 0])
    np.testing.assert_array_equal(q1, q[:, 0])
    np.testing.assert_array_equal(n1, n[:, 0])
    np.testing.assert_allclose(d[:, 0], [3.0, -2.0])
    np.testing.assert_allclose(q[0, 0], [1.0 + 2 * 0.6, 2 * 0.8])
    np.testing.assert_allclose(n[0, 0], [0.6, 0.8])
    np.testing.assert_allclose(n[1, 0], [1.0, 0.0])  # at the centre: a fixed unit vector


# -- compiled twins against the references --------------------------------------------------
def test_compiled_kernels_match_the_numpy_references():
    rng = np.random.default_rng(3)
    obs = _random_obstacles(rng, 40, 25)
    pts = rng.uniform(-35, 35, (300, 2))
    pts[:5] = obs.poly_vertices[:5]
    pts[5:8] = obs.centres[:3]
    m = obs.n_circles
    ref = obs.signed_distances(pts)
    for j in range(obs.n_polygons):
        s0, s1 = obs.poly_start[j], obs.poly_start[j + 1]
        got = [point_polygon_signed_distance(x, y, obs.poly_vertices, s0, s1) for x, y in pts]
        np.testing.assert_allclose(got, ref[:, m + j], rtol=0, atol=1e-12)
    for o in range(m):
        cx, cy = obs.centres[o]
        got = [point_circle_signed_distance(x, y, cx, cy, obs.radii[o]) for x, y in pts]
        np.testing.assert_allclose(got, ref[:, o], rtol=0, atol=1e-12)
    np.testing.assert_allclose(obs.clearance(pts, 0.3), ref.min(axis=1) - 0.3, atol=1e-12)
    args = (obs.centres, obs.radii, obs.poly_vertices, obs.poly_start, 0.3)
    np.testing.assert_allclose(clearance_kernel(pts, *args), ref.min(axis=1) - 0.3, atol=1e-12)
    assert min_clearance_kernel(pts, *args) == pytest.approx(ref.min() - 0.3, abs=1e-12)
    q, n, d = obs.nearest_points(pts)
    np.testing.assert_allclose(d, ref, atol=0)
    idx = np.array([0, 7, m, m + 3, len(obs) - 1])
    kq, kn, kd = nearest_points_kernel(pts, obs.centres, obs.radii, obs.poly_vertices,
                                       obs.poly_start, idx)  # fmt: skip
    np.testing.assert_allclose(kd, d[:, idx], atol=1e-12)
    for a, b in zip(obs.nearest_points(pts, idx), (kq, kn, kd), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="index"):
        obs.nearest_points(pts, [len(obs)])
    np.testing.assert_allclose(kq, q[:, idx], atol=1e-9)
    np.testing.assert_allclose(kn, n[:, idx], atol=1e-9)
    for x, y in pts[:50]:
        s0, s1 = obs.poly_start[3], obs.poly_start[4]
        qx, qy, nx, ny, sd = point_polygon_nearest(x, y, obs.poly_vertices, s0, s1)
        rq, rn, rd = polygon_nearest(
            np.array([[x, y]]), obs.poly_vertices[s0:s1], np.array([0, s1 - s0])
        )
        np.testing.assert_allclose(
            [qx, qy, nx, ny, sd], [*rq[0, 0], *rn[0, 0], rd[0, 0]], atol=1e-9
        )


def test_swept_circle_distance_matches_dense_sampling():
    """The distance to a circle moving over an interval (its capsule) equals the
    smallest distance over finely sampled times; the compiled twin takes the minimum
    over circles; a static circle gives its plain distance; the distance at a time of
    the interval is never below the capsule's."""
    rng = np.random.default_rng(11)
    pts = rng.uniform(-12, 12, (80, 2))
    centres = rng.uniform(-8, 8, (5, 2))
    radii = rng.uniform(0.5, 2.0, 5)
    vel = rng.normal(size=(5, 2))
    vel[0] = 0.0
    duration = 3.0
    ref = swept_circle_signed_distance(pts, centres, radii, vel, duration)
    taus = np.linspace(0.0, duration, 6001)
    sampled = np.full(ref.shape, np.inf)
    for tau in taus:
        d = circle_signed_distance(pts[:, None], (centres + vel * tau)[None], radii[None])
        np.minimum(sampled, d, out=sampled)
    step = np.linalg.norm(vel, axis=1).max() * duration / (len(taus) - 1)
    assert (ref <= sampled + 1e-12).all() and (sampled - ref).max() <= step
    np.testing.assert_allclose(
        ref[:, 0], circle_signed_distance(pts, centres[:1], radii[:1]), atol=1e-12
    )
    np.testing.assert_allclose(
        swept_circles_clearance_kernel(pts, centres, radii, vel, duration),
        ref.min(axis=1),
        atol=1e-12,
    )
    assert swept_circles_clearance_kernel(pts, centres[:0], radii[:0], vel[:0], 1.0)[0] == np.inf
    # each point against the circles where they are at its own time
    times = rng.uniform(0.0, duration, len(pts))
    moved = centres[None] + vel[None] * times[:, None, None]  # (P, M, 2)
    expected = circle_signed_distance(pts[:, None], moved, radii[None]).min(axis=1)
    np.testing.assert_allclose(
        timed_clearance_kernel(pts, times, centres, radii, vel), expected, atol=1e-12
    )
    assert (
        timed_clearance_kernel(pts, times, centres, radii, vel) >= ref.min(axis=1) - 1e-12
    ).all()


def test_min_robot_gap_kernel_matches_brute_force():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 10, (30, 2))
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    ref = d[np.triu_indices(30, 1)].min() - 2 * 0.25
    assert min_robot_gap_kernel(p, 0.25) == pytest.approx(ref, abs=1e-12)
    assert min_robot_gap_kernel(p[:1], 0.25) == np.inf


def test_chunked_paths_equal_one_shot_references(monkeypatch):
    """Tiny chunks (several point, circle and polygon groups) give the same numbers."""
    rng = np.random.default_rng(5)
    obs = _random_obstacles(rng, 23, 17)
    pts = rng.uniform(-35, 35, (41, 2))
    full_d = obs.signed_distances(pts)
    full = obs.nearest_points(pts)
    monkeypatch.setattr(obs_mod, "CHUNK_ELEMENTS", 7)
    np.testing.assert_array_equal(obs.signed_distances(pts), full_d)
    for a, b in zip(obs.nearest_points(pts), full, strict=True):
        np.testing.assert_array_equal(a, b)


# -- input rules -----------------------------------------------------------------------------
def test_clockwise_polygon_is_reordered_counter_clockwise():
    obs = Obstacles(polygons=[SQUARE[::-1]])
    v = obs.polygons[0]
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    assert area == pytest.approx(4.0)
    assert {tuple(x) for x in v} == set(SQUARE)
    assert obs.clearance([[1.0, 1.0]])[0] == pytest.approx(-1.0)


def test_repeated_and_straight_edge_vertices_are_dropped():
    raw = [(0, 0), (1, 0), (2, 0), (2, 0), (2, 2), (0, 2), (0, 0)]
    v = Obstacles(polygons=[raw]).polygons[0]
    assert len(v) == 4
    assert {tuple(x) for x in v} == set(SQUARE)


@pytest.mark.parametrize(
    ("polygon", "message"),
    [
        ([(0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)], "polygons[1]: not convex"),  # dent
        ([(np.cos(a), np.sin(a)) for a in np.arange(5) * 4 * np.pi / 5], "polygons[1]: not convex"),
        ([(0, 0), (1, 0), (2, 0)], "polygons[1]: degenerate"),
        ([(0, 0), (1, 1), (0, 0), (1, 1)], "polygons[1]: degenerate"),
        ([(0, 0), (1, 1)], "polygons[1]: at least 3 vertices"),
        ([(0, 0), (1, np.nan), (0, 1)], "polygons[1]: vertices must be finite"),
        ([(0, 0, 1), (1, 0, 1), (0, 1, 1)], "polygons[1]: expected a list of (x, y)"),
    ],
)
def test_bad_polygons_are_refused_with_the_index(polygon, message):
    with pytest.raises(ValueError) as err:
        Obstacles(polygons=[SQUARE, polygon])
    assert str(err.value).startswith(message)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"circles": [((0, 0), 1), ((1, 1), 0.0)]}, "circles[1]: radius must be > 0"),
        ({"circles": [((0, 0), -1)]}, "circles[0]: radius must be > 0"),
        ({"circles": [((0, np.inf), 1)]}, "circles[0]: centre and radius must be finite"),
        ({"circles": [(0, 1)]}, "circles[0]: expected ((x, y), r)"),
        ({"circles": [((0, 0), 1)], "circle_velocities": [(1, 0), (0, 0)]},
         "circle_velocities: shape (1, 2) expected, got (2, 2)"),
        ({"circles": [((0, 0), 1)], "circle_velocities": [(np.nan, 0)]},
         "circle_velocities[0]: must be finite"),
    ],
)  # fmt: skip
def test_bad_circles_are_refused_with_the_index(kwargs, message):
    with pytest.raises(ValueError) as err:
        Obstacles(**kwargs)
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_obstacles_are_immutable_and_pickle():
    obs = Obstacles(circles=[((0, 0), 1)], polygons=[SQUARE], circle_velocities=[(1, 0)])
    with pytest.raises(AttributeError):
        obs.time = 3.0
    with pytest.raises(ValueError):
        obs.centres[0, 0] = 5.0
    with pytest.raises(ValueError):
        obs.polygons[0][0, 0] = 5.0
    assert pickle.loads(pickle.dumps(obs)) == obs
    assert Obstacles.from_arrays(obs.centres, obs.radii, obs.velocities, obs.polygons) == obs


# -- motion and subsets ----------------------------------------------------------------------
def test_at_moves_circles_and_keeps_velocities_and_polygons():
    obs = Obstacles(circles=[((0, 0), 1), ((5, 5), 1)], polygons=[SQUARE],
                    circle_velocities=[(1.0, -0.5), (0, 0)])  # fmt: skip
    later = obs.at(2.0)
    np.testing.assert_allclose(later.centres, [[2.0, -1.0], [5.0, 5.0]])
    np.testing.assert_array_equal(later.velocities, obs.velocities)
    assert later.time == 2.0 and obs.time == 0.0
    np.testing.assert_allclose(later.at(1.0).centres, obs.at(1.0).centres)
    assert later.polygons[0] is obs.polygons[0]
    assert not obs.is_static and obs.static().is_static
    assert obs.static().n_circles == 1 and obs.static().n_polygons == 1
    assert obs.moving().n_circles == 1 and obs.moving().n_polygons == 0
    np.testing.assert_allclose(obs.moving().at(2.0).centres, [[2.0, -1.0]])
    assert obs.clearance([[2.0, -1.0]])[0] > 0 > later.clearance([[2.0, -1.0]])[0]


def test_clearance_is_negative_inside_and_infinite_without_obstacles():
    obs = Obstacles(circles=[((10, 0), 2)], polygons=[SQUARE])
    c = obs.clearance([[1.0, 1.5], [10.5, 0.0], [5.0, 1.0], [1.0, 3.0]], robot_radius=0.5)
    np.testing.assert_allclose(c, [-1.0, -2.0, 2.5, 0.5])
    assert obs.min_clearance([[5.0, 1.0]], 0.5) == pytest.approx(2.5)
    empty = Obstacles()
    assert empty.is_empty and len(empty) == 0
    assert np.all(empty.clearance(np.zeros((3, 2))) == np.inf)
    assert empty.signed_distances(np.zeros((3, 2))).shape == (3, 0)
    assert len(empty.near(np.zeros((3, 2)), 5.0)) == 0
    lo, hi = obs.bounding_box()
    np.testing.assert_allclose([lo, hi], [[0, -2], [12, 2]])
    assert "1 circles" in repr(obs) and "1 polygons" in repr(obs)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 6.0), st.floats(0.0, 5.0))
def test_near_equals_brute_force(seed, radius, t):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    obs = _random_obstacles(rng, n, int(rng.integers(0, 30)), n_moving=int(rng.integers(0, 5)))
    pts = rng.uniform(-35, 35, (int(rng.integers(1, 20)), 2))
    brute = np.flatnonzero((obs.signed_distances(pts) <= radius).any(axis=0))
    np.testing.assert_array_equal(obs.near(pts, radius), brute)
    later = obs.at(t)  # shares the static trees; the moving circles have moved
    brute = np.flatnonzero((later.signed_distances(pts) <= radius).any(axis=0))
    np.testing.assert_array_equal(later.near(pts, radius), brute)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_tree_clearance_equals_every_obstacle_kernel(seed):
    """Above TREE_MIN_OBSTACLES only KD-tree candidates are evaluated: same minimum as
    the kernel over every obstacle, also inside obstacles, far away and after at(t)."""
    rng = np.random.default_rng(seed)
    obs = _random_obstacles(rng, 400, 150, span=60.0, n_moving=20)
    assert len(obs) >= obs_mod.TREE_MIN_OBSTACLES
    pts = np.vstack([rng.uniform(-70, 70, (300, 2)), rng.uniform(-300, 300, (20, 2)),
                     obs.centres[:30], obs.poly_vertices[:30]])  # fmt: skip
    for o in (obs, obs.at(3.0)):
        args = (o.centres, o.radii, o.poly_vertices, o.poly_start, 0.25)
        np.testing.assert_allclose(
            o.clearance(pts, 0.25), clearance_kernel(pts, *args), rtol=0, atol=1e-12
        )
        assert o.min_clearance(pts, 0.25) == pytest.approx(
            min_clearance_kernel(pts, *args), abs=1e-12
        )


def test_subset_keeps_the_obstacle_numbering_order():
    obs = Obstacles(
        circles=[((0, 0), 1), ((5, 0), 1)], polygons=[SQUARE, [(9, 9), (10, 9), (9, 10)]]
    )
    sub = obs.subset([3, 0])
    assert sub.n_circles == 1 and sub.n_polygons == 1
    pts = np.array([[9.0, 8.0], [0.0, 3.0]])
    np.testing.assert_array_equal(sub.signed_distances(pts), obs.signed_distances(pts)[:, [0, 3]])


# -- memory ----------------------------------------------------------------------------------
def test_ten_thousand_obstacles_stay_small_in_memory():
    rng = np.random.default_rng(1)
    n = 5000
    centres = rng.uniform(0, 1000, (n, 2))
    square = np.array(SQUARE)
    polys = [c + square for c in rng.uniform(0, 1000, (n, 2))]
    obs = Obstacles.from_arrays(centres, np.full(n, 1.0), polygons=polys)
    pts = rng.uniform(0, 1000, (2000, 2))
    obs.clearance(pts[:1])  # compile outside the measurement
    tracemalloc.start()
    try:
        clear = obs.clearance(pts, 0.5)
        near = obs.near(pts, 3.0)
        few = pts[:40]
        d = obs.signed_distances(few)  # output (40, 10000): 3.2 MB
        _, normal, _ = obs.nearest_points(few)  # outputs 16 MB; unchunked: ~75 MB peak
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50e6, f"peak {peak / 1e6:.1f} MB"
    np.testing.assert_allclose(clear[:40], d.min(axis=1) - 0.5, atol=1e-12)
    assert set(np.flatnonzero((d <= 3.0).any(axis=0))) <= set(near)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0)
