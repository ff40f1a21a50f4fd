"""Grid shortest path of the leader centroid in the inflated configuration space.

The APF planner (:mod:`formation_opt.planning.apf`) is fast and smooth but, like every potential
field, stalls in front of narrow passages: against obstacles inflated by the formation's
smallest half-width, a corridor that the formation can pass is a narrow slot of the
inflated space, and the repulsion of its two walls cancels the attraction (the classic
narrow-passage local minimum). Its boundary-following escape then walks *around* the
walls. This module is the complete alternative: a shortest path on a grid, so it finds a
passage whenever one exists at the grid's resolution, and reports the goal unreachable
(with a reason) when none does.

Method
------
Only the static obstacles are planned against (:meth:`Obstacles.static`); moving circles
are left to the controllers.

1. A grid of spacing ``resolution`` (m) covers the start, the goal and every obstacle,
   padded by ``inflate + pad`` so the way around the outside is on the grid; it is aligned
   so the start is a grid node.
2. Clearance ``C(x)``, the signed distance (m) from node x to the nearest obstacle edge
   (circle or convex polygon, :meth:`formation_opt.geometry.obstacles.Obstacles.clearance`), is
   evaluated exactly at every node: this rasterises every obstacle, and it is the
   signed Euclidean distance transform of the obstacle set without a transform's
   discretisation. A node is free iff ``C ≥ inflate``, so inflating works alike for
   both kinds (a polygon grows by a disc: rounded corners).
3. Free nodes form an 8-connected graph; an edge of length ℓ costs
   ``ℓ · (1 + w · max(0, 1 − e/pref)²)`` with ``e = C − inflate`` the excess clearance of
   the edge's midpoint (mean of its two nodes): paths prefer the middle of passages
   narrower than ``2·pref`` and keep ``pref`` from inflated obstacles in the open.
   :func:`scipy.sparse.csgraph.dijkstra` finds the cheapest path.
4. The node path is resampled at ``step`` spacing and smoothed (Laplacian relaxation,
   a move is kept only if the point stays free), then resampled at ``step`` again: the
   result has the APF path's form (equally spaced points, start first, the goal last) and
   is returned as :class:`~formation_opt.planning.apf.ApfPath`.

Resolution limit: a passage of the inflated space narrower than about ``resolution`` can
be missed (it may fall between grid nodes); a found path's nodes are free, and between
nodes the clearance can dip below ``inflate`` by at most ``resolution/√2`` (C is
1-Lipschitz). The path is a reference: the controller's QP, not the path, enforces the
clearance of every robot.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from formation_opt.geometry.obstacles import Obstacles
from formation_opt.planning.apf import ApfPath

if TYPE_CHECKING:
    import scipy.sparse as sp

log = logging.getLogger(__name__)

#: Largest number of grid nodes (memory and time bound; the resolution is coarsened to
#: stay below it).
MAX_NODES = 2_000_000
#: Laplacian smoothing: relaxation factor and number of sweeps.
_SMOOTH_LAMBDA = 0.5
_SMOOTH_SWEEPS = 60


def resample(points: np.ndarray, step: float) -> np.ndarray:
    """Polyline ``(K, 2)`` resampled by arc length at ``step`` (m); keeps both ends (the
    last segment may be shorter)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-12]
    points, seg = points[keep], seg[seg > 1e-12]
    if len(points) < 2:
        return points.copy()
    cum = np.r_[0.0, np.cumsum(seg)]
    s = np.arange(0.0, cum[-1], step)
    if cum[-1] - s[-1] < 1e-9:
        s = s[:-1]
    s = np.r_[s, cum[-1]]
    return np.column_stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])])


def plan_grid_path(
    start: np.ndarray | tuple[float, float],
    goal: np.ndarray | tuple[float, float],
    obstacles: Obstacles,
    inflate: float,
    step: float,
    resolution: float = 0.25,
    centre_weight: float = 0.1,
    clearance_pref: float = 2.0,
    pad: float = 3.0,
) -> ApfPath:
    """Shortest path from ``start`` to ``goal`` keeping ``inflate`` from every obstacle
    edge (see module docstring).

    Parameters
    ----------
    start, goal
        ``(2,)`` positions (m).
    obstacles
        The obstacles; only their static part is used.
    inflate
        Clearance the path must keep from every obstacle edge (m).
    step
        Spacing of the returned points (m), normally ``apf.step``.
    resolution
        Grid spacing (m); coarsened if the grid would exceed :data:`MAX_NODES`.
    centre_weight, clearance_pref
        Cost of running close to the inflated obstacles: weight w and range pref (m).
    pad
        Extra margin of the grid around the obstacles beyond ``inflate`` (m).

    Returns
    -------
    ApfPath
        ``reached`` False with a reason when the start or goal is not free or no
        free path connects them; ``escapes`` is always 0.
    """
    p0 = np.asarray(start, dtype=float)
    q = np.asarray(goal, dtype=float)
    obstacles = obstacles.static()
    for name, p in (("start", p0), ("goal", q)):
        c = float(obstacles.clearance(p[None])[0])
        if c < inflate:
            return ApfPath(
                p0[None].copy(), False,
                f"goal unreachable: the {name} ({p[0]:.2f}, {p[1]:.2f}) is {c:.2f} m from an "
                f"obstacle edge, less than the formation needs ({inflate:.2f} m)",
            )  # fmt: skip
    if obstacles.is_empty:
        return ApfPath(resample(np.vstack([p0, q]), step), True)
    border = inflate + pad + 2 * resolution
    box_lo, box_hi = obstacles.bounding_box()
    lo = np.minimum(np.minimum(p0, q), box_lo) - border
    hi = np.maximum(np.maximum(p0, q), box_hi) + border
    while np.prod(np.ceil((hi - lo) / resolution) + 1) > MAX_NODES:
        resolution *= 1.5
    # align the grid so the start is a node
    i_lo = np.floor((lo - p0) / resolution)
    i_hi = np.ceil((hi - p0) / resolution)
    xs = p0[0] + resolution * np.arange(i_lo[0], i_hi[0] + 1)
    ys = p0[1] + resolution * np.arange(i_lo[1], i_hi[1] + 1)
    nx, ny = len(xs), len(ys)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    clear = obstacles.clearance(nodes)
    free = clear >= inflate
    start_node = int(-i_lo[0]) * ny + int(-i_lo[1])
    goal_node = _nearest_free(nodes, free, q)
    if goal_node < 0 or np.linalg.norm(nodes[goal_node] - q) > 2 * resolution:
        return ApfPath(
            p0[None].copy(), False,
            "goal unreachable: no free grid node near the goal at resolution "
            f"{resolution:.3g} m",
        )  # fmt: skip
    free[start_node] = True  # the start itself was checked exactly above
    graph = _grid_graph(free, clear - inflate, nx, ny, resolution, centre_weight, clearance_pref)
    from scipy.sparse.csgraph import dijkstra  # import cost paid only when planning

    dist, pred = dijkstra(graph, indices=start_node, return_predecessors=True)
    if not np.isfinite(dist[goal_node]):
        return ApfPath(
            p0[None].copy(), False,
            f"goal unreachable: no passage keeps {inflate:.2f} m from every obstacle edge "
            f"(grid search at resolution {resolution:.3g} m)",
        )  # fmt: skip
    chain = [goal_node]
    while chain[-1] != start_node:
        chain.append(int(pred[chain[-1]]))
    pts = np.vstack([p0, nodes[chain[::-1]][1:-1], q])
    pts = _smooth(resample(pts, step), obstacles, inflate)
    pts = resample(pts, step)
    log.info(
        "grid path: %d points, %.1f m, resolution %.3g m, %d free of %d nodes",
        len(pts), float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()), resolution,
        int(free.sum()), nx * ny,
    )  # fmt: skip
    return ApfPath(pts, True)


def _nearest_free(nodes: np.ndarray, free: np.ndarray, p: np.ndarray) -> int:
    idx = np.flatnonzero(free)
    if len(idx) == 0:
        return -1
    return int(idx[np.argmin(np.linalg.norm(nodes[idx] - p, axis=1))])


def _grid_graph(free, excess, nx, ny, res, weight, pref) -> sp.csr_matrix:
    """Sparse 8-connected graph of the free nodes with the cost of the module docstring."""
    import scipy.sparse as sp  # import cost paid only when planning

    f2 = free.reshape(nx, ny)
    e2 = excess.reshape(nx, ny)
    ids = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, vals = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = (slice(0, nx - di), slice(max(0, -dj), ny - max(0, dj)))
        b = (slice(di, nx), slice(max(0, dj), ny - max(0, -dj)))
        ok = f2[a] & f2[b]
        ea = 0.5 * (e2[a] + e2[b])[ok]
        length = res * np.hypot(di, dj)
        pen = np.maximum(0.0, 1.0 - ea / pref) ** 2 if pref > 0 else 0.0
        cost = length * (1.0 + weight * pen)
        rows.append(ids[a][ok])
        cols.append(ids[b][ok])
        vals.append(np.broadcast_to(cost, ea.shape))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    n = nx * ny
    g = sp.coo_matrix((np.r_[v, v], (np.r_[r, c], np.r_[c, r])), shape=(n, n))
    return g.tocsr()


def _smooth(pts: np.ndarray, obstacles: Obstacles, inflate: float) -> np.ndarray:
    """Laplacian relaxation of the interior points; a move that would leave the free
    space (clearance below ``inflate``, or below the point's own clearance when that is
    already lower) is not made."""
    p = pts.copy()
    if len(p) < 3:
        return p
    floor = np.minimum(obstacles.clearance(p), inflate)
    for _ in range(_SMOOTH_SWEEPS):
        mid = 0.5 * (p[:-2] + p[2:])
        cand = p[1:-1] + _SMOOTH_LAMBDA * (mid - p[1:-1])
        ok = obstacles.clearance(cand) >= floor[1:-1]
        p[1:-1][ok] = cand[ok]
    return p
