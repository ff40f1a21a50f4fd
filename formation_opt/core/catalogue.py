"""A small library of nominal formations with automatically built graphs.

Each function returns a :class:`FormationSpec` whose ``nominal``, ``leaders`` and
``edges`` drop straight into a scenario's ``[formation]`` table, so studies and
benchmarks can scale the number of robots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The paper's 7-robot formation: Zhao (IEEE TAC 2018) scaled by 5 (``docs/method.md``, "Formation").
PAPER_NOMINAL = [[10, 0], [5, 5], [5, -5], [0, 5], [0, -5], [-5, 5], [-5, -5]]
#: A directed graph for it in which every follower has three affinely independent
#: neighbours and L_ff is nonsingular (the paper's Fig. 6 is not in the text).
PAPER_EDGES = [
    [3, 1], [3, 4], [3, 5],
    [4, 0], [4, 1], [4, 3],
    [5, 0], [5, 1], [5, 2],
    [6, 0], [6, 1], [6, 3],
]  # fmt: skip


@dataclass(frozen=True)
class FormationSpec:
    """Nominal positions ``(N, 2)`` (m), number of leaders and directed edges."""

    nominal: list[list[float]]
    leaders: int
    edges: list[list[int]]

    def as_table(self) -> dict:
        """The ``[formation]`` table of a scenario (robot_radius left to its default)."""
        return {"nominal": self.nominal, "leaders": self.leaders, "edges": self.edges}


def paper_formation() -> FormationSpec:
    """The paper's 7 robots, 3 leaders, with :data:`PAPER_EDGES`."""
    return FormationSpec([list(map(float, p)) for p in PAPER_NOMINAL], 3, PAPER_EDGES)


def grid_formation(n_robots: int, spacing: float = 4.0) -> FormationSpec:
    """``n_robots`` robots: a leader triangle in front, followers in a grid behind it.

    Each follower listens to the three nearest robots with a lower index that are
    affinely independent, so L_ff is unit lower triangular (nonsingular, every leading
    principal minor 1; :meth:`~formation_opt.core.formation.Formation.grid` builds and
    validates the formation). The formation points along +x.

    Parameters
    ----------
    n_robots
        N ≥ 4.
    spacing
        Distance between neighbouring grid slots (m).
    """
    if n_robots < 4:
        raise ValueError(f"n_robots must be at least 4, got {n_robots}")
    leaders = np.array([[spacing, 0.0], [0.0, spacing], [0.0, -spacing]])
    nominal = np.vstack([leaders, _grid_behind(n_robots - 3, spacing)])
    edges = _nearest_lower_edges(nominal, 3)
    return FormationSpec(nominal.round(6).tolist(), 3, edges)


def _grid_behind(n: int, spacing: float) -> np.ndarray:
    """``n`` slots column-major in a roughly square grid behind x = 0, centred on y = 0."""
    side = int(np.ceil(np.sqrt(n)))
    out = np.empty((n, 2))
    for k in range(n):
        col, row = divmod(k, side)
        in_col = min(side, n - col * side)
        out[k] = (-(col + 1) * spacing, (row - (in_col - 1) / 2) * spacing)
    return out


def _nearest_lower_edges(nominal: np.ndarray, n_leaders: int) -> list[list[int]]:
    edges: list[list[int]] = []
    for i in range(n_leaders, len(nominal)):
        order = np.argsort(np.linalg.norm(nominal[:i] - nominal[i], axis=1), kind="stable")
        chosen: list[int] = []
        for j in order.tolist():
            trial = [*chosen, j]
            if (
                len(trial) < 3
                or np.linalg.matrix_rank(nominal[trial] - nominal[trial].mean(axis=0), tol=1e-9)
                == 2
            ):
                chosen = trial
            if len(chosen) == 3:
                break
        edges += [[i, j] for j in chosen]
    return edges
