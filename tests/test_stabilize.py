"""Tests of the stabilising diagonal D (formation_opt.control.stabilize)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_opt.control.stabilize import (
    analyse_diagonal_stabilisation,
    find_minor_ordering,
    leading_minors,
    loop_stable_for_mu,
    min_d_scale,
    stabilising_d,
)
from formation_opt.core.catalogue import grid_formation, paper_formation
from formation_opt.core.errors import FormationGraphError
from formation_opt.core.formation import Formation

#: A 7-robot graph (paper nominal) whose barycentric L_ff has eigenvalue −0.267.
NEG_EDGES = [[3, 4], [3, 5], [3, 6], [4, 0], [4, 2], [4, 5],
             [5, 1], [5, 2], [5, 3], [6, 0], [6, 2], [6, 5]]  # fmt: skip


def _lff(spec_nominal, leaders, edges) -> np.ndarray:
    return Formation.build(spec_nominal, leaders, edges).l_ff


def test_leading_minors_match_determinants():
    m = np.array([[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]])
    assert np.allclose(leading_minors(m), [2.0, 5.0, 18.0])


@pytest.mark.parametrize(
    "lff",
    [
        _lff(paper_formation().nominal, 3, paper_formation().edges),
        _lff(paper_formation().nominal, 3, NEG_EDGES),
        _lff(grid_formation(10).nominal, 3, grid_formation(10).edges),
    ],
    ids=["paper", "negative-eigenvalue", "grid10"],
)
def test_constructed_d_puts_eigenvalues_in_rhp(lff):
    d = stabilising_d(lff)
    assert np.abs(d).max() == pytest.approx(1.0)
    assert np.linalg.eigvals(np.diag(d) @ lff).real.min() > 0


def test_negative_eigenvalue_graph_needs_a_sign_flip():
    lff = _lff(paper_formation().nominal, 3, NEG_EDGES)
    assert np.linalg.eigvals(lff).real.min() < 0
    d = stabilising_d(lff)
    assert (d < 0).any()


def test_reordering_when_a_leading_minor_is_zero():
    lff = np.array([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 2.0]])
    assert leading_minors(lff)[0] == 0
    order = find_minor_ordering(lff)
    assert order is not None and order != [0, 1, 2]
    info = analyse_diagonal_stabilisation(lff)
    assert info.exists is True
    assert np.linalg.eigvals(info.d[:, None] * lff).real.min() > 0
    assert "reordering" in info.reason


def test_no_d_exists_is_explained():
    # every 2x2 principal minor is zero, det = 0.5: E_2(D L) = 0 for every D
    lff = np.array([[1.0, 1.0, 2.0], [1.0, 1.0, 1.0], [0.5, 1.0, 1.0]])
    assert abs(np.linalg.det(lff)) > 0.1
    info = analyse_diagonal_stabilisation(lff)
    assert info.exists is False and info.d is None
    assert "2×2 principal minor" in info.reason
    with pytest.raises(FormationGraphError, match="no stabilising diagonal D"):
        stabilising_d(lff)
    # and indeed random diagonals never work
    rng = np.random.default_rng(0)
    for _ in range(2000):
        d = rng.normal(size=3) * rng.choice([0.01, 1, 100], size=3)
        assert np.linalg.eigvals(d[:, None] * lff).real.min() <= 1e-9


def test_singular_and_malformed_matrices():
    with pytest.raises(FormationGraphError, match="singular"):
        stabilising_d(np.array([[1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="square"):
        analyse_diagonal_stabilisation(np.ones((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        analyse_diagonal_stabilisation(np.array([[np.nan]]))


@settings(max_examples=60, deadline=None)
@given(
    re=st.floats(0.05, 3.0),
    im=st.floats(0.05, 3.0),
    kp=st.floats(0.1, 3.0),
    kv=st.floats(0.1, 5.0),
)
def test_min_d_scale_is_the_stability_boundary(re, im, kp, kv):
    mu = np.array([re + 1j * im, re - 1j * im])
    c = min_d_scale(mu, kp, kv)
    assert c is not None and c > 0
    assert loop_stable_for_mu(1.05 * c * mu, kp, kv)
    assert not loop_stable_for_mu(0.95 * c * mu, kp, kv)


def test_min_d_scale_none_when_impossible():
    assert min_d_scale(np.array([-0.1 + 0j]), 0.5, 3.0) is None
    assert min_d_scale(np.array([1.0 + 0j]), -0.5, 3.0) is None
    assert min_d_scale(np.array([1.0 + 0j, 2.0 + 0j]), 0.5, 3.0) == 0.0


def test_gain_scaled_d_makes_complex_eigenvalue_loop_stable():
    from formation_opt.control.stabilize import gain_scaled_d, loop_stable_for_mu

    # L_ff with complex eigenvalues 1 ± 2i: Re > 0, but k_v² Re|μ|² = 9·5 < k_p·4·... fails
    l_ff = np.array([[1.0, -2.0], [2.0, 1.0]])
    d = np.ones(2)
    kp, kv = 20.0, 1.0
    mu = np.linalg.eigvals(l_ff)
    assert mu.real.min() > 0 and not loop_stable_for_mu(mu, kp, kv)
    scaled = gain_scaled_d(d, l_ff, kp, kv)
    assert loop_stable_for_mu(np.linalg.eigvals(scaled[:, None] * l_ff), kp, kv)
    # gains that are already fine leave D alone
    assert np.array_equal(gain_scaled_d(d, l_ff, 0.5, 3.0), d)


def test_leading_minors_of_large_and_random_matrices():
    rng = np.random.default_rng(4)
    for n in (3, 6, 12):
        m = rng.normal(size=(n, n)) + n * np.eye(n)
        expected = [np.linalg.det(m[:k, :k]) for k in range(1, n + 1)]
        assert np.allclose(leading_minors(m), expected, rtol=1e-9)


@pytest.mark.parametrize("n_robots", [50, 200])
def test_large_grids_are_not_called_singular(n_robots):
    """|det| was compared with 1e-10·max|L_ff|^k, which called every grid of 30+ robots
    singular (no D for no_feedforward); the leading minors here are all exactly 1."""
    spec = grid_formation(n_robots)
    lff = _lff(spec.nominal, spec.leaders, spec.edges)
    info = analyse_diagonal_stabilisation(lff)
    assert info.exists is True, info.reason
    assert np.allclose(info.minors, 1.0)
    assert np.linalg.eigvals(info.d[:, None] * lff).real.min() > 0


def test_discrete_mode_radius_is_the_exact_law_at_mu_1():
    from formation_opt.control.dynamics import exact_law_dt_limit
    from formation_opt.control.stabilize import discrete_mode_radius

    limit = exact_law_dt_limit(0.5, 3.0)
    assert discrete_mode_radius(1.0, 0.5, 3.0, 0.999 * limit) < 1.0
    assert discrete_mode_radius(1.0, 0.5, 3.0, 1.001 * limit) > 1.0
    mu = np.array([0.3 + 2.0j, 1.5, 4.0 - 0.5j])
    for m in mu:
        roots = np.roots([1.0, -(2 - 0.05 * 3.0 * m - 0.05**2 * 0.5 * m), 1 - 0.05 * 3.0 * m])
        assert discrete_mode_radius(m, 0.5, 3.0, 0.05) == pytest.approx(np.abs(roots).max())


def test_d_for_step_keeps_a_d_that_is_already_stable():
    from formation_opt.control.stabilize import d_for_step, gain_scaled_d

    lff = _lff(paper_formation().nominal, 3, NEG_EDGES)
    d = gain_scaled_d(stabilising_d(lff), lff, 0.5, 3.0)
    choice = d_for_step(d, lff, 0.5, 3.0, 0.02)
    assert choice.stable and not choice.changed and np.array_equal(choice.d, d)
    bad = d_for_step(d, lff, 0.5, -1.0, 0.02)
    assert not bad.stable and "k_v is not positive" in bad.how
