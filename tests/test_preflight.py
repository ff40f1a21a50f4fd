"""`run` checks the loops it will run first: one warning line per unstable loop."""

from __future__ import annotations

import numpy as np

from analysis.preflight import loop_warnings
from formation_opt.control.stabilize import gain_scaled_d, stabilising_d
from formation_opt.core.formation import Formation
from formation_opt.scenario.schema import load_scenario
from tests.conftest import cli
from tests.test_analysis_stability import dt_scenario, negative_scenario


def test_paper_scenario_has_no_warnings():
    assert loop_warnings(load_scenario("paper")) == []
    for law in ("delayed", "no_feedforward"):
        assert loop_warnings(load_scenario("paper", [f"control.follower_law={law}"])) == []


def test_undamped_and_unstable_gains_name_the_loop():
    (undamped,) = loop_warnings(load_scenario("paper", ["control.kv=0"]))
    assert undamped.startswith("follower loop (exact law) is undamped: k_v = 0")
    (unstable,) = loop_warnings(load_scenario("paper", ["control.kv=-0.02"]))
    assert unstable.startswith("follower loop (exact law) is unstable at control.dt = 0.02 s")
    (delayed,) = loop_warnings(load_scenario("paper", ["control.follower_law=delayed",
                                                       "control.kp=-0.5"]))  # fmt: skip
    assert delayed.startswith("follower loop (delayed law) is unstable")
    assert loop_warnings(negative_scenario(follower_law="delayed"))[0].startswith(
        "follower loop (delayed law) is unstable at control.dt = 0.02 s (spectral radius 1.6"
    )


def test_step_beyond_the_leader_and_follower_limits():
    lines = loop_warnings(load_scenario("paper", ["control.dt=0.7"]))
    assert len(lines) == 2
    assert lines[0].startswith("control.dt = 0.7 s is not below the leader loop's stable step")
    assert lines[1].startswith("follower loop (exact law) is unstable at control.dt = 0.7 s")


def test_delay_beyond_the_margin():
    assert loop_warnings(negative_scenario().with_overrides(["sensing.delay=0.06"])) == []
    (line,) = loop_warnings(negative_scenario().with_overrides(["sensing.delay=0.3"]))
    assert line.startswith(
        "sensing.delay 0.3 s exceeds the delay margin 0.06 s of the follower loop (exact law)"
    )


def test_no_feedforward_with_the_constructed_d_that_is_unstable_at_dt():
    assert loop_warnings(dt_scenario()) == []  # the dt-aware D
    sc = dt_scenario()
    graph = Formation.from_settings(sc.formation)
    old = gain_scaled_d(stabilising_d(graph.l_ff), graph.l_ff, 0.5, 3.0)
    (line,) = loop_warnings(dt_scenario(d_gains=np.round(old, 12).tolist()))
    assert line.startswith("follower loop (no_feedforward law) is unstable at control.dt = 0.02")


def test_run_prints_the_warning(tmp_path):
    proc = cli("run", "paper", "--set", "control.kv=0", "--set", "control.t_max=2",
               "--no-plots", "--out", str(tmp_path / "o"))  # fmt: skip
    assert "warning: follower loop (exact law) is undamped: k_v = 0" in proc.stderr
    assert proc.stderr.count("warning:") == 1


def test_a_very_long_delay_is_decided_without_building_a_huge_model():
    # 100 s = 5000 steps: the paper's loop has no delayed feedback at all; the negative
    # graph's is beyond its 0.06 s margin (its 5000-step model is never built)
    assert loop_warnings(load_scenario("paper", ["sensing.delay=100"])) == []
    (line,) = loop_warnings(negative_scenario().with_overrides(["sensing.delay=100"]))
    assert line.startswith("sensing.delay 100 s exceeds the delay margin 0.06 s")
