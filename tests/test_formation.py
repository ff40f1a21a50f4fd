"""Formation math: weights, Laplacian, affine invariance, graph validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_opt.core.catalogue import grid_formation, paper_formation
from formation_opt.core.errors import FormationGraphError
from formation_opt.core.formation import Formation

GRAPHS = {
    "paper": paper_formation(),
    "grid10": grid_formation(10),
    "grid50": grid_formation(50),
}


@pytest.mark.parametrize("name", GRAPHS)
def test_laplacian_annihilates_nominal(name):
    spec = GRAPHS[name]
    g = Formation.build(spec.nominal, spec.leaders, spec.edges)
    assert np.allclose(g.laplacian @ g.nominal, 0.0, atol=1e-9)
    assert np.allclose(g.laplacian[: g.n_leaders], 0.0)
    assert np.allclose(g.laplacian.sum(axis=1), 0.0, atol=1e-12)  # L 1 = 0


def test_paper_barycentric_weights_match_hand_computation():
    g = Formation.build(paper_formation().nominal, 3, paper_formation().edges)
    # follower 3 at (0, 5) listens to 1 (5, 5), 4 (0, -5), 5 (-5, 5): (0,5) = ½(5,5) + ½(-5,5)
    row = {int(j): w for (i, j), w in zip(g.edges, g.weights, strict=True) if i == 3}
    assert row[1] == pytest.approx(0.5) and row[5] == pytest.approx(0.5)
    assert row[4] == pytest.approx(0.0, abs=1e-12)


matrices = st.tuples(*[st.floats(-3, 3, allow_nan=False) for _ in range(4)]).filter(
    lambda a: abs(a[0] * a[3] - a[1] * a[2]) > 0.05
)
shifts = st.tuples(st.floats(-100, 100), st.floats(-100, 100))


@settings(max_examples=60, deadline=None)
@given(a=matrices, b=shifts, name=st.sampled_from(sorted(GRAPHS)))
def test_affine_image_of_leaders_gives_affine_image_of_followers(a, b, name):
    spec = GRAPHS[name]
    g = Formation.build(spec.nominal, spec.leaders, spec.edges)
    A = np.array(a).reshape(2, 2)
    image = g.nominal @ A.T + np.array(b)
    targets = g.follower_targets(image[: g.n_leaders])
    assert np.allclose(targets, image[g.n_leaders :], atol=1e-7 * (1 + np.abs(image).max()))
    assert g.formation_error(image) < 1e-6 * (1 + np.abs(image).max())


def _build(nominal, edges, leaders=3, weights=None):
    return Formation.build(nominal, leaders, edges, weights)


NOM = paper_formation().nominal
EDGES = paper_formation().edges


@pytest.mark.parametrize(
    ("nominal", "edges", "weights", "field", "words"),
    [
        ([[0, 0], [1, 1], [2, 2], [0, 5]], [[3, 0], [3, 1], [3, 2]], None, "formation.nominal",
         "collinear"),
        (NOM, [e for e in EDGES if e != [3, 5]], None, "formation.edges", "affinely independent"),
        (NOM, [*EDGES, [0, 3]], None, "formation.edges[12]", "leader"),
        (NOM, [*EDGES, [3, 3]], None, "formation.edges[12]", "itself"),
        (NOM, [*EDGES, [3, 9]], None, "formation.edges[12]", "0..6"),
        (NOM, [*EDGES, [3, 1]], None, "formation.edges[12]", "twice"),
        (NOM, [e for e in EDGES if e[0] != 6], None, "formation.edges", "listens to nobody"),
        (NOM, EDGES, [1.0, -1.0, 0.0] * 4, "formation.weights", "sum to zero"),
        (NOM, EDGES, [0.2, 0.3, 0.5] * 4, "formation.weights", "not an equilibrium"),
    ],
)  # fmt: skip
def test_graph_validation_names_field_and_rule(nominal, edges, weights, field, words):
    with pytest.raises(FormationGraphError) as info:
        _build(nominal, edges, weights=weights)
    assert info.value.field == field
    assert words in info.value.rule


def test_singular_lff_is_refused():
    # followers 3 and 4 listen only to each other and one leader pair: L_ff singular
    nominal = [[0, 0], [4, 0], [0, 4], [2, 1], [1, 2]]
    # choose weights that satisfy the equilibrium but make L_ff = [[1, -1], [-1, 1]]
    r = np.array(nominal, float)
    # follower 3 = r4 + (r1 - r0)·a + ...: build by hand: 3 = 1·r4 + α(r1 − r0) + β(r2 − r0)
    d = r[3] - r[4]
    alpha, beta = np.linalg.solve(np.column_stack([r[1] - r[0], r[2] - r[0]]), d)
    w3 = {4: 1.0, 1: alpha, 2: beta, 0: -alpha - beta}
    d = r[4] - r[3]
    alpha, beta = np.linalg.solve(np.column_stack([r[1] - r[0], r[2] - r[0]]), d)
    w4 = {3: 1.0, 1: alpha, 2: beta, 0: -alpha - beta}
    edges = [[3, j] for j in w3] + [[4, j] for j in w4]
    weights = list(w3.values()) + list(w4.values())
    with pytest.raises(FormationGraphError, match="singular"):
        _build(nominal, edges, weights=weights)


@pytest.mark.parametrize("n", [4, 7, 20, 50, 100])
def test_grid_formation_is_valid_for_any_n(n):
    spec = grid_formation(n)
    g = Formation.build(spec.nominal, spec.leaders, spec.edges)
    assert g.n_robots == n
    assert np.allclose(g.laplacian @ g.nominal, 0.0, atol=1e-8)
