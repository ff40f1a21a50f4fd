"""Stability verdicts of the analysis, each confirmed by a simulation where it matters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.stability import analyse_scenario
from formation_opt.core.catalogue import paper_formation
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import make_controller
from formation_opt.scenario.schema import load_scenario, scenario_from_dict

#: Paper nominal, a graph whose barycentric L_ff has an eigenvalue −0.267 and whose
#: Jacobi matrix −Λ⁻¹(L_ff − Λ) has spectral radius 1.53.
NEG_EDGES = [[3, 4], [3, 5], [3, 6], [4, 0], [4, 2], [4, 5],
             [5, 1], [5, 2], [5, 3], [6, 0], [6, 2], [6, 5]]  # fmt: skip


def negative_scenario(**control):
    """No obstacles, the leaders move 1 m: the error is essentially the initial one."""
    return scenario_from_dict(
        {
            "name": "negative",
            "formation": {"nominal": paper_formation().nominal, "leaders": 3, "edges": NEG_EDGES},
            "mission": {"start": [0.0, 0.0], "goal": [1.0, 0.0]},
            "control": {"t_max": 30.0, **control},
            "robots": {"v_max": float("inf"), "a_max": float("inf")},  # the linear model
        }
    )


def running(analysis, time="discrete"):
    return [lp for lp in analysis.loops if lp.runs_in_scenario and lp.time == time]


def test_paper_scenario_is_stable_with_expected_limits():
    analysis = analyse_scenario(load_scenario("paper"))
    assert analysis.stable
    kp, kv, kj = 0.5, 3.0, 5.0
    exact = analysis.loop("follower_exact", "discrete")
    # independent closed form (Jury): h kv < 2 and kp h^2 + 2 kv h < 4
    h_jury = min(2 / kv, (-kv + math.sqrt(kv**2 + 4 * kp)) / kp)
    assert exact.max_stable_dt == pytest.approx(h_jury, rel=1e-6)
    leader = analysis.loop("leader", "discrete")
    assert leader.max_stable_dt == pytest.approx(2 / kj, rel=1e-6)
    assert np.allclose(analysis.loop("leader", "continuous").poles, -kj)


def test_negative_eigenvalue_graph_without_and_with_d():
    no_d = negative_scenario(follower_law="no_feedforward", d_gains=[1.0] * 4)
    with_d = negative_scenario(follower_law="no_feedforward")
    a_no, a_with = analyse_scenario(no_d, scan_dt=False), analyse_scenario(with_d, scan_dt=False)
    assert np.linalg.eigvals(a_no.graph.l_ff).real.min() < 0
    # the report's own loops: D = I unstable, constructed D stable
    assert not a_no.loop("follower_no_feedforward_without_D", "continuous").stable
    assert not a_no.loop("follower_no_feedforward_without_D", "discrete").stable
    assert not a_no.stable
    assert a_with.loop("follower_no_feedforward_with_D", "continuous").stable
    assert a_with.loop("follower_no_feedforward_with_D", "discrete").stable
    assert a_with.stable and a_with.d_used is not None
    assert np.linalg.eigvals(np.diag(a_with.d_used) @ a_with.graph.l_ff).real.min() > 0
    # the simulator agrees: the error grows without D, decays with it
    r_no = simulate(no_d, make_controller(no_d, "heuristic"))
    assert r_no.diverged or r_no.formation_error[-1] > 100 * r_no.formation_error[0]
    r_with = simulate(with_d, make_controller(with_d, "heuristic"))
    assert not r_with.diverged
    assert r_with.formation_error[-1] < 0.05 * r_with.formation_error[0]


@pytest.mark.parametrize("dt, should_diverge", [(0.5, True), (0.38, False)])
def test_leader_dt_limit_predicts_the_simulation(dt, should_diverge):
    sc = load_scenario("paper", [f"control.dt={dt}", "control.t_max=40.0"])
    analysis = analyse_scenario(sc, scan_dt=False)
    assert (sc.control.kj * dt > 2) == should_diverge
    assert analysis.loop("leader", "discrete").stable is not should_diverge
    assert analysis.loop("follower_exact", "discrete").stable  # only the leader loop fails
    assert analysis.stable is not should_diverge
    result = simulate(sc, make_controller(sc, "heuristic"))
    assert result.diverged is should_diverge


def test_delayed_law_verdict_agrees_with_simulation():
    stable_sc = load_scenario("paper", ["control.follower_law=delayed", "control.t_max=30.0"])
    unstable_sc = negative_scenario(follower_law="delayed")
    a_stable, a_unstable = analyse_scenario(stable_sc), analyse_scenario(unstable_sc)
    assert a_stable.loop("follower_delayed", "discrete").stable
    assert a_stable.stable
    assert not a_unstable.loop("follower_delayed", "discrete").stable
    assert a_unstable.jacobi_radius > 1
    assert a_unstable.loop("follower_delayed", "discrete").max_stable_dt is None
    assert not a_unstable.stable
    r_stable = simulate(stable_sc, make_controller(stable_sc, "heuristic"))
    assert not r_stable.diverged
    late = r_stable.t > 20
    assert r_stable.formation_error[late].max() < 0.2 * r_stable.formation_error[0]
    r_unstable = simulate(unstable_sc, make_controller(unstable_sc, "heuristic"))
    assert r_unstable.diverged


@pytest.mark.parametrize(
    "overrides",
    [
        ["control.kp=-0.5"],
        ["control.kv=-3.0"],
        ["control.kj=-5.0"],
        ["control.kp=0.0"],
        ["control.kj=0.0"],
    ],
)
def test_bad_gains_are_reported_unstable_not_crashing(overrides):
    analysis = analyse_scenario(load_scenario("paper", overrides), scan_dt=False)
    assert analysis.stable is False
    assert any(not lp.stable for lp in analysis.loops if lp.runs_in_scenario)


def test_negative_gain_has_no_stable_dt():
    analysis = analyse_scenario(load_scenario("paper", ["control.kp=-0.5"]))
    exact = analysis.loop("follower_exact", "discrete")
    assert exact.max_stable_dt is None and "no stable dt" in exact.max_stable_dt_note


#: Paper nominal with a graph found by a random search over random 3-neighbour graphs:
#: the constructed D (Ballantine, scaled for the gains) makes the continuous loop stable
#: (eig D L_ff = 0.17 ± 4.77j, 0.66, 1) but the discrete one unstable at dt = 0.02 s
#: (spectral radius 1.034), and no scaling c D is stable at that step.
DT_EDGES = [[3, 1], [3, 0], [3, 2], [4, 5], [4, 3], [4, 0],
            [5, 6], [5, 4], [5, 0], [6, 3], [6, 4], [6, 2]]  # fmt: skip


def dt_scenario(**control):
    return scenario_from_dict(
        {
            "name": "dt-aware",
            "formation": {"nominal": paper_formation().nominal, "leaders": 3, "edges": DT_EDGES},
            "mission": {"start": [0.0, 0.0], "goal": [1.0, 0.0]},
            "control": {"t_max": 40.0, "follower_law": "no_feedforward", **control},
            # the linear analysis' ideal robots (no limits)
            "robots": {"v_max": math.inf, "a_max": math.inf},
        }
    )


def test_dt_aware_d_is_stable_in_simulation_where_the_constructed_d_is_not():
    from formation_opt.control.dynamics import make_follower_law
    from formation_opt.control.stabilize import (
        discrete_loop_radius,
        gain_scaled_d,
        loop_stable_for_mu,
        stabilising_d,
    )
    from formation_opt.core.formation import Formation

    sc = dt_scenario()
    kp, kv, dt = sc.control.kp, sc.control.kv, sc.control.dt
    graph = Formation.from_settings(sc.formation)
    old = gain_scaled_d(stabilising_d(graph.l_ff), graph.l_ff, kp, kv)
    assert loop_stable_for_mu(np.linalg.eigvals(old[:, None] * graph.l_ff), kp, kv)
    assert discrete_loop_radius(old, graph.l_ff, kp, kv, dt) > 1.03
    scales = np.geomspace(1e-3, 1e3, 400)
    assert min(discrete_loop_radius(c * old, graph.l_ff, kp, kv, dt) for c in scales) > 1.0
    new = make_follower_law(graph, "no_feedforward", None, (kp, kv), dt).d_gains
    assert discrete_loop_radius(new, graph.l_ff, kp, kv, dt) < 1.0
    # without dt the law keeps the constructed D (earlier behaviour)
    assert np.array_equal(make_follower_law(graph, "no_feedforward", None, (kp, kv)).d_gains, old)
    # the simulator: the constructed D diverges, the dt-aware D settles
    sc_old = sc.with_overrides([f"control.d_gains={old.tolist()}"])
    r_old = simulate(sc_old, make_controller(sc_old, "heuristic"))
    assert r_old.diverged or r_old.formation_error[-1] > 100 * r_old.formation_error[0]
    r_new = simulate(sc, make_controller(sc, "heuristic"))
    assert np.array_equal(r_new.law.d_gains, new)
    assert not r_new.diverged
    assert r_new.formation_error[-1] < 0.05 * r_new.formation_error[0]
    # the report analyses the D the simulator uses, and says how it was chosen
    analysis = analyse_scenario(sc, scan_dt=False, sensing=False)
    assert np.array_equal(analysis.d_used, new)
    assert analysis.loop("follower_no_feedforward_with_D", "discrete").stable
    assert analysis.d_step.changed and analysis.d_step.stable
    assert f"spectral radius {discrete_loop_radius(old, graph.l_ff, kp, kv, dt):.6g}" in (
        analysis.d_source
    )
    told = analyse_scenario(sc.with_overrides([f"control.d_gains={old.tolist()}"]), scan_dt=False,
                            sensing=False)  # fmt: skip
    assert not told.loop("follower_no_feedforward_with_D", "discrete").stable
    assert told.loop("follower_no_feedforward_with_D", "continuous").stable


def test_sensing_delay_beyond_the_margin_is_reported_unstable():
    within = analyse_scenario(negative_scenario(**{}).with_overrides(["sensing.delay=0.06"]))
    beyond = analyse_scenario(negative_scenario().with_overrides(["sensing.delay=0.08"]))
    for analysis in (within, beyond):
        exact = analysis.loop("follower_exact", "discrete")
        assert exact.delay_margin.seconds == pytest.approx(0.06)
        assert exact.stable_without_delay
    assert within.stable and within.loop("follower_exact", "discrete").stable
    lp = beyond.loop("follower_exact", "discrete")
    assert not lp.stable and lp.stable_at_sensing_delay is False
    assert not beyond.stable
    assert "beyond its delay margin 0.06 s" in lp.to_json()["note"]
    assert lp.to_json()["delay_margin_s"] == pytest.approx(0.06)
    assert lp.to_json()["noise_gain"] is None  # unstable at the scenario's delay


def test_a_very_long_delay_is_analysed_without_building_a_huge_model():
    analysis = analyse_scenario(load_scenario("paper", ["sensing.delay=100"]), scan_dt=False)
    assert analysis.stable
    exact = analysis.loop("follower_exact", "discrete")
    assert exact.stable_at_sensing_delay is True and exact.delay_margin.capped
    assert "every delay" in exact.delay_margin.note
    assert exact.noise.rms is None and "not computed" in exact.noise.note
    beyond = analyse_scenario(negative_scenario().with_overrides(["sensing.delay=100"]),
                              scan_dt=False)  # fmt: skip
    assert beyond.loop("follower_exact", "discrete").stable_at_sensing_delay is False
    assert not beyond.stable
