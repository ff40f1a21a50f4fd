"""Formation math (algorithm.md §1): barycentric weights, signed Laplacian, follower
targets and formation error.

Shape convention, used everywhere in the package: positions are ``(N, 2)`` arrays in
metres, leaders first (rows ``0 .. N_l-1``), followers after.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_opt.errors import FormationGraphError
from formation_opt.scenario import FormationSettings

#: L_ff whose condition number exceeds this is refused as numerically singular.
MAX_CONDITION = 1e8


def barycentric_weights(nominal: np.ndarray, i: int, neighbours: list[int]) -> np.ndarray:
    """Weights ω_ij with Σ_j ω_ij (r_j − r_i) = 0 and Σ_j ω_ij = 1.

    Minimum-norm solution when there are more than three neighbours.

    Parameters
    ----------
    nominal
        Nominal positions ``(N, 2)`` (m).
    i
        The follower.
    neighbours
        The robots follower ``i`` listens to.

    Returns
    -------
    numpy.ndarray
        ``(len(neighbours),)`` weights, possibly negative.
    """
    m = np.vstack([nominal[neighbours].T, np.ones(len(neighbours))])
    rhs = np.r_[nominal[i], 1.0]
    w, *_ = np.linalg.lstsq(m, rhs, rcond=None)
    return w


@dataclass(frozen=True)
class FormationGraph:
    """A validated nominal formation with its directed graph and signed Laplacian.

    Attributes
    ----------
    nominal
        ``(N, 2)`` nominal positions r (m).
    n_leaders
        N_l.
    edges
        ``(E, 2)`` int array of ``[i, j]``: follower i listens to j.
    weights
        ``(E,)`` edge weights ω_ij.
    laplacian
        ``(N, N)`` signed Laplacian L (leader rows zero, ``L @ nominal == 0``).
    """

    nominal: np.ndarray
    n_leaders: int
    edges: np.ndarray
    weights: np.ndarray
    laplacian: np.ndarray

    @classmethod
    def from_settings(cls, settings: FormationSettings) -> FormationGraph:
        """Build and validate from a scenario's ``[formation]`` table."""
        return cls.build(settings.nominal, settings.leaders, settings.edges, settings.weights)

    @classmethod
    def build(
        cls,
        nominal: np.ndarray | list,
        n_leaders: int,
        edges: np.ndarray | list,
        weights: np.ndarray | list | None = None,
    ) -> FormationGraph:
        """Build and validate a formation graph.

        Parameters
        ----------
        nominal
            ``(N, 2)`` nominal positions (m), leaders first.
        n_leaders
            N_l ≥ 3.
        edges
            ``(E, 2)`` pairs ``[i, j]``: follower i listens to robot j.
        weights
            ``(E,)`` edge weights, or None for barycentric (minimum-norm) weights.

        Raises
        ------
        FormationGraphError
            When the leaders do not span the plane, an edge is malformed, a follower's
            nominal position is not an affine combination of its neighbours', some
            γ_i = Σ_j ω_ij is zero, or L_ff is singular or ill-conditioned.
        """
        r = np.asarray(nominal, dtype=float)
        n = len(r)
        e = np.asarray(edges, dtype=int).reshape(-1, 2)
        _check_leaders(r, n_leaders)
        _check_edges(e, n, n_leaders)
        w = np.zeros(len(e))
        for i in range(n_leaders, n):
            rows = np.flatnonzero(e[:, 0] == i)
            nbrs = e[rows, 1].tolist()
            if weights is None:
                if np.linalg.matrix_rank(r[nbrs] - r[nbrs].mean(axis=0), tol=1e-9) < 2:
                    raise FormationGraphError(
                        "formation.edges",
                        f"follower {i} needs at least 3 affinely independent neighbours "
                        f"(has {nbrs}); add an edge [{i}, j]",
                    )
                w[rows] = barycentric_weights(r, i, nbrs)
            else:
                w[rows] = np.asarray(weights, dtype=float)[rows]
            gamma = w[rows].sum()
            if abs(gamma) < 1e-9:
                raise FormationGraphError(
                    "formation.weights", f"follower {i}: the weights sum to zero (γ_i ≠ 0 needed)"
                )
            residual = np.linalg.norm(w[rows] @ (r[nbrs] - r[i]))
            if residual > 1e-6 * max(1.0, np.abs(r).max()):
                raise FormationGraphError(
                    "formation.weights",
                    f"follower {i}: Σ ω_ij (r_j − r_i) = {residual:.3g} ≠ 0, so the nominal "
                    "formation is not an equilibrium; fix the weights or omit them",
                )
        lap = np.zeros((n, n))
        np.add.at(lap, (e[:, 0], e[:, 1]), -w)
        np.add.at(lap, (e[:, 0], e[:, 0]), w)
        lff = lap[n_leaders:, n_leaders:]
        cond = np.linalg.cond(lff)
        if not np.isfinite(cond) or cond > MAX_CONDITION:
            raise FormationGraphError(
                "formation.edges",
                f"L_ff is singular or ill-conditioned (condition number {cond:.3g}); the "
                "followers' targets are not determined by the leaders — change the graph",
            )
        return cls(r, n_leaders, e, w, lap)

    # -- views -----------------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        """N."""
        return len(self.nominal)

    @property
    def n_followers(self) -> int:
        """N_f = N − N_l."""
        return self.n_robots - self.n_leaders

    @property
    def l_ff(self) -> np.ndarray:
        """Follower–follower block L_ff ``(N_f, N_f)``."""
        return self.laplacian[self.n_leaders :, self.n_leaders :]

    @property
    def l_fl(self) -> np.ndarray:
        """Follower–leader block L_fl ``(N_f, N_l)``."""
        return self.laplacian[self.n_leaders :, : self.n_leaders]

    @property
    def target_map(self) -> np.ndarray:
        """G = −L_ff⁻¹ L_fl ``(N_f, N_l)``: follower targets are ``G @ p_l`` (Eq. 6)."""
        return -np.linalg.solve(self.l_ff, self.l_fl)

    @property
    def nominal_leader_offsets(self) -> np.ndarray:
        """r_l − r̄_l ``(N_l, 2)``: the leaders' nominal shape about their centroid."""
        rl = self.nominal[: self.n_leaders]
        return rl - rl.mean(axis=0)

    def follower_targets(self, leader_positions: np.ndarray) -> np.ndarray:
        """p_f* = −L_ff⁻¹ L_fl p_l, ``(N_f, 2)`` (m)."""
        return self.target_map @ leader_positions

    def tracking_errors(self, positions: np.ndarray) -> np.ndarray:
        """δp_f = p_f − p_f*, ``(..., N_f, 2)``, for positions ``(..., N, 2)``."""
        nl = self.n_leaders
        return positions[..., nl:, :] - self.target_map @ positions[..., :nl, :]

    def formation_error(self, positions: np.ndarray) -> np.ndarray | float:
        """Mean over followers of ‖δp_f,i‖ (m); positions ``(..., N, 2)``."""
        return np.linalg.norm(self.tracking_errors(positions), axis=-1).mean(axis=-1)


def _check_leaders(r: np.ndarray, n_leaders: int) -> None:
    offsets = r[:n_leaders] - r[:n_leaders].mean(axis=0)
    sv = np.linalg.svd(offsets, compute_uv=False)
    if len(sv) < 2 or sv[-1] < 1e-6 * max(1.0, sv[0]):
        raise FormationGraphError(
            "formation.nominal",
            f"the {n_leaders} leaders are collinear: they must affinely span the plane",
        )


def _check_edges(e: np.ndarray, n: int, n_leaders: int) -> None:
    seen: set[tuple[int, int]] = set()
    for k, (i, j) in enumerate(e.tolist()):
        where = f"formation.edges[{k}]"
        if not (0 <= i < n and 0 <= j < n):
            raise FormationGraphError(where, f"[{i}, {j}]: robot ids must be in 0..{n - 1}")
        if i < n_leaders:
            raise FormationGraphError(
                where, f"[{i}, {j}]: robot {i} is a leader; leaders listen to nobody"
            )
        if i == j:
            raise FormationGraphError(where, f"[{i}, {j}]: a robot cannot listen to itself")
        if (i, j) in seen:
            raise FormationGraphError(where, f"[{i}, {j}] is listed twice")
        seen.add((i, j))
    listening = {i for i, _ in e.tolist()}
    for i in range(n_leaders, n):
        if i not in listening:
            raise FormationGraphError(
                "formation.edges", f"follower {i} listens to nobody; add edges [{i}, j]"
            )
