"""Valid but very expensive scenarios are announced before the run starts."""

from __future__ import annotations

from formation_opt.scenario.schema import load_scenario
from tests.conftest import cli


def test_a_long_horizon_is_warned_with_an_estimate():
    from formation_opt.runs.cost_estimate import cost_warnings, mpc_cost

    sc = load_scenario("paper", ["affine.horizon=200"])
    cost = mpc_cost(sc)
    assert cost.n_var > 900 and cost.n_rows > 6000
    assert cost.realtime_factor > 10
    (warning,) = cost_warnings(sc, "mpc")
    assert "affine.horizon = 200" in warning and "slower than real time" in warning
    assert cost_warnings(sc, "heuristic") == []


def test_the_defaults_run_without_a_cost_warning():
    from formation_opt.runs.cost_estimate import cost_warnings, mpc_cost

    for name in ("paper", "corridor", "channel"):
        sc = load_scenario(name)
        assert cost_warnings(sc, "mpc") == []
        assert mpc_cost(sc).realtime_factor < 0.1


def test_run_prints_the_cost_warning_before_it_starts(tmp_path):
    res = cli("run", "paper", "--controller", "mpc", "--no-plots", "--out", str(tmp_path),
              "--set", "affine.horizon=80", "--set", "control.t_max=0.02")  # fmt: skip
    assert "warning: affine.horizon = 80" in res.stderr
    assert "slower than real time" in res.stderr
