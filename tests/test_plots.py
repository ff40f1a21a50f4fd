"""Run and comparison figures: collisions found and shown, clearance on its own axis in
metres, the inter-robot gap figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from formation_opt.runs.run_figures import (
    collisions,
    draw_clearance,
    plot_comparison,
    write_run_figures,
)
from formation_opt.runs.runner import run_scenario


@pytest.fixture
def corridor(builtin_outcome):
    return {c: builtin_outcome("corridor", c) for c in ("heuristic", "mpc")}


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


def test_figures_draw_polygons_and_moving_circles(tmp_path):
    from formation_opt.runs.run_figures import centroid_obstacle_distance, write_animation
    from formation_opt.study.scenarios import obstacle_density
    from tests.conftest import make_scenario

    sc = make_scenario(
        mission={"start": [0.0, 0.0], "goal": [30.0, 0.0]},
        obstacles=[{"polygon": [[12.0, 6.0], [18.0, 6.0], [18.0, 9.0], [12.0, 9.0]]},
                   {"center": [20.0, -12.0], "radius": 1.0, "velocity": [0.0, 0.2]}],
        control={"t_max": 60.0},
    )  # fmt: skip
    out = run_scenario(sc, "heuristic", plots=False)
    files = write_run_figures(out.result, tmp_path)
    assert all(p.stat().st_size > 0 for p in files)
    write_animation(out.result, tmp_path / "a.gif", frames=5)
    d = centroid_obstacle_distance(out.result)
    # the moving circle is where it is at each sample: never farther than its t = 0 place
    # explains alone, and the distance matches a direct computation at the last sample
    t, c = out.result.t[-1], out.result.positions[-1, :3].mean(axis=0)
    circle = np.hypot(*(c - (np.array([20.0, -12.0]) + t * np.array([0.0, 0.2])))) - 1.0
    px = np.clip(c[0], 12.0, 18.0) - c[0]
    py = np.clip(c[1], 6.0, 9.0) - c[1]
    assert d[-1] == pytest.approx(min(circle, np.hypot(px, py)), abs=1e-9)
    box = (30 + 2 * sc.apf.influence) * (0 + 2 * sc.apf.influence)
    assert obstacle_density(sc) == pytest.approx((18.0 + np.pi) / box)


def test_trajectories_show_each_moving_circle_at_each_snapshot_time(tmp_path):
    """Fig. 8a draws a moving circle where it is at every formation snapshot's time,
    outlined in that snapshot's colour and labelled with the same time stamp; the GIF
    shows it moving."""
    from matplotlib.patches import Circle, Polygon
    from PIL import Image

    from formation_opt.runs.run_figures import (
        draw_trajectories,
        snapshot_colours,
        snapshot_samples,
        write_animation,
    )
    from tests.conftest import make_scenario

    centre, velocity, radius = np.array([20.0, -9.0]), np.array([0.0, 0.15]), 1.0
    sc = make_scenario(
        mission={"start": [0.0, 0.0], "goal": [30.0, 0.0]},
        obstacles=[{"center": centre.tolist(), "radius": radius, "velocity": velocity.tolist()}],
        control={"t_max": 60.0},
    )  # fmt: skip
    result = run_scenario(sc, "heuristic", plots=False).result
    fig, ax = plt.subplots()
    draw_trajectories(ax, result)
    samples = snapshot_samples(result)
    colours = snapshot_colours(len(samples))
    assert len(set(samples.tolist())) == len(samples) > 2
    outlines = [p for p in ax.patches if isinstance(p, Circle) and not p.get_fill()]
    hulls = [p for p in ax.patches if isinstance(p, Polygon) and not p.get_fill()]
    for k, colour in zip(samples, colours, strict=True):
        t = result.t[k]
        where = centre + t * velocity
        at = [p for p in outlines if np.allclose(p.center, where) and p.radius == radius]
        assert len(at) == 1, f"no outline of the circle at t = {t:.1f} s"
        np.testing.assert_allclose(at[0].get_edgecolor(), colour)
        hull = [p for p in hulls if np.allclose(p.get_edgecolor(), colour)]
        assert len(hull) == 1  # the formation snapshot of the same time, same colour
        np.testing.assert_allclose(np.sort(hull[0].get_xy()[:-1], axis=0),
                                   np.sort(result.positions[k], axis=0))  # fmt: skip
        stamps = [a for a in ax.texts if a.get_text() == f"{t:.0f} s"]
        assert len(stamps) == 2  # the formation's label and the circle's
        assert min(np.hypot(*(np.asarray(a.xy) - where)) for a in stamps) <= radius + 1.0
    plt.close(fig)
    # the GIF: the red of the moving circle moves up the frames as the circle does
    gif = write_animation(result, tmp_path / "a.gif", frames=6)
    rows = []
    with Image.open(gif) as im:
        for f in range(im.n_frames):
            im.seek(f)
            rgb = np.asarray(im.convert("RGB"), dtype=int)
            red = (rgb[..., 0] > 180) & (rgb[..., 1] < 120) & (rgb[..., 2] < 120)
            rows.append(np.nonzero(red)[0].mean())  # the circle stays in view
    assert np.all(np.diff(rows) < 0)  # image rows grow downwards
