"""Study arms: built-in arms, --arms files and their validation, heuristic-fair's path,
the ablation table and the sweep grid."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from formation_opt.core.errors import ScenarioError
from formation_opt.runs.runner import run_scenario
from formation_opt.scenario.schema import AffineSettings, Scenario, load_scenario
from formation_opt.study import run_study
from formation_opt.study.arms import (
    BUILTIN_ARMS,
    Arm,
    ablation_chain,
    factors,
    load_arms,
    resolve_arms,
)
from formation_opt.study.design import design_study, parse_sweeps, sweep_points
from formation_opt.study.summary import ablation
from tests.conftest import cli, make_scenario


def _tiny(name: str, **tables) -> Scenario:
    """A short free-field mission (a few seconds of simulation)."""
    sc = make_scenario(mission={"start": [0.0, 0.0], "goal": [12.0, 0.0]},
                       obstacles=[{"center": [6.0, 6.5], "radius": 1.0}],
                       control={"t_max": 40.0}, metrics={"settle_time": 5.0}, **tables)  # fmt: skip
    return sc.with_overrides([f"name={name}"])


def test_builtin_arms_resolve_and_unknown_names_are_refused():
    arms = resolve_arms(["heuristic", "heuristic-fair", "mpc"])
    assert [a.controller for a in arms] == ["heuristic", "heuristic", "mpc"]
    fair = BUILTIN_ARMS["heuristic-fair"]
    assert dict(fair.overrides) == {"affine.heuristic_path": "formation",
                                    "affine.heuristic_radius_aware": True}  # fmt: skip
    assert BUILTIN_ARMS["heuristic-bounded"].overrides == (("affine.heuristic_bounds", True),)
    with pytest.raises(ScenarioError, match=r"--controllers.*'nope'"):
        resolve_arms(["heuristic", "nope"])
    with pytest.raises(ScenarioError, match="used twice"):
        resolve_arms(["heuristic"], [Arm("mine", "heuristic")] * 2)
    with pytest.raises(ScenarioError, match="built-in arm with another definition"):
        resolve_arms(["heuristic"], [Arm("heuristic-fair", "heuristic")])


def test_arm_keys_exist_in_the_scenario_schema():
    """Every built-in arm's overrides validate on a real scenario."""
    sc = load_scenario("paper")
    for arm in BUILTIN_ARMS.values():
        applied = arm.apply(sc)
        for key, value in arm.overrides:
            table, field = key.split(".")
            assert getattr(getattr(applied, table), field) == value, (arm.name, key)


def test_cbf_arms_switch_the_filter_on():
    for name in ("mpc-cbf", "heuristic-cbf"):
        assert BUILTIN_ARMS[name].apply(load_scenario("paper")).safety.filter == "cbf"


def test_arms_file_is_loaded_and_validated(tmp_path):
    good = tmp_path / "arms.toml"
    good.write_text('[[arm]]\nname = "wide"\ncontroller = "heuristic"\n'
                    'set = { "affine.k_dmax" = 14.0, "apf.inflate" = 1.0 }\n')  # fmt: skip
    (arm,) = load_arms(good)
    assert arm == Arm("wide", "heuristic", (("affine.k_dmax", 14.0), ("apf.inflate", 1.0)))
    sc = arm.apply(load_scenario("paper"))
    assert sc.affine.k_dmax == 14.0 and sc.apf.inflate == 1.0
    cases = {
        'name = "x"\ncontroller = "pid"\n': "arm 'x': controller: must be one of",
        'name = "x"\ncontroller = "mpc"\ncolour = 1\n': r"arm\[0\].colour: unknown key",
        'controller = "mpc"\n': r"arm\[0\].name",
        'name = "x"\ncontroller = "mpc"\nset = 3\n': "arm 'x': set: must be a table",
    }
    for body, message in cases.items():
        bad = tmp_path / "bad.toml"
        bad.write_text("[[arm]]\n" + body)
        with pytest.raises(ScenarioError, match=message):
            load_arms(bad)
    typo = Arm("typo", "heuristic", (("affine.k_dmx", 13.0),))
    with pytest.raises(ScenarioError, match=r"arm 'typo'.*affine.k_dmx: unknown key"):
        design_study([load_scenario("paper")], [typo])


def test_cli_refuses_a_bad_arm_naming_arm_and_key_before_writing(tmp_path):
    bad = tmp_path / "arms.toml"
    bad.write_text('[[arm]]\nname = "slow"\ncontroller = "mpc"\nset = { "affine.speed" = -1 }\n')
    out = tmp_path / "study"
    proc = cli("study", "--scenarios", "paper", "--arms", str(bad), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "arm 'slow'" in proc.stderr and "affine.speed" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_heuristic_fair_uses_the_same_path_as_mpc(builtin_outcome):
    sc = load_scenario("corridor")
    fair_sc = BUILTIN_ARMS["heuristic-fair"].apply(sc)
    fair = run_scenario(fair_sc, "heuristic", plots=False)
    mpc = builtin_outcome("corridor", "mpc")
    plain = builtin_outcome("corridor", "heuristic")
    np.testing.assert_array_equal(fair.result.path.points, mpc.result.path.points)
    assert not np.array_equal(plain.result.path.points, mpc.result.path.points)
    # its k_dmax counts robot radius and margin
    assert fair_sc.affine.heuristic_radius_aware is True
    assert fair.metrics["min_clearance"] > 0 > plain.metrics["min_clearance"]


def test_ablation_factors_come_from_the_overrides():
    assert factors(BUILTIN_ARMS["heuristic"]) == frozenset()
    assert factors(BUILTIN_ARMS["heuristic-fair"]) == {"planner", "radius"}
    assert factors(BUILTIN_ARMS["mpc"]) == {"planner", "radius", "bounds", "rule"}
    assert factors(BUILTIN_ARMS["mpc-cbf"]) is None  # changes something else
    assert factors(Arm("x", "heuristic", (("affine.heuristic_bounds", False),))) == frozenset()
    chain = ablation_chain(resolve_arms(["mpc", "heuristic-bounded", "heuristic-fair",
                                         "heuristic", "heuristic-planner"]))  # fmt: skip
    assert [a.name for a in chain] == ["heuristic", "heuristic-planner", "heuristic-fair", "mpc"]
    assert AffineSettings().heuristic_path == "apf"  # the paper's rule is the default


def _rows(successes: dict[str, list[int]]) -> list[dict]:
    arm_ctrl = {a: BUILTIN_ARMS[a].controller for a in successes}
    return [{"scenario": f"s{k:02d}", "arm": a, "controller": arm_ctrl[a], "error": "",
             "success": bool(v)} for a, vals in successes.items() for k, v in enumerate(vals)]  # fmt: skip


def test_ablation_steps_add_up_to_the_gap_with_paired_cis():
    n = 20
    succ = {
        "heuristic": [0] * n,
        "heuristic-planner": [1] * 4 + [0] * 16,
        "heuristic-fair": [1] * 14 + [0] * 6,
        "heuristic-fair-bounded": [1] * 15 + [0] * 5,
        "mpc": [1] * 20,
        "heuristic-bounded": [0] * 19 + [1],
    }
    rows = _rows(succ)
    rows.append({"scenario": "s99", "arm": "mpc", "controller": "mpc", "error": "", "success": 1})
    table = ablation(rows, resolve_arms(list(succ)))
    steps = [e for e in table if e["kind"] == "step"]
    assert [(e["from_arm"], e["to_arm"]) for e in steps] == [
        ("heuristic", "heuristic-planner"), ("heuristic-planner", "heuristic-fair"),
        ("heuristic-fair", "heuristic-fair-bounded"), ("heuristic-fair-bounded", "mpc")]  # fmt: skip
    assert [e["adds"] for e in steps] == ["planner", "radius", "bounds", "rule"]
    assert [e["diff"] for e in steps] == pytest.approx([0.2, 0.5, 0.05, 0.25])
    assert all(e["n_pairs"] == n for e in steps)  # s99 lacks the other arms: not paired
    total = next(e for e in table if e["kind"] == "total")
    assert total["diff"] == pytest.approx(1.0)
    assert sum(e["share_of_gap"] for e in steps) == pytest.approx(1.0)
    for e in steps:
        if e["diff"] not in (0.0, 1.0):
            assert e["ci_low"] <= e["diff"] <= e["ci_high"]
            assert e["ci_low"] < e["ci_high"]
    assert all(e["p_holm"] >= e["p_value"] for e in table)
    alone = [e for e in table if e["kind"] == "alone"]
    assert [(e["to_arm"], e["adds"]) for e in alone] == [("heuristic-bounded", "bounds")]
    assert alone[0]["diff"] == pytest.approx(0.05)


def test_sweep_parsing_and_errors():
    sweep = parse_sweeps(["sensing.position_noise=0,0.05,0.1", "control.follower_law=exact,delayed",
                          "formation.nominal=[[1,0],[0,1]],[[2,0],[0,2]]"])  # fmt: skip
    assert sweep["sensing.position_noise"] == [0, 0.05, 0.1]
    assert sweep["control.follower_law"] == ["exact", "delayed"]
    assert sweep["formation.nominal"] == [[[1, 0], [0, 1]], [[2, 0], [0, 2]]]
    assert len(sweep_points(sweep)) == 12
    for bad, message in {"kp": "expected KEY=V1", "control.kp=0.5,,1": "empty value",
                         "control.kp=1,1": "repeated"}.items():  # fmt: skip
        with pytest.raises(ScenarioError, match=message):
            parse_sweeps([bad])
    with pytest.raises(ScenarioError, match="swept twice"):
        parse_sweeps(["control.kp=1", "control.kp=2"])
    with pytest.raises(ScenarioError, match="also set by arm 'heuristic-bounded'"):
        design_study([load_scenario("paper")], resolve_arms(["heuristic-bounded"]),
                     parse_sweeps(["affine.heuristic_bounds=true,false"]))  # fmt: skip
    with pytest.raises(ScenarioError, match=r"--sweep control.dt=-1.*control.dt"):
        design_study([load_scenario("paper")], resolve_arms(["heuristic"]),
                     parse_sweeps(["control.dt=0.02,-1"]))  # fmt: skip


def test_sweep_rows_carry_their_override_values(tmp_path, study_in_process):
    scs = [_tiny("a"), _tiny("b")]
    sweep = parse_sweeps(["control.kp=0.5,0.8", "control.follower_law=exact,delayed"])
    run_study(scs, ["heuristic", "heuristic-bounded"], tmp_path, workers=1,
                        progress=False, sweep=sweep)  # fmt: skip
    with open(tmp_path / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 4 * 2
    header = list(rows[0])
    assert header.index("control.kp") < header.index("success")  # beside the scenario columns
    assert {(r["control.kp"], r["control.follower_law"]) for r in rows} == {
        ("0.5", "exact"), ("0.5", "delayed"), ("0.8", "exact"), ("0.8", "delayed")}  # fmt: skip
    assert all(r["follower_law"] == r["control.follower_law"] for r in rows)
    # a row is the run of its scenario with its arm's and its sweep point's overrides
    row = next(r for r in rows if r["scenario"] == "b" and r["arm"] == "heuristic-bounded"
               and r["control.kp"] == "0.8" and r["control.follower_law"] == "delayed")  # fmt: skip
    again = run_scenario(load_scenario(tmp_path / row["scenario_file"],
                                       ["affine.heuristic_bounds=true", "control.kp=0.8",
                                        "control.follower_law=delayed"]), "heuristic", plots=False)  # fmt: skip
    for key in ("mean_formation_error", "min_clearance", "steps", "scale_min"):
        assert repr(again.metrics[key]) == row[key] or str(again.metrics[key]) == row[key]
    table = {
        (e["control.kp"], e["control.follower_law"], e["arm"]): e for e in summary_sweep(tmp_path)
    }
    assert table["0.8", "delayed", "heuristic"]["completed"] == "2"
    for name in ("sweep_success.png", "sweep_formation_error.png", "sweep.csv"):
        assert (tmp_path / name).stat().st_size > 0
    assert "## Sweep" in (tmp_path / "summary.md").read_text()


def summary_sweep(out: Path) -> list[dict]:
    with open(out / "sweep.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_arms_and_space_separated_scenarios_through_the_cli(tmp_path, study_in_process):
    files = []
    for name in ("one", "two"):
        path = tmp_path / f"{name}.toml"
        path.write_text(_tiny(name).to_toml())
        files.append(str(path))
    arms = tmp_path / "arms.toml"
    arms.write_text('[[arm]]\nname = "tight"\ncontroller = "heuristic"\n'
                    'set = { "affine.k_dmax" = 10.0 }\n')  # fmt: skip
    out = tmp_path / "study"
    proc = cli("study", "--scenarios", *files, "--controllers", "heuristic", "--arms", str(arms),
               "--workers", "1", "--out", str(out), "--no-progress")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted((r["scenario"], r["arm"], r["controller"]) for r in rows) == [
        ("one", "heuristic", "heuristic"), ("one", "tight", "heuristic"),
        ("two", "heuristic", "heuristic"), ("two", "tight", "heuristic")]  # fmt: skip
    assert {r["k_dmax"] for r in rows if r["arm"] == "tight"} == {"10.0"}
    # a non-empty --out is refused, and the message says how to continue
    again = cli("study", "--scenarios", files[0], "--out", str(out))
    assert again.returncode == 2
    assert "--resume" in again.stderr and "--force" in again.stderr
