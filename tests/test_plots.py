"""Run and comparison figures: collisions found and shown, clearance on its own axis in
metres, the inter-robot gap figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from formation_opt.plots import collisions, draw_clearance, plot_comparison, write_run_figures
from formation_opt.runner import run_scenario
from formation_opt.scenario import load_scenario


@pytest.fixture(scope="module")
def corridor():
    sc = load_scenario("corridor")
    return {c: run_scenario(sc, c, plots=False) for c in ("heuristic", "mpc")}


def test_collisions_are_found_where_the_metrics_say(corridor):
    h = corridor["heuristic"]
    k, _, c = collisions(h.result)
    assert k.size and c.min() == pytest.approx(h.metrics["min_clearance"])
    assert np.all(c < 0)
    assert np.all(h.result.min_clearance[k] < 0)  # the logged per-sample minimum agrees
    assert not collisions(corridor["mpc"].result)[0].size


def test_clearance_axis_is_in_metres_with_the_collision_visible(corridor):
    fig, ax = plt.subplots()
    results = [corridor[c].result for c in ("heuristic", "mpc")]
    draw_clearance(ax, results, ["heuristic", "mpc"])
    lo, hi = ax.get_ylim()
    worst = corridor["heuristic"].metrics["min_clearance"]
    assert lo < worst < 0 < hi
    assert hi <= 10  # not the 0–35 m of the whole run: the 0.23 m dip stays visible
    assert any(np.allclose(line.get_ydata(), 0.0) for line in ax.get_lines())  # contact line
    labels = [t.get_text() for t in ax.texts]
    assert any("heuristic: collision" in t and f"{worst:.2f}" in t for t in labels)
    assert {"heuristic", "mpc"} <= {line.get_label() for line in ax.get_lines()}
    plt.close(fig)


def test_run_figures_include_the_robot_gap_and_the_comparison_draws(corridor, tmp_path):
    files = write_run_figures(corridor["heuristic"].result, tmp_path)
    names = [p.name for p in files]
    assert names.index("fig8d_robot_gap.png") == names.index("fig8c_obstacle_distance.png") + 1
    assert all(p.stat().st_size > 0 for p in files)
    path = plot_comparison([corridor[c].result for c in ("heuristic", "mpc")],
                           tmp_path / "cmp.png")  # fmt: skip
    assert path.stat().st_size > 0
