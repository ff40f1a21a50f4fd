"""The installed ``formation-opt`` console script, once per command, in a new process:
the exit statuses and printed lines that the other tests check through
:func:`formation_opt.cli.main.main` in this process also hold for the real entry point.
The demo's console-script run is in ``test_demo.py``."""

from __future__ import annotations

import csv
import json

import pytest

from tests.conftest import console_script, make_scenario

pytestmark = pytest.mark.e2e


def test_bare_command_shows_the_help_and_exits_2():
    proc = console_script()
    assert proc.returncode == 2
    assert proc.stderr.startswith("Usage: formation-opt") and "run" in proc.stderr


def test_scenarios_lists_the_builtins():
    proc = console_script("scenarios")
    assert proc.returncode == 0, proc.stderr
    assert "paper" in proc.stdout and "corridor" in proc.stdout


def test_run_of_a_failed_mission_exits_1_after_writing_its_outputs(tmp_path):
    out = tmp_path / "o"
    proc = console_script("run", "paper", "--set", "control.t_max=10", "--no-plots",
                          "--out", str(out))  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert f"outputs in {out}" in proc.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["reached_goal"] is False and "t_max" in m["reason"]


def test_run_with_a_bad_value_exits_2_with_one_line_naming_the_field(tmp_path):
    proc = console_script("run", "paper", "--set", "control.dt=-1", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("formation-opt: error: "), proc.stderr
    assert "control.dt" in lines[0]
    assert not (tmp_path / "o").exists()


def test_stability_of_an_unstable_step_exits_1(tmp_path):
    proc = console_script("stability", "paper", "--set", "control.dt=0.5",
                          "--out", str(tmp_path / "st"))  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert "UNSTABLE  leader (discrete, dt = 0.5 s)" in proc.stdout
    assert json.loads((tmp_path / "st" / "stability.json").read_text())["stable"] is False


def test_study_of_one_short_scenario_exits_0(tmp_path):
    path = tmp_path / "short.toml"
    sc = make_scenario(mission={"start": [0.0, 0.0], "goal": [12.0, 0.0]},
                       control={"t_max": 40.0}, metrics={"settle_time": 5.0})  # fmt: skip
    path.write_text(sc.with_overrides(["name=short"]).to_toml())
    out = tmp_path / "study"
    proc = console_script("study", "--scenarios", str(path), "--controllers", "heuristic",
                          "--workers", "1", "--no-progress", "--out", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"study in {out}" in proc.stdout
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["scenario"], r["controller"], r["error"]) for r in rows] == [
        ("short", "heuristic", "")
    ]
