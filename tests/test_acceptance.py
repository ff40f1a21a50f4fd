"""The robots' acceptance on every built-in scenario, recomputed from the CSVs alone
(``benchmarks/acceptance.py``): ``mpc-cbf`` (v_max = a_max = 1.5) never lets robots touch
each other or an obstacle at any logged sample, never exceeds the limits, and reaches
the goal or ends blocked with a reason (a few minutes: slow)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from formation_opt.scenario.schema import builtin_names
from tests.conftest import cli

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from acceptance import check_run, verdict

CBF = ["--set", 'safety.filter="cbf"', "--set", "robots.v_max=1.5", "--set",
       "robots.a_max=1.5", "--set", "control.log_every=1"]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("name", builtin_names())
def test_mpc_cbf_is_safe_and_within_limits_on_every_builtin(tmp_path, name):
    out = tmp_path / name
    proc = cli("run", name, "--controller", "mpc", "--no-plots", "--out", str(out), *CBF,
               timeout=900)  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr
    r = check_run(out)
    assert verdict(r) == [], r
    m = json.loads((out / "metrics.json").read_text())
    assert m["reached_goal"] or (m["blocked"] and m["reason"]), m["reason"]
    assert not m["robot_contact"] and not m["collision_all_steps"]
