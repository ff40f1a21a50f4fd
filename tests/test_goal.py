"""The goal means settled: error and rate within tolerance over the hold window; loops
that cannot settle never succeed; a formation error beyond the limit is divergence."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formation_opt.control.dynamics import exact_law_dt_limit, make_follower_law
from formation_opt.core.catalogue import grid_formation
from formation_opt.core.formation import Formation
from tests.conftest import cli, make_scenario


def test_undamped_follower_loop_exits_1_naming_the_loop(tmp_path):
    res = cli("run", "paper", "--no-plots", "--set", "control.kv=0", "--out", str(tmp_path / "r"))
    assert res.returncode == 1, res.stdout + res.stderr
    assert "FAILED" in res.stdout and "goal NOT reached" in res.stdout
    assert "follower loop (exact law) is undamped" in res.stdout
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["reached_goal"] is False and metrics["success"] is False


def test_unstable_follower_loop_never_succeeds(tmp_path):
    res = cli("run", "paper", "--no-plots", "--set", "control.kv=-0.02", "--out", str(tmp_path))
    assert res.returncode == 1, res.stdout + res.stderr
    assert "follower loop (exact law) is unstable" in res.stdout


def test_formation_error_beyond_the_limit_is_divergence(tmp_path):
    res = cli("run", "paper", "--no-plots", "--set", "control.follower_law=delayed",
              "--set", "control.dt=0.3", "--out", str(tmp_path))  # fmt: skip
    assert res.returncode == 1
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["diverged"] is True
    assert "exceeds control.error_limit" in metrics["reason"]
    limit = float(metrics["reason"].split("control.error_limit = ")[1].split()[0])
    assert metrics["max_formation_error_all"] > limit


def _monitor(hold: float = 2.0):
    from formation_opt.scenario.build import goal_monitor_of

    sc = make_scenario(mission={"settle_hold": hold})
    graph = Formation.from_settings(sc.formation)
    law = make_follower_law(graph, "exact")
    goal = np.asarray(sc.mission.goal, dtype=float)
    return goal_monitor_of(sc, graph, law, goal), graph


def _state(graph: Formation, goal: np.ndarray, offset: float, rate: float):
    nl = graph.n_leaders
    p = graph.nominal - graph.nominal[:nl].mean(axis=0) + goal
    p[nl:] += offset  # every follower off its target by (offset, offset)
    v = np.zeros_like(p)
    v[nl:, 0] = rate
    err = float(graph.formation_error(p))
    return p, v, err


def test_an_error_crossing_zero_at_speed_is_not_settled():
    mon, graph = _monitor(hold=0.0)
    goal = mon.goal
    p, v, err = _state(graph, goal, 0.0, rate=1.5)  # in phase through zero, 1.5 m/s
    assert err < 1e-12
    assert mon.check(1, 10.0, p, v, err, path_done=True) is None
    p, v, err = _state(graph, goal, 0.0, rate=0.0)
    end = mon.check(2, 10.02, p, v, err, path_done=True)
    assert end is not None and end.reached


def test_the_goal_needs_the_whole_hold_window():
    mon, graph = _monitor(hold=2.0)
    p, v, err = _state(graph, mon.goal, 0.01, rate=0.01)
    assert err <= 0.05
    assert all(mon.check(k, 0.02 * k, p, v, err, True) is None for k in range(1, 100))
    # a break (error above tolerance for one step) restarts the window
    bad = _state(graph, mon.goal, 1.0, rate=0.0)
    assert mon.check(100, 2.0, *bad, path_done=True) is None
    assert all(mon.check(k, 0.02 * k, p, v, err, True) is None for k in range(101, 200))
    end = mon.check(201, 4.02, p, v, err, True)
    assert end is not None and end.reached and not end.diverged


def _cyclic_graph() -> Formation:
    """Ten random robots, each follower listening to its 4 nearest: L_ff has complex and
    negative eigenvalues, so the three laws differ."""
    r = np.random.default_rng(1).uniform(-10, 10, (10, 2))
    edges = []
    for i in range(3, 10):
        d = np.linalg.norm(r - r[i], axis=1)
        d[i] = np.inf
        edges += [[i, int(j)] for j in np.argsort(d)[:4]]
    return Formation(r, 3, edges)


def test_follower_loop_radius_matches_the_full_step_matrix():
    """The per-mode reduction against the plainly built 3 N_f matrix."""
    from analysis.modes import follower_loop_radius

    graph = _cyclic_graph()
    lff = graph.l_ff
    nf = graph.n_followers
    eye = np.eye(nf)
    assert np.ptp(np.linalg.eigvals(lff).real) > 0.1
    for name in ("exact", "delayed", "no_feedforward"):
        law = make_follower_law(graph, name, gains=(0.5, 3.0))
        for h in (0.02, 0.3, 0.6):
            b, ff = law.gain @ lff, law.ff_followers
            kp, kv = 0.5, 3.0
            full = np.block([
                [eye - h * h * kp * b, h * (eye - h * kv * b), h * h * ff],
                [-h * kp * b, eye - h * kv * b, h * ff],
                [-kp * b, -kv * b, ff],
            ])  # fmt: skip
            expected = np.abs(np.linalg.eigvals(full)).max()
            assert follower_loop_radius(graph, law, kp, kv, h) == pytest.approx(expected, rel=1e-9)


def test_loop_verdicts_at_the_closed_form_limits():
    from formation_opt.sim.loops import follower_loop, leader_loop

    spec = grid_formation(12)
    graph = Formation(spec.nominal, spec.leaders, spec.edges)
    law = make_follower_law(graph, "exact")
    lim = exact_law_dt_limit(0.5, 3.0)
    assert follower_loop(graph, law, 0.5, 3.0, 0.99 * lim).verdict == "stable"
    assert follower_loop(graph, law, 0.5, 3.0, 1.01 * lim).verdict == "unstable"
    assert follower_loop(graph, law, 0.5, 0.0, 0.02).verdict == "undamped"
    assert leader_loop(5.0, 0.39).verdict == "stable"
    assert leader_loop(5.0, 0.4).verdict == "undamped"
    assert leader_loop(5.0, 0.41).verdict == "unstable"
