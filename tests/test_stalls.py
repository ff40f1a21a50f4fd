"""Runs that stall: the progress metrics a run records, the cause rules of
formation_opt.study.stalls, and the study summary's section on them."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import make_controller
from formation_opt.scenario.random_field import random_scenarios
from formation_opt.scenario.schema import load_scenario
from formation_opt.sim import stall
from formation_opt.sim.metrics import compute_metrics, ran_out_cause, theta_reversals
from formation_opt.sim.stall import THETA_REVERSAL_DEG
from formation_opt.study import stalls
from formation_opt.study.arms import BUILTIN_ARMS
from formation_opt.study.orchestration import finish_study
from formation_opt.study.tasks import Task, run_task_obj

H = math.radians(THETA_REVERSAL_DEG)


def test_theta_reversals_count_turns_back_beyond_the_hysteresis():
    d = math.radians(1.0)
    zigzag = np.radians([0, 20, -20, 20, -20])
    assert theta_reversals(np.interp(np.arange(0, 4.01, 0.01), range(5), zigzag), H) == 3
    wiggle = np.radians(5.0) * np.sin(np.linspace(0, 20 * np.pi, 1000))  # ±5°: no reversal
    assert theta_reversals(wiggle, H) == 0
    assert theta_reversals(np.linspace(0, 10, 500), H) == 0  # one long turn
    # a turn back of just under / just over the hysteresis
    assert theta_reversals(np.array([0.0, 1.0, 1.0 - H + d]), H) == 0
    assert theta_reversals(np.array([0.0, 1.0, 1.0 - H - d]), H) == 1


@pytest.fixture(scope="module")
def field():
    return random_scenarios(1, seed=13)[0]


@pytest.fixture(scope="module")
def stalled_row(field):
    """The paper's rule on robots limited to 1.5 m/s and 1.5 m/s², with the filter and the
    paper's ptar_min = 0.05 m (not the limits-aware default), out of time after 30 s."""
    sc = BUILTIN_ARMS["heuristic-cbf"].apply(field, ["control.t_max=30", "control.ptar_min=0.05"])
    return run_task_obj(Task(sc, "heuristic", "heuristic-cbf"))


@pytest.fixture(scope="module")
def reached_row(field):
    """The paper's rule on the same field without limits: it reaches the goal."""
    return run_task_obj(Task(field, "heuristic", "heuristic"))


def test_a_run_that_runs_out_of_time_stalls_with_its_measured_cause(stalled_row):
    r = stalled_row
    assert not r["error"] and not r["reached_goal"] and not r["blocked"] and not r["diverged"]
    assert stall.is_stall(r)
    # the index kept advancing, slowly: a few path points in 30 s
    assert 0 < r["final_path_advance_m"] < 5 and 0 < r["path_progress"] < 0.05
    assert r["final_window_s"] == pytest.approx(30.0)
    # θ turns back more than once every two seconds, every leader step is limited
    assert r["final_theta_reversals_per_min"] > 20
    assert r["final_leaders_limited_fraction"] > 0.95
    assert r["final_filter_active_fraction"] == 0.0
    assert stall.stall_cause(r) == stall.OSCILLATION_LIMITED
    # the run itself says so: its cause, and a reason that begins with class and cause
    assert r["stall_cause"] == stall.OSCILLATION_LIMITED and r["timeout"] and not r["stalled"]
    assert r["reason"].startswith(f"timeout: {stall.OSCILLATION_LIMITED} (over the last 30 s")
    assert r["reason"].endswith("goal not reached within control.t_max = 30 s")


def test_a_run_that_reaches_the_goal_is_not_a_stall(reached_row):
    r = reached_row
    assert r["reached_goal"] and r["path_progress"] == 1.0
    assert r["leaders_limited_fraction"] == 0.0  # no limits
    assert r["final_filter_active_fraction"] is None  # no filter
    assert r["final_theta_reversals_per_min"] < stall.REVERSALS_PER_MIN
    assert not stall.is_stall(r)
    assert r["stall_cause"] in (None, "")  # a row read back may have it as text


def _row(**kw):
    base = {"scenario": "s", "arm": "a", "controller": "heuristic", "error": "",
            "reached_goal": False, "blocked": False, "diverged": False, "path_progress": 0.3,
            "final_path_advance_m": 2.0, "final_theta_reversals_per_min": 0.0,
            "final_leaders_limited_fraction": 0.0, "final_filter_active_fraction": 0.0}  # fmt: skip
    return base | kw


@pytest.mark.parametrize(
    ("row", "cause"),
    [
        (_row(path_progress=1.0, final_path_advance_m=0.0), stall.FINISHED),
        (_row(final_path_advance_m=0.0, final_filter_active_fraction=0.5), stall.HELD_FILTER),
        (_row(final_path_advance_m=0.0, final_filter_active_fraction=0.49), stall.HELD),
        (_row(final_path_advance_m=0.0, final_filter_active_fraction=None), stall.HELD),
        (
            _row(final_theta_reversals_per_min=6.0, final_leaders_limited_fraction=0.5),
            stall.OSCILLATION_LIMITED,
        ),
        (
            _row(
                final_theta_reversals_per_min=6.0,
                final_leaders_limited_fraction=1.0,
                final_filter_active_fraction=0.5,
            ),
            stall.OSCILLATION_LIMITED_FILTER,
        ),
        (
            _row(
                final_theta_reversals_per_min=6.0,
                final_leaders_limited_fraction=0.4,
                final_filter_active_fraction=0.9,
            ),
            stall.OSCILLATION,
        ),
        (_row(final_theta_reversals_per_min=5.9, final_leaders_limited_fraction=1.0), stall.SLOW),
        (
            _row(final_theta_reversals_per_min=5.9, final_filter_active_fraction=0.5),
            stall.SLOW_FILTER,
        ),
        (_row(final_theta_reversals_per_min=5.9, final_filter_active_fraction=None), stall.SLOW),
        (_row(path_progress=None), stall.NOT_MEASURED),
    ],
)
def test_cause_rules_in_order(row, cause):
    assert stall.stall_cause(row) == cause


def test_blocked_diverged_reached_and_failed_rows_are_not_stalls():
    assert stall.is_stall(_row())
    for kw in ({"reached_goal": True}, {"blocked": True}, {"diverged": True},
               {"error": "ValueError: x"}):  # fmt: skip
        assert not stall.is_stall(_row(**kw)), kw


def test_study_summary_lists_the_stalled_run_with_its_cause(stalled_row, reached_row, tmp_path):
    rows = [stalled_row, reached_row]
    finish_study(rows, ["heuristic", "heuristic-cbf"], tmp_path, 1, figures=False)
    md = (tmp_path / "summary.md").read_text()
    assert "## Runs that stall" in md
    assert "| ran out of time (stalled or timeout; see below) | 0.0 % | 100.0 % |" in md
    assert "| heuristic | 1 | 0 = 0.0 % " in md and "| heuristic-cbf | 1 | 1 = 100.0 % " in md
    # the rules with their thresholds are in the summary
    assert f"≥ {stall.REVERSALS_PER_MIN:g} times a minute" in md
    cause_lines = [ln for ln in md.splitlines() if ln.startswith("| heuristic-cbf | θ osc")]
    assert len(cause_lines) == 1 and stall.OSCILLATION_LIMITED in cause_lines[0]
    assert f"| heuristic-cbf | {stalls.ALL} | 1 |" in md
    causes = json.loads((tmp_path / "summary.json").read_text())["stall_causes"]
    assert {e["arm"] for e in causes} == {"heuristic-cbf"}  # the run that reached: not listed
    with open(tmp_path / "stalls.csv", newline="", encoding="utf-8") as fh:
        listed = list(csv.DictReader(fh))
    assert [(r["arm"], r["cause"]) for r in listed] == [
        ("heuristic-cbf", stall.OSCILLATION_LIMITED)
    ]
    assert float(listed[0]["final_goal_distance"]) == pytest.approx(
        stalled_row["final_goal_distance"]
    )


def test_a_study_where_nothing_stalls_says_so(reached_row, tmp_path):
    finish_study([reached_row], ["heuristic"], tmp_path, 1, figures=False)
    md = (tmp_path / "summary.md").read_text()
    assert "No run stalled." in md
    assert (tmp_path / "stalls.csv").read_text().count("\n") == 1  # the header only


def test_filter_activity_per_sample_matches_the_filters_own_count():
    """The paper scenario's followers cross each other as they converge: the filter acts
    in the first seconds, and the per-sample counts add up to its robot-steps."""
    sc = load_scenario("paper", ["safety.filter=cbf", "control.t_max=4"])
    res = simulate(sc, make_controller(sc, "heuristic"))
    m = compute_metrics(res)
    n, steps = res.positions.shape[1], res.steps
    assert res.filter_active[0] == 0 and res.filter_active.max() > 0
    assert res.filter_active.sum() / (n * steps) == pytest.approx(m["filter_active_fraction"])
    assert m["final_filter_active_fraction"] == pytest.approx(np.mean(res.filter_active[1:] > 0))
    assert m["leaders_limited_fraction"] == 0.0  # the paper scenario has no limits


def test_no_limits_no_filter_nothing_is_limited():
    sc = load_scenario("paper", ["control.t_max=3"])
    res = simulate(sc, make_controller(sc, "heuristic"))
    assert not res.leaders_limited.any() and not res.filter_active.any()


def test_a_held_run_is_stalled_and_its_reason_names_the_cause():
    m = _row(final_path_advance_m=0.0, final_filter_active_fraction=0.8, final_window_s=60.0,
             stalled=True, timeout=False, reason="goal not reached within control.t_max = 9 s")  # fmt: skip
    out = ran_out_cause(m)
    assert out["stall_cause"] == stall.HELD_FILTER
    assert out["reason"] == (
        "stalled: held by the safety filter (over the last 60 s the path index advanced "
        "0.0 m, θ reversed 0.0 times a minute, a limit changed a leader's command in 0 % of "
        "the steps, the safety filter changed a command in 80 % of the steps, path 30.0 % "
        "done); goal not reached within control.t_max = 9 s"
    )
    assert ran_out_cause(m | {"reached_goal": True}) == {"stall_cause": None}
