"""Scenario loading and validation: every rule has a bad input and a message check."""

from __future__ import annotations

import math
import tomllib

import pytest

from formation_opt.core.errors import ScenarioError
from formation_opt.scenario.overrides import apply_overrides
from formation_opt.scenario.schema import (
    builtin_dir,
    builtin_names,
    load_scenario,
    scenario_from_dict,
)
from tests.conftest import cli

PAPER_TEXT = (builtin_dir() / "paper.toml").read_text()


def _bad(mutate) -> ScenarioError:
    data = tomllib.loads(PAPER_TEXT)
    data.setdefault("affine", {})
    mutate(data)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, source="t.toml")
    return info.value


def test_builtins_load_and_have_defaults():
    assert {"paper", "corridor"} <= set(builtin_names())
    sc = load_scenario("paper")
    assert sc.n_robots == 7 and sc.n_leaders == 3
    assert sc.k_dmax == pytest.approx(12.69, abs=0.01)
    assert sc.control.kp == 0.5 and sc.control.kv == 3.0 and sc.control.kj == 5.0
    assert sc.mission.start == (17.0, 10.0) and sc.mission.goal == (90.0, 95.0)


def test_scenario_is_immutable():
    sc = load_scenario("paper")
    with pytest.raises(Exception, match="frozen"):
        sc.control.kp = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("mutate", "field", "words"),
    [
        (lambda d: d["control"].update(kpp=1), "control.kpp", "unknown key"),
        (lambda d: d.update(extra=1), "extra", "unknown key"),
        (lambda d: d["control"].update(dt="fast"), "control.dt", "valid number"),
        (lambda d: d["control"].update(dt=math.nan), "control.dt", "finite"),
        (lambda d: d["control"].update(t_max=math.inf), "control.t_max", "finite"),
        (lambda d: d["control"].update(dt=-0.1), "control.dt", "greater than 0"),
        (lambda d: d["obstacles"][2].update(radius=-1.0), "obstacles[2].radius", "greater than 0"),
        (lambda d: d["formation"].update(robot_radius=0), "formation.robot_radius", "greater than 0"),
        (lambda d: d["mission"].update(start=d["obstacles"][1]["center"]), "", "inside obstacles[1]"),
        (lambda d: d["mission"].update(goal=list(d["obstacles"][0]["center"])), "", "obstacles[0]"),
        (lambda d: d.pop("formation"), "formation", "missing"),
        (lambda d: d["mission"].pop("goal"), "mission.goal", "missing"),
        (lambda d: d["mission"].update(start=[1, 2, 3]), "mission.start", "2"),
        (lambda d: d["mission"].update(followers_start=[[0, 0]]), "", "4 followers"),
        (lambda d: d["mission"].update(followers_start="line"), "mission.followers_start", "random"),
        (lambda d: d["control"].update(follower_law="magic"), "control.follower_law", "exact"),
        (lambda d: d["affine"].update(s_min=0.9, s_max=0.8), "affine", "s_min"),
        (lambda d: d["formation"].update(leaders=2), "formation.leaders", "greater than or equal to 3"),
        (lambda d: d["formation"].update(weights=[1.0]), "formation", "one weight per edge"),
        (lambda d: d["formation"]["edges"].append([0, 4]), "formation.edges[12]", "leader"),
        (lambda d: d["apf"].update(step=0), "apf.step", "greater than 0"),
        (lambda d: d["control"].update(d_gains=[1.0]), "", "d_gains"),
        (lambda d: d["control"].update(kp="0.5"), "control.kp", "valid number"),
        (lambda d: d["control"].update(kp=True), "control.kp", "valid number"),
        (lambda d: d["formation"].update(leaders=3.0), "formation.leaders", "valid integer"),
        (lambda d: d.update(seed=True), "seed", "valid integer"),
        (lambda d: d["affine"].update(heuristic_bounds=1), "affine.heuristic_bounds", "boolean"),
        (lambda d: d["control"].update(t_max=1e300), "", "steps exceeds"),
        (lambda d: d["obstacles"].append({"center": [20.5, 10.0], "radius": 1.0}), "", "leader 0"),
        (lambda d: d.update(sensing={"delay": 0.03}), "", "sensing.delay = 0.03 s must be a whole"),
        (lambda d: d.update(sensing={"delay": -0.02}), "sensing.delay", "greater than or equal"),
        (lambda d: d.update(sensing={"dropout": 1.0}), "sensing.dropout", "less than 1"),
        (lambda d: d.update(sensing={"dropout": -0.1}), "sensing.dropout", "greater than or equal"),
        (lambda d: d.update(sensing={"position_noise": -1}), "sensing.position_noise", "greater"),
        (lambda d: d.update(sensing={"velocity_noise": math.inf}), "sensing.velocity_noise", "finite"),
        (lambda d: d.update(sensing={"latency": 0.1}), "sensing.latency", "unknown key"),
    ],
)  # fmt: skip
def test_validation_names_field_and_rule(mutate, field, words):
    err = _bad(mutate)
    assert err.field == field, str(err)
    assert words in str(err), str(err)
    assert str(err).startswith("t.toml: ")


def test_sensing_defaults_and_delay_in_steps():
    sc = load_scenario("paper")
    assert sc.sensing.model_dump() == {
        "position_noise": 0.0, "velocity_noise": 0.0, "delay": 0.0, "dropout": 0.0
    }  # fmt: skip
    assert sc.delay_steps == 0
    delayed = load_scenario("paper", ["sensing.delay=0.3", "sensing.dropout=0.25"])
    assert delayed.delay_steps == 15 and delayed.sensing.dropout == 0.25
    fine = load_scenario("paper", ["control.dt=0.01", "sensing.delay=0.07"])
    assert fine.delay_steps == 7
    again = scenario_from_dict(tomllib.loads(delayed.to_toml()))
    assert again.sensing == delayed.sensing


def test_overrides_apply_and_reject_unknown_keys():
    sc = load_scenario("paper", ["affine.s_min=0.5", "control.follower_law=delayed",
                                 "obstacles.0.radius=2.5"])  # fmt: skip
    assert sc.affine.s_min == 0.5 and sc.control.follower_law == "delayed"
    assert sc.obstacles[0].radius == 2.5
    with pytest.raises(ScenarioError, match=r"affine\.smin: unknown key"):
        load_scenario("paper", ["affine.smin=0.5"])
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        load_scenario("paper", ["affine.s_min"])
    with pytest.raises(ScenarioError, match="index must be"):
        load_scenario("paper", ["obstacles.99.radius=1"])


def test_resolved_toml_round_trips():
    sc = load_scenario("paper", ["control.t_max=200"])
    again = scenario_from_dict(tomllib.loads(sc.to_toml()))
    assert again == sc.resolved()
    assert again.affine.k_dmax == pytest.approx(sc.k_dmax)


def test_apply_overrides_does_not_mutate_input():
    data = {"control": {"kp": 1.0}}
    apply_overrides(data, ["control.kp=2.0"])
    assert data["control"]["kp"] == 1.0


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["run", "paper", "--set", "control.kpp=1"], "control.kpp: unknown key"),
        (["run", "paper", "--set", "control.dt=nan"], "control.dt: must be a finite number"),
        (
            ["run", "paper", "--set", "affine.horizon=500"],
            "affine.horizon: Input should be less than or equal to 200",
        ),
        (
            ["run", "paper", "--set", "control.ptar_min=0"],
            "control.ptar_min: Input should be greater than 0",
        ),
        (["run", "nowhere.toml"], "no such scenario"),
        (["run", "paper", "--bogus"], "No such option"),
        (["run", "paper", "--controller", "pid"], "--controller"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(tmp_path, args, words):
    proc = cli(*args, "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert words in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_cli_unwritable_out_and_bad_demo_args_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for args, words in (
        (["run", "paper", "--out", str(blocker / "sub"), "--no-plots"], "--out: cannot create"),
        (["demo", "--study-size", "0", "--out", str(tmp_path / "d")], "--study-size"),
        (["demo", "--out", str(tmp_path)], "holds no earlier demo output"),
    ):
        proc = cli(*args, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert words in proc.stderr and "Traceback" not in proc.stderr
    assert blocker.read_text() == "x"


def test_cli_refuses_non_empty_out_without_force(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = cli("run", "paper", "--out", str(out), "--no-plots", cwd=tmp_path)
    assert proc.returncode == 2 and "--force" in proc.stderr
    assert (out / "keep.txt").read_text() == "mine"
