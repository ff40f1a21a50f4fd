"""A robot loop as a user writes it (``benchmarks/bench_reference.py``: a 100 Hz plant,
the controller called at 5, 10 and 50 Hz): holding the last ``cmd.targets`` reaches the
goal at every rate with arrival times within 10 % of each other; tracking
``ctl.reference(t)`` arrives within 5 %, and its mean formation errors agree within 5 %.
The MPC on the paper scenario and on a field with moving circles, the heuristic on the
paper scenario. The leaders are limited together (``LeaderLaw(..., formation=f)``)."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_reference as bench


@functools.cache
def _flights(scene: str, mode: str, controller: str = "mpc") -> tuple:
    field = bench.SCENES[scene]()
    return tuple(bench.fly(field, controller, rate, mode) for rate in bench.RATES)


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("scene", "controller"), [("paper", "mpc"), ("moving", "mpc"), ("paper", "heuristic")]
)
@pytest.mark.parametrize(("mode", "spread"), [("hold", 0.10), ("reference", 0.05)])
def test_arrival_does_not_depend_on_the_call_rate(scene, controller, mode, spread):
    flights = _flights(scene, mode, controller)
    arrivals = [f.arrival for f in flights]
    assert all(a is not None for a in arrivals), [f.reason for f in flights]
    assert bench.spread(arrivals) <= spread, arrivals
    assert all(f.min_clearance > 0.0 for f in flights)


@pytest.mark.e2e
@pytest.mark.parametrize("scene", ["paper", "moving"])
def test_the_formation_error_does_not_depend_on_the_call_rate(scene):
    errors = [f.error_mean for f in _flights(scene, "reference")]
    assert max(errors) <= 1.05 * min(errors), errors
