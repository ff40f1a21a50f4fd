"""Imperfect sensing in the simulation: the plant replays the analysis' delayed, noisy
follower loop step for step; the analysis' delay margin is the simulated stability
boundary; its noise gain is the simulated RMS formation error; dropout holds the last
message; the recorded trajectory is the truth; runs are reproducible; and with no
effect the sensing path is today's plant bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.imperfect_sensing import delay_margin, noise_gain
from analysis.models import delay_loop_matrices
from formation_opt.control.dynamics import make_follower_law
from formation_opt.core.catalogue import paper_formation
from formation_opt.core.formation import Formation
from formation_opt.geometry.obstacles import Obstacles
from formation_opt.runs.runner import run_scenario, simulate
from formation_opt.scenario.build import (
    formation_of,
    initial_positions,
    make_controller,
    obstacles_of,
    sensing_of,
)
from formation_opt.sim.metrics import compute_metrics
from formation_opt.sim.plant import Plant, RobotModel
from formation_opt.sim.sensing import SensingModel, Sensors
from tests.conftest import make_scenario

DT, KJ = 0.02, 5.0
#: The paper's nominal shape with follower cycles: finite delay margins (the paper's own
#: graph has none among its followers and is stable at every delay).
CYCLIC_EDGES = [[3, 4], [3, 5], [3, 6], [4, 0], [4, 2], [4, 5],
                [5, 1], [5, 2], [5, 3], [6, 0], [6, 2], [6, 5]]  # fmt: skip


def _graph(cyclic: bool) -> Formation:
    spec = paper_formation()
    return Formation.build(spec.nominal, spec.leaders, CYCLIC_EDGES if cyclic else spec.edges)


def _cyclic_scenario(**tables):
    formation = {**paper_formation().as_table(), "edges": CYCLIC_EDGES}
    return make_scenario(formation=formation, **tables)


def _resting_plant(graph, law_name, kp, kv, sensing, robots=None):
    """A plant with the leaders at rest at their nominal positions and the followers
    displaced from theirs."""
    law = make_follower_law(graph, law_name, None, (kp, kv), DT)
    robots = RobotModel() if robots is None else robots
    p0 = graph.nominal.copy()
    p0[graph.n_leaders :] += np.random.default_rng(4).normal(size=(graph.n_followers, 2))
    return Plant(graph, law, (kp, kv, KJ), DT, robots, None, Obstacles(), p0, sensing), law


def _deviation(plant, graph):
    nl = graph.n_leaders
    return plant.p[nl:] - graph.target_map @ plant.p[:nl]


@pytest.mark.parametrize(
    ("cyclic", "law_name", "steps"),
    [(True, "exact", 0), (True, "exact", 2), (True, "no_feedforward", 3),
     (False, "delayed", 0), (False, "delayed", 2), (False, "exact", 5)],
)  # fmt: skip
def test_sensed_plant_replays_the_analysis_model(cyclic, law_name, steps):
    """Leaders at rest, position noise, messages ``steps`` old: the plant's formation
    error is the analysis' delay model driven by the very noise samples the plant drew
    (to rounding), in both coordinates."""
    graph = _graph(cyclic)
    kp, kv = 2.0, 3.0
    plant, law = _resting_plant(graph, law_name, kp, kv, SensingModel(0.05, 0.0, steps, 0.0, 7))
    model = delay_loop_matrices(graph, law, kp, kv, DT, steps)
    nf = graph.n_followers
    targets = plant.p[: graph.n_leaders].copy()
    dp0 = _deviation(plant, graph)
    x = np.zeros((model.a.shape[0], 2))
    x[:nf] = dp0
    for k in range(steps):  # before the start the messages hold the start positions
        x[2 * nf + k * nf : 2 * nf + (k + 1) * nf] = dp0
    for _ in range(150):
        plant.measure()
        noise = plant.sensors.position_error.copy()
        plant.step(0.0, targets)
        x = model.a @ x + model.b @ noise
        np.testing.assert_allclose(_deviation(plant, graph), model.c @ x, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kp", [0.5, 5.0])
def test_delay_beyond_the_margin_diverges_and_within_it_does_not(kp):
    """Cyclic graph, exact law, ideal robots, heuristic controller on the way to the
    goal: the analysis' delay margin (3 steps = 0.06 s for both gains) is stable and
    reaches the goal; one step more leaves the divergence box."""
    sc = _cyclic_scenario(control={"kp": kp, "t_max": 60.0})
    cs = sc.control
    graph = formation_of(sc)
    law = make_follower_law(graph, cs.follower_law, cs.d_gains, (cs.kp, cs.kv), cs.dt)
    margin = delay_margin(graph, law, cs.kp, cs.kv, cs.dt)
    assert not margin.capped and margin.steps is not None and margin.steps >= 1
    within = sc.with_overrides([f"sensing.delay={margin.seconds}"])
    beyond = sc.with_overrides([f"sensing.delay={(margin.steps + 1) * cs.dt}"])
    assert within.delay_steps == margin.steps and beyond.delay_steps == margin.steps + 1
    ok = simulate(within, make_controller(within, "heuristic"))
    bad = simulate(beyond, make_controller(beyond, "heuristic"))
    assert not ok.diverged and ok.reached_goal
    assert ok.formation_error[-1] < 0.05
    assert bad.diverged and "diverged" in bad.reason


def _batch_rms(samples: np.ndarray, batches: int = 20) -> tuple[float, float]:
    """RMS of ``samples`` ``(K, ...)`` and its relative standard error from batch means."""
    ms = (samples**2).reshape(batches, -1).mean(axis=1)
    rms = math.sqrt(ms.mean())
    return rms, 0.5 * ms.std(ddof=1) / math.sqrt(batches) / ms.mean()


@pytest.mark.parametrize(
    ("cyclic", "law_name", "steps"),
    [(False, "exact", 0), (False, "no_feedforward", 0), (False, "delayed", 3),
     (True, "exact", 2)],
)  # fmt: skip
def test_noise_gain_is_the_simulated_rms_formation_error(cyclic, law_name, steps):
    """One long run (1000 s) with the leaders at rest and σ = 1 cm on every measured
    position: the RMS formation error per follower and coordinate is noise_gain · σ to
    within 5 % (the batch-means standard error is below 1.7 %: 3 standard errors)."""
    graph = _graph(cyclic)
    kp, kv, sigma = 5.0, 3.0, 0.01
    plant, law = _resting_plant(graph, law_name, kp, kv, SensingModel(sigma, 0.0, steps, 0.0, 1))
    gain = noise_gain(graph, law, kp, kv, DT, steps).rms
    targets = plant.p[: graph.n_leaders].copy()
    burn, keep = 1000, 50000
    out = np.empty((keep, graph.n_followers, 2))
    for k in range(burn + keep):
        plant.step(k * DT, targets)
        if k >= burn:
            out[k - burn] = _deviation(plant, graph)
    rms, rel_se = _batch_rms(out)
    print(
        f"rms/sigma {rms / sigma:.5f} noise_gain {gain:.5f} ratio {rms / sigma / gain:.4f} "
        f"standard error {rel_se:.4f}"
    )
    assert rel_se < 0.017
    assert rms / sigma == pytest.approx(gain, rel=0.05)


def test_formation_error_rms_metric_under_noise_matches_the_noise_gain():
    """A whole run (heuristic controller, leaders moving 150 m): with the exact law the
    error does not depend on the leaders' motion, so ``formation_error_rms`` (of the
    norm) is √2 · noise_gain · σ; to within 10 % (about 3 standard errors of a run this
    long: seeds 0–2 gave +0.6 %, +5.9 %, +0.1 %)."""
    sigma = 0.02
    sc = make_scenario(control={"kp": 5.0, "t_max": 400.0}, mission={"goal": [150.0, 0.0]},
                       metrics={"settle_time": 10.0}, sensing={"position_noise": sigma})  # fmt: skip
    cs = sc.control
    graph = formation_of(sc)
    law = make_follower_law(graph, cs.follower_law, cs.d_gains, (cs.kp, cs.kv), cs.dt)
    gain = noise_gain(graph, law, cs.kp, cs.kv, cs.dt).rms
    result = simulate(sc, make_controller(sc, "heuristic"))
    m = compute_metrics(result)
    assert result.reached_goal
    assert m["formation_error_rms"] == pytest.approx(math.sqrt(2) * gain * sigma, rel=0.10)
    assert m["formation_error_rms"] >= m["mean_formation_error"]  # RMS ≥ mean


def test_dropout_holds_the_last_message_received():
    """Messages of step k carry the value k; with delay m and dropout q a follower holds,
    from every robot, the message of step k − m − L where L counts the losses in a row
    on that pair; the loss fraction is q."""
    n, nl, m, q = 6, 2, 3, 0.3
    sensors = Sensors(SensingModel(0.0, 0.0, m, q, 5), n, nl, np.full((n, 2), -1.0))
    run = np.zeros((n - nl, n), dtype=int)  # losses in a row per pair
    lost = total = 0
    for k in range(3000):
        held_p, held_a = sensors.send_positions(np.full((n, 2), float(k)), np.full((n, 2), -k))
        held_v = sensors.send_velocities(np.full((n, 2), 2.0 * k))
        got = np.zeros((n - nl, n), dtype=bool)
        got[sensors._got] = True
        run = np.where(got, 0, run + 1)
        lost += int((~got).sum())
        total += got.size
        expect = (k - m - run).astype(float)
        expect[expect < 0] = -1.0  # before the start: the start position ...
        np.testing.assert_array_equal(held_p[..., 0], expect)
        vel = np.where(expect < 0, 0.0, 2.0 * expect)  # ... at rest
        np.testing.assert_array_equal(held_v[..., 1], vel)
        np.testing.assert_array_equal(held_a[..., 0], np.where(expect < 0, 0.0, -expect))
        sensors.advance()
    assert lost / total == pytest.approx(q, abs=0.01)


@pytest.mark.parametrize(("controller", "bound"), [("mpc", 0.2), ("heuristic", 10.0)])
def test_dropout_changes_the_run_but_it_stays_bounded(controller, bound):
    """30 % of the messages lost: a different run that still reaches the goal in
    formation. The largest settled formation error stays bounded (mpc 0.11 m either
    way; the heuristic's target jumps make the leaders' accelerations impulses, and a
    follower holding one over lost messages applies it again: 0.11 m → 6.6 m)."""
    scenarios = [
        make_scenario(control={"t_max": 120.0}, sensing={"dropout": q}) for q in (0.0, 0.3)
    ]
    runs = [simulate(s, make_controller(s, controller)) for s in scenarios]
    k = min(len(r.t) for r in runs)
    assert not np.array_equal(runs[0].positions[:k], runs[1].positions[:k])
    for s, result in zip(scenarios, runs, strict=True):
        m = compute_metrics(result)
        assert result.reached_goal and not result.diverged
        assert result.formation_error[-1] <= s.mission.formation_tolerance
        assert m["max_formation_error"] < bound


class _Spy:
    """A controller that records the positions it is given."""

    def __init__(self, controller):
        self._c = controller
        self.seen: list[np.ndarray] = []

    def step(self, t, positions, velocities):
        self.seen.append(np.array(positions))
        return self._c.step(t, positions, velocities)

    def __getattr__(self, name):
        return getattr(self._c, name)


def test_trajectory_is_the_truth_and_the_controller_sees_the_measurements(tmp_path):
    sigma = 0.05
    sc = make_scenario(control={"t_max": 20.0},
                       sensing={"position_noise": sigma, "velocity_noise": 0.1})  # fmt: skip
    spy = _Spy(make_controller(sc, "heuristic"))
    result = simulate(sc, spy)
    p, v = result.positions, result.velocities
    # the truth integrates: p[k] = p[k-1] + h v[k] for every robot (leaders: last step's
    # velocity is what is logged), which noisy positions would break by ~σ
    np.testing.assert_allclose(p[1:] - p[:-1], DT * v[1:], rtol=0, atol=1e-9)
    seen = np.array(spy.seen)[: len(p)]
    offsets = seen - p
    assert offsets.std() == pytest.approx(sigma, rel=0.05)
    assert abs(offsets.mean()) < 0.03 * sigma  # unbiased (standard error ≈ 0.006 σ)
    # trajectory.csv is the logged truth
    outcome = run_scenario(sc, "heuristic", tmp_path, plots=False)
    rows = np.genfromtxt(tmp_path / "trajectory.csv", delimiter=",", names=True, dtype=None,
                         encoding="utf-8")  # fmt: skip
    xy = np.column_stack([rows["x"], rows["y"]]).reshape(p.shape)
    np.testing.assert_allclose(xy, outcome.result.positions, atol=1e-7)
    np.testing.assert_allclose(xy, p, atol=1e-7)


def test_same_seed_same_run_and_sensing_leaves_the_start_alone():
    base = {"control": {"t_max": 30.0}}
    noisy = {"position_noise": 0.05, "velocity_noise": 0.05, "delay": 0.04, "dropout": 0.2}
    a, b = (make_scenario(sensing=noisy, **base) for _ in range(2))
    other = make_scenario(sensing=noisy, seed=1, **base)
    ra, rb = (simulate(s, make_controller(s, "heuristic")) for s in (a, b))
    ro = simulate(other, make_controller(other, "heuristic"))
    np.testing.assert_array_equal(ra.positions, rb.positions)
    assert compute_metrics(ra)["formation_error_rms"] == compute_metrics(rb)["formation_error_rms"]
    k = min(len(ra.t), len(ro.t))
    assert not np.array_equal(ra.positions[1:k], ro.positions[1:k])
    # the follower starts come from the seed's root stream, not the sensing streams
    plain = make_scenario(**base)
    np.testing.assert_array_equal(
        initial_positions(a, formation_of(a), obstacles_of(a)),
        initial_positions(plain, formation_of(plain), obstacles_of(plain)),
    )
    rp = simulate(plain, make_controller(plain, "heuristic"))
    np.testing.assert_array_equal(ra.positions[0], rp.positions[0])
    # each effect on its own changes the run
    for key, value in noisy.items():
        s = make_scenario(sensing={key: value}, **base)
        r = simulate(s, make_controller(s, "heuristic"))
        k = min(len(r.t), len(rp.t))
        assert not np.array_equal(r.positions[:k], rp.positions[:k]), key


@pytest.mark.parametrize(
    "robots",
    [RobotModel(), RobotModel(v_max=1.5, a_max=2.0), RobotModel("unicycle", 1.5, 2.0, 3.0)],
)
@pytest.mark.parametrize("law_name", ["exact", "delayed", "no_feedforward"])
def test_sensing_path_without_effects_is_the_plain_plant_bit_for_bit(robots, law_name):
    """A sensing model with no effect runs the law through the message buffers and the
    two compiled halves: the same numbers as the plain plant (ideal: ``plant_step``)."""
    graph = _graph(False)
    plain, _ = _resting_plant(graph, law_name, 0.5, 3.0, None, robots)
    sensed, _ = _resting_plant(graph, law_name, 0.5, 3.0, SensingModel(), robots)
    assert plain.sensors is None and sensed.sensors is not None
    rng = np.random.default_rng(3)
    targets = plain.p[:3] + rng.normal(size=(3, 2))
    for k in range(400):
        if k % 80 == 0:
            targets = targets + 5 * rng.normal(size=(3, 2))
        for plant in (plain, sensed):
            pm, vm = plant.measure()
            np.testing.assert_array_equal(pm, plant.p)
            np.testing.assert_array_equal(vm, plant.v)
            plant.step(k * DT, targets)
        np.testing.assert_array_equal(sensed.p, plain.p)
        np.testing.assert_array_equal(sensed.v, plain.v)
        np.testing.assert_array_equal(sensed.a, plain.a)


def test_zero_sensing_table_is_the_run_without_it():
    sc = make_scenario(control={"t_max": 30.0})
    zero = make_scenario(control={"t_max": 30.0}, sensing={"position_noise": 0.0, "delay": 0.0,
                                                            "velocity_noise": 0.0, "dropout": 0.0})  # fmt: skip
    assert not sensing_of(zero).active
    r0 = simulate(sc, make_controller(sc, "heuristic"))
    r1 = simulate(zero, make_controller(zero, "heuristic"))
    np.testing.assert_array_equal(r0.positions, r1.positions)


def test_sensing_model_rejects_bad_values():
    for kwargs, field in (({"position_noise": -1.0}, "position_noise"),
                          ({"velocity_noise": math.nan}, "velocity_noise"),
                          ({"delay_steps": 1.5}, "delay_steps"),
                          ({"dropout": 1.0}, "dropout")):  # fmt: skip
        with pytest.raises(ValueError, match=field):
            SensingModel(**kwargs)
