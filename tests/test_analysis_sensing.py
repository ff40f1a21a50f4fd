"""Delay margin and noise gain of the follower loops, each checked against an
independent simulation of the delayed, noisy discrete recursion (written here from the
documented semantics, not from the model's matrices)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.imperfect_sensing import delay_margin, delayed_radius, noise_gain
from analysis.models import delay_loop_matrices, error_loop_matrices, follower_law
from analysis.modes import delay_modes, loop_modes, modal_poles
from formation_opt.core.catalogue import grid_formation, paper_formation
from formation_opt.core.formation import Formation

KP, KV, DT = 0.5, 3.0, 0.02
#: Paper nominal, a graph with follower cycles: finite delay margins.
NEG_EDGES = [[3, 4], [3, 5], [3, 6], [4, 0], [4, 2], [4, 5],
             [5, 1], [5, 2], [5, 3], [6, 0], [6, 2], [6, 5]]  # fmt: skip


def _graph(kind: str) -> Formation:
    spec = grid_formation(10) if kind == "grid" else paper_formation()
    edges = NEG_EDGES if kind == "negative" else spec.edges
    return Formation.build(spec.nominal, spec.leaders, edges)


def simulate_delayed(graph, law, steps, delay, p0, noise=None, chains=1):
    """The follower law with neighbour messages ``delay`` steps old, leaders at rest at
    the origin (so δp = p_f): a follower uses its own position and velocity now, and
    each neighbour's message (measured position, velocity after the feedforward jump,
    acceleration) from ``delay`` steps ago; the delayed law's F_f acts on the neighbours'
    accelerations of step k − 1 − delay; before the start every robot rests where it
    starts. ``noise``: ``(steps, chains, N)`` samples added to every measured position.

    Returns the follower positions ``(steps + 1, chains, N_f)``.
    """
    nl, nf = graph.n_leaders, graph.n_followers
    lam = np.diag(graph.l_ff)
    off = graph.l_ff - np.diag(lam)
    lfl, m, ffm = graph.l_fl, law.gain, law.ff_followers
    p = np.broadcast_to(np.asarray(p0, float), (chains, nf)).copy()
    v = np.zeros((chains, nf))
    history = []  # messages (P_f, V_f, A_f, P_l) of steps 0, 1, ...
    before = (p.copy(), np.zeros_like(v), np.zeros_like(v), np.zeros((chains, nl)))
    out = [p.copy()]
    for k in range(steps):
        n = np.zeros((chains, nl + nf)) if noise is None else noise[k]
        p_msg, pl_msg = p + n[:, nl:], n[:, :nl]
        a_old = history[k - 1 - delay][2] if k - 1 - delay >= 0 else before[2]
        ff = a_old @ ffm.T
        v_plus = v + DT * ff if law.impulse else v
        if delay == 0:
            old = (p_msg, v_plus, None, pl_msg)
        else:
            old = history[k - delay] if k - delay >= 0 else before
        e = lam * p_msg + old[0] @ off.T + old[3] @ lfl.T
        de = lam * v_plus + old[1] @ off.T  # the leaders' velocity is 0
        a = ff - (KP * e + KV * de) @ m.T
        history.append((p_msg, v_plus, a, pl_msg))
        v = v + DT * a
        p = p + DT * v
        out.append(p.copy())
    return np.array(out)


@pytest.mark.parametrize("kind", ["paper", "negative", "grid"])
@pytest.mark.parametrize("law_name", ["exact", "delayed", "no_feedforward"])
def test_delay_model_without_delay_is_the_error_loop(kind, law_name):
    graph = _graph(kind)
    law = follower_law(graph, law_name, gains=(KP, KV), dt=DT)
    plain = error_loop_matrices(graph, law, KP, KV, DT).a
    delayed = delay_loop_matrices(graph, law, KP, KV, DT, 0).a
    assert np.allclose(plain, delayed, atol=1e-14)


@pytest.mark.parametrize("kind", ["paper", "negative", "grid"])
@pytest.mark.parametrize("law_name", ["exact", "delayed", "no_feedforward"])
@pytest.mark.parametrize("steps", [1, 4])
def test_delay_model_replays_the_recursion(kind, law_name, steps):
    graph = _graph(kind)
    law = follower_law(graph, law_name, gains=(KP, KV), dt=DT)
    model = delay_loop_matrices(graph, law, KP, KV, DT, steps)
    rng = np.random.default_rng(2)
    nf, n = graph.n_followers, graph.n_robots
    p0 = rng.normal(size=nf)
    noise = rng.normal(size=(40, 1, n))
    sim = simulate_delayed(graph, law, 40, steps, p0, noise)
    x = np.zeros(model.a.shape[0])
    x[:nf] = p0
    for k in range(steps):  # the initial history: every robot at rest where it starts
        x[2 * nf + k * nf : 2 * nf + (k + 1) * nf] = p0
    for k in range(40):
        assert np.allclose(model.c @ x, sim[k, 0], atol=1e-9)
        x = model.a @ x + model.b @ noise[k, 0]


@pytest.mark.parametrize("law_name", ["exact", "no_feedforward"])
def test_delay_margin_is_the_stability_boundary_of_the_model(law_name):
    """exact reduces to modal blocks, the no-feedforward law with this graph's D does
    not (the full model is used): both checked against the full model's eigenvalues."""
    graph = _graph("negative")
    law = follower_law(graph, law_name, gains=(KP, KV), dt=DT)
    assert (delay_modes(graph, law) is None) == (law_name == "no_feedforward")
    margin = delay_margin(graph, law, KP, KV, DT)
    assert not margin.capped and margin.steps >= 1
    assert margin.seconds == pytest.approx(margin.steps * DT)

    def radius(m):
        return np.abs(np.linalg.eigvals(delay_loop_matrices(graph, law, KP, KV, DT, m).a)).max()

    for m in range(margin.steps + 1):  # stable at every delay up to the margin
        assert radius(m) < 1.0
    assert radius(margin.steps + 1) > 1.0
    assert margin.radius_beyond == pytest.approx(radius(margin.steps + 1), rel=1e-9)


def test_delay_margin_predicts_the_simulated_recursion():
    graph = _graph("negative")
    law = follower_law(graph, "exact")
    margin = delay_margin(graph, law, KP, KV, DT)
    p0 = np.random.default_rng(5).normal(size=graph.n_followers)
    steps = 4000
    at = np.linalg.norm(simulate_delayed(graph, law, steps, margin.steps, p0)[:, 0], axis=-1)
    beyond = np.linalg.norm(simulate_delayed(graph, law, steps, margin.steps + 1, p0)[:, 0],
                            axis=-1)  # fmt: skip
    assert at[-1] < 1e-3 * at[0]  # decays
    assert beyond[-1] > 1e3 * beyond[0]  # grows
    # at the model's rate (the dominant poles are complex: the norm oscillates a little)
    rate = (beyond[-1] / beyond[-2001]) ** (1 / 2000)
    assert rate == pytest.approx(margin.radius_beyond, rel=1e-3)


def test_graph_without_follower_cycles_is_delay_robust():
    """Each follower of the grid listens only to robots before it: a delay only delays
    signals down the chain, so the loop is stable at every delay (capped margin)."""
    graph = _graph("grid")
    for law_name in ("exact", "delayed", "no_feedforward"):
        law = follower_law(graph, law_name, gains=(KP, KV), dt=DT)
        margin = delay_margin(graph, law, KP, KV, DT)
        assert margin.capped and margin.steps == margin.cap_steps == 100
        full = delay_loop_matrices(graph, law, KP, KV, DT, 7).a
        assert np.abs(np.linalg.eigvals(full)).max() < 1.0


def test_modal_blocks_give_the_full_models_spectral_radius():
    for kind in ("paper", "negative"):
        graph = _graph(kind)
        for law_name in ("exact", "delayed"):
            law = follower_law(graph, law_name)
            for m in (0, 2, 5):
                full = np.abs(np.linalg.eigvals(delay_loop_matrices(graph, law, KP, KV, DT, m).a))
                assert delayed_radius(graph, law, KP, KV, DT, m) == pytest.approx(
                    full.max(), abs=1e-6
                )
            modes = loop_modes(graph, law)
            poles = modal_poles(modes.a(KP, KV, DT), modes.count)
            full = np.linalg.eigvals(error_loop_matrices(graph, law, KP, KV, DT).a)
            assert len(poles) == len(full)
            assert np.abs(poles).max() == pytest.approx(np.abs(full).max(), abs=1e-6)


@pytest.mark.parametrize(("kind", "law_name", "delay"),
                         [("paper", "exact", 0), ("negative", "no_feedforward", 0),
                          ("negative", "exact", 2)])  # fmt: skip
def test_noise_gain_matches_monte_carlo(kind, law_name, delay):
    """Stationary RMS formation error under unit white position noise on every robot:
    within 5 % of 240 independent simulated chains (about 6 standard errors)."""
    graph = _graph(kind)
    law = follower_law(graph, law_name, gains=(KP, KV), dt=DT)
    gain = noise_gain(graph, law, KP, KV, DT, delay)
    assert gain.rms is not None and gain.h2 == pytest.approx(gain.rms * np.sqrt(graph.n_followers))
    burn, keep, chains = 3000, 6000, 240
    rng = np.random.default_rng(11)
    noise = rng.normal(size=(burn + keep, chains, graph.n_robots))
    p = simulate_delayed(graph, law, burn + keep, delay, np.zeros(graph.n_followers), noise,
                         chains)  # fmt: skip
    rms = float(np.sqrt(np.mean(p[burn:] ** 2)))
    assert rms == pytest.approx(gain.rms, rel=0.05)


def test_noise_gain_is_none_when_unstable():
    graph = _graph("negative")
    law = follower_law(graph, "delayed")  # Jacobi radius 1.53: unstable
    gain = noise_gain(graph, law, KP, KV, DT)
    assert gain.rms is None and "unstable" in gain.note
