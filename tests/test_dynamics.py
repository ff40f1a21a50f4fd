"""Follower laws in closed loop, driven by leaders that rotate, scale and translate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_opt.control.base import Command, Controller
from formation_opt.control.dynamics import make_follower_law
from formation_opt.core.affine import affine_image
from formation_opt.core.catalogue import grid_formation
from formation_opt.core.formation import Formation
from formation_opt.core.settings import HeuristicSettings
from formation_opt.planning.apf import ApfPath
from formation_opt.runs.runner import simulate
from formation_opt.scenario.build import formation_of, obstacles_of
from tests.conftest import make_scenario


class SpinAndBreathe(Controller):
    """Test double: leaders circle, rotate at 0.3 rad/s and scale in 0.6–1."""

    name = "spin"
    settings_class = HeuristicSettings

    def _plan(self):
        return ApfPath(np.array([self.start, self.goal]), True), "given"

    def _setup(self):
        self.offsets = self.formation.nominal_leader_offsets

    def _command(self, t, positions, velocities):
        theta = 0.3 * t
        s = 0.8 + 0.2 * math.sin(0.5 * t)
        centre = np.array([10 * math.cos(0.05 * t), 10 * math.sin(0.05 * t)])
        targets = affine_image(centre, self.offsets, theta, s, s)
        return Command(targets, centre, theta, s, s, False, False, "", 0)

    @property
    def path_done(self):
        return False


def spin(sc):
    return SpinAndBreathe(formation_of(sc), obstacles_of(sc), sc.mission.start, sc.mission.goal)


@pytest.mark.parametrize("formation", ["paper", "grid12"])
def test_exact_law_error_vanishes_while_leaders_rotate_and_scale(formation):
    tables = {"control": {"t_max": 60.0}}
    if formation == "grid12":
        tables["formation"] = grid_formation(12).as_table()
    sc = make_scenario(**tables)
    result = simulate(sc, spin(sc))
    err = result.formation_error
    assert err[0] > 1.0  # random follower starts
    assert err[result.t >= 40].max() < 1e-3 * err[0]
    # the leaders really did rotate by more than a full turn and scale
    assert np.ptp(np.unwrap(result.theta)) > 2 * np.pi
    assert result.s_par.min() < 0.65 and result.s_par.max() > 0.95


def test_no_feedforward_law_tracks_with_bounded_error_only():
    sc = make_scenario(control={"t_max": 100.0, "follower_law": "no_feedforward"})
    result = simulate(sc, spin(sc))
    err, t = result.formation_error, result.t
    first, second = err[(t >= 40) & (t < 70)], err[t >= 70]
    assert np.isfinite(err).all()
    assert first.max() > 1e-3  # without feedforward, accelerating leaders leave an error
    assert second.max() < 10.0  # ... but it stays bounded (stable loop, bounded forcing)
    assert second.max() <= 1.01 * first.max()  # a periodic steady state, not growth


def test_exact_law_discrete_error_dynamics_do_not_depend_on_leaders():
    """One plant step maps (δp, δv) linearly, and leader motion does not enter it."""
    from formation_opt.control.dynamics import plant_step

    spec = grid_formation(9)
    g = Formation.build(spec.nominal, spec.leaders, spec.edges)
    law = make_follower_law(g, "exact")
    rng = np.random.default_rng(3)
    h, kp, kv, kj = 0.02, 0.5, 3.0, 5.0
    results = []
    for leaders_move in (False, True):
        p = rng.normal(size=(g.n_robots, 2)) * 5
        v = rng.normal(size=(g.n_robots, 2))
        a = rng.normal(size=(g.n_robots, 2))
        targets = p[: g.n_leaders] + (rng.normal(size=(g.n_leaders, 2)) * 3 if leaders_move else 0)
        # make the initial follower error identical in both cases
        dp0 = np.ones((g.n_followers, 2)) * 0.3
        dv0 = -np.ones((g.n_followers, 2)) * 0.1
        gm = g.target_map
        p[g.n_leaders :] = gm @ p[: g.n_leaders] + dp0
        # on entry v's leader rows hold last step's leader velocity; δv is relative to it
        v[g.n_leaders :] = gm @ v[: g.n_leaders] + dv0
        plant_step(p, v, a, targets, g.n_leaders, g.l_ff, g.l_fl, law.gain, law.ff_leaders,
                   law.ff_followers, law.impulse, kp, kv, kj, h)  # fmt: skip
        results.append(p[g.n_leaders :] - gm @ p[: g.n_leaders])
    dv1 = (1 - h * kv) * dv0 - h * kp * dp0
    assert np.allclose(results[0], dp0 + h * dv1, atol=1e-12)
    assert np.allclose(results[1], results[0], atol=1e-9)
