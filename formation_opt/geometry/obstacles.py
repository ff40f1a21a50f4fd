"""Obstacle geometry: circles (static or moving at constant velocity) and static convex
polygons, and the distance from points to them.

The obstacle distances are defined here, once:

- **point–circle**: signed distance ``‖p − c‖ − R`` (negative inside), nearest boundary
  point ``c + R u`` and outward unit normal ``u = (p − c)/‖p − c‖``;
- **point–moving circle over a time interval** (the centre moving from c to c + v T):
  the distance to that segment of centres minus R, the circle's swept capsule;
- **point–polygon** (convex, counter-clockwise): the distance to the nearest edge
  segment, negative when the point is inside (on the left of every edge); the nearest
  boundary point is the closest point of that edge, and the outward unit normal is the
  gradient of the signed distance: ``(p − q)/‖p − q‖`` outside, the nearest edge's
  outward normal inside and on the boundary (for a convex polygon the nearest boundary
  point of an inside point is the foot of the perpendicular on its nearest edge).

Each kind has one numpy reference (vectorised over points and obstacles:
:func:`circle_signed_distance`, :func:`circle_nearest`,
:func:`swept_circle_signed_distance`, :func:`polygon_signed_distance`,
:func:`polygon_nearest`) and numba twins for the hot loops (:func:`min_clearance_kernel`,
:func:`clearance_kernel`, :func:`point_circle_signed_distance`,
:func:`point_polygon_signed_distance`, :func:`point_polygon_nearest`,
:func:`nearest_points_kernel`, :func:`timed_clearance_kernel`,
:func:`swept_circles_clearance_kernel`, :func:`min_robot_gap_kernel`); the test suite checks the twins against the references.

:class:`Obstacles` is the immutable obstacle set the planners, controllers, safety filter
and metrics share. Its obstacles are indexed ``k = 0 … K−1``: circles first (in the
order given), then polygons. Polygons are packed for compiled code: the vertices of
polygon ``j`` are ``poly_vertices[poly_start[j]:poly_start[j + 1]]``.

Polygon input rules: at least 3 vertices, all finite; exactly repeated consecutive
vertices (also a closing vertex equal to the first) and vertices in the middle of a
straight edge are dropped; what is left must have at least 3 vertices and positive area
(else "degenerate") and turn the same way at every vertex, once around (else "not
convex"). A clockwise list is reversed to counter-clockwise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from itertools import pairwise
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from formation_opt.core import checks

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

#: Elements of one ``(points × edges)`` or ``(points × circles)`` intermediate array in
#: the chunked numpy paths (8 bytes each; about ten such arrays are alive at once).
CHUNK_ELEMENTS = 1 << 16
#: From this many obstacles on, :meth:`Obstacles.clearance` evaluates only the
#: candidates found in KD-trees instead of every obstacle.
TREE_MIN_OBSTACLES = 256
#: :meth:`Obstacles.near` checks every obstacle with the compiled :func:`near_kernel`
#: while ``P (M + NEAR_VERTEX_WEIGHT V) <= NEAR_DIRECT_PAIRS + NEAR_DIRECT_PER_POINT P``
#: (``P`` points, ``M`` circles, ``V`` polygon vertices: the direct check's work in
#: circle distances against the KD-tree queries' fixed and per-point cost), and queries
#: the KD-trees beyond. Measured with 7 to 200 points and 8 to 1024 circles or squares.
NEAR_DIRECT_PAIRS = 20_000
#: See :data:`NEAR_DIRECT_PAIRS`.
NEAR_DIRECT_PER_POINT = 2_000
#: Cost of one polygon vertex in circle distances; see :data:`NEAR_DIRECT_PAIRS`.
NEAR_VERTEX_WEIGHT = 4
#: Points per KD-tree query batch in :meth:`Obstacles.clearance` is
#: :data:`CHUNK_ELEMENTS` divided by this.
TREE_CHUNK_WIDTH = 16
#: Two consecutive edges whose sine of turning angle is below this are one straight edge.
COLLINEAR_SINE = 1e-9
#: A point this close to a polygon's boundary (m) gets the nearest edge's normal.
BOUNDARY_TOLERANCE = 1e-12
#: A polygon whose area is below this times its squared extent is degenerate.
AREA_TOLERANCE = 1e-12


# -- numpy references ------------------------------------------------------------------
def circle_signed_distance(
    points: np.ndarray, centres: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Signed distance ``‖p − c‖ − R`` (m) of points to circle edges, broadcasting.

    Parameters
    ----------
    points
        ``(..., 2)`` points (m).
    centres, radii
        ``(..., 2)`` circle centres and ``(...)`` radii (m), broadcast against the points
        (``points[:, None]``, ``centres[None]``, ``radii[None]`` for every pair).

    Returns
    -------
    np.ndarray
        The broadcast shape; negative inside a circle.
    """
    return _centre_distance(points, centres)[2] - radii


def _centre_distance(
    points: np.ndarray, centres: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p − c`` components and ``‖p − c‖`` (m), broadcasting."""
    dx = points[..., 0] - centres[..., 0]
    dy = points[..., 1] - centres[..., 1]
    return dx, dy, np.sqrt(dx * dx + dy * dy)


def circle_nearest(
    points: np.ndarray, centres: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest boundary point, outward unit normal and signed distance of points to
    circles, broadcasting as :func:`circle_signed_distance`.

    Returns
    -------
    (nearest, normal, signed)
        Boundary points ``(..., 2)`` (m), unit normals ``(p − c)/‖p − c‖`` ``(..., 2)``
        (``(1, 0)`` for a point at the centre) and signed distances ``(...)`` (m).
    """
    dx, dy, dist = _centre_distance(points, centres)
    at_centre = dist == 0.0
    safe = np.where(at_centre, 1.0, dist)
    normal = np.stack(
        [np.where(at_centre, 1.0, dx / safe), np.where(at_centre, 0.0, dy / safe)], axis=-1
    )
    nearest = centres + radii[..., None] * normal
    return nearest, normal, dist - radii


def swept_circle_signed_distance(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    velocities: np.ndarray,
    duration: float,
) -> np.ndarray:
    """Smallest signed distance (m) of every point to every circle while the circle
    moves from ``c`` to ``c + v · duration``: the distance to that segment of centres
    minus R (a capsule).

    Parameters
    ----------
    points
        ``(P, 2)`` points (m).
    centres, radii, velocities
        ``(M, 2)`` centres at the start of the interval (m), ``(M,)`` radii (m) and
        ``(M, 2)`` constant velocities (m/s).
    duration
        Length of the interval (s, ≥ 0).

    Returns
    -------
    np.ndarray
        ``(P, M)``; negative where a circle covers the point at some time of the
        interval.
    """
    d = np.asarray(velocities, dtype=float) * float(duration)
    dd = (d * d).sum(axis=-1)
    ap = points[:, None, :] - centres[None]
    t = np.clip((ap * d[None]).sum(axis=-1) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    q = ap - t[..., None] * d[None]
    return np.sqrt((q * q).sum(axis=-1)) - radii[None]


def _next_vertex(start: np.ndarray) -> np.ndarray:
    """Index of the next vertex of every packed vertex (wrapping within its polygon)."""
    n = int(start[-1])
    nxt = np.arange(1, n + 1, dtype=np.int64)
    if len(start) > 1:
        nxt[start[1:] - 1] = start[:-1]
    return nxt


def _polygon_edge_terms(
    points: np.ndarray, vertices: np.ndarray, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-edge closest-point parameter, squared distance, and per-polygon inside flag
    and squared distance for points ``(P, 2)`` and packed polygons."""
    nxt = _next_vertex(start)
    abx = vertices[nxt, 0] - vertices[:, 0]
    aby = vertices[nxt, 1] - vertices[:, 1]
    apx = points[:, 0, None] - vertices[None, :, 0]
    apy = points[:, 1, None] - vertices[None, :, 1]
    t = np.clip((apx * abx + apy * aby) / (abx * abx + aby * aby), 0.0, 1.0)
    dx = apx - t * abx
    dy = apy - t * aby
    d2 = dx * dx + dy * dy
    first = start[:-1]
    inside = np.minimum.reduceat(abx * apy - aby * apx, first, axis=1) >= 0.0
    d2min = np.minimum.reduceat(d2, first, axis=1)
    return t, d2, inside, d2min, abx, aby


def polygon_signed_distance(
    points: np.ndarray, vertices: np.ndarray, start: np.ndarray
) -> np.ndarray:
    """Signed distance (m) of every point to every convex polygon's boundary.

    Parameters
    ----------
    points
        ``(P, 2)`` points (m).
    vertices, start
        Packed counter-clockwise convex polygons: ``(sum V_j, 2)`` vertices (m) and
        ``(Q + 1,)`` offsets.

    Returns
    -------
    np.ndarray
        ``(P, Q)``; negative inside a polygon.
    """
    if len(start) < 2:
        return np.zeros((len(points), 0))
    _, _, inside, d2min, _, _ = _polygon_edge_terms(points, vertices, start)
    d = np.sqrt(d2min)
    return np.where(inside, -d, d)


def polygon_nearest(
    points: np.ndarray, vertices: np.ndarray, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest boundary point, outward unit normal and signed distance of every point to
    every convex polygon (see the module docstring for the normal).

    Parameters
    ----------
    points
        ``(P, 2)`` points (m).
    vertices, start
        Packed counter-clockwise convex polygons (see :func:`polygon_signed_distance`).

    Returns
    -------
    (nearest, normal, signed)
        ``(P, Q, 2)`` boundary points (m), ``(P, Q, 2)`` outward unit normals and
        ``(P, Q)`` signed distances (m).
    """
    p, q = len(points), len(start) - 1
    if q < 1:
        return np.zeros((p, 0, 2)), np.zeros((p, 0, 2)), np.zeros((p, 0))
    t, d2, inside, d2min, abx, aby = _polygon_edge_terms(points, vertices, start)
    n_edges = len(vertices)
    first = start[:-1]
    owner = np.repeat(np.arange(q), np.diff(start))
    # first edge of each polygon that attains the minimum distance
    score = np.where(d2 == d2min[:, owner], n_edges - np.arange(n_edges)[None, :], 0)
    edge = n_edges - np.maximum.reduceat(score, first, axis=1)  # (P, Q)
    rows = np.arange(p)[:, None]
    te = t[rows, edge]
    ex, ey = abx[edge], aby[edge]
    qx = vertices[edge, 0] + te * ex
    qy = vertices[edge, 1] + te * ey
    d = np.sqrt(d2min)
    signed = np.where(inside, -d, d)
    elen = np.sqrt(ex * ex + ey * ey)
    # outside: the direction from the nearest point (the same differences as d2);
    # inside or on the boundary: the nearest edge's outward normal
    dx = (points[:, 0, None] - vertices[edge, 0]) - te * ex
    dy = (points[:, 1, None] - vertices[edge, 1]) - te * ey
    use_edge = inside | (d <= BOUNDARY_TOLERANCE)
    safe = np.where(use_edge, 1.0, d)
    nx = np.where(use_edge, ey / elen, dx / safe)
    ny = np.where(use_edge, -ex / elen, dy / safe)
    return np.stack([qx, qy], axis=-1), np.stack([nx, ny], axis=-1), signed


# -- compiled twins --------------------------------------------------------------------
@numba.njit(cache=True)
def point_circle_signed_distance(px: float, py: float, cx: float, cy: float, r: float) -> float:
    """Signed distance ``‖p − c‖ − R`` (m) of ``(px, py)`` to the circle ``(cx, cy), r``
    (negative inside); compiled twin of :func:`circle_signed_distance`."""
    dx = px - cx
    dy = py - cy
    return np.sqrt(dx * dx + dy * dy) - r


@numba.njit(cache=True)
def point_polygon_signed_distance(
    px: float, py: float, vertices: np.ndarray, start: int, stop: int
) -> float:
    """Signed distance (m) of ``(px, py)`` to the convex counter-clockwise polygon
    ``vertices[start:stop]`` (negative inside); compiled twin of
    :func:`polygon_signed_distance` (the distance part of
    :func:`point_polygon_nearest`)."""
    return point_polygon_nearest(px, py, vertices, start, stop)[4]


@numba.njit(cache=True)
def point_polygon_nearest(
    px: float, py: float, vertices: np.ndarray, start: int, stop: int
) -> tuple[float, float, float, float, float]:
    """Nearest boundary point ``(qx, qy)``, outward unit normal ``(nx, ny)`` and signed
    distance of ``(px, py)`` to the polygon ``vertices[start:stop]``; compiled twin of
    :func:`polygon_nearest`."""
    best = np.inf
    inside = True
    qx = qy = ex = ey = bx = by = 0.0
    for e in range(start, stop):
        f = e + 1 if e + 1 < stop else start
        ax = vertices[e, 0]
        ay = vertices[e, 1]
        abx = vertices[f, 0] - ax
        aby = vertices[f, 1] - ay
        apx = px - ax
        apy = py - ay
        if abx * apy - aby * apx < 0.0:
            inside = False
        t = (apx * abx + apy * aby) / (abx * abx + aby * aby)
        t = min(max(t, 0.0), 1.0)
        dx = apx - t * abx
        dy = apy - t * aby
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
            qx = ax + t * abx
            qy = ay + t * aby
            ex = abx
            ey = aby
            bx = dx
            by = dy
    d = np.sqrt(best)
    if inside or d <= BOUNDARY_TOLERANCE:
        elen = np.sqrt(ex * ex + ey * ey)
        return qx, qy, ey / elen, -ex / elen, -d if inside else d
    return qx, qy, bx / d, by / d, d


@numba.njit(cache=True)
def _point_clearance(
    px: float,
    py: float,
    centres: np.ndarray,
    radii: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
) -> float:
    best = np.inf
    for o in range(centres.shape[0]):
        c = point_circle_signed_distance(px, py, centres[o, 0], centres[o, 1], radii[o])
        if c < best:
            best = c
    for j in range(poly_start.shape[0] - 1):
        c = point_polygon_signed_distance(px, py, poly_vertices, poly_start[j], poly_start[j + 1])
        if c < best:
            best = c
    return best


@numba.njit(cache=True)
def clearance_kernel(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
    robot_radius: float,
) -> np.ndarray:
    """``(P,)`` min over all obstacles of the signed edge distance minus
    ``robot_radius`` (m) of every point ``(P, 2)``; inf without obstacles."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = (
            _point_clearance(points[i, 0], points[i, 1], centres, radii, poly_vertices, poly_start)
            - robot_radius
        )
    return out


@numba.njit(cache=True)
def min_clearance_kernel(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
    robot_radius: float,
) -> float:
    """min over points ``(P, 2)`` and obstacles of the signed edge distance minus
    ``robot_radius`` (m); inf when there is no obstacle or no point."""
    best = np.inf
    for i in range(points.shape[0]):
        c = _point_clearance(points[i, 0], points[i, 1], centres, radii, poly_vertices, poly_start)
        if c < best:
            best = c
    return best - robot_radius


@numba.njit(cache=True)
def nearest_points_kernel(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
    index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest boundary point ``(P, L, 2)``, outward normal ``(P, L, 2)`` and signed
    distance ``(P, L)`` of every point ``(P, 2)`` to the obstacles ``index (L,)``
    (circles ``0 … M−1``, then polygons); compiled twin of
    :meth:`Obstacles.nearest_points` on a subset."""
    n_p = points.shape[0]
    n_l = index.shape[0]
    m = centres.shape[0]
    nearest = np.empty((n_p, n_l, 2))
    normal = np.empty((n_p, n_l, 2))
    signed = np.empty((n_p, n_l))
    for i in range(n_p):
        px = points[i, 0]
        py = points[i, 1]
        for a in range(n_l):
            k = index[a]
            if k < m:
                dx = px - centres[k, 0]
                dy = py - centres[k, 1]
                d = np.sqrt(dx * dx + dy * dy)
                ux, uy = (dx / d, dy / d) if d > 0.0 else (1.0, 0.0)
                nearest[i, a, 0] = centres[k, 0] + radii[k] * ux
                nearest[i, a, 1] = centres[k, 1] + radii[k] * uy
                normal[i, a, 0] = ux
                normal[i, a, 1] = uy
                signed[i, a] = d - radii[k]
            else:
                j = k - m
                qx, qy, nx, ny, sd = point_polygon_nearest(
                    px, py, poly_vertices, poly_start[j], poly_start[j + 1]
                )
                nearest[i, a, 0] = qx
                nearest[i, a, 1] = qy
                normal[i, a, 0] = nx
                normal[i, a, 1] = ny
                signed[i, a] = sd
    return nearest, normal, signed


@numba.njit(cache=True)
def near_kernel(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
    radius: float,
) -> np.ndarray:
    """Sorted ``int64`` indices of the obstacles (circles ``0 … M−1``, then polygons)
    whose signed distance to at least one point ``(P, 2)`` is at most ``radius`` (m), by
    checking every pair; compiled twin of :meth:`Obstacles.near` (same distance
    formulas, hence the same set)."""
    m = centres.shape[0]
    n_k = m + poly_start.shape[0] - 1
    hit = np.zeros(n_k, dtype=np.bool_)
    for k in range(n_k):
        for i in range(points.shape[0]):
            if k < m:
                d = point_circle_signed_distance(
                    points[i, 0], points[i, 1], centres[k, 0], centres[k, 1], radii[k]
                )
            else:
                d = point_polygon_signed_distance(
                    points[i, 0], points[i, 1], poly_vertices, poly_start[k - m],
                    poly_start[k - m + 1],
                )  # fmt: skip
            if d <= radius:
                hit[k] = True
                break
    return np.flatnonzero(hit)


@numba.njit(cache=True)
def _pair_polygon_distances(
    points: np.ndarray,
    pi: np.ndarray,
    qj: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
) -> np.ndarray:
    out = np.empty(pi.shape[0])
    for a in range(pi.shape[0]):
        j = qj[a]
        out[a] = point_polygon_signed_distance(
            points[pi[a], 0], points[pi[a], 1], poly_vertices, poly_start[j], poly_start[j + 1]
        )
    return out


@numba.njit(cache=True)
def timed_clearance_kernel(
    points: np.ndarray,
    times: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    velocities: np.ndarray,
) -> np.ndarray:
    """``(P,)`` min over circles moving at constant velocity of the signed distance (m)
    of point ``i`` ``(P, 2)`` to the circles where they are at ``times[i]`` (s after
    the time ``centres (M, 2)`` refer to): :func:`circle_signed_distance` at the moved
    centres ``c + v · times[i]``; inf without circles (compiled twin)."""
    out = np.full(points.shape[0], np.inf)
    for i in range(points.shape[0]):
        for o in range(centres.shape[0]):
            c = point_circle_signed_distance(
                points[i, 0], points[i, 1], centres[o, 0] + velocities[o, 0] * times[i],
                centres[o, 1] + velocities[o, 1] * times[i], radii[o],
            )  # fmt: skip
            if c < out[i]:
                out[i] = c
    return out


@numba.njit(cache=True)
def swept_circles_clearance_kernel(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    velocities: np.ndarray,
    duration: float,
) -> np.ndarray:
    """``(P,)`` min over circles of :func:`swept_circle_signed_distance` (m) of every
    point ``(P, 2)``; inf without circles (compiled twin)."""
    out = np.full(points.shape[0], np.inf)
    for o in range(centres.shape[0]):
        dx = velocities[o, 0] * duration
        dy = velocities[o, 1] * duration
        dd = dx * dx + dy * dy
        for i in range(points.shape[0]):
            ax = points[i, 0] - centres[o, 0]
            ay = points[i, 1] - centres[o, 1]
            t = (ax * dx + ay * dy) / dd if dd > 0.0 else 0.0
            t = min(max(t, 0.0), 1.0)
            c = point_circle_signed_distance(ax, ay, t * dx, t * dy, radii[o])
            if c < out[i]:
                out[i] = c
    return out


@numba.njit(cache=True)
def min_robot_gap_kernel(points: np.ndarray, robot_radius: float) -> float:
    """min over pairs i < j of ``‖p_i − p_j‖ − 2·robot_radius`` (m), the edge-to-edge gap
    of equal round robots; inf for fewer than two points."""
    best = np.inf
    for i in range(points.shape[0]):
        for j in range(i + 1, points.shape[0]):
            dx = points[i, 0] - points[j, 0]
            dy = points[i, 1] - points[j, 1]
            g = np.sqrt(dx * dx + dy * dy) - 2.0 * robot_radius
            if g < best:
                best = g
    return best


# -- validation --------------------------------------------------------------------------
def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


def _turns(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cross and dot products of the incoming and outgoing edge at every vertex of the
    closed polygon ``v (V, 2)``, and the product of the two edge lengths."""
    e_out = v[(np.arange(len(v)) + 1) % len(v)] - v
    e_in = e_out[np.arange(len(v)) - 1]
    cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
    dot = e_in[:, 0] * e_out[:, 0] + e_in[:, 1] * e_out[:, 1]
    return cross, dot, np.sqrt((e_in * e_in).sum(axis=1) * (e_out * e_out).sum(axis=1))


def clean_polygon(name: str, raw: Any) -> np.ndarray:
    """The polygon ``raw`` as a ``(V, 2)`` counter-clockwise convex array (see the module
    docstring for the rules); ValueError naming ``name`` otherwise."""
    try:
        v = np.array(checks.real_array(name, raw, "(V, 2)"))
    except ValueError:
        raise ValueError(f"{name}: expected a list of (x, y) vertices") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"{name}: expected a list of (x, y) vertices, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name}: vertices must be finite")
    if np.abs(v).max(initial=0.0) > checks.MAX_COORDINATE:
        raise ValueError(f"{name}: vertices must lie within ±{checks.MAX_COORDINATE:g} m")
    if len(v) < 3:
        raise ValueError(f"{name}: at least 3 vertices needed, got {len(v)}")
    keep = (v != v[np.arange(len(v)) - 1]).any(axis=1)
    keep[0] |= not keep.any()
    v = v[keep]
    if len(v) >= 3:
        cross, dot, scale = _turns(v)
        v = v[(np.abs(cross) > COLLINEAR_SINE * scale) | (dot <= 0)]
    if len(v) >= 3:
        nxt = v[(np.arange(len(v)) + 1) % len(v)]
        area = 0.5 * float((v[:, 0] * nxt[:, 1] - nxt[:, 0] * v[:, 1]).sum())
        extent = float((v.max(axis=0) - v.min(axis=0)).max())
    if len(v) < 3 or abs(area) <= AREA_TOLERANCE * extent**2:
        raise ValueError(f"{name}: degenerate (fewer than 3 distinct corners or zero area)")
    if area < 0:
        v = v[::-1].copy()
    cross, dot, _ = _turns(v)
    turning = float(np.arctan2(cross, dot).sum())
    if (cross <= 0).any() or abs(turning - 2 * math.pi) > 1e-6:
        raise ValueError(f"{name}: not convex")
    return v


def _parse_circles(circles: Iterable[Any]) -> tuple[np.ndarray, np.ndarray]:
    items = list(circles)
    centres = np.zeros((len(items), 2))
    radii = np.zeros(len(items))
    for i, item in enumerate(items):
        try:
            if len(item) == 2:
                (x, y), r = item
            else:
                x, y, r = item
            centres[i] = float(x), float(y)
            radii[i] = float(r)
        except (TypeError, ValueError):
            raise ValueError(f"circles[{i}]: expected ((x, y), r)") from None
    return centres, radii


def _check_circles(centres: np.ndarray, radii: np.ndarray) -> None:
    bad = ~np.isfinite(centres).all(axis=1) | ~np.isfinite(radii)
    if bad.any():
        raise ValueError(f"circles[{int(np.argmax(bad))}]: centre and radius must be finite")
    bad = radii <= 0
    if bad.any():
        raise ValueError(f"circles[{int(np.argmax(bad))}]: radius must be > 0")
    bad = (np.abs(centres) > checks.MAX_COORDINATE).any(axis=1) | (radii > checks.MAX_COORDINATE)
    if bad.any():
        raise ValueError(
            f"circles[{int(np.argmax(bad))}]: centre and radius must lie within "
            f"±{checks.MAX_COORDINATE:g} m"
        )


def _check_velocities(velocities: Any, m: int) -> np.ndarray:
    if velocities is None:
        return np.zeros((m, 2))
    v = np.array(checks.real_array("circle_velocities", velocities, f"({m}, 2)"))
    if v.shape != (m, 2):
        raise ValueError(f"circle_velocities: shape ({m}, 2) expected, got {v.shape}")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise ValueError(f"circle_velocities[{int(np.argmax(bad))}]: must be finite")
    return v


def _validated(
    centres: np.ndarray, radii: np.ndarray, velocities: Any, polygons: Iterable[Any], time: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray], float]:
    """Checked constructor arguments (ValueError naming the first bad one)."""
    _check_circles(centres, radii)
    v = _check_velocities(velocities, len(radii))
    polys = [clean_polygon(f"polygons[{j}]", p) for j, p in enumerate(polygons)]
    try:
        t = float(time)
    except (TypeError, ValueError):
        t = math.nan
    if not math.isfinite(t):
        raise ValueError("time: must be a finite number")
    return centres, radii, v, polys, t


def _check_points(points: Any, name: str = "points") -> np.ndarray:
    p = checks.real_array(name, points, "(P, 2)")
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name}: shape (P, 2) expected, got {p.shape}")
    return np.ascontiguousarray(p)


# -- the obstacle set ----------------------------------------------------------------------
class Obstacles:
    """An immutable set of circles (static or moving at constant velocity) and static
    convex polygons.

    Parameters
    ----------
    circles
        ``[((x, y), r), ...]`` centres and radii (m), ``r > 0`` (``(x, y, r)`` rows are
        accepted too).
    polygons
        ``[[(x, y), ...], ...]`` convex polygons (m); clockwise lists are reversed,
        repeated and straight-edge vertices dropped (module docstring).
    circle_velocities
        ``(M, 2)`` constant circle velocities (m/s); None: all static.
    time
        Time (s) the circle positions refer to.

    Raises
    ------
    ValueError
        One line naming the argument and index, e.g. ``"polygons[2]: not convex"``.

    Attributes
    ----------
    centres, radii, velocities
        ``(M, 2)`` (m), ``(M,)`` (m), ``(M, 2)`` (m/s; zeros when static), read-only.
    polygons
        Tuple of ``(V_j, 2)`` counter-clockwise vertex arrays (m), read-only.
    poly_vertices, poly_start
        Packed polygons: ``(sum V_j, 2)`` vertices and ``(Q + 1,)`` int64 offsets.
    time
        Time (s) of the circle positions.

    Notes
    -----
    Obstacle ``k`` (the column of :meth:`signed_distances`, an index of :meth:`near`) is
    circle ``k`` for ``k < n_circles``, else polygon ``k − n_circles``.
    """

    __slots__ = (
        "_index",
        "_moving",
        "centres",
        "poly_start",
        "poly_vertices",
        "polygons",
        "radii",
        "time",
        "velocities",
    )

    def __init__(
        self,
        circles: Iterable[Any] | None = (),
        polygons: Iterable[Any] | None = (),
        circle_velocities: Any = None,
        *,
        time: float = 0.0,
    ) -> None:
        centres, radii = _parse_circles(() if circles is None else circles)
        polygons = () if polygons is None else polygons
        self._set(*_validated(centres, radii, circle_velocities, polygons, time))

    @classmethod
    def from_arrays(
        cls,
        centres: np.ndarray,
        radii: np.ndarray,
        velocities: np.ndarray | None = None,
        polygons: Iterable[Any] | None = (),
        time: float = 0.0,
    ) -> Obstacles:
        """Build from circle arrays ``(M, 2)``, ``(M,)`` (m) and optional velocities
        ``(M, 2)`` (m/s) and polygons, with the same checks as the constructor."""
        try:
            c = np.array(centres, dtype=float).reshape(-1, 2)
            r = np.array(radii, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError("centres, radii: arrays of shape (M, 2) and (M,) expected") from None
        if len(c) != len(r):
            raise ValueError(f"radii: {len(c)} expected (one per centre), got {len(r)}")
        obj = cls.__new__(cls)
        obj._set(*_validated(c, r, velocities, () if polygons is None else polygons, time))
        return obj

    @classmethod
    def _trusted(
        cls,
        centres: np.ndarray,
        radii: np.ndarray,
        velocities: np.ndarray,
        polygons: Sequence[np.ndarray],
        time: float,
        packed: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Obstacles:
        """Build from already validated parts (no checks); ``packed``: the polygons'
        ``(poly_vertices, poly_start)`` when already known."""
        obj = cls.__new__(cls)
        obj._set(centres, radii, velocities, polygons, time, packed)
        return obj

    def _set(self, centres, radii, velocities, polygons, time, packed=None) -> None:
        put = object.__setattr__
        put(self, "centres", _readonly(np.asarray(centres, dtype=float).reshape(-1, 2)))
        put(self, "radii", _readonly(np.asarray(radii, dtype=float).ravel()))
        put(self, "velocities", _readonly(np.asarray(velocities, dtype=float).reshape(-1, 2)))
        put(self, "_moving", bool(np.any(self.velocities != 0.0)))
        if packed is None:  # pack, and make the polygons read-only views of the pack
            polys = [np.asarray(p, dtype=float) for p in polygons]
            start = np.zeros(len(polys) + 1, dtype=np.int64)
            start[1:] = np.cumsum([len(p) for p in polys])
            verts = _readonly(np.concatenate(polys) if polys else np.zeros((0, 2)))
            polys = tuple(verts[a:b] for a, b in pairwise(start.tolist()))
        else:  # the read-only polygons of another Obstacles
            polys, (verts, start) = tuple(polygons), packed
        put(self, "polygons", polys)
        put(self, "poly_vertices", _readonly(verts))
        put(self, "poly_start", _readonly(start))
        put(self, "time", float(time))
        put(self, "_index", None)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Obstacles is immutable: cannot set {name!r}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"Obstacles is immutable: cannot delete {name!r}")

    def __reduce__(self):
        return (
            Obstacles._trusted,
            (
                np.array(self.centres),
                np.array(self.radii),
                np.array(self.velocities),
                [np.array(p) for p in self.polygons],
                self.time,
            ),
        )

    # -- sizes -------------------------------------------------------------------------
    @property
    def n_circles(self) -> int:
        """Number of circles M."""
        return len(self.radii)

    @property
    def n_polygons(self) -> int:
        """Number of polygons Q."""
        return len(self.polygons)

    @property
    def is_static(self) -> bool:
        """True when no circle moves."""
        return not self._moving

    @property
    def is_empty(self) -> bool:
        """True when there is no obstacle."""
        return len(self) == 0

    def __len__(self) -> int:
        return self.n_circles + self.n_polygons

    def __repr__(self) -> str:
        moving = int(np.any(self.velocities != 0.0, axis=1).sum())
        text = f"Obstacles({self.n_circles} circles ({moving} moving), {self.n_polygons} polygons, t={self.time:g} s"
        if not self.is_empty:
            lo, hi = self.bounding_box()
            text += f", box [{lo[0]:.4g}, {hi[0]:.4g}] x [{lo[1]:.4g}, {hi[1]:.4g}] m"
        return text + ")"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Obstacles):
            return NotImplemented
        return (
            self.time == other.time
            and np.array_equal(self.centres, other.centres)
            and np.array_equal(self.radii, other.radii)
            and np.array_equal(self.velocities, other.velocities)
            and np.array_equal(self.poly_start, other.poly_start)
            and np.array_equal(self.poly_vertices, other.poly_vertices)
        )

    __hash__ = None  # type: ignore[assignment]

    # -- derived sets --------------------------------------------------------------------
    def at(self, t: float) -> Obstacles:
        """The obstacles at time ``t`` (s): circle centres moved by
        ``velocity · (t − self.time)``, velocities and polygons kept, ``time = t``."""
        t = checks.time("t", t)
        centres = self.centres
        if not self.is_static:
            centres = self.centres + self.velocities * (t - self.time)
        moved = Obstacles._trusted(
            centres, self.radii, self.velocities, self.polygons, t,
            (self.poly_vertices, self.poly_start),
        )  # fmt: skip
        object.__setattr__(moved, "_index", self._index)  # the static part is the same
        return moved

    def static(self) -> Obstacles:
        """Only the static obstacles (non-moving circles and every polygon)."""
        keep = ~np.any(self.velocities != 0.0, axis=1)
        if keep.all():
            return self
        return Obstacles._trusted(
            self.centres[keep], self.radii[keep], self.velocities[keep], self.polygons,
            self.time, (self.poly_vertices, self.poly_start),
        )  # fmt: skip

    def moving(self) -> Obstacles:
        """Only the moving circles."""
        keep = np.any(self.velocities != 0.0, axis=1)
        return Obstacles._trusted(
            self.centres[keep], self.radii[keep], self.velocities[keep], (), self.time
        )

    def subset(self, indices: Any) -> Obstacles:
        """The obstacles ``indices`` (obstacle numbering of the class notes, in that
        numbering's order)."""
        idx = np.unique(np.asarray(indices, dtype=np.int64).ravel())
        if len(idx) and (idx[0] < 0 or idx[-1] >= len(self)):
            raise ValueError(f"indices: must lie in [0, {len(self)})")
        m = self.n_circles
        ci, pj = idx[idx < m], idx[idx >= m] - m
        return Obstacles._trusted(
            self.centres[ci], self.radii[ci], self.velocities[ci],
            [self.polygons[j] for j in pj], self.time,
        )  # fmt: skip

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` ``(2,)`` corners (m) of the box around every obstacle at
        ``self.time``; ``(+inf, −inf)`` per axis when empty."""
        lo = np.full(2, np.inf)
        hi = np.full(2, -np.inf)
        if self.n_circles:
            lo = np.minimum(lo, (self.centres - self.radii[:, None]).min(axis=0))
            hi = np.maximum(hi, (self.centres + self.radii[:, None]).max(axis=0))
        if self.n_polygons:
            lo = np.minimum(lo, self.poly_vertices.min(axis=0))
            hi = np.maximum(hi, self.poly_vertices.max(axis=0))
        return lo, hi

    # -- distances -----------------------------------------------------------------------
    def clearance(self, points: Any, robot_radius: float = 0.0) -> np.ndarray:
        """``(P,)`` min over all obstacles of the signed edge distance of every point
        ``(P, 2)`` minus ``robot_radius`` (m): negative inside (or within
        ``robot_radius`` of) an obstacle, +inf when there is none.

        From :data:`TREE_MIN_OBSTACLES` obstacles on, only the obstacles that can be the
        nearest are evaluated (KD-trees of the static circles and the polygons' bounding
        circles; moving circles all); the result is the same minimum."""
        p = _check_points(points)
        if len(self) < TREE_MIN_OBSTACLES or len(p) == 0:
            return clearance_kernel(
                p,
                self.centres,
                self.radii,
                self.poly_vertices,
                self.poly_start,
                float(robot_radius),
            )
        out = np.empty(len(p))
        for rows in self._rows(len(p), TREE_CHUNK_WIDTH):
            out[rows] = self._tree_clearance(p[rows])
        return out - float(robot_radius)

    def min_clearance(self, points: Any, robot_radius: float = 0.0) -> float:
        """``min`` of :meth:`clearance` (m); +inf without obstacles or points."""
        p = _check_points(points)
        if len(self) < TREE_MIN_OBSTACLES or len(p) == 0:
            return float(
                min_clearance_kernel(
                    p,
                    self.centres,
                    self.radii,
                    self.poly_vertices,
                    self.poly_start,
                    float(robot_radius),
                )
            )
        return float(self.clearance(p, robot_radius).min())

    def _spatial_index(self) -> _StaticIndex:
        if self._index is None:
            object.__setattr__(self, "_index", _StaticIndex(self))
        return self._index

    def _tree_clearance(self, p: np.ndarray) -> np.ndarray:
        """Exact ``min`` signed edge distance of points ``(P, 2)`` over all obstacles,
        evaluating only the candidates that can attain it."""
        ix = self._spatial_index()
        no_poly = (np.zeros((0, 2)), np.zeros(1, dtype=np.int64))
        best = np.full(len(p), np.inf)
        if len(ix.moving_ids):
            mov = ix.moving_ids
            best = clearance_kernel(p, self.centres[mov], self.radii[mov], *no_poly, 0.0)
        rows = np.arange(len(p))
        if ix.circle_tree is not None:  # upper bound from the circle with the nearest centre
            _, j = ix.circle_tree.query(p)
            np.minimum(best, _pair_circle_distances(p, rows, ix.static_ids[j], self), out=best)
        if ix.poly_tree is not None:  # ... and from the polygon with the nearest bound centre
            _, j = ix.poly_tree.query(p)
            d = _pair_polygon_distances(p, rows, j, self.poly_vertices, self.poly_start)
            np.minimum(best, d, out=best)
        # a circle or polygon can only beat ``best`` if its centre (bound centre) is
        # within best + its radius (bound radius)
        if ix.circle_tree is not None:
            pi, cj = _ball_pairs(ix.circle_tree, p, _reach(best, ix.circle_rmax))
            if len(pi):
                d = _pair_circle_distances(p, pi, ix.static_ids[cj], self)
                np.minimum.at(best, pi, d)
        if ix.poly_tree is not None:
            pi, qj = _ball_pairs(ix.poly_tree, p, _reach(best, ix.poly_rmax))
            if len(pi):
                d = _pair_polygon_distances(p, pi, qj, self.poly_vertices, self.poly_start)
                np.minimum.at(best, pi, d)
        return best

    @staticmethod
    def _rows(n_points: int, width: int) -> Iterable[slice]:
        """Row slices of at most about :data:`CHUNK_ELEMENTS` / ``width`` points."""
        step = max(1, CHUNK_ELEMENTS // max(width, 1))
        return (slice(i, i + step) for i in range(0, n_points, step))

    def _poly_groups(self) -> list[tuple[int, int]]:
        """Consecutive polygon ranges ``[j0, j1)`` of at most about
        :data:`CHUNK_ELEMENTS` vertices each."""
        groups, j0 = [], 0
        start = self.poly_start
        q = self.n_polygons
        while j0 < q:
            j1 = int(np.searchsorted(start, start[j0] + CHUNK_ELEMENTS, side="right")) - 1
            j1 = min(max(j1, j0 + 1), q)
            groups.append((j0, j1))
            j0 = j1
        return groups

    def _circle_groups(self) -> list[tuple[int, int]]:
        m = self.n_circles
        return [(a, min(a + CHUNK_ELEMENTS, m)) for a in range(0, m, CHUNK_ELEMENTS)]

    def signed_distances(self, points: Any) -> np.ndarray:
        """``(P, K)`` signed edge distance (m) of every point ``(P, 2)`` to every
        obstacle (circles first, then polygons; negative inside)."""
        p = _check_points(points)
        m = self.n_circles
        out = np.empty((len(p), len(self)))
        for a, b in self._circle_groups():
            for rows in self._rows(len(p), b - a):
                out[rows, a:b] = circle_signed_distance(
                    p[rows, None], self.centres[None, a:b], self.radii[None, a:b]
                )
        for j0, j1 in self._poly_groups():
            verts, start = self._packed(j0, j1)
            for rows in self._rows(len(p), len(verts)):
                out[rows, m + j0 : m + j1] = polygon_signed_distance(p[rows], verts, start)
        return out

    def nearest_points(
        self, points: Any, index: Any = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest boundary point, outward unit normal and signed distance of every point
        ``(P, 2)`` to every obstacle, or to the obstacles ``index``.

        Parameters
        ----------
        points
            ``(P, 2)`` points (m).
        index
            Optional ``(L,)`` obstacle indices (e.g. from :meth:`near`): only these
            columns, in this order, computed by the compiled
            :func:`nearest_points_kernel` (the per-step path of the controllers).
            None: every obstacle, by the chunked numpy references.

        Returns
        -------
        (nearest, normal, signed)
            ``(P, K, 2)`` boundary points (m), ``(P, K, 2)`` outward unit normals (the
            gradient of the signed distance; for a point inside a polygon the normal of
            its nearest edge) and ``(P, K)`` signed distances (m); ``L`` columns with
            ``index``.
        """
        p = _check_points(points)
        if index is not None:
            idx = np.ascontiguousarray(index, dtype=np.int64).ravel()
            if len(idx) and (idx.min() < 0 or idx.max() >= len(self)):
                raise ValueError(f"index: obstacle indices must lie in [0, {len(self)})")
            return nearest_points_kernel(
                p, self.centres, self.radii, self.poly_vertices, self.poly_start, idx
            )
        m = self.n_circles
        n, k = len(p), len(self)
        nearest, normal, signed = np.empty((n, k, 2)), np.empty((n, k, 2)), np.empty((n, k))
        for a, b in self._circle_groups():
            for rows in self._rows(n, b - a):
                q, u, d = circle_nearest(
                    p[rows, None], self.centres[None, a:b], self.radii[None, a:b]
                )
                nearest[rows, a:b], normal[rows, a:b], signed[rows, a:b] = q, u, d
        for j0, j1 in self._poly_groups():
            verts, start = self._packed(j0, j1)
            cols = slice(m + j0, m + j1)
            for rows in self._rows(n, len(verts)):
                q, u, d = polygon_nearest(p[rows], verts, start)
                nearest[rows, cols], normal[rows, cols], signed[rows, cols] = q, u, d
        return nearest, normal, signed

    def _packed(self, j0: int, j1: int) -> tuple[np.ndarray, np.ndarray]:
        s = self.poly_start
        return self.poly_vertices[s[j0] : s[j1]], s[j0 : j1 + 1] - s[j0]

    def near(self, points: Any, radius: float) -> np.ndarray:
        """Sorted ``int64`` indices (obstacle numbering of the class notes) of the
        obstacles whose edge is within ``radius`` (m, ≥ 0) of at least one point
        ``(P, 2)`` (an obstacle containing a point is included).

        Static circles and polygons are looked up in KD-trees (of the centres and of the
        polygons' bounding circles; built once and shared with :meth:`at`), moving
        circles are checked directly; for few points and obstacles
        (:data:`NEAR_DIRECT_PAIRS`) every obstacle is checked directly
        (:func:`near_kernel`), with the same result."""
        p = _check_points(points)
        radius = float(radius)
        if not radius >= 0.0:
            raise ValueError(f"radius: must be >= 0, got {radius}")
        if len(p) == 0 or self.is_empty:
            return np.zeros(0, dtype=np.int64)
        work = len(p) * (self.n_circles + NEAR_VERTEX_WEIGHT * len(self.poly_vertices))
        if work <= NEAR_DIRECT_PAIRS + NEAR_DIRECT_PER_POINT * len(p):
            return near_kernel(
                p, self.centres, self.radii, self.poly_vertices, self.poly_start, radius
            )
        ix = self._spatial_index()
        found = [np.zeros(0, dtype=np.int64)]
        if len(ix.moving_ids):
            mov = ix.moving_ids
            hit = np.zeros(len(mov), dtype=bool)
            for rows in self._rows(len(p), len(mov)):
                d = circle_signed_distance(
                    p[rows, None], self.centres[None, mov], self.radii[None, mov]
                )
                hit |= (d <= radius).any(axis=0)
            found.append(mov[hit])
        if ix.circle_tree is not None:
            pi, cj = _ball_pairs(ix.circle_tree, p, _reach(radius, ix.circle_rmax))
            if len(pi):
                ids = ix.static_ids[cj]
                ok = _pair_circle_distances(p, pi, ids, self) <= radius
                found.append(ids[ok])
        if ix.poly_tree is not None:
            pi, qj = _ball_pairs(ix.poly_tree, p, _reach(radius, ix.poly_rmax))
            if len(pi):
                d = _pair_polygon_distances(p, pi, qj, self.poly_vertices, self.poly_start)
                found.append(qj[d <= radius] + self.n_circles)
        return np.unique(np.concatenate(found)).astype(np.int64)


class _StaticIndex:
    """KD-trees of an obstacle set's static part: the static circles' centres and the
    polygons' bounding circles (box middles); the moving circles' indices."""

    def __init__(self, obs: Obstacles) -> None:
        from scipy.spatial import cKDTree  # import cost paid only by large obstacle sets

        moving = np.any(obs.velocities != 0.0, axis=1)
        self.moving_ids = np.flatnonzero(moving)
        self.static_ids = np.flatnonzero(~moving)
        self.circle_tree = None
        self.circle_rmax = 0.0
        if len(self.static_ids):
            self.circle_tree = cKDTree(obs.centres[self.static_ids])
            self.circle_rmax = float(obs.radii[self.static_ids].max())
        self.poly_tree = None
        self.poly_rmax = 0.0
        if obs.n_polygons:
            first = obs.poly_start[:-1]
            lo = np.minimum.reduceat(obs.poly_vertices, first, axis=0)
            hi = np.maximum.reduceat(obs.poly_vertices, first, axis=0)
            centre = 0.5 * (lo + hi)
            owner = np.repeat(np.arange(obs.n_polygons), np.diff(obs.poly_start))
            dist = np.hypot(*(obs.poly_vertices - centre[owner]).T)
            self.poly_tree = cKDTree(centre)
            self.poly_rmax = float(dist.max())


def _reach(distance: np.ndarray | float, rmax: float) -> np.ndarray | float:
    """Search radius (m) around a point that holds every centre of an obstacle of radius
    at most ``rmax`` whose edge is within ``distance``, with a rounding allowance."""
    r = np.maximum(np.asarray(distance, dtype=float) + rmax, 0.0)
    return r + 1e-9 * (1.0 + r)


def _pair_circle_distances(
    points: np.ndarray, pi: np.ndarray, cj: np.ndarray, obs: Obstacles
) -> np.ndarray:
    """Signed distance (m) of ``points[pi]`` to circles ``cj`` (the same formula as
    :func:`circle_signed_distance`)."""
    return circle_signed_distance(points[pi], obs.centres[cj], obs.radii[cj])


def _ball_pairs(tree: cKDTree, points: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """``(point index, tree index)`` pairs within distance ``r`` (m)."""
    hits = tree.query_ball_point(points, r)
    counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
    if counts.sum() == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    pi = np.repeat(np.arange(len(points), dtype=np.int64), counts)
    tj = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits if len(h)])
    return pi, tj


def check_obstacles(obstacles: Any, name: str = "obstacles") -> Obstacles:
    """``obstacles`` if it is an :class:`Obstacles`, else a ``ValueError`` naming ``name``."""
    if not isinstance(obstacles, Obstacles):
        raise ValueError(
            f"{name}: expected a formation_opt.Obstacles, got {type(obstacles).__name__}"
        )
    return obstacles
