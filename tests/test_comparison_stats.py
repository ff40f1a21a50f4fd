"""Holm-adjusted comparisons and the formation-error metrics that cannot differ."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from formation_opt.study.summary import cannot_differ, compare, comparisons, holm


def test_holm_step_down_by_hand():
    # sorted p: 0.01 (x3 = 0.03), 0.03 (x2 = 0.06), 0.04 (x1 = 0.04 -> monotone: 0.06)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, None, 0.01]) == [pytest.approx(0.5), None, pytest.approx(0.02)]
    assert holm([0.9, 0.8]) == [1.0, 1.0]  # 2 × 0.8 capped at 1; monotone
    assert holm([]) == []


def _rows(a, b, metric, **extra):
    rows = []
    for k, (va, vb) in enumerate(zip(a, b, strict=True)):
        for arm, v in (("heuristic", va), ("mpc", vb)):
            rows.append({"scenario": f"s{k:02d}", "arm": arm, "controller": arm, metric: v,
                         "error": "", **extra})  # fmt: skip
    return rows


def test_comparisons_carry_holm_p_and_better_uses_it():
    rng = np.random.default_rng(3)
    a = rng.uniform(0.5, 1.5, 8)
    b = a + np.array([0.3, 0.2, 0.25, -0.05, 0.3, 0.1, 0.2, 0.15])  # p ≈ 0.016 alone
    rows = _rows(a, b, "min_clearance")
    single = compare(rows, "heuristic", "mpc", "min_clearance")
    assert single["p_value"] == pytest.approx(stats.wilcoxon(b - a).pvalue)
    assert single["p_value"] < 0.05 and single["better"] == "mpc"
    table = comparisons(rows, ["heuristic", "mpc"])
    tested = [c for c in table if c["p_value"] is not None]
    adj = holm([c["p_value"] for c in tested])
    assert [c["p_holm"] for c in tested] == pytest.approx(adj)
    clear = next(c for c in table if c["metric"] == "min_clearance")
    assert clear["p_holm"] >= clear["p_value"]
    # with a family of 1 tested metric the adjusted p is the raw one: still significant
    assert clear["better"] == ("mpc" if clear["p_holm"] < 0.05 else "none")


def test_formation_error_is_not_tested_where_it_cannot_differ():
    a = np.linspace(0.005, 0.01, 12)
    b = a * 0.9  # "mpc better": only because its runs last longer
    exact = _rows(a, b, "mean_formation_error", follower_law="exact",
                  formation_error_leader_independent=True)  # fmt: skip
    res = compare(exact, "heuristic", "mpc", "mean_formation_error")
    assert res["test"] == "not run" and res["p_value"] is None and res["better"] == "none"
    assert "cannot differ" in res["note"]
    assert res["mean_diff"] == pytest.approx(float(np.mean(b - a)))  # the numbers stay
    assert cannot_differ(exact, "max_formation_error")
    assert not cannot_differ(exact, "min_clearance")
    # rows from before the flag: the exact law alone decides
    old = _rows(a, b, "mean_formation_error", follower_law="exact")
    assert compare(old, "heuristic", "mpc", "mean_formation_error")["test"] == "not run"
    for extra in ({"follower_law": "delayed"},
                  {"follower_law": "exact", "formation_error_leader_independent": False}):  # fmt: skip
        res = compare(_rows(a, b, "mean_formation_error", **extra), "heuristic", "mpc",
                      "mean_formation_error")  # fmt: skip
        assert res["test"] == "wilcoxon" and res["better"] == "mpc"
