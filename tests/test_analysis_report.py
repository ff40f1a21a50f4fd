"""stability.json / stability.md: documented shape, strict JSON, the comparison section."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.compare import compare_runs
from analysis.stability_report import distinct_poles, write_stability_report
from formation_opt.core.formation import Formation
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import initial_positions, make_controller, obstacles_of
from formation_opt.scenario.schema import load_scenario

LOOP_KEYS = {"name", "law", "time", "dt", "poles", "stable", "damping", "settling_time_s"}


def _strict_load(path):
    def bad(token):
        raise AssertionError(f"non-strict JSON constant {token}")

    return json.loads(path.read_text(), parse_constant=bad)


@pytest.fixture(scope="module")
def paper_runs(builtin_outcome):
    sc = load_scenario("paper")
    bounded = sc.with_overrides(["affine.heuristic_bounds=true", "affine.s_min=0.8"])
    return sc, {"heuristic": builtin_outcome("paper", "heuristic").result,
                "bounded": simulate(bounded, make_controller(bounded, "heuristic"))}  # fmt: skip


def test_report_files_and_contract_shape(tmp_path, paper_runs):
    sc, runs = paper_runs
    data = write_stability_report(sc, tmp_path, runs)
    on_disk = _strict_load(tmp_path / "stability.json")
    assert on_disk == data
    assert data["stable"] is True
    assert isinstance(data["D"], list) and len(data["D"]) == 4
    names = {(lp["name"], lp["time"]) for lp in data["loops"]}
    for name in ("follower_exact", "follower_no_feedforward_without_D",
                 "follower_no_feedforward_with_D", "leader"):  # fmt: skip
        assert (name, "continuous") in names and (name, "discrete") in names
    for lp in data["loops"]:
        assert LOOP_KEYS <= lp.keys()
        assert lp["time"] in ("continuous", "discrete")
        assert (lp["dt"] is None) == (lp["time"] == "continuous")
        assert all(len(p) == 2 for p in lp["poles"])
    for fig in data["figures"]:
        assert (tmp_path / fig).stat().st_size > 1000
    md = (tmp_path / "stability.md").read_text()
    for fig in data["figures"]:
        assert f"({fig})" in md
    assert "## Update rules compared" in md
    assert not list(tmp_path.glob(".*tmp*"))


def test_unstable_dt_gives_top_level_false(unstable_dt_stability):
    _, out = unstable_dt_stability  # the report of the paper scenario at control.dt = 0.5 s
    data = _strict_load(out / "stability.json")
    assert data["stable"] is False
    leader = [lp for lp in data["loops"] if lp["name"] == "leader" and lp["time"] == "discrete"]
    assert leader[0]["stable"] is False
    assert "leader" in data["verdict"]
    md = (out / "stability.md").read_text()
    assert "Not included" in md
    # --no-plots: the same analysis, no figure files and no figure lines
    assert data["figures"] == [] and not list(out.glob("*.png")) and "](" not in md


def test_model_replay_explains_the_runs(paper_runs):
    _, runs = paper_runs
    comps, notes = compare_runs(runs)
    assert notes == []  # same graph, gains, start
    for c in comps:
        assert c.stats["model_vs_observed_max_abs_m"] < 1e-9
        # exact law: the leader accelerations excite nothing; the other laws do
        assert c.stats["forced_error_max_m"]["exact"] == 0.0
        assert c.stats["forced_error_max_m"]["no_feedforward"] > 0.01
        assert c.stats["max_leader_accel_m_s2"] > 1.0


def test_exact_law_error_is_only_the_initial_transient():
    """Followers started exactly on their targets stay there (to rounding) for the whole
    run, however the leaders accelerate: the report's 'gain 0' claim."""
    sc = load_scenario("paper", ["control.t_max=60.0"])
    graph = Formation.from_settings(sc.formation)
    p0 = initial_positions(sc, graph, obstacles_of(sc))
    targets = graph.follower_targets(p0[: graph.n_leaders])
    on_target = sc.with_overrides([f"mission.followers_start={targets.tolist()}"])
    result = simulate(on_target, make_controller(on_target, "heuristic"))
    assert np.abs(result.leader_accel).max() > 1.0
    assert result.formation_error.max() < 1e-9


def test_distinct_poles_groups_numerical_splitting():
    poles = np.array([-2.0 + 1e-7j, -2.0 - 1e-7j, -2.0, -0.5])
    assert distinct_poles(poles) == "-2 (×3), -0.5"
