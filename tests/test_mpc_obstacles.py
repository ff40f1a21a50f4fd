"""The optimised controller among convex polygons and moving circles, driven through the
array API from a plant loop of our own (leaders behind a velocity lag, followers on the
distributed law), every command and every simulated robot checked against the true
obstacle positions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import formation_opt as fo
from formation_opt.control.mpc.model import clearance_rows
from formation_opt.control.mpc.obstacle_state import ObstacleState
from formation_opt.control.mpc.path_progress import PathProgress
from formation_opt.core.affine import affine_image

PAPER = fo.Formation.paper()


def _need(ctl) -> float:
    s = ctl.settings
    return ctl.formation.robot_radius + s.margin + s.lag_allowance


def _fly(ctl, truth, observe=None, t_max=150.0, rate=0.1, dt=0.01):
    """Run ``ctl`` from its start in a plant loop at ``1/dt`` Hz, calling it every
    ``rate`` s (``observe(t)``, if given, is passed to ``update_obstacles`` first).

    Every call checks that all N targets keep ``robot_radius + margin + lag_allowance``
    from ``truth.at(t)`` and is never blocked; every plant step checks that no robot
    touches an obstacle. Returns the arrival time (s), the smallest target clearance
    beyond that requirement and the smallest robot clearance (edge to edge, m), and the
    ``(t, arc length)`` history of the calls."""
    f = ctl.formation
    nl, n = f.n_leaders, f.n_robots
    law = fo.FollowerLaw(f, kp=0.5, kv=3.0, kind="delayed")
    p = np.asarray(ctl.start) + f.nominal - f.nominal[:nl].mean(axis=0)
    v, a = np.zeros((n, 2)), np.zeros((n, 2))
    need = _need(ctl)
    t, t_next, worst_target, worst_robot, history = 0.0, 0.0, math.inf, math.inf, []
    while t < t_max:
        if t >= t_next - 1e-9:
            if observe is not None:
                ctl.update_obstacles(observe(t))
            cmd = ctl.step(t, p, v)
            assert not cmd.blocked, cmd.reason
            margin = truth.at(t).min_clearance(ctl.applied.targets) - need
            assert margin >= -1e-9, f"a target within the required clearance at t = {t:.2f} s"
            worst_target = min(worst_target, margin)
            history.append((t, ctl.arc_length))
            if cmd.done:
                return t, worst_target, worst_robot, np.array(history)
            t_next += rate
        acc = np.empty((n, 2))
        acc[:nl] = (5.0 * (cmd.targets - p[:nl]) - v[:nl]) / 0.1
        acc[nl:] = law.accelerations(p, v, a)
        v = v + dt * acc
        p = p + dt * v
        a = acc
        t += dt
        gap = truth.at(t).min_clearance(p, f.robot_radius)
        assert gap > 0.0, f"a robot touches an obstacle at t = {t:.2f} s ({gap:.3f} m)"
        worst_robot = min(worst_robot, gap)
    raise AssertionError(f"goal not reached in {t_max} s")


def _longest_stall(history: np.ndarray) -> float:
    """Longest time (s) the arc length did not grow."""
    t, sigma = history[:, 0], history[:, 1]
    longest, since = 0.0, t[0]
    for k in range(1, len(t)):
        if sigma[k] > sigma[k - 1] + 1e-9:
            since = t[k]
        longest = max(longest, t[k] - since)
    return longest


# -- polygons ---------------------------------------------------------------------------
def test_doorway_polygon_wall_is_squeezed_through():
    """A wall of two polygons with a 9.2 m door across the path (the formation is 11 m
    wide): the formation shrinks, passes the door and reaches the goal, every target of
    every robot keeping the required clearance from the true polygons at every call."""
    door = 4.6
    walls = [
        [(40, door), (42, door), (42, 30), (40, 30)],
        [(40, -30), (42, -30), (42, -door), (40, -door)],
    ]
    obs = fo.Obstacles(polygons=walls)
    ctl = fo.MpcController(PAPER, obs, start=(0, 0), goal=(80, 0), block_time=5.0)
    scales = []
    orig = ctl.step

    def step(t, p, v):
        cmd = orig(t, p, v)
        scales.append(cmd.s_par)
        return cmd

    ctl.step = step
    arrival, target_margin, robot_gap, _ = _fly(ctl, obs)
    assert min(scales) < 0.9  # it had to shrink to pass
    assert ctl.applied.centre[0] > 42.0 and arrival < 120.0
    assert target_margin >= 0.0 and robot_gap >= ctl.settings.margin
    assert ctl.stats()["qp_held_steps"] == 0


def _convex(rng, centre, size):
    pts = centre + rng.normal(size=(8, 2)) * size
    hull = shapely.MultiPoint([tuple(q) for q in pts]).convex_hull
    return np.asarray(hull.exterior.coords)[:-1]


def _signed(poly: shapely.Polygon, x: np.ndarray) -> float:
    d = poly.exterior.distance(shapely.Point(*x))
    return -d if poly.contains(shapely.Point(*x)) else d


def test_polygon_rows_match_brute_force_geometry():
    """The compiled rows of polygons: each robot's slots hold its nearest polygons in
    order, a row's value is the signed distance (shapely), its gradient the derivative
    of that distance along z (central differences), and its half-plane never claims
    more clearance than the polygon leaves (checked at random points)."""
    rng = np.random.default_rng(5)
    polys = [_convex(rng, rng.uniform(-15, 15, 2), 3.0) for _ in range(4)]
    obs = fo.Obstacles(polygons=polys)
    shp = [shapely.Polygon(p) for p in obs.polygons]
    h, slots = 4, 3
    lin = np.column_stack(
        [rng.uniform(-3, 3, h), rng.uniform(0.6, 1.0, (h, 2)), rng.uniform(-1, 1, (h, 2))]
    )
    preview = rng.uniform(-10, 10, (h, 2))
    ang = rng.uniform(-3, 3, h)
    tang = np.column_stack([np.cos(ang), np.sin(ang)])
    offsets = PAPER.nominal - PAPER.nominal[:3].mean(axis=0)
    ids = np.arange(obs.n_polygons, dtype=np.int64)
    none2 = np.zeros((0, 2))
    grad, value, valid, moving = clearance_rows(
        lin, preview, tang, offsets, none2, np.zeros(0), none2, np.zeros(h),
        obs.poly_vertices, obs.poly_start, ids, slots,
    )  # fmt: skip
    assert valid.all() and not moving.any()

    def target(z, k, i):
        centre = preview[k] + z[3] * tang[k] + z[4] * np.array([-tang[k, 1], tang[k, 0]])
        return affine_image(centre, offsets[i : i + 1], z[0], z[1], z[2])[0]

    checked = 0
    for k in range(h):
        for i in range(len(offsets)):
            x = target(lin[k], k, i)
            dist = np.array([_signed(p, x) for p in shp])
            np.testing.assert_allclose(value[k, i], np.sort(dist)[:slots], atol=1e-9)
            nearest = int(np.argmin(dist))
            # gradient: derivative of the nearest polygon's signed distance
            eps = 1e-6
            fd = []
            for c in range(5):
                dz = np.zeros(5)
                dz[c] = eps
                fd.append((_signed(shp[nearest], target(lin[k] + dz, k, i))
                           - _signed(shp[nearest], target(lin[k] - dz, k, i))) / (2 * eps))  # fmt: skip
            np.testing.assert_allclose(grad[k, i, 0], fd, atol=1e-5)
            # the row's half-plane in the plane: value + ν·(y − x), ν from the α, β columns
            nu = grad[k, i, 0, 3] * tang[k] + grad[k, i, 0, 4] * np.array([-tang[k, 1], tang[k, 0]])
            assert abs(np.linalg.norm(nu) - 1.0) < 1e-9
            for y in x + rng.normal(size=(40, 2)) * 6.0:
                assert value[k, i, 0] + nu @ (y - x) <= _signed(shp[nearest], y) + 1e-9
                checked += 1
    assert checked > 1000


def test_circle_and_polygon_share_the_slots_by_distance():
    """A circle and a polygon compete for one slot: the nearer one by signed distance
    gets it (both orders), a moving circle being where it is at the step's time."""
    lin = np.array([[0.0, 1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 1.0, 0.0, 0.0]])
    preview = np.zeros((2, 2))
    tang = np.tile([1.0, 0.0], (2, 1))
    offsets = np.zeros((1, 2))
    square = np.array([[4.0, -1.0], [6.0, -1.0], [6.0, 1.0], [4.0, 1.0]])  # 4 m away
    start = np.array([0, 4], dtype=np.int64)
    # a circle 5 m away at step 0, moving towards the point at 2 m/s: 3 m away at step 1
    centres, radii, vel = np.array([[0.0, 6.0]]), np.array([1.0]), np.array([[0.0, -2.0]])
    ahead = np.array([0.0, 1.0])
    _, value, _, moving = clearance_rows(lin, preview, tang, offsets, centres, radii, vel,
                                         ahead, square, start, np.array([0]), 1)  # fmt: skip
    np.testing.assert_allclose(value[:, 0, 0], [4.0, 3.0], atol=1e-6)
    assert moving[:, 0, 0].tolist() == [False, True]


# -- moving circles ---------------------------------------------------------------------
CROSSING = fo.Obstacles(circles=[((30.0, -35.0), 4.0)], circle_velocities=[(0.0, 1.0)])
"""A circle of 4 m crossing the straight path at x = 30 at 1 m/s: it reaches the path
when the formation would be passing (at t ≈ 35 s), and it is too large to pass between
the robots."""


def test_crossing_circle_makes_the_formation_wait_then_reach_the_goal():
    """The formation waits before the crossing (longer than block_time: waiting for a
    moving circle is not a blockage), never lets a target within the required clearance
    nor a robot touch the circle, and reaches the goal once it has passed."""
    ctl = fo.MpcController(PAPER, CROSSING, start=(0, 0), goal=(70, 0), block_time=5.0)
    arrival, target_margin, robot_gap, history = _fly(ctl, CROSSING)
    assert _longest_stall(history) > 8.0  # it waited, for longer than block_time
    assert ctl.stats()["moving_wait_steps"] > 0
    assert target_margin >= 0.0 and robot_gap >= ctl.settings.margin
    assert arrival > 70.0 + 8.0  # 70 m at 1 m/s, plus the wait


def test_estimated_velocities_also_pass_the_crossing():
    """``obstacle_velocity = "estimated"``: the positions come fresh every call with a
    wrong velocity attached (ignored); the controller estimates the velocity from the
    positions and waits as well."""

    def observe(t):
        c = CROSSING.at(t).centres[0]
        return fo.Obstacles(circles=[(c, 4.0)], circle_velocities=[(3.0, -2.0)], time=t)

    ctl = fo.MpcController(PAPER, observe(0.0), start=(0, 0), goal=(70, 0), block_time=5.0,
                           obstacle_velocity="estimated")  # fmt: skip
    _, target_margin, robot_gap, history = _fly(ctl, CROSSING, observe=observe)
    np.testing.assert_allclose(ctl.obstacle_velocities, [[0.0, 1.0]], atol=1e-9)
    assert _longest_stall(history) > 8.0
    assert target_margin >= 0.0 and robot_gap > 0.0
    latest = ctl.obstacles
    with pytest.raises(ValueError, match="obstacles: time went backwards") as info:
        ctl.update_obstacles(observe(1.0))  # an observation older than the latest
    assert "\n" not in str(info.value) and ctl.obstacles is latest


def test_circle_coming_at_the_formation_makes_it_back_off():
    """A circle coming at the waiting formation from ahead and the side: the formation
    backs off along the path (the arc length goes down) instead of being run over."""
    obs = fo.Obstacles(circles=[((73.4, -15.6), 2.6)], circle_velocities=[(-0.69, 0.35)])
    ctl = fo.MpcController(PAPER, obs, start=(0, 0), goal=(70, 0))
    _, target_margin, robot_gap, history = _fly(ctl, obs)
    assert np.diff(history[:, 1]).min() < -0.05  # it went back along the path
    assert target_margin >= 0.0 and robot_gap > 0.0


PINCER = fo.Obstacles(circles=[((13.8, -20.9), 4.9), ((13.3, 19.8), 4.9)],
                      circle_velocities=[(-0.35, 0.73), (0.17, -0.62)])  # fmt: skip
"""Two circles of 4.9 m closing on the straight path from both sides just ahead of the
start, at 0.81 and 0.64 m/s: the pair of ``study --random 40 --seed 8 --field moving``'s
random-8-0009 in the frame of its path. The formation is between them when they
arrive."""


def test_two_circles_closing_from_both_sides_are_given_way_to():
    """Every call keeps every target the required clearance from both circles, no robot
    touches either at any plant step, the formation steps off the path to let them
    pass (farther than ``tube``) within the shift-rate limit (:func:`_standing_rates`)
    and then reaches the goal."""
    ctl = fo.MpcController(PAPER, PINCER, start=(0, 0), goal=(70, 0), block_time=5.0)
    shifts = []

    def observe(t):
        shifts.append(float(np.hypot(*ctl.applied.shift)))
        return PINCER.at(t)

    record = _record_commands(ctl)
    arrival, target_margin, robot_gap, _ = _fly(ctl, PINCER, observe=observe, t_max=250.0)
    stats = ctl.stats()
    assert target_margin >= 0.0 and robot_gap >= ctl.settings.margin
    assert stats["give_way_steps"] > 0 and stats["no_escape_steps"] == 0
    assert max(shifts) > ctl.settings.tube
    assert _standing_rates(ctl, record).max() <= ctl.settings.shift_rate_max * (1 + 1e-9)
    assert arrival < 250.0 and not ctl.status.blocked


def test_give_way_grid_is_coarsened_to_its_cell_cap():
    """With ``horizon_dt = 0.1`` s the give-way grid at steps of ``horizon_dt`` would
    hold far more than ``GIVE_WAY_MAX_CELLS`` cells: its time step becomes a multiple of
    ``horizon_dt`` that keeps it within the cap; at 0.5 s it is unchanged."""
    from formation_opt.control.mpc.moving import GIVE_WAY_MAX_CELLS, GIVE_WAY_PACE, grid_size

    reach, stop_time, rate = 25.0, 50.0, 1.0  # m, s, m/s
    coarse = grid_size(reach, stop_time, 0.5, rate)
    assert coarse.dt == 0.5 and (2 * coarse.half + 1) ** 2 * coarse.steps <= GIVE_WAY_MAX_CELLS
    fine = grid_size(reach, stop_time, 0.1, rate)
    fine_half = math.ceil(reach / (GIVE_WAY_PACE * rate * 0.1))
    fine_steps = math.ceil(stop_time / 0.1) + 1
    assert (2 * fine_half + 1) ** 2 * fine_steps > GIVE_WAY_MAX_CELLS
    m = fine.dt / 0.1
    assert m > 1 and abs(m - round(m)) < 1e-9
    assert (2 * fine.half + 1) ** 2 * fine.steps <= GIVE_WAY_MAX_CELLS
    # the smallest multiple: one step finer would exceed the cap
    finer = (round(m) - 1) * 0.1
    half = math.ceil(reach / (GIVE_WAY_PACE * rate * finer))
    assert (2 * half + 1) ** 2 * (math.ceil(stop_time / finer) + 1) > GIVE_WAY_MAX_CELLS
    assert fine.cell == pytest.approx(GIVE_WAY_PACE * rate * fine.dt)
    assert fine.half == math.ceil(reach / fine.cell)


@pytest.mark.e2e  # a whole random mission; the pincer test above covers its give-way
def test_random_moving_field_gives_way_within_the_shift_rate():
    """random-8-0009 of the moving field (the pincer's source) in the simulator, called
    every simulator step: the formation gives way, reaches the goal without collision,
    and the centroid moves within ``shift_rate_max`` per path axis while it stands."""
    from formation_opt.runs.runner import simulate
    from formation_opt.scenario.random_field import FieldParams, random_scenarios
    from formation_opt.sim.metrics import compute_metrics

    sc = random_scenarios(10, 8, FieldParams(field="moving"))[9]
    ctl = fo.make_controller(sc, "mpc")
    record = _record_commands(ctl)
    metrics = compute_metrics(simulate(sc, ctl))
    assert metrics["success"]
    assert ctl.stats()["give_way_steps"] > 0
    assert _standing_rates(ctl, record).max() <= ctl.settings.shift_rate_max * (1 + 1e-9)


def _record_commands(ctl) -> list:
    """Wrap ``ctl.step`` to record ``(t, arc length, centroid)`` of every command."""
    out, step = [], ctl.step

    def recording_step(t, p, v):
        cmd = step(t, p, v)
        out.append((t, ctl.arc_length, *cmd.centroid))
        return cmd

    ctl.step = recording_step
    return out


def _standing_rates(ctl, record: list) -> np.ndarray:
    """``(M, 2)`` rate of change (m/s) of the centroid between consecutive commands while
    the formation stands at one arc length (waiting or giving way: only the shift moves
    it), per axis of the path frame there (the axes the shift-rate limit
    ``shift_rate_max`` holds in). A move counts when the arc length is the same at the
    last m + 1 commands, m = ⌈control_period / call interval⌉: the commands between
    solves move towards the last solution from the one before."""
    r = np.array(record)
    dt = np.diff(r[:, 0])
    m = math.ceil(ctl.settings.control_period / dt.min() - 1e-9)
    flat = np.diff(r[:, 1]) == 0.0
    runs = np.convolve(flat, np.ones(m, dtype=int), mode="full")[: len(flat)]
    same = np.flatnonzero(runs == m)  # moves i → i + 1 with m flat moves ending there
    tan = PathProgress(ctl.path.points, ctl.settings.planning.step).tangent(r[same, 1], 0.0)
    d = (r[same + 1, 2:4] - r[same, 2:4]) / dt[same, None]
    along = d[:, 0] * tan[:, 0] + d[:, 1] * tan[:, 1]
    across = -d[:, 0] * tan[:, 1] + d[:, 1] * tan[:, 0]
    return np.abs(np.column_stack([along, across]))


def test_static_blockage_still_blocks_with_a_moving_circle_about():
    """A circle the formation cannot pass is put on the path, and a moving circle runs
    alongside: the formation stops, the probe without the moving circle cannot go on
    either, and the controller reports itself blocked after block_time."""
    moving = ((20.0, -19.0), 1.0)
    obs = fo.Obstacles(circles=[moving], circle_velocities=[(0.2, 0.0)])
    ctl = fo.MpcController(PAPER, obs, start=(0, 0), goal=(70, 0), block_time=3.0)
    wall = fo.Obstacles(circles=[moving, ((32.0, 0.0), 9.0)],
                        circle_velocities=[(0.2, 0.0), (0.0, 0.0)])  # fmt: skip
    ctl.update_obstacles(wall)
    f = PAPER
    p = np.asarray(ctl.start) + f.nominal - f.nominal[:3].mean(axis=0)
    for k in range(400):
        t = 0.1 * k
        ctl.update_obstacles(wall.at(t))
        cmd = ctl.step(t, p, np.zeros_like(p))
        assert wall.at(t).min_clearance(ctl.applied.targets) >= _need(ctl) - 1e-9
        p = ctl.applied.targets.copy()  # every robot on its target
        if cmd.blocked:
            break
    assert cmd.blocked and "no progress" in cmd.reason
    assert t < 30.0 and ctl.applied.centre[0] < 32.0 - 9.0


def test_obstacle_state_estimates_velocities_by_finite_differences():
    truth = fo.Obstacles(circles=[((0.0, 0.0), 1.0), ((5.0, 5.0), 2.0)],
                         circle_velocities=[(1.0, -0.5), (0.0, 0.0)])  # fmt: skip
    wrong = np.array([[9.0, 9.0], [9.0, 9.0]])

    def seen(t):
        o = truth.at(t)
        return fo.Obstacles.from_arrays(o.centres, o.radii, wrong, time=t)

    sc = ObstacleState("estimated")
    assert sc.observe(seen(0.0))
    assert not sc.has_moving  # one observation: all at rest where seen
    sc.observe(seen(0.0))  # same time: positions replaced, nothing estimated
    assert not sc.has_moving
    sc.observe(seen(0.25))
    np.testing.assert_allclose(sc.velocities, truth.velocities, atol=1e-12)
    np.testing.assert_allclose(sc.moving_centres(1.0), truth.at(1.0).centres[:1], atol=1e-12)
    np.testing.assert_array_equal(sc.static_centres, [[5.0, 5.0]])
    with pytest.raises(ValueError, match="backwards"):
        sc.observe(seen(0.1))
    sc.observe(fo.Obstacles(circles=[((0.0, 0.0), 1.0)], time=0.5))  # another set: reset
    assert not sc.has_moving
    known = ObstacleState("known")
    known.observe(truth.at(2.0))
    np.testing.assert_allclose(known.moving_centres(3.0), truth.at(3.0).centres[:1])


# -- random obstacle sets ---------------------------------------------------------------
circles = st.lists(st.tuples(st.floats(8, 60), st.floats(-14, 14), st.floats(1.0, 3.0)),
                   max_size=3)  # fmt: skip
boxes = st.lists(
    st.tuples(st.floats(8, 60), st.floats(-14, 14), st.floats(0.5, 3.0), st.floats(0.5, 3.0),
              st.floats(0, math.pi)), max_size=3,
)  # fmt: skip
movers = st.lists(
    st.tuples(st.floats(10, 60), st.floats(-25, 25), st.floats(0.8, 2.5), st.floats(0, 2 * math.pi),
              st.floats(0.2, 1.0)), min_size=1, max_size=3,
)  # fmt: skip


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(circles, boxes, movers, st.sampled_from(["uniform", "nonuniform"]))
def test_every_new_command_keeps_the_exact_clearance(cs, bs, ms, scaling):
    """Random static circles, rotated boxes and moving circles around the path: every
    command the controller moves to (solved or interpolated) keeps the required clearance
    from every obstacle at the call time, with the leaders put on their targets."""
    polys = []
    for x, y, w, hh, a in bs:
        r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        polys.append(np.array([x, y]) + np.array([[-w, -hh], [w, -hh], [w, hh], [-w, hh]]) @ r.T)
    cen = [(x, y) for x, y, _ in cs] + [(x, y) for x, y, *_ in ms]
    rad = [r for *_, r in cs] + [r for _, _, r, _, _ in ms]
    vel = [(0.0, 0.0)] * len(cs) + [(s * math.cos(a), s * math.sin(a)) for *_, a, s in ms]
    obs = fo.Obstacles.from_arrays(np.array(cen), np.array(rad), np.array(vel), polys)
    f = PAPER
    p = f.nominal - f.nominal[:3].mean(axis=0)
    assume(obs.min_clearance(p) > 2.5 and obs.static().min_clearance(p) > 4.0)
    ctl = fo.MpcController(f, obs, start=(0, 0), goal=(80, 0), scaling=scaling,
                           planner="apf", block_time=3.0)  # fmt: skip
    assume(ctl.path.reached)
    need = _need(ctl)
    before = ctl.applied.targets.copy()
    moved = 0
    for k in range(120):
        t = 0.1 * k
        cmd = ctl.step(t, p, np.zeros_like(p))
        if not np.array_equal(ctl.applied.targets, before):
            moved += 1
            assert obs.at(t).min_clearance(ctl.applied.targets) >= need - 1e-9
        before = ctl.applied.targets.copy()
        p = ctl.applied.targets.copy()  # every robot on its target (the QP is under test)
        if cmd.blocked or cmd.done:
            break
    assert moved > 0
