"""The analysis models are the simulator's dynamics: one-step maps against plant_step,
error-loop replays against the full plant, and the exact law's poles."""

from __future__ import annotations

import control
import numpy as np
import pytest

from analysis.models import (
    error_loop,
    error_loop_matrices,
    follower_law,
    leader_loop,
    plant_step_matrices,
)
from formation_opt.control.dynamics import plant_step
from formation_opt.core.catalogue import grid_formation, paper_formation
from formation_opt.core.formation import Formation

LAWS = ["exact", "delayed", "no_feedforward", "no_feedforward_without_D"]
NEG_EDGES = [[3, 4], [3, 5], [3, 6], [4, 0], [4, 2], [4, 5],
             [5, 1], [5, 2], [5, 3], [6, 0], [6, 2], [6, 5]]  # fmt: skip


def _graph(kind: str) -> Formation:
    if kind == "paper":
        spec = paper_formation()
        return Formation.build(spec.nominal, spec.leaders, spec.edges)
    if kind == "negative":
        return Formation.build(paper_formation().nominal, 3, NEG_EDGES)
    spec = grid_formation(10)
    return Formation.build(spec.nominal, spec.leaders, spec.edges)


def _step(graph, law, p, v, a, targets, kp, kv, kj, h):
    plant_step(p, v, a, targets, graph.n_leaders, np.ascontiguousarray(graph.l_ff),
               np.ascontiguousarray(graph.l_fl), law.gain, law.ff_leaders, law.ff_followers,
               law.impulse, kp, kv, kj, h)  # fmt: skip


@pytest.mark.parametrize("kind", ["paper", "negative", "grid"])
@pytest.mark.parametrize("law_name", LAWS)
def test_one_step_map_equals_plant_step(kind, law_name):
    graph = _graph(kind)
    law = follower_law(graph, law_name)
    rng = np.random.default_rng(7)
    n, nl = graph.n_robots, graph.n_leaders
    for _ in range(3):
        kp, kv, kj = rng.uniform(0.1, 4.0, size=3)
        h = float(rng.uniform(0.005, 0.3))
        a_mat, b_mat = plant_step_matrices(graph, law, kp, kv, kj, h)
        p, v, a = (rng.normal(size=(n, 2)) for _ in range(3))
        targets = rng.normal(size=(nl, 2))
        predicted = a_mat @ np.concatenate([p, v, a]) + b_mat @ targets
        _step(graph, law, p, v, a, targets, kp, kv, kj, h)
        assert np.allclose(np.concatenate([p, v, a]), predicted, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("kind", ["paper", "negative"])
@pytest.mark.parametrize("law_name", LAWS)
def test_error_loop_replays_the_plant(kind, law_name):
    """Drive plant_step with random leader targets; the error loop fed with the
    resulting leader accelerations reproduces the formation error δp."""
    graph = _graph(kind)
    law = follower_law(graph, law_name)
    kp, kv, kj, h = 0.5, 3.0, 5.0, 0.02
    rng = np.random.default_rng(3)
    n, nl, nf = graph.n_robots, graph.n_leaders, graph.n_followers
    p = rng.normal(size=(n, 2))
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    steps = 60
    dps, als = [], []
    for _ in range(steps):
        dps.append(graph.tracking_errors(p))
        _step(graph, law, p, v, a, rng.normal(size=(nl, 2)), kp, kv, kj, h)
        als.append(a[:nl].copy())
    m = error_loop_matrices(graph, law, kp, kv, h)
    for c in range(2):
        x = np.zeros(m.a.shape[0])
        x[:nf] = dps[0][:, c]
        for k in range(steps):
            assert np.allclose(m.c @ x, dps[k][:, c], atol=1e-8)
            u = np.concatenate([als[k][:, c], np.zeros(nf)])
            x = m.a @ x + m.b @ u


@pytest.mark.parametrize("kind", ["paper", "grid"])
@pytest.mark.parametrize("kp, kv", [(0.5, 3.0), (2.0, 1.0), (1.3, 0.4)])
def test_exact_law_poles_are_roots_of_the_characteristic_polynomial(kind, kp, kv):
    graph = _graph(kind)
    law = follower_law(graph, "exact")
    expected = np.roots([1.0, kv, kp])
    poles = control.poles(error_loop(graph, law, kp, kv))
    assert len(poles) == 2 * graph.n_followers
    for p in poles:
        assert np.min(np.abs(expected - p)) < 1e-6
    for root in expected:  # each root with multiplicity N_f
        assert np.sum(np.abs(poles - root) < 1e-6) == graph.n_followers


@pytest.mark.parametrize("kind", ["paper", "grid"])
def test_exact_law_discrete_poles_follow_the_euler_polynomial(kind):
    graph = _graph(kind)
    kp, kv, h = 0.5, 3.0, 0.05
    expected = np.roots([1.0, -(2 - h * kv - h * h * kp), 1 - h * kv])
    poles = control.poles(error_loop(graph, follower_law(graph, "exact"), kp, kv, h))
    for p in poles:
        assert np.min(np.abs(expected - p)) < 1e-6


def test_no_feedforward_poles_come_from_eig_d_lff():
    graph = _graph("negative")
    law = follower_law(graph, "no_feedforward")
    kp, kv = 0.5, 3.0
    mu = np.linalg.eigvals(np.diag(law.d_gains) @ graph.l_ff)
    expected = np.concatenate([np.roots([1.0, kv * m, kp * m]) for m in mu])
    poles = control.poles(error_loop(graph, law, kp, kv))
    for p in poles:
        assert np.min(np.abs(expected - p)) < 1e-6


def test_leader_loop_poles_and_labels():
    sys_c, sys_d = leader_loop(3, 5.0), leader_loop(3, 5.0, 0.02)
    assert np.allclose(control.poles(sys_c), -5.0)
    assert np.allclose(control.poles(sys_d), 1 - 0.02 * 5.0)
    assert sys_d.input_labels == ["p_tar[0]", "p_tar[1]", "p_tar[2]"]
    graph = _graph("paper")
    err = error_loop(graph, follower_law(graph, "delayed"), 0.5, 3.0, 0.02)
    assert err.input_labels[:3] == ["a_l[0]", "a_l[1]", "a_l[2]"]
    assert err.output_labels == ["dp[3]", "dp[4]", "dp[5]", "dp[6]"]
    assert err.dt == 0.02


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), float("inf")])
def test_invalid_dt_is_a_clear_error(dt):
    graph = _graph("paper")
    with pytest.raises(ValueError, match="dt must be a finite time step > 0 s"):
        error_loop(graph, follower_law(graph, "exact"), 0.5, 3.0, dt)
    with pytest.raises(ValueError, match="dt must be"):
        leader_loop(3, 5.0, dt)


def test_non_finite_gain_is_a_clear_error():
    graph = _graph("paper")
    with pytest.raises(ValueError, match="kp must be a finite number"):
        error_loop(graph, follower_law(graph, "exact"), float("nan"), 3.0)
