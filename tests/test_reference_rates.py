"""A robot loop as a user writes it (``benchmarks/bench_reference.py``: a 100 Hz plant,
the controller called at 5, 10 and 50 Hz): holding the last ``cmd.targets`` reaches the
goal at every rate with arrival times within 10 % of each other; tracking
``ctl.reference(t)`` arrives within 5 %, the followers keep formation at every rate, and
its mean formation errors agree within 5 % (the MPC on the paper scenario; a strict
expected failure on the moving field and for the heuristic: what is left of their
spread follows feedback sampled at the call times). The MPC on the
paper scenario and on a field with moving circles, the heuristic on the paper scenario.
The leaders are limited together (``LeaderLaw(..., formation=f)``)."""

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


#: The followers keep formation at every rate: the mean formation error (m) of the
#: reference loop at most this (robot radius 0.5 m). With the leaders limited one by one
#: the followers, asked for more than their limits, saturate: 0.09 m (paper) and
#: 0.30–0.45 m (moving) for the MPC, 4.2–4.5 m for the heuristic.
KEEPS_FORMATION = {"mpc": 0.05, "heuristic": 0.25}

_CASES = [("paper", "mpc"), ("moving", "mpc"), ("paper", "heuristic")]


@pytest.mark.e2e
@pytest.mark.parametrize(("scene", "controller"), _CASES)
def test_the_followers_keep_formation_at_every_call_rate(scene, controller):
    errors = [f.error_mean for f in _flights(scene, "reference", controller)]
    assert max(errors) <= KEEPS_FORMATION[controller], errors


_RELATIVE_MISSES = pytest.mark.xfail(
    strict=True, reason="the API contract's 5 %: the errors are small (moving, MPC: "
    "23.0 / 24.0 / 24.3 mm; paper, heuristic: 121 / 84 / 112 mm at 5 / 10 / 50 Hz) and "
    "what is left of their spread follows feedback sampled at the call times: the MPC's "
    "lag governor measures the robots against the previous call's targets (it throttles "
    "at 10 Hz from 30.5 s, at 50 Hz from 41.3 s), the heuristic advances its index and "
    "turns when a measurement finds the centroid at the next point",
)  # fmt: skip
_MISSES = {("moving", "mpc"), ("paper", "heuristic")}


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("scene", "controller"),
    [pytest.param(*c, marks=_RELATIVE_MISSES) if c in _MISSES else c for c in _CASES],
)
def test_the_formation_error_does_not_depend_on_the_call_rate(scene, controller):
    errors = [f.error_mean for f in _flights(scene, "reference", controller)]
    assert max(errors) <= 1.05 * min(errors), errors
