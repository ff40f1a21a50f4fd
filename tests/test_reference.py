"""The leaders' reference: ``Command.target_velocities`` / ``target_accelerations``,
``ctl.reference(t)`` (continuous, consistent with its own derivatives, refused before
the first step and before the last one), the plan's spline, and ``LeaderLaw`` (the
formula as documented, per leader and for all, and the simulator's law)."""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
import pytest

import formation_opt as fo
from formation_opt.control.dynamics import make_follower_law
from formation_opt.control.reference import LeaderPlan
from formation_opt.safety.robots import limit_acceleration
from formation_opt.sim.plant import Plant, RobotModel


def _scene():
    f = fo.Formation.paper(robot_radius=0.5)
    obs = fo.Obstacles(circles=[((40.0, 32.0), 2.0), ((55.0, 40.0), 2.5)])
    p = np.array([17.0, 10.0]) + f.nominal - f.nominal[:3].mean(axis=0)
    return f, obs, p


@pytest.fixture(scope="module")
def mpc_calls():
    """An MPC controller called at 10 Hz for 2 s on robots sitting on their targets,
    and the commands."""
    f, obs, p = _scene()
    ctl = fo.MpcController(f, obs, start=(17, 10), goal=(80, 70))
    v = np.zeros_like(p)
    cmds = []
    for k in range(20):
        cmd = ctl.step(0.1 * k, p, v)
        cmds.append(cmd)
        p = p.copy()
        p[:3] = cmd.targets
    return ctl, cmds


def test_reference_before_the_first_step_is_refused():
    f, obs, _ = _scene()
    ctl = fo.HeuristicController(f, obs, start=(17, 10), goal=(80, 70))
    with pytest.raises(ValueError, match=r"^t: reference\(\) needs a plan: call step\(\) first$"):
        ctl.reference(0.0)


def test_reference_before_the_last_step_or_not_finite_is_refused(mpc_calls):
    ctl, _ = mpc_calls
    with pytest.raises(ValueError, match=r"^t: 1.8 s is before the last step \(1.9 s\)$"):
        ctl.reference(1.8)
    with pytest.raises(ValueError, match=r"^t: must be a finite time"):
        ctl.reference(math.nan)


def test_mpc_plan_moves_and_starts_at_the_command(mpc_calls):
    ctl, cmds = mpc_calls
    last = cmds[-1]
    ref = ctl.reference(0.1 * 19)
    np.testing.assert_allclose(ref.targets, last.targets, atol=1e-9)
    np.testing.assert_allclose(ref.velocities, last.target_velocities)
    np.testing.assert_allclose(ref.accelerations, last.target_accelerations)
    assert last.target_velocities.shape == last.target_accelerations.shape == (3, 2)
    # the plan moves the leaders along the path at about the controller's speed (1 m/s)
    centroid_speed = np.linalg.norm(last.target_velocities.mean(axis=0))
    assert 0.5 < centroid_speed < 1.5


def test_mpc_reference_is_continuous_and_its_derivatives_match(mpc_calls):
    ctl, _ = mpc_calls
    ts = 0.1 * 19 + np.arange(0, 6001) * 1e-3  # over the horizon and beyond it
    refs = [ctl.reference(t) for t in ts]
    x = np.array([r.targets for r in refs])
    v = np.array([r.velocities for r in refs])
    acc = np.array([r.accelerations for r in refs])
    h = ts[1] - ts[0]
    # no jump anywhere: each sample moves by at most the largest speed times the step
    assert np.abs(np.diff(x, axis=0)).max() <= np.abs(v).max() * h * 1.01 + 1e-12
    assert np.abs(np.diff(v, axis=0)).max() <= np.abs(acc).max() * h * 1.01 + 1e-12
    # central differences of the targets give the velocities, of those the accelerations
    # (within h times the jerk's jump at a knot; not where the plan ends: there the
    # accelerations drop to zero)
    held = np.all(v == 0.0, axis=(1, 2)) & np.all(acc == 0.0, axis=(1, 2))
    assert held[-1] and not held[0]  # after the plan: held, at rest
    t_end = ts[np.argmax(held)]
    inside = np.abs(ts[1:-1] - t_end) > 2.5 * h
    np.testing.assert_allclose(((x[2:] - x[:-2]) / (2 * h))[inside], v[1:-1][inside],
                               atol=1e-4)  # fmt: skip
    np.testing.assert_allclose(((v[2:] - v[:-2]) / (2 * h))[inside], acc[1:-1][inside],
                               atol=1e-2)  # fmt: skip


def _loop(
    rate_hz: float, dt: float | None = None, seconds: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """An MPC controller (the setting ``dt``) called at ``rate_hz`` on robots sitting on
    their targets; its reference sampled every 0.01 s (the latest plan), and the applied
    targets of the calls every 0.2 s."""
    f, obs, p = _scene()
    ctl = fo.MpcController(f, obs, start=(17, 10), goal=(80, 70), dt=dt)
    v = np.zeros_like(p)
    every = round(100 / rate_hz)
    refs, targets = [], []
    for k in range(round(100 * seconds)):
        t = 0.01 * k
        if k % every == 0:
            cmd = ctl.step(t, p, v)
            p = ctl.applied.targets.copy()
            if k % 20 == 0:
                targets.append(cmd.targets)
        refs.append(ctl.reference(t).targets)
    return np.array(refs), np.array(targets)


def test_mpc_plan_and_commands_do_not_depend_on_the_call_rate():
    # the solves fall on the control period's grid whatever the call rate, and the plan
    # changes at the same times: a loop sees the same reference at 5, 10 and 50 Hz
    r10, x10 = _loop(10.0)
    assert np.linalg.norm(r10[-1] - r10[0], axis=1).min() > 1.5  # the leaders move
    for refs, targets in (_loop(50.0), _loop(5.0, dt=0.2)):
        np.testing.assert_allclose(refs, r10, atol=1e-9)
        np.testing.assert_allclose(targets, x10, atol=1e-9)
    # without dt the first call cannot know that the next is two periods away: from the
    # second call on the plans agree
    refs, targets = _loop(5.0)
    np.testing.assert_allclose(refs[20:], r10[20:], atol=1e-9)
    np.testing.assert_allclose(targets, x10, atol=1e-9)


def test_mpc_called_about_once_a_period_solves_at_most_once_a_call():
    # a jittered 10 Hz loop (a robot's timer): no call pays for two solves; a 5 Hz loop
    # solves twice per call, for the period that ended and for the period ahead
    f, obs, p = _scene()
    rng = np.random.default_rng(3)
    loops = ((0.1 + rng.uniform(-0.004, 0.004, 40), 1, None), (np.full(20, 0.2), 2, 0.2))
    for intervals, most, dt_expected in loops:
        ctl = fo.MpcController(f, obs, start=(17, 10), goal=(80, 70), dt=dt_expected)
        with mock.patch.object(ctl, "_solve", wraps=ctl._solve) as solve:
            t, counts = 0.0, []
            for dt in intervals:
                before = solve.call_count
                ctl.step(t, p, np.zeros_like(p))
                counts.append(solve.call_count - before)
                p = ctl.applied.targets.copy()
                t += float(dt)
        assert max(counts) == most, counts
        # one solve per period on the whole
        assert abs(sum(counts) - round(t / 0.1)) <= 2, (sum(counts), t)


def test_a_plan_hands_over_to_a_later_one():
    first = LeaderPlan.through(np.array([0.0, 1.0]), np.stack([np.zeros((3, 2)), np.ones((3, 2))]))
    later = LeaderPlan.held(0.5, np.full((3, 2), 7.0))
    both = first.then(0.5, later)
    for t in (0.0, 0.25, 0.4999):
        np.testing.assert_array_equal(both.sample(t).targets, first.sample(t).targets)
    for t in (0.5, 0.9, 3.0):
        np.testing.assert_array_equal(both.sample(t).targets, later.sample(t).targets)
    np.testing.assert_array_equal(both.times, [0.0, 0.5])


def test_heuristic_plan_is_its_held_target():
    f, obs, p = _scene()
    ctl = fo.HeuristicController(f, obs, start=(17, 10), goal=(80, 70))
    cmd = ctl.step(0.0, p, np.zeros_like(p))
    assert np.all(cmd.target_velocities == 0.0) and np.all(cmd.target_accelerations == 0.0)
    ref = ctl.reference(3.0)
    np.testing.assert_array_equal(ref.targets, cmd.targets)


def test_plan_spline_passes_its_knots_and_stops_at_the_last():
    rng = np.random.default_rng(0)
    times = np.array([0.0, 0.08, 0.58, 1.08, 1.58])
    knots = rng.normal(size=(5, 3, 2))
    plan = LeaderPlan.through(times, knots)
    for t, x in zip(times, knots, strict=True):
        np.testing.assert_allclose(plan.sample(t).targets, x, atol=1e-12)
    end = plan.sample(times[-1] - 1e-9)
    np.testing.assert_allclose(end.velocities, 0.0, atol=1e-6)
    after = plan.sample(5.0)
    np.testing.assert_array_equal(after.targets, knots[-1])
    # the first segment is a parabola: the same acceleration at its two ends
    np.testing.assert_allclose(plan.sample(0.0).accelerations,
                               plan.sample(0.08 - 1e-12).accelerations, atol=1e-6)  # fmt: skip


def _documented_law(p, v, ref, kj, v_max, a_max, dt, tau):
    """The module docstring's formula, written out leader by leader."""
    out = np.empty_like(p)
    for j in range(len(p)):
        e = p[j] - ref.targets[j]
        c = -kj * e
        if math.isfinite(a_max) and np.linalg.norm(c) > 0:
            c *= min(1.0, math.sqrt(2 * a_max * np.linalg.norm(e)) / np.linalg.norm(c))
        cmd = (ref.velocities[j] + c - v[j]) / tau + ref.accelerations[j]
        out[j] = limit_acceleration(v[j : j + 1], cmd[None], a_max, v_max, dt)[0]
    return out


@pytest.mark.parametrize("tau", [None, 0.1])
@pytest.mark.parametrize(("v_max", "a_max"), [(2.0, 3.0), (math.inf, math.inf), (1.0, 0.5)])
def test_leader_law_is_the_documented_formula_per_leader_and_for_all(v_max, a_max, tau):
    rng = np.random.default_rng(1)
    law = fo.LeaderLaw(kj=5.0, v_max=v_max, a_max=a_max, dt=0.01, tau=tau)
    for _ in range(20):
        p, v = rng.normal(scale=3, size=(7, 2)), rng.normal(size=(7, 2))
        ref = fo.Reference(0.0, rng.normal(scale=3, size=(3, 2)), rng.normal(size=(3, 2)),
                           rng.normal(size=(3, 2)))  # fmt: skip
        expected = _documented_law(p[:3], v[:3], ref, 5.0, v_max, a_max, 0.01, tau or 0.01)
        all_ = law.accelerations(p, v, ref)
        np.testing.assert_allclose(all_, expected, rtol=1e-12, atol=1e-12)
        for j in range(3):
            np.testing.assert_array_equal(law.acceleration_of(j, p, v, ref), all_[j])


def _documented_law_together(p, v, ref, f, kj, v_max, a_max, dt, tau):
    """The module docstring's law with a formation, written out: the wanted velocities
    scaled together so that every robot's implied velocity (the leaders' own and G times
    them for the followers) is within v_max, the commands so that every robot's implied
    acceleration is within a_max, then each leader's own limits."""
    c = np.empty_like(p)
    for j in range(len(p)):
        e = p[j] - ref.targets[j]
        c[j] = -kj * e
        if np.linalg.norm(c[j]) > 0:
            c[j] *= min(1.0, math.sqrt(2 * a_max * np.linalg.norm(e)) / np.linalg.norm(c[j]))
    wanted = ref.velocities + c
    wanted *= min(
        1.0, v_max / np.linalg.norm(np.vstack([wanted, f.target_map @ wanted]), axis=1).max()
    )
    cmd = (wanted - v) / tau + ref.accelerations
    implied = np.vstack([cmd, f.target_map @ cmd])
    cmd *= min(1.0, a_max / np.linalg.norm(implied, axis=1).max())
    return limit_acceleration(v, cmd, a_max, v_max, dt)


def test_leader_law_with_a_formation_asks_no_robot_more_than_its_limits():
    """Given the formation, the leaders are limited together: the documented formula
    (wanted velocities, then commands, scaled so that every robot's implied velocity and
    acceleration are within v_max and a_max), every follower's target acceleration (G
    times the leaders') within a_max; with nothing to limit it is the per-leader law;
    acceleration_of(j) is row j."""
    f = fo.Formation.paper()
    rng = np.random.default_rng(4)
    together = fo.LeaderLaw(kj=5.0, v_max=2.0, a_max=3.0, dt=0.01, formation=f)
    alone = fo.LeaderLaw(kj=5.0, v_max=2.0, a_max=3.0, dt=0.01)
    scaled = 0
    for _ in range(50):
        p, v = rng.normal(scale=2, size=(7, 2)), rng.normal(scale=0.5, size=(7, 2))
        ref = fo.Reference(0.0, p[:3] + rng.normal(scale=0.3, size=(3, 2)),
                           rng.normal(scale=0.8, size=(3, 2)), rng.normal(size=(3, 2)))  # fmt: skip
        a = together.accelerations(p, v, ref)
        expected = _documented_law_together(p[:3], v[:3], ref, f, 5.0, 2.0, 3.0, 0.01, 0.1)
        np.testing.assert_allclose(a, expected, rtol=1e-12, atol=1e-12)
        assert np.linalg.norm(f.target_map @ a, axis=1).max() <= 3.0 + 1e-9
        for j in range(3):
            np.testing.assert_array_equal(together.acceleration_of(j, p, v, ref), a[j])
        scaled += not np.allclose(a, alone.accelerations(p, v, ref))
    assert scaled > 10  # the samples do reach the limits
    calm = fo.Reference(0.0, np.zeros((3, 2)), np.full((3, 2), 0.1), np.zeros((3, 2)))
    z = np.zeros((7, 2))
    np.testing.assert_array_equal(
        together.accelerations(z, z, calm), alone.accelerations(z, z, calm)
    )


def test_leader_law_with_a_formation_refuses_a_wrong_formation_or_reference():
    with pytest.raises(ValueError, match=r"^formation: must be a formation_opt.Formation"):
        fo.LeaderLaw(formation="paper")
    law = fo.LeaderLaw(a_max=3.0, formation=fo.Formation.paper())
    z = np.zeros((2, 2))
    with pytest.raises(ValueError, match=r"^ref: 2 leader rows, the formation has 3 leaders"):
        law.accelerations(np.zeros((7, 2)), np.zeros((7, 2)), fo.Reference(0.0, z, z, z))


def test_leader_law_refuses_bad_arguments():
    with pytest.raises(ValueError, match=r"^a_max: must be > 0"):
        fo.LeaderLaw(kj=5.0, v_max=2.0, a_max=0.0)
    with pytest.raises(ValueError, match=r"^dt: must be finite"):
        fo.LeaderLaw(kj=5.0, dt=math.inf)
    with pytest.raises(ValueError, match=r"^tau: must be >= dt \(0.01 s\), got 0.005$"):
        fo.LeaderLaw(kj=5.0, dt=0.01, tau=0.005)
    law = fo.LeaderLaw()
    z = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"^j: must be a leader's index in 0..2, got 3$"):
        law.acceleration_of(3, np.zeros((7, 2)), np.zeros((7, 2)), fo.Reference(0.0, z, z, z))


def test_leader_law_follows_a_moving_reference_without_lag():
    """A reference moving at constant velocity is tracked with no steady error: the
    reference's velocity is fed forward."""
    law = fo.LeaderLaw(kj=5.0, v_max=2.0, a_max=3.0, dt=0.01)
    p, v = np.zeros((1, 2)), np.zeros((1, 2))
    vel = np.array([[1.0, 0.5]])
    for k in range(1000):
        t = 0.01 * k
        ref = fo.Reference(t, 2.0 + vel * t, vel, np.zeros((1, 2)))
        a = law.accelerations(p, v, ref)
        v = v + 0.01 * a
        p = p + 0.01 * v
    assert np.abs(p - (2.0 + vel * 10.0)).max() < 0.02


def test_simulator_leaders_run_leader_law():
    """The plant's leaders (limited robots, no filter) move as LeaderLaw with the
    plant's step as its time constant says, the targets held."""
    sc = fo.load_scenario("paper")
    from formation_opt.scenario.build import formation_of, obstacles_of

    f = formation_of(sc)
    m = make_follower_law(f, "delayed", None, (0.5, 3.0))
    robots = RobotModel(v_max=2.0, a_max=3.0)
    p0 = np.array([17.0, 10.0]) + f.nominal - f.nominal[:3].mean(axis=0)
    plant = Plant(f, m, (0.5, 3.0, 5.0), 0.02, robots, None, obstacles_of(sc), p0)
    law = fo.LeaderLaw(kj=5.0, v_max=2.0, a_max=3.0, dt=0.02, tau=None)
    rng = np.random.default_rng(3)
    targets = p0[:3] + rng.normal(size=(3, 2))
    z = np.zeros((3, 2))
    for k in range(50):
        p, v = plant.p.copy(), plant.v.copy()
        expected = law.accelerations(p, v, fo.Reference(0.02 * k, targets, z, z))
        plant.step(0.02 * k, targets)
        np.testing.assert_allclose(plant.a[:3], expected, rtol=1e-12, atol=1e-12)
