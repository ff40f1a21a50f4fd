"""Frequency responses by block substitution over the strongly connected blocks of A
agree with a dense solve of ``(s I − A) x = B``, for loops that split into small blocks
and for one that does not (then one sparse LU per frequency)."""

from __future__ import annotations

import itertools

import control
import numpy as np
import pytest
import scipy.sparse as sp

import analysis.responses as responses
from analysis.models import error_loop_matrices, follower_law
from analysis.responses import FrequencyResponse, triangular_blocks
from formation_opt.core.catalogue import grid_formation
from formation_opt.core.formation import Formation
from formation_opt.scenario.schema import scenario_from_dict


def _dense_response(sys: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    a, b, c, d = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    s = 1j * omega if sys.dt == 0 else np.exp(1j * omega * sys.dt)
    x = np.linalg.solve(s[:, None, None] * np.eye(len(a)) - a, b)
    return c @ x + d


def test_triangular_blocks_order_a_shuffled_block_triangular_matrix():
    rng = np.random.default_rng(4)
    sizes = [2, 3, 1, 2, 2]
    n = sum(sizes)
    a = np.zeros((n, n))
    start = np.cumsum([0, *sizes])
    for lo, hi in itertools.pairwise(start):
        a[lo:hi, lo:hi] = rng.normal(size=(hi - lo, hi - lo)) + 3.0  # strongly connected
        if lo:  # depends on some earlier states only
            a[lo:hi, :lo] = rng.normal(size=(hi - lo, lo)) * (rng.random((hi - lo, lo)) < 0.4)
    perm = rng.permutation(n)
    shuffled = a[np.ix_(perm, perm)]
    blocks = triangular_blocks(sp.csr_matrix(shuffled))
    assert sorted(len(b) for b in blocks) == sorted(sizes)
    seen: set[int] = set()
    for idx in blocks:
        assert np.all(np.diff(idx) > 0)
        deps = set(np.flatnonzero(np.any(shuffled[idx] != 0, axis=0))) - set(idx.tolist())
        assert deps <= seen  # only on blocks before it
        seen |= set(idx.tolist())
    assert seen == set(range(n))


@pytest.fixture(scope="module")
def grid20():
    sc = scenario_from_dict({
        "name": "grid20",
        "formation": grid_formation(20).as_table(),
        "mission": {"start": [0.0, 0.0], "goal": [40.0, 0.0]},
    })  # fmt: skip
    return Formation.from_settings(sc.formation)


@pytest.mark.parametrize("law", ["delayed", "no_feedforward_without_D"])
@pytest.mark.parametrize("dt", [None, 0.02])
def test_block_substitution_matches_a_dense_solve(grid20, law, dt):
    m = error_loop_matrices(grid20, follower_law(grid20, law), 0.5, 3.0, dt)
    sys = control.ss(m.a, m.b, m.c, m.d, 0 if dt is None else dt)  # a_l and w
    omega = np.geomspace(1e-3, 1e2 if dt is None else np.pi / dt, 37)
    fr = FrequencyResponse(sys)
    assert fr._blocks is not None and max(len(b) for b in fr._blocks) <= 3
    want = _dense_response(sys, omega)
    assert np.abs(want).max() > 0
    assert np.allclose(fr(omega), want, rtol=1e-11, atol=1e-11 * np.abs(want).max())


def test_a_loop_with_one_large_block_uses_one_lu_per_frequency(grid20, monkeypatch):
    monkeypatch.setattr(responses, "MAX_BLOCK_STATES", 1)  # every follower block has 2
    m = error_loop_matrices(grid20, follower_law(grid20, "no_feedforward_without_D"), 0.5,
                            3.0, 0.02)  # fmt: skip
    sys = control.ss(m.a, m.b, m.c, m.d, 0.02)
    fr = FrequencyResponse(sys)
    omega = np.geomspace(1e-3, np.pi / 0.02, 11)
    blocks = triangular_blocks(fr.a)
    assert blocks is None and fr._blocks is None
    want = _dense_response(sys, omega)
    assert np.allclose(fr(omega), want, rtol=1e-11, atol=1e-11 * np.abs(want).max())
