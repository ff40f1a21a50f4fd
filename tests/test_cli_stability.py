"""`formation-opt stability` through the command line: stability.json shape, exit codes."""

from __future__ import annotations

import json

import numpy as np

from tests.conftest import cli


def test_stability_paper_contract_shape(tmp_path):
    out = tmp_path / "st"
    proc = cli("stability", "paper", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "stability.json").read_text())
    assert data["stable"] is True
    assert isinstance(data["D"], list) or data["D"] is None
    names = {(loop["name"], loop["time"]) for loop in data["loops"]}
    assert ("follower_exact", "continuous") in names and ("follower_exact", "discrete") in names
    assert ("leader", "continuous") in names and ("leader", "discrete") in names
    for loop in data["loops"]:
        for key in ("name", "law", "time", "dt", "poles", "stable", "damping", "settling_time_s"):
            assert key in loop, key
        poles = np.array(loop["poles"], dtype=float)
        assert poles.ndim == 2 and poles.shape[1] == 2
    exact = next(
        x for x in data["loops"] if x["name"] == "follower_exact" and x["time"] == "continuous"
    )
    roots = np.sort(np.roots([1.0, 3.0, 0.5]).real)  # λ² + k_v λ + k_p, paper gains
    assert np.allclose(np.unique(np.round(np.array(exact["poles"])[:, 0], 6)), np.round(roots, 6))
    md = (out / "stability.md").read_text()
    for png in ("poles.png", "step_responses.png", "dt_sweep.png"):
        assert png in md and (out / png).stat().st_size > 0


def test_stability_beyond_leader_dt_limit_exits_1(unstable_dt_stability):
    proc, _ = unstable_dt_stability
    assert proc.returncode == 1, proc.stderr
    assert "UNSTABLE  leader (discrete, dt = 0.5 s)" in proc.stdout


def test_stability_with_a_delay_beyond_the_margin_exits_1(tmp_path):
    from formation_opt.core.catalogue import paper_formation
    from tests.test_analysis_stability import NEG_EDGES

    spec = paper_formation()
    path = tmp_path / "delayed.toml"
    path.write_text(
        "\n".join([
            'name = "delayed"',
            "[formation]",
            f"nominal = {spec.nominal}",
            f"edges = {NEG_EDGES}",
            "[mission]",
            "start = [0.0, 0.0]",
            "goal = [1.0, 0.0]",
            "[sensing]",
            "delay = 0.1",
        ]) + "\n"
    )  # fmt: skip
    proc = cli("stability", str(path), "--no-plots", "--out", str(tmp_path / "st"))
    assert proc.returncode == 1, proc.stderr
    assert "UNSTABLE  follower_exact (discrete, dt = 0.02 s)" in proc.stdout
    data = json.loads((tmp_path / "st" / "stability.json").read_text())
    exact = next(x for x in data["loops"]
                 if x["name"] == "follower_exact" and x["time"] == "discrete")  # fmt: skip
    assert exact["delay_margin_s"] == 0.06 and exact["delay_margin_steps"] == 3
    assert exact["stable"] is False and exact["stable_without_delay"] is True
    assert "sensing.delay = 0.1 s" in data["verdict"]
    md = (tmp_path / "st" / "stability.md").read_text()
    assert "## Sensing: delay margin and noise gain" in md
