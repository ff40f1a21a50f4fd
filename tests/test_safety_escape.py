"""Backup-verified safety filter: the robot steps aside where a one-step filter is run
over, sees every obstacle that can matter, says so where no escape exists, and flags
obstacles that cannot be outrun. Contact is measured on the sampled plant at every
step."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from formation_opt.geometry.obstacles import Obstacles
from formation_opt.safety.filter import SafetyFilter
from formation_opt.safety.outrun import outrun_speed, unoutrunnable
from formation_opt.safety.robots import limit_acceleration

R, A_MAX, V_MAX, DT, SEP = 0.5, 3.0, 2.0, 0.02, 0.1
MODES = ["centralized", "decentralized"]


def episode(p, obs, flt, seconds, cruise=None):
    """Semi-implicit Euler plant within the limits, the filter on a velocity-tracking
    command (``cruise`` (N, 2) m/s; at rest when None): the smallest robot–obstacle and
    robot–robot edge-to-edge gaps over every step (m)."""
    p = np.array(p, float)
    v = np.zeros_like(p) if cruise is None else np.array(cruise, float)
    want = np.zeros_like(p) if cruise is None else v.copy()
    iu = np.triu_indices(len(p), 1)
    clear = gap = math.inf
    for k in range(round(seconds / DT)):
        a = flt.filter(p, v, 5.0 * (want - v), obs, t=k * DT)
        a = limit_acceleration(v, a, A_MAX, V_MAX, DT)
        v = v + DT * a
        p = p + DT * v
        clear = min(clear, float(obs.at((k + 1) * DT).clearance(p, R).min()))
        if len(p) > 1:
            gap = min(gap, float((np.linalg.norm(p[:, None] - p[None], axis=2)[iu] - 2 * R).min()))
    return clear, gap


def make(mode, **kw):
    return SafetyFilter(R, A_MAX, V_MAX, separation=SEP, mode=mode, dt=DT, **kw)


def wall_behind():
    """Robot at rest at the origin, a wall 1 m behind it, a circle (r 1 m) at 1.2 m/s."""
    wall = [[-1.6, -5.0], [-1.5, -5.0], [-1.5, 5.0], [-1.6, 5.0]]
    return Obstacles(circles=[((6.0, 0.0), 1.0)], circle_velocities=[(-1.2, 0.0)],
                     polygons=[wall])  # fmt: skip


def closing_pair():
    """Robot at rest between two circles (r 1 m) closing at 1.2 m/s each."""
    return Obstacles(circles=[((-6.5, 0.0), 1.0), ((6.5, 0.0), 1.0)],
                     circle_velocities=[(1.2, 0.0), (-1.2, 0.0)])  # fmt: skip


def post_corridor():
    """Two rows of posts (r 0.2 m every 1 m, 3 m apart) and a circle (r 0.5 m) coming down
    the middle at 1.0 m/s: more than eight posts are nearer to the robot than the circle
    until it is about 1.5 m away."""
    posts = [((x, y), 0.2) for x in np.arange(-20.0, 40.0) for y in (-1.5, 1.5)]
    return Obstacles(circles=[*posts, ((25.0, 0.0), 0.5)],
                     circle_velocities=[(0.0, 0.0)] * len(posts) + [(-1.0, 0.0)])  # fmt: skip


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("field", [wall_behind, closing_pair])
def test_a_robot_at_rest_steps_aside(field, mode):
    flt = make(mode)
    clear, _ = episode([[0.0, 0.0]], field(), flt, 7.0)
    assert clear >= SEP
    assert flt.stats()["no_escape_steps"] == 0


@pytest.mark.parametrize("mode", MODES)
def test_a_cruising_robot_sees_a_head_on_circle_beyond_its_nearest_posts(mode):
    flt = make(mode)
    clear, _ = episode([[0.0, 0.0]], post_corridor(), flt, 18.0, cruise=[[1.4, 0.0]])
    assert clear >= SEP


@pytest.mark.e2e
@pytest.mark.parametrize("mode", MODES)
def test_a_cluster_at_rest_makes_way_for_a_circle(mode):
    grid = [(x, y) for x in (-1.3, 0.0, 1.3) for y in (-1.3, 0.0, 1.3)]
    obs = Obstacles(circles=[((-6.0, 0.3), 1.0)], circle_velocities=[(0.5, 0.0)])
    flt = make(mode)
    clear, gap = episode(grid, obs, flt, 26.0)
    assert clear >= SEP and gap >= SEP
    assert flt.stats()["no_escape_steps"] == 0


@pytest.mark.parametrize("mode", MODES)
def test_no_escape_is_named_counted_and_flagged_before_contact(mode, caplog):
    """A robot boxed in by walls on three sides, a circle filling the open side coming
    at it: no backup verifies long before contact, and the filter says so."""
    walls = [[[-1.2, -1.2], [3.0, -1.2], [3.0, -1.1], [-1.2, -1.1]],
             [[-1.2, 1.1], [3.0, 1.1], [3.0, 1.2], [-1.2, 1.2]],
             [[-1.3, -1.2], [-1.2, -1.2], [-1.2, 1.2], [-1.3, 1.2]]]  # fmt: skip
    obs = Obstacles(circles=[((8.0, 0.0), 1.5)], circle_velocities=[(-1.0, 0.0)],
                    polygons=walls)  # fmt: skip
    flt = make(mode)
    p, v = np.zeros((1, 2)), np.zeros((1, 2))
    contact = None
    with caplog.at_level(logging.WARNING, logger="formation_opt.safety.filter"):
        for k in range(400):
            a = limit_acceleration(v, flt.filter(p, v, np.zeros((1, 2)), obs, k * DT), A_MAX,
                                   V_MAX, DT)  # fmt: skip
            v = v + DT * a
            p = p + DT * v
            if obs.at((k + 1) * DT).clearance(p, R).min() < 0.0:
                contact = (k + 1) * DT
                break
    st = flt.stats()
    assert contact is not None and st["first_no_escape_time"] is not None
    assert st["first_no_escape_time"] <= contact - 1.0
    assert st["first_no_escape_robot"] == 0
    assert st["first_no_escape_threat"] == "obstacle 0"
    assert st["no_escape_steps"] >= 1
    warnings = [r for r in caplog.records if "no verified escape" in r.getMessage()]
    assert len(warnings) == 1 and "robot 0" in warnings[0].getMessage()


def test_last_call_names_the_robot_without_escape():
    obs = Obstacles(circles=[((0.9, 0.0), 0.4)])  # robot 0 already inside the allowance
    flt = make("centralized")
    flt.filter(np.array([[0.0, 0.0], [20.0, 0.0]]), np.zeros((2, 2)), np.zeros((2, 2)), obs)
    np.testing.assert_array_equal(flt.last_no_escape, [True, False])
    assert flt.last_threats == [(0, "obstacle 0")]
    assert flt.last_margin[0] < 0.0 <= flt.last_margin[1]


@pytest.mark.parametrize("mode", MODES)
def test_far_from_everything_the_command_is_kept(mode):
    p = np.array([[0.0, 0.0], [40.0, 0.0]])
    v = np.array([[1.0, 0.0], [0.0, -1.0]])
    a = np.array([[0.5, 0.2], [-0.3, 0.1]])
    flt = make(mode)
    np.testing.assert_array_equal(flt.filter(p, v, a), a)
    assert not flt.last_active.any() and not flt.last_no_escape.any()


def test_outrun_speed_and_the_circles_that_reach_it():
    bound = outrun_speed(V_MAX, A_MAX, DT)
    assert bound == pytest.approx(math.sqrt(V_MAX**2 - (A_MAX * DT) ** 2))
    assert outrun_speed(math.inf, A_MAX, DT) == math.inf
    assert outrun_speed(V_MAX, math.inf, DT) == V_MAX
    obs = Obstacles(circles=[((0, 0), 1.0), ((5, 0), 1.0), ((9, 0), 1.0)],
                    circle_velocities=[(0.0, 0.95 * bound), (0.0, bound), (-2.5, 0.0)])  # fmt: skip
    np.testing.assert_array_equal(unoutrunnable(obs, V_MAX, A_MAX, DT), [1, 2])
    np.testing.assert_array_equal(make("centralized").unoutrunnable(obs), [1, 2])
    assert unoutrunnable(Obstacles(), V_MAX, A_MAX, DT).size == 0
    with pytest.raises(ValueError, match="v_max"):
        outrun_speed(-1.0, A_MAX, DT)


def test_bad_backup_arguments_raise_one_line():
    with pytest.raises(ValueError, match="backup_step"):
        make("centralized", backup_step=3.0, backup_horizon=2.0)
    with pytest.raises(ValueError, match="backup_horizon"):
        make("centralized", backup_horizon=math.nan)


def test_a_circle_that_cannot_be_outrun_is_named_in_one_warning_line(caplog):
    import tomllib

    from formation_opt.scenario.build import obstacles_of, warn_unoutrunnable
    from formation_opt.scenario.schema import builtin_dir, scenario_from_dict

    data = tomllib.loads((builtin_dir() / "crossing.toml").read_text())
    data["obstacles"][1]["velocity"] = [0.0, -2.0]  # robots: v_max 2 m/s, a_max 3 m/s²
    scenario = scenario_from_dict(data)
    with caplog.at_level(logging.WARNING, logger="formation_opt.scenario.build"):
        fast = warn_unoutrunnable(scenario, obstacles_of(scenario))
    np.testing.assert_array_equal(fast, [1])
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "obstacle 1 (2 m/s)" in lines[0]


@pytest.mark.e2e
def test_run_metrics_carry_the_no_escape_keys(tmp_path):
    import json

    from tests.conftest import cli

    res = cli("run", "crossing", "--controller", "heuristic", "--set", "safety.filter=cbf",
              "--set", "control.t_max=20", "--no-plots", "--out", str(tmp_path))  # fmt: skip
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert res.returncode in (0, 1)
    assert metrics["no_escape_steps"] == 0
    for key in ("first_no_escape_time", "first_no_escape_robot", "first_no_escape_threat"):
        assert key in metrics and metrics[key] is None


def _falsify():
    """``benchmarks/falsify.py`` as a module (its episodes and escape oracle)."""
    import sys
    from pathlib import Path

    path = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if path not in sys.path:
        sys.path.insert(0, path)
    import falsify

    return falsify


@pytest.mark.parametrize(
    "seed",
    [
        # 9 robots cruising (decentralised): the first call verified against the others'
        # unchecked brakes; a later robot found no escape at t = 0 and touched at 4.58 s
        pytest.param(10, marks=pytest.mark.e2e),
        # 2 robots fleeing a pursuer (decentralised) on an endless backup whose ray was
        # checked only against the obstacles within reach: a post came within reach on
        # it at 3.86 s, no option was left, contact at 4.34 s
        1383,
    ],
)
def test_falsification_counterexamples_are_escaped(seed):
    falsify = _falsify()
    spec = falsify.episode_spec(seed)
    assert spec.mode == "decentralized" and not spec.unicycle
    assert falsify.oracle(spec, 6.0)  # an escape exists
    contact, _flag, _times = falsify.run_filter(spec, 6.0)
    assert contact is None


def test_an_endless_backup_is_checked_against_posts_beyond_the_reach():
    """A robot fleeing down a corridor (2.4 m wide) from a circle that closes from
    behind; a post 30 m ahead, far beyond the filter's reach, leaves no way past it.
    Fleeing for ever is the only backup that outlasts the horizon, and its ray meets the
    post: no escape, flagged at once."""
    walls = [[[-20.0, y], [100.0, y], [100.0, y + s], [-20.0, y + s]]
             for y, s in ((1.2, 0.2), (-1.2, -0.2))]  # fmt: skip
    obs = Obstacles(circles=[((30.0, 0.0), 0.4), ((-4.0, 0.0), 1.0)],
                    circle_velocities=[(0.0, 0.0), (1.8, 0.0)], polygons=walls)  # fmt: skip
    flt = make("centralized")
    flt.filter(np.zeros((1, 2)), np.array([[1.9, 0.0]]), np.zeros((1, 2)), obs)
    assert flt.reach(1.9, 1.8) < 29.0
    assert flt.last_no_escape[0]


def test_filter_robot_with_broadcast_backups_is_the_decentralised_filter():
    """Each robot on board (its own filter, in index order, the backups broadcast as
    they are chosen) commands what the decentralised filter commands, step by step."""
    obs = closing_pair()
    p = np.array([[0.0, 0.0], [0.0, 1.4]])
    v = np.zeros((2, 2))
    whole = make("decentralized")
    boards = [make("decentralized") for _ in p]
    rng = np.random.default_rng(3)
    for k in range(120):
        a_nom = rng.normal(0.0, 1.0, (2, 2))
        a = whole.filter(p, v, a_nom, obs, t=k * DT)
        if k == 0:  # the whole filter's first call commits checked backups
            sent = (whole._committed.copy(), whole._hold.copy(), np.full((2, 2), np.nan))
        else:
            sent[2][:] = np.nan
            for i, board in enumerate(boards):
                ai, _ = board.filter_robot(i, p, v, a_nom[i], obs, t=k * DT, backups=sent)
                np.testing.assert_allclose(ai, a[i], atol=1e-12)
                assert board.last_robot_no_escape == whole.last_no_escape[i]
                sent[0][i], sent[1][i] = board.last_robot_backup
                sent[2][i] = ai
        a = limit_acceleration(v, a, A_MAX, V_MAX, DT)
        v = v + DT * a
        p = p + DT * v
    assert obs.at(120 * DT).clearance(p, R).min() >= SEP


def test_filter_robot_checks_its_backups_arguments():
    flt = make("decentralized")
    p, v = np.zeros((2, 2)), np.zeros((2, 2))
    p[1, 0] = 5.0
    with pytest.raises(ValueError, match="backups holds"):
        flt.filter_robot(0, p, v, np.zeros(2), backups=(np.zeros((2, 2)), [0.0, -1.0], v))
    with pytest.raises(ValueError, match="backups targets"):
        flt.filter_robot(0, p, v, np.zeros(2), backups=(np.zeros((3, 2)), [0.0, 0.0], v))
    with pytest.raises(ValueError, match="backups commands"):
        flt.filter_robot(0, p, v, np.zeros(2), backups=(v, [0.0, 0.0], np.zeros(2)))
