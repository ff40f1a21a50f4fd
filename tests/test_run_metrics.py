"""Run metrics added for comparisons (control effort, jerk, time at a limit, the
leader-independence of the formation error) and the one-line summary."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from formation_opt.runs.runner import run_scenario
from formation_opt.scenario.build import run_settings_of
from formation_opt.scenario.schema import load_scenario
from formation_opt.sim.metrics import jerk_rms, leader_independent_error, summary_line


def test_jerk_of_known_motions():
    t = np.arange(101) * 0.1
    v = np.zeros((101, 2, 2))
    v[:, 0, 0] = 2.0 * t  # robot 0 accelerates at 2 m/s² along x, robot 1 stands still
    assert jerk_rms(t, v) == pytest.approx(0.0, abs=1e-9)
    v[50:, 0, 0] = v[50, 0, 0]  # robot 0 stops accelerating at t = 5 s: one jerk of -2/0.1
    n_terms = 2 * (len(t) - 2)
    assert jerk_rms(t, v) == pytest.approx(math.sqrt((2.0 / 0.1) ** 2 / n_terms))


def test_leader_independence_of_the_formation_error():
    def independent(overrides=(), **fractions):
        sc = load_scenario("paper", list(overrides))
        st = run_settings_of(sc, "heuristic")
        return leader_independent_error(
            st.follower_law, st.measured_exactly, sc.robots.model, **fractions
        )

    assert independent()
    assert not independent(["control.follower_law=delayed"])
    # any imperfection or limit makes it dependent
    assert not independent(["sensing.position_noise=0.05"])
    assert not independent(["sensing.delay=0.1"])
    assert not independent(["sensing.dropout=0.1"])
    assert independent(["sensing.position_noise=0.0", "sensing.delay=0.0"])
    assert not independent(saturated_fraction=0.01)
    assert not independent(filter_active_fraction=0.2)
    assert independent(filter_active_fraction=0.0)
    assert not independent(["robots.model=unicycle"])


def test_the_error_trajectory_really_is_the_same_for_both_controllers():
    """What makes 'cannot differ' true: under the exact law with ideal robots the
    formation error is the same at every sample, whatever the leader controller does;
    with limits that bind it is not."""
    sc = load_scenario("paper", ["control.t_max=30"])
    runs = {c: run_scenario(sc, c, plots=False) for c in ("heuristic", "mpc")}
    assert all(o.metrics["formation_error_leader_independent"] for o in runs.values())
    h, m = runs["heuristic"].result, runs["mpc"].result
    assert not np.allclose(h.positions[:, :3], m.positions[:, :3])  # the leaders differ
    np.testing.assert_allclose(h.formation_error, m.formation_error, rtol=1e-9, atol=1e-12)
    d = load_scenario("paper", ["control.t_max=30", "control.follower_law=delayed"])
    hd = run_scenario(d, "heuristic", plots=False).result
    md = run_scenario(d, "mpc", plots=False).result
    assert np.abs(hd.formation_error - md.formation_error).max() > 1e-3
    limited = load_scenario("paper", ["control.t_max=30", "robots.v_max=2.0", "robots.a_max=3.0"])
    hl = run_scenario(limited, "heuristic", plots=False)
    assert hl.metrics["saturated_fraction"] > 0  # the heuristic's initial jump saturates
    assert not hl.metrics["formation_error_leader_independent"]


def test_run_metrics_include_effort_jerk_and_scale_ranges():
    m = run_scenario(load_scenario("channel", ["affine.scaling=nonuniform"]), "mpc",
                     plots=False).metrics  # fmt: skip
    assert m["control_effort"] > 0 and m["jerk_rms"] > 0
    assert m["saturated_fraction"] == 0 and m["formation_error_leader_independent"]
    assert m["s_par_min"] == pytest.approx(1.0) and m["s_perp_min"] < 0.7
    line = summary_line(m)
    assert f"s_par in [{m['s_par_min']:.3f}, {m['s_par_max']:.3f}]" in line
    assert f"s_perp in [{m['s_perp_min']:.3f}, {m['s_perp_max']:.3f}]" in line


def test_summary_line_says_missing_values_in_words():
    m = run_scenario(load_scenario("paper", ["control.t_max=5"]), "heuristic",
                     plots=False).metrics  # fmt: skip
    assert m["time_to_goal"] is None and m["mean_formation_error"] is None
    line = summary_line(m)
    assert "goal NOT reached (run ended at 5.00 s)" in line
    assert "no formation error" in line
    assert " - " not in line and "in -" not in line and "None" not in line
    free = summary_line({**m, "min_clearance": None})
    assert "no obstacles" in free and "None" not in free
    assert "s in [" in line  # uniform: one range


WALL = """
from formation_opt.runs.runner import run_scenario
from formation_opt.scenario.schema import load_scenario
sc = load_scenario("paper")
print(*(run_scenario(sc, "heuristic", plots=False).metrics["wall_time_s"] for _ in range(2)))
"""


@pytest.mark.e2e
def test_first_run_wall_time_excludes_numba_compilation(tmp_path):
    """In a fresh process with an empty numba cache the kernels compile on first use;
    that must not land in the first run's wall_time_s (without the warm-up it is ≈ 15×
    the second run's)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run([sys.executable, "-c", WALL], capture_output=True, text=True,
                          env=env, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    first, second = map(float, proc.stdout.split())
    assert first < 3 * second, (first, second)
