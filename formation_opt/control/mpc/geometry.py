"""Geometry of the optimised controller: how far the targets can reach, and the
largest scales at which the formation fits along its path.

Shapes follow the package convention: positions ``(N, 2)`` in metres. Distances to
obstacles come from :mod:`formation_opt.geometry.obstacles` (one routine per obstacle kind).
"""

from __future__ import annotations

import numpy as np

from formation_opt.geometry.obstacles import clearance_kernel


def reach(offsets: np.ndarray, s_max: float, tube: float, need: float) -> float:
    """Farthest any target can be from the path point it is placed about (m), plus the
    clearance required: obstacles farther than this from every preview point cannot
    matter within the horizon."""
    return s_max * float(np.linalg.norm(offsets, axis=1).max()) + np.sqrt(2.0) * tube + need


def scale_profile(
    points: np.ndarray,
    tangents: np.ndarray,
    offsets: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    poly_vertices: np.ndarray,
    poly_start: np.ndarray,
    need: float,
    s_min: float,
    s_max: float,
    nonuniform: bool,
    n_grid: int = 41,
) -> np.ndarray:
    """Largest scales ``(K, n_scale)`` at which the formation, placed at each path point
    ``(K, 2)`` heading along its unit tangent ``(K, 2)`` without shift, keeps ``need``
    (m) from every obstacle edge (``s_min`` where none does): circles ``(M, 2)``,
    ``(M,)`` and packed convex polygons ``poly_vertices``, ``poly_start`` (m).

    Uniform: one scale s. Non-uniform: the largest s_perp with s_par = s_max, then the
    largest s_par with that s_perp. Searched on ``n_grid`` values in [s_min, s_max].
    """
    k = len(points)
    grid = np.linspace(s_max, s_min, n_grid)
    if len(radii) == 0 and len(poly_start) < 2:
        return np.full((k, 2 if nonuniform else 1), s_max)
    c, s = tangents[:, 0], tangents[:, 1]

    def fits(a: float, b: np.ndarray | float) -> np.ndarray:
        b = np.broadcast_to(np.asarray(b, dtype=float), (k,))
        x = offsets[None, :, 0] * a
        y = offsets[None, :, 1] * b[:, None]
        px = points[:, 0, None] + c[:, None] * x - s[:, None] * y
        py = points[:, 1, None] + s[:, None] * x + c[:, None] * y
        pts = np.column_stack([px.ravel(), py.ravel()])
        clear = clearance_kernel(pts, centres, radii, poly_vertices, poly_start, 0.0)
        return clear.reshape(px.shape).min(axis=1) >= need

    def largest(fun) -> np.ndarray:
        best = np.full(k, s_min)
        found = np.zeros(k, dtype=bool)
        for g in grid:
            ok = fun(g) & ~found
            best[ok] = g
            found |= ok
            if found.all():
                break
        return best

    if not nonuniform:
        return largest(lambda g: fits(g, g))[:, None]
    b = largest(lambda g: fits(s_max, g))
    a = largest(lambda g: fits(g, b))
    return np.column_stack([a, b])


def window_min(arc: np.ndarray, values: np.ndarray, back: float, front: float) -> np.ndarray:
    """``min`` of ``values (K, ...)`` over the path points whose arc length lies in
    ``[arc_k − back, arc_k + front]`` (m), for every k."""
    lo = np.searchsorted(arc, arc - back, side="left")
    hi = np.searchsorted(arc, arc + front, side="right")
    out = np.empty_like(values)
    for j in range(len(arc)):
        out[j] = values[lo[j] : hi[j]].min(axis=0)
    return out


def scale_reference(
    points: np.ndarray,
    arc: np.ndarray,
    tangents: np.ndarray,
    offsets: np.ndarray,
    static: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    need: float,
    s_min: float,
    s_max: float,
    nonuniform: bool,
) -> np.ndarray:
    """The QP cost's scale reference ``(K, n_scale)`` along the path (points ``(K, 2)``
    (m) at arc lengths ``arc (K,)`` (m), unit ``tangents (K, 2)``): the largest scales
    at which the formation keeps ``need + 0.01`` m from the static obstacles (circles'
    centres and radii, packed polygons' vertices and starts) at each path point
    (:func:`scale_profile`, never above the nominal shape s = 1), minimised over the
    stretch of path the formation covers (its length at ``s_max`` behind and ahead of
    the centre, plus 1 m). The formation does not grow into every notch of a wall while
    part of it is still in a passage: a uniformly scaled formation that grows there
    cannot shrink again without pushing its rear robots forward into the next
    obstacle."""
    nominal = min(s_max, max(1.0, s_min))
    fit = scale_profile(points, tangents, offsets, *static, need + 1e-2, s_min, nominal,
                        nonuniform)  # fmt: skip
    ext = s_max * offsets[:, 0]
    return window_min(
        arc, fit, back=float(max(-ext.min(), 0.0)) + 1.0, front=float(max(ext.max(), 0.0)) + 1.0
    )
