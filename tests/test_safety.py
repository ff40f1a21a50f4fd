"""CBF safety filter: no contact at any step of the sampled plant, limits never exceeded,
infeasible steps brake and are counted, both modes agree on safety."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_opt.geometry.obstacles import Obstacles
from formation_opt.safety.filter import SafetyFilter
from formation_opt.safety.robots import limit_acceleration

R, A_MAX, V_MAX, DT, SEP = 0.5, 3.0, 2.0, 0.02, 0.1
MODES = ["centralized", "decentralized"]


def nominal(p, v, goals):
    """Full speed straight at the goal (a stiff velocity loop)."""
    d = goals - p
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    want = d / np.maximum(dist, 1e-9) * np.minimum(V_MAX, 2.0 * dist)
    return 10.0 * (want - v)


def run(p, v, goals, flt=None, obs=None, steps=700):
    """Semi-implicit Euler plant with the limits; the smallest robot-robot and
    robot-obstacle edge-to-edge gaps over every step, and the final positions."""
    p, v = np.array(p, float), np.array(v, float)
    iu = np.triu_indices(len(p), 1)
    gap = clear = math.inf
    for k in range(steps):
        a = nominal(p, v, goals)
        if flt is not None:
            a = flt.filter(p, v, a, obs, t=k * DT)
        a = limit_acceleration(v, a, A_MAX, V_MAX, DT)
        v = v + DT * a
        p = p + DT * v
        if len(p) > 1:
            d = np.linalg.norm(p[:, None] - p[None], axis=2)[iu] - 2 * R
            gap = min(gap, float(d.min()))
        if obs is not None:
            clear = min(clear, float(obs.at((k + 1) * DT).clearance(p, R).min()))
    return gap, clear, p


def head_on():
    p = np.array([[-6.0, 0.0], [6.0, 0.05]])
    return p, np.array([[V_MAX, 0.0], [-V_MAX, 0.0]]), p[::-1] * [1, 0] + [0, 0]


def four_crossing():
    ang = np.array([0.0, 0.5, 1.0, 1.5]) * math.pi + 0.01
    p = 6.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    return p, -p / 6.0 * V_MAX, -p


def make(mode, **kw):
    return SafetyFilter(R, A_MAX, V_MAX, separation=SEP, mode=mode, dt=DT, **kw)


@pytest.mark.parametrize("case", [head_on, four_crossing])
def test_robots_touch_without_the_filter(case):
    gap, _, _ = run(*case(), steps=400)
    assert gap < 0


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", [head_on, four_crossing])
def test_robots_at_full_speed_never_touch_with_the_filter(case, mode):
    flt = make(mode)
    gap, _, _ = run(*case(), flt=flt)
    assert gap >= SEP  # the separation is kept, so no contact at any step
    st = flt.stats()
    assert st["filter_active_fraction"] > 0
    assert st["filter_infeasible_steps"] == 0


def obstacle_cases():
    return {
        "circle": (
            [[0.0, 0.0]], [[V_MAX, 0.0]], [[20.0, 0.1]], Obstacles(circles=[((8.0, 0.0), 2.0)])
        ),
        "polygon": (
            [[0.0, 0.0]], [[V_MAX, 0.0]], [[20.0, 0.3]],
            Obstacles(polygons=[[(6, -3), (10, -3), (10, 3), (6, 3)]]),
        ),
        "polygon corner": (
            [[0.0, 0.0]], [[1.4, 1.4]], [[20.0, 20.0]],
            Obstacles(polygons=[[(6, 3), (10, 6), (7, 10)]]),
        ),
        "moving circle crossing": (
            [[0.0, 0.0]], [[V_MAX, 0.0]], [[20.0, 0.0]],
            Obstacles(circles=[((8.0, -6.0), 1.0)], circle_velocities=[(0.0, 1.5)]),
        ),
        "robots and obstacles": (
            [[0.0, 0.0], [0.0, 2.0], [0.0, -2.0]], [[V_MAX, 0.0]] * 3,
            [[20.0, 0.0], [20.0, 2.0], [20.0, -2.0]],
            Obstacles(circles=[((8.0, 0.0), 1.5)], polygons=[[(12, 1), (14, 1), (14, 5), (12, 5)]]),
        ),
    }  # fmt: skip


@pytest.mark.parametrize("name", list(obstacle_cases()))
def test_obstacles_are_hit_without_the_filter(name):
    p, v, g, obs = obstacle_cases()[name]
    _, clear, _ = run(p, v, np.array(g), obs=obs, steps=500)
    assert clear < 0


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", list(obstacle_cases()))
def test_obstacles_never_touched_with_the_filter(name, mode):
    p, v, g, obs = obstacle_cases()[name]
    gap, clear, _ = run(p, v, np.array(g), flt=make(mode), obs=obs, steps=500)
    assert clear >= SEP
    assert gap >= SEP


def test_moving_circle_gets_out_of_the_way_of_a_robot_at_rest():
    """A robot that cannot outrun the circle still moves away from it."""
    obs = Obstacles(circles=[((0.0, -6.0), 1.0)], circle_velocities=[(0.0, 1.0)])
    p = np.array([[0.0, 0.0]])
    flt = make("centralized")
    _, clear, final = run(p, np.zeros((1, 2)), p.copy(), flt=flt, obs=obs, steps=500)
    assert clear >= SEP
    assert final[0, 1] > 1.0  # it was pushed ahead of the circle


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 6),
    mode=st.sampled_from(MODES),
    scale=st.floats(0.1, 100.0),
)
def test_filter_output_within_limits_whatever_the_command(seed, n, mode, scale):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-4, 4, size=(n, 2))
    speed = rng.uniform(0, V_MAX, size=(n, 1))
    ang = rng.uniform(0, 2 * np.pi, size=n)
    v = speed * np.column_stack([np.cos(ang), np.sin(ang)])
    a_nom = scale * rng.normal(size=(n, 2))
    obs = Obstacles(circles=[((0.0, 5.0), 1.0)], polygons=[[(-6, -6), (-4, -6), (-5, -4)]])
    flt = make(mode)
    a = flt.filter(p, v, a_nom, obs)
    assert np.all(np.linalg.norm(a, axis=1) <= A_MAX * (1 + 1e-12))
    assert np.all(np.linalg.norm(v + DT * a, axis=1) <= V_MAX + 1e-9)
    # the plant's own limits never have to change the filtered command
    np.testing.assert_allclose(limit_acceleration(v, a, A_MAX, V_MAX, DT), a, atol=1e-12)
    assert flt.last_active.shape == flt.last_infeasible.shape == (n,)


def test_far_apart_robots_get_their_limited_command_unchanged():
    p = np.array([[0.0, 0.0], [30.0, 0.0]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0]])
    a_nom = np.array([[50.0, 0.0], [0.5, 0.2]])
    for mode in MODES:
        flt = make(mode)
        a = flt.filter(p, v, a_nom)
        np.testing.assert_array_equal(a, limit_acceleration(v, a_nom, A_MAX, V_MAX, DT))
        assert not flt.last_active.any()
        assert flt.stats()["filter_active_fraction"] == 0.0


@pytest.mark.parametrize("mode", MODES)
def test_overlapping_start_is_counted_and_brakes(mode):
    p = np.array([[0.0, 0.0], [0.8, 0.0], [10.0, 0.0]])  # robots 0 and 1 overlap
    v = np.array([[1.0, 0.0], [0.0, 0.01], [0.0, 1.0]])
    flt = make(mode, backups=False)
    a = flt.filter(p, v, np.array([[3.0, 0.0], [-3.0, 0.0], [0.0, 0.0]]))
    np.testing.assert_array_equal(flt.last_infeasible, [True, True, False])
    np.testing.assert_allclose(a[0], [-A_MAX, 0.0])  # full braking against v
    np.testing.assert_allclose(a[1], [0.0, -0.01 / DT])  # stops, does not reverse
    st = flt.stats()
    assert st["filter_infeasible_steps"] == 1
    assert st["filter_infeasible_robot_steps"] == 2


@pytest.mark.parametrize("mode", MODES)
def test_too_fast_start_is_counted_and_brakes(mode):
    # 1.3 m between edges closing at 4 m/s: no acceleration within a_max can stop them
    p = np.array([[0.0, 0.0], [2.3, 0.0]])
    v = np.array([[V_MAX, 0.0], [-V_MAX, 0.0]])
    flt = make(mode, backups=False)
    a = flt.filter(p, v, np.zeros((2, 2)))
    assert flt.last_infeasible.all()
    np.testing.assert_allclose(a, [[-A_MAX, 0.0], [A_MAX, 0.0]])
    assert flt.stats()["filter_infeasible_robot_steps"] == 2


def test_robot_inside_an_obstacle_brakes():
    obs = Obstacles(polygons=[[(0, -1), (2, -1), (2, 1), (0, 1)]])
    flt = make("centralized", backups=False)
    a = flt.filter(np.array([[0.2, 0.0], [8.0, 0.0]]), np.array([[1.0, 0.0], [0, 0]]),
                   np.ones((2, 2)), obs)  # fmt: skip
    np.testing.assert_array_equal(flt.last_infeasible, [True, False])
    np.testing.assert_allclose(a[0], [-A_MAX, 0.0])


def test_centralised_solvers_agree_and_runs_are_deterministic():
    p, v, g = four_crossing()

    def final_positions(solver):
        flt = make("centralized", solver=solver)
        pp, vv = p.copy(), v.copy()
        for _ in range(150):
            a = flt.filter(pp, vv, nominal(pp, vv, g))
            vv = vv + DT * a
            pp = pp + DT * vv
        assert flt.stats()["qp_solves"] > 0
        return pp

    outs = {solver: final_positions(solver) for solver in ("osqp", "daqp")}
    np.testing.assert_allclose(outs["osqp"], outs["daqp"], atol=0.05)
    for solver, pp in outs.items():  # a second run repeats the first bit for bit
        np.testing.assert_array_equal(final_positions(solver), pp)


def test_filter_robot_is_the_decentralised_row():
    p, v, g = four_crossing()
    p = p * 0.4  # close enough for the filter to act
    a_nom = nominal(p, v, g)
    flt = make("decentralized")
    a = flt.filter(p, v, a_nom)
    assert flt.last_active.any()
    for i in range(len(p)):
        ai, infeasible = flt.filter_robot(i, p, v, a_nom[i])
        np.testing.assert_allclose(ai, a[i], atol=1e-12)
        assert infeasible == flt.last_infeasible[i]


def test_stats_keys():
    flt = make("centralized")
    run(*head_on(), flt=flt, steps=50)
    st = flt.stats()
    assert set(st["filter_time_ms"]) == {"median", "p99", "max"}
    assert st["filter_calls"] == 50
    assert 0.0 <= st["filter_active_fraction"] <= 1.0
    flt.reset()
    assert flt.stats()["filter_calls"] == 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"robot_radius": 0.0}, "robot_radius"),
        ({"a_max": math.inf}, "a_max"),
        ({"a_max": -1.0}, "a_max"),
        ({"v_max": math.nan}, "v_max"),
        ({"separation": -0.1}, "separation"),
        ({"mode": "swarm"}, "mode"),
        ({"range": 0.0}, "range"),
        ({"dt": 0.0}, "dt"),
        ({"gamma": -1.0}, "gamma"),
        ({"solver": "cvxopt"}, "solver"),
        ({"braking_fraction": 1.5}, "braking_fraction"),
    ],
)
def test_bad_filter_arguments_raise_one_line(kwargs, name):
    args = {"robot_radius": R, "a_max": A_MAX, "v_max": V_MAX, **kwargs}
    with pytest.raises(ValueError) as err:
        SafetyFilter(**args)
    assert str(err.value).startswith(f"{name}:")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((np.zeros((2, 3)), np.zeros((2, 2)), np.zeros((2, 2))), "positions"),
        ((np.zeros((2, 2)), np.zeros((3, 2)), np.zeros((2, 2))), "velocities"),
        ((np.zeros((2, 2)), np.zeros((2, 2)), np.full((2, 2), math.nan)), "a_nominal"),
    ],
)
def test_bad_filter_inputs_raise_one_line(args, name):
    with pytest.raises(ValueError, match=f"^{name}:"):
        make("centralized").filter(*args)


def test_centralised_problem_grows_with_the_robots_taking_part():
    """12 robots crossing: more take part than the first OSQP problem has slots, it is
    rebuilt larger, and the run stays contact-free with both solvers."""
    ang = 2 * np.pi * (np.arange(12) + 0.1) / 12
    p = 7.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    v = -p / 7.0 * V_MAX
    for solver in ("osqp", "daqp"):
        flt = make("centralized", solver=solver)
        gap, _, _ = run(p, v, -p, flt=flt, steps=300)
        assert gap >= SEP
        if solver == "osqp":  # the fixed-sparsity problem; DAQP's has no slots
            assert flt._qp.rebuilds >= 1
            assert flt._qp.s > 8


def ring(n, spacing=2.5, seed=1):
    """``n`` robots on a circle (about ``spacing`` apart, jittered) at full speed towards
    the antipodal point: they all meet in the middle."""
    rng = np.random.default_rng(seed)
    radius = n * spacing / (2 * np.pi)
    ang = 2 * np.pi * np.arange(n) / n + 0.1 * rng.standard_normal(n) / n
    p = radius * np.column_stack([np.cos(ang), np.sin(ang)])
    return p, -p / radius * V_MAX, -p


def joint_qp_through_qpsolvers(flt, a_nom, pn, pb, on, ob, coef, upper, pinned, pin, involved):
    """The whole centralised QP of one call, written out row by row from the filter's
    rows and solved by qpsolvers (DAQP backend): the accelerations of ``involved``."""
    import qpsolvers

    robots = np.flatnonzero(involved)
    col = {int(r): c for c, r in enumerate(robots)}
    n_var = 2 * robots.size
    g_rows, h, eq_rows, eq_b = [], [], [], []

    def row(entries):
        g = np.zeros(n_var)
        for r, vec in entries:
            g[2 * col[r] : 2 * col[r] + 2] = vec
        return g

    iu = np.triu_indices(len(a_nom), 1)
    for k in np.flatnonzero(np.isfinite(pb)):
        i, j = int(iu[0][k]), int(iu[1][k])
        g_rows.append(row([(i, -pn[k]), (j, pn[k])]))
        h.append(pb[k] - flt._backoff)
    for i in robots:
        for t in np.flatnonzero(np.isfinite(ob[i])):
            g_rows.append(row([(i, -on[i, t])]))
            h.append(ob[i, t] - flt._backoff)
        for px, py in zip(flt._poly_x, flt._poly_y, strict=True):
            g_rows.append(row([(i, np.array([px, py]))]))
            h.append(flt.a_bound)
        if np.isfinite(upper[i]):
            g_rows.append(row([(i, coef[i])]))
            h.append(upper[i])
        if pinned[i]:
            for e in range(2):
                eq_rows.append(row([(i, np.eye(2)[e])]))
                eq_b.append(pin[i, e])
    x = qpsolvers.solve_qp(
        np.identity(n_var), -a_nom[robots].ravel(), np.array(g_rows), np.array(h),
        np.array(eq_rows) if eq_rows else None, np.array(eq_b) if eq_b else None,
        solver="daqp",
    )  # fmt: skip
    return robots, x.reshape(-1, 2)


def test_constraint_generation_gives_the_joint_qp_solution(monkeypatch):
    """The DAQP path (working sets, robots solved on their own, warm starts) returns the
    solution of the whole joint QP, on the dense states of a 24-robot ring."""
    from formation_opt.safety import barriers as cbf

    calls = []
    solve = cbf.GeneratedQp.solve

    def record(qp, *args):
        x = solve(qp, *args)
        calls.append((tuple(np.copy(a) for a in args), None if x is None else x.copy(),
                      qp.rounds, qp.coupled))  # fmt: skip
        return x

    monkeypatch.setattr(cbf.GeneratedQp, "solve", record)
    flt = make("centralized", solver="daqp")
    gap, _, _ = run(*ring(24), flt=flt, steps=450)
    assert gap >= SEP
    assert len(calls) > 100
    assert max(c[2] for c in calls) > 1  # rows were generated beyond the carried-over set
    assert max(c[3] for c in calls) >= 10  # and many robots were solved jointly
    worst = 0.0
    for args, x, _rounds, _coupled in calls:
        assert x is not None
        robots, ref = joint_qp_through_qpsolvers(flt, *args)
        worst = max(worst, float(np.abs(x[robots] - ref).max()))
    assert worst < 1e-6


def platoons(n, seed=1):
    """Two platoons of ``n/2`` robots (grids at 2.5 m, jittered) 20 m apart at full speed
    towards each other; each robot's goal is its mirror image beyond the other."""
    rng = np.random.default_rng(seed)
    half = n // 2
    cols = int(np.ceil(np.sqrt(half)))
    k = np.arange(n)
    side = np.where(k < half, -1.0, 1.0)
    j = np.where(k < half, k, k - half)
    x = side * (10.0 + 2.5 * (j // cols))
    y = 2.5 * (j % cols - (cols - 1) / 2) + 0.25 * rng.standard_normal(n)
    return np.column_stack([x, y]), np.column_stack([-side * V_MAX, np.zeros(n)]), \
        np.column_stack([-x, y])  # fmt: skip


@pytest.mark.e2e  # 50 robots for hundreds of filtered steps: 10-20 s each
@pytest.mark.parametrize(
    ("case", "mode"),
    [("ring", "decentralized"), ("platoons", "decentralized"), ("ring", "centralized")],
)
def test_dense_crowds_of_fifty_never_touch(case, mode):
    """50 robots meeting in the middle of a ring, or two platoons of 25 crossing: the
    separation is kept at every step, decentralised as centralised."""
    p, v, goals = ring(50) if case == "ring" else platoons(50)
    flt = make(mode, solver="daqp")
    gap, _, _ = run(p, v, goals, flt=flt, steps=800)
    assert gap >= SEP


@settings(max_examples=300, deadline=None)
@given(
    angle=st.floats(0, 2 * np.pi),
    speed=st.floats(0.1, V_MAX),
    heading=st.floats(0, 2 * np.pi),
    closing=st.floats(-2 * V_MAX, 2 * V_MAX),
    extra=st.floats(0.0, 5.0),
    brake_at=st.floats(0.0, 1.0),
)
def test_braking_along_its_velocity_satisfies_a_decentralised_pair_row(
    angle, speed, heading, closing, extra, brake_at
):
    """Whatever the other robot does, a robot braking along its own velocity at between
    the planned deceleration and full braking satisfies both of its rows of a pair whose
    barrier holds (the other's velocity differs from its own along the normal only, so
    the normal does not turn)."""
    from formation_opt.safety import barriers as cbf

    flt = make("decentralized")
    n = np.array([np.cos(angle), np.sin(angle)])
    vi = speed * np.array([np.cos(heading), np.sin(heading)])
    vj = vi + closing * n
    ci, cj = -n @ vi, n @ vj
    gap = (max(ci, 0) * speed + max(cj, 0) * np.linalg.norm(vj)) / (2 * flt.kappa) + extra
    gx, gy, b, b_off, h = cbf.own_pair_row(
        n[0], n[1], gap, gap + flt.d_pair, *vi, *vj, flt.kappa, cbf.PAIR_GAIN, flt._cap, DT
    )
    assert h >= -1e-12
    a = -(flt.kappa + brake_at * (flt.a_bound - flt.kappa)) * vi / speed
    assert gx * a[0] + gy * a[1] <= b + 1e-9
    assert -n @ a <= b_off + 1e-9


def _random_field(rng, circles, squares, moving):
    centres = rng.uniform(-20.0, 20.0, (circles, 2))
    radii = rng.uniform(0.3, 3.0, circles)
    vel = rng.normal(0.0, 1.0, (circles, 2)) * (rng.random(circles) < moving)[:, None]
    corners = rng.uniform(-20.0, 20.0, (squares, 2))
    polygons = [c + np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.5], [0.0, 1.5]]) for c in corners]
    return Obstacles.from_arrays(centres, radii, vel, polygons, time=0.5)


def _reference_contacts(flt, p, obs, t, decentralised):
    """The contacts from every obstacle's nearest point (numpy) of the obstacles within
    the filter's reach: all of them in index order, used within range (decentralised) or
    by every robot and padded with unused slots to a power of two (centralised)."""
    now = obs.at(t)
    _q, normal, signed = now.nearest_points(p)
    radius = flt.reach(0.0, float(np.linalg.norm(now.velocities, axis=1).max(initial=0.0)))
    if decentralised:
        radius = min(radius, flt.range + flt.robot_radius)
    keep = np.flatnonzero((signed <= radius).any(axis=0))
    normal, signed = normal[:, keep], signed[:, keep]
    circle = keep < now.n_circles
    vel = np.zeros((len(keep), 2))
    vel[circle] = now.velocities[keep[circle]]
    vel = np.broadcast_to(vel, normal.shape)
    gaps = signed - flt.d_obstacle
    if decentralised:
        return normal, gaps, vel, signed - flt.robot_radius <= flt.range
    use = np.ones(gaps.shape, dtype=bool)
    pad = (1 << (len(keep) - 1).bit_length()) - len(keep) if len(keep) else 0
    fill = [np.zeros((len(p), pad, 2)), np.ones((len(p), pad)), np.zeros((len(p), pad, 2)),
            np.zeros((len(p), pad), dtype=bool)]  # fmt: skip
    return tuple(np.concatenate([a, b], axis=1)
                 for a, b in zip((normal, gaps, vel, use), fill, strict=True))  # fmt: skip


def _contacts(flt, p, obs, t, decentralised):
    now = obs.at(t)
    index = flt._reachable(p, np.zeros_like(p), now, decentralised=decentralised)
    return flt._obstacle_contacts(p, now, index, decentralised=decentralised)


@pytest.mark.parametrize("decentralised", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_obstacle_contacts_are_the_nearest_points_of_the_obstacles_in_range(seed, decentralised):
    rng = np.random.default_rng(seed)
    obs = _random_field(rng, int(rng.integers(0, 14)), int(rng.integers(0, 4)), 0.3)
    if obs.is_empty:
        obs = _random_field(rng, 3, 0, 0.3)
    flt = SafetyFilter(0.5, 3.0, 2.0, range=float(rng.uniform(2.0, 15.0)))
    p = rng.uniform(-25.0, 25.0, (int(rng.integers(1, 12)), 2))
    got = _contacts(flt, p, obs, 1.3, decentralised)
    want = _reference_contacts(flt, p, obs, 1.3, decentralised)
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ["centralized", "decentralized"])
def test_direct_obstacle_lookup_gives_what_the_kd_trees_give(monkeypatch, mode):
    """Small obstacle sets skip the KD-trees: the filter's rows and commands are the same
    bit for bit as through the trees."""
    from formation_opt.geometry import obstacles as geometry

    rng = np.random.default_rng(3)
    found = changed = 0
    for _ in range(20):
        obs = _random_field(rng, int(rng.integers(1, 30)), int(rng.integers(0, 5)), 0.3)
        p = rng.uniform(-20.0, 20.0, (int(rng.integers(1, 15)), 2))
        v, a = rng.normal(0.0, 1.5, p.shape), rng.normal(0.0, 3.0, p.shape)
        results = []
        for direct in (True, False):
            monkeypatch.setattr(geometry, "NEAR_DIRECT_PAIRS", 10**9 if direct else -(10**9))
            flt = SafetyFilter(0.5, 3.0, 2.0, mode=mode, range=8.0)
            results.append((obs.at(0.7).near(p, 8.5),
                            _contacts(flt, p, obs, 0.7, mode == "decentralized"),
                            flt.filter(p, v, a, obs, 0.7), flt.last_active))  # fmt: skip
        (i0, c0, x0, a0), (i1, c1, x1, a1) = results
        np.testing.assert_array_equal(i0, i1)
        for g, w in zip(c0, c1, strict=True):
            np.testing.assert_array_equal(g, w)
        np.testing.assert_array_equal(x0, x1)
        np.testing.assert_array_equal(a0, a1)
        found += len(i0)
        changed += int(a0.sum())
    assert found > 0 and changed > 0  # the cases had obstacles in range and active rows
