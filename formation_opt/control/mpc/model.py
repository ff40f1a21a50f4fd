"""The controller's model: where the targets are, and their derivatives.

One horizon step k has the decision variables ``z_k = (θ_k, a_k, b_k, α_k, β_k)``:
rotation (rad), scale along / across the formation's own x axis (uniform: a = b = s),
and the centroid shift (m) along the path tangent t_k and its normal n_k. Robot i's
target is

.. math::

    x_{k,i} = P_k + α_k t_k + β_k n_k + R(θ_k)\\,\\mathrm{diag}(a_k, b_k)\\, r_i .

A circle obstacle (centre c, radius R) becomes the half-plane tangent at the point of
the (inflated) circle nearest to the linearisation point x̄ (unit normal
``ν = (x̄ − c)/‖x̄ − c‖``): ``ν·(x − c) ≥ R + robot_radius + margin``. The half-plane lies
outside the circle, so a point satisfying it is collision-free (convex inner
approximation). Linearised in z about z̄ the row is
``ν·J Δz ≥ R + need − ‖x̄ − c‖``. A moving circle (constant velocity v) enters step k
at its predicted centre ``c + v τ_k``, τ_k the step's time ahead of the time c refers
to.

A convex polygon becomes the separating half-plane at its point q nearest to x̄, with
the outward unit normal ν there (:func:`~formation_opt.geometry.obstacles.point_polygon_nearest`:
``(x̄ − q)/‖x̄ − q‖`` outside, the nearest edge's normal inside):
``ν·(x − q) ≥ need``. The whole polygon lies in ``ν·(y − q) ≤ 0``, so again a point
satisfying the row keeps ``need`` from the polygon. Linearised:
``ν·J Δz ≥ need − d(x̄)``, d the signed distance (``ν·(x̄ − q) = d``).

Each robot and step gets rows for its ``slots`` nearest candidates of either kind, by
signed distance.

Two models evaluate these rows (``affine.model``, :func:`~formation_opt.control.mpc.row_models.row_model`):
``"compiled"`` (the default), the numba kernel :func:`clearance_rows`, and
``"casadi"``, :class:`~formation_opt.control.mpc.casadi_model.CasadiRows`, the same
formulas as CasADi ``Function`` s (symbolics and automatic derivatives), where the model
is changed symbolically. Both give the same rows to rounding (tested at every step of
a run); the compiled kernel is the faster (``benchmarks/bench_api.py`` prints both).
CasADi is imported only when its model is selected.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from formation_opt.core.affine import affine_image_kernel
from formation_opt.geometry.obstacles import (
    clearance_kernel,
    point_circle_signed_distance,
    point_polygon_nearest,
    point_polygon_signed_distance,
)

#: Added under the square root of a distance so its derivative stays finite (m²).
_DIST_EPS = 1e-12

#: What a row model returns: gradients, values, valid and moving slots (see
#: :func:`clearance_rows`).
RowArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
#: A row model: called with the arguments of :func:`clearance_rows`.
RowModel = Callable[..., RowArrays]


@numba.njit(cache=True)
def clearance_rows(lin: np.ndarray, preview: np.ndarray, tangents: np.ndarray,
                   offsets: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                   velocities: np.ndarray, ahead: np.ndarray, poly_vertices: np.ndarray,
                   poly_start: np.ndarray, poly_ids: np.ndarray,
                   slots: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Linearised clearance rows of every robot against its ``slots`` nearest obstacles
    (circles and convex polygons, by signed distance; see the module docstring).

    Parameters
    ----------
    lin
        ``(H, 5)`` linearisation point z̄ per step.
    preview, tangents
        ``(H, 2)`` path point P_k (m) and unit tangent t_k per step.
    offsets
        ``(N, 2)`` nominal offsets r_i (m).
    centres, radii, velocities
        Candidate circles: ``(M, 2)`` centres at the reference time (m), ``(M,)`` radii
        (m) and ``(M, 2)`` constant velocities (m/s; zero for a static circle).
    ahead
        ``(H,)`` time of every step after the reference time (s): circle ``o`` is at
        ``centres[o] + velocities[o] · ahead[k]`` at step k.
    poly_vertices, poly_start
        Packed convex counter-clockwise polygons (as in
        :class:`~formation_opt.geometry.obstacles.Obstacles`).
    poly_ids
        ``(Q,)`` int64 indices of the candidate polygons in the pack.
    slots
        Rows per robot and step.

    Returns
    -------
    grad, slack, valid, moving
        ``(H, N, slots, 5)`` ν·∂x/∂z, ``(H, N, slots)`` the row's value at z̄ (m: ‖x̄ − c‖
        − R for a circle, ν·(x̄ − q) = the signed distance for a polygon), whether the
        slot holds an obstacle (fewer than ``slots`` candidates leave empty slots) and
        whether it holds a moving circle.
    """
    h, n, m = lin.shape[0], offsets.shape[0], radii.shape[0]
    nq = poly_ids.shape[0]
    total = m + nq
    grad = np.zeros((h, n, slots, 5))
    slack = np.zeros((h, n, slots))
    valid = np.zeros((h, n, slots), dtype=np.bool_)
    moving = np.zeros((h, n, slots), dtype=np.bool_)
    dist = np.empty(total)
    taken = np.zeros(total, dtype=np.bool_)
    pnx = np.empty(nq)
    pny = np.empty(nq)
    cx = np.empty(m)
    cy = np.empty(m)
    for k in range(h):
        th, a, b, al, be = lin[k, 0], lin[k, 1], lin[k, 2], lin[k, 3], lin[k, 4]
        c, s = math.cos(th), math.sin(th)
        tx, ty = tangents[k, 0], tangents[k, 1]
        bx = preview[k, 0] + al * tx - be * ty
        by = preview[k, 1] + al * ty + be * tx
        for o in range(m):  # the circles where they are at step k
            cx[o] = centres[o, 0] + velocities[o, 0] * ahead[k]
            cy[o] = centres[o, 1] + velocities[o, 1] * ahead[k]
        for i in range(n):
            rx, ry = offsets[i, 0], offsets[i, 1]
            vx, vy = a * rx, b * ry
            x = bx + c * vx - s * vy
            y = by + s * vx + c * vy
            # columns of ∂x/∂z: θ, a, b, α, β
            jx0, jy0 = -s * vx - c * vy, c * vx - s * vy
            jx1, jy1 = c * rx, s * rx
            jx2, jy2 = -s * ry, c * ry
            for o in range(m):
                dist[o] = point_circle_signed_distance(x, y, cx[o], cy[o], radii[o])
                taken[o] = False
            for j in range(nq):
                p = poly_ids[j]
                _, _, nx, ny, sd = point_polygon_nearest(
                    x, y, poly_vertices, poly_start[p], poly_start[p + 1]
                )
                pnx[j], pny[j], dist[m + j] = nx, ny, sd
                taken[m + j] = False
            for q in range(min(slots, total)):
                best = -1
                for o in range(total):
                    if not taken[o] and (best < 0 or dist[o] < dist[best]):
                        best = o
                taken[best] = True
                if best < m:  # tangent half-plane of the circle
                    dx, dy = x - cx[best], y - cy[best]
                    nd = math.sqrt(dx * dx + dy * dy + _DIST_EPS)
                    nx, ny = dx / nd, dy / nd
                    value = nd - radii[best]
                    moving[k, i, q] = velocities[best, 0] != 0.0 or velocities[best, 1] != 0.0
                else:  # separating half-plane at the polygon's nearest point
                    nx, ny = pnx[best - m], pny[best - m]
                    value = dist[best]
                grad[k, i, q, 0] = nx * jx0 + ny * jy0
                grad[k, i, q, 1] = nx * jx1 + ny * jy1
                grad[k, i, q, 2] = nx * jx2 + ny * jy2
                grad[k, i, q, 3] = nx * tx + ny * ty
                grad[k, i, q, 4] = -nx * ty + ny * tx
                slack[k, i, q] = value
                valid[k, i, q] = True
    return grad, slack, valid, moving


@numba.njit(cache=True)
def candidate_contacts(points: np.ndarray, circles: np.ndarray, radii: np.ndarray,
                       poly_vertices: np.ndarray, poly_start: np.ndarray,
                       poly_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Signed distances and polygon contacts of every point ``(K, 2)`` (m) to its
    candidates: the circles ``circles (K, M, 2)`` (centres where they are for that
    point, m), ``radii (M,)`` (m), and the polygons ``poly_ids (Q,)`` of the pack.

    Returns
    -------
    dist, contact
        ``(K, M + Q)`` signed distances (m; circles first, the distances
        :func:`clearance_rows` ranks its candidates by) and ``(K, Q, 4)`` each
        polygon's nearest boundary point q (m) and outward unit normal ν there
        (:func:`~formation_opt.geometry.obstacles.point_polygon_nearest`).
    """
    k_pts, m, nq = points.shape[0], radii.shape[0], poly_ids.shape[0]
    dist = np.empty((k_pts, m + nq))
    contact = np.empty((k_pts, nq, 4))
    for r in range(k_pts):
        x, y = points[r, 0], points[r, 1]
        for o in range(m):
            dist[r, o] = point_circle_signed_distance(x, y, circles[r, o, 0], circles[r, o, 1],
                                                      radii[o])  # fmt: skip
        for j in range(nq):
            p = poly_ids[j]
            qx, qy, nx, ny, sd = point_polygon_nearest(
                x, y, poly_vertices, poly_start[p], poly_start[p + 1]
            )
            contact[r, j, 0], contact[r, j, 1], contact[r, j, 2], contact[r, j, 3] = qx, qy, nx, ny
            dist[r, m + j] = sd
    return dist, contact


@numba.njit(cache=True)
def clearance_coefficients(a: np.ndarray, grad: np.ndarray, slack: np.ndarray,
                           valid: np.ndarray, moving: np.ndarray, nvk: int, need: float,
                           err0: np.ndarray, short: bool, hard_moving: bool, clear_off: int,
                           mirror_off: int, soft_off: int) -> np.ndarray:  # fmt: skip
    """Write the clearance rows of one QP step into A's COO values ``a`` (in place) and
    return their lower bounds ``(H·N·slots,)`` (m).

    ``grad, slack, valid, moving`` are the rows of :func:`clearance_rows` (``(H, N,
    slots, ·)``); ``nvk`` = 4 sums the a and b columns (uniform scaling). A row is
    active if its slot is valid (and, with ``short``, only at step 0): coefficients
    ν·J, lower bound ``need − value``; an inactive row has zero coefficients and bound
    −inf. Step 0's rows are written twice (at ``clear_off`` and ``mirror_off``), with
    ``∓ err0[i]`` (m/rad) added to the θ coefficient of robot i's rows. The slack
    coefficients from ``soft_off`` on are 1 (0 with ``short``; 0 in the rows against
    moving circles with ``hard_moving``).
    """
    h, n, sl = slack.shape
    m = n * sl
    low = np.empty(h * m)
    fill = 0.0 if short else 1.0
    for p in range(soft_off, a.shape[0]):
        a[p] = fill
    for k in range(h):
        for i in range(n):
            for q in range(sl):
                r = (k * n + i) * sl + q
                ok = valid[k, i, q] and not (short and k > 0)
                g = grad[k, i, q]
                base = clear_off + r * nvk
                if ok:
                    low[r] = need - slack[k, i, q]
                    a[base] = g[0]
                    if nvk == 4:
                        a[base + 1] = g[1] + g[2]
                    else:
                        a[base + 1] = g[1]
                        a[base + 2] = g[2]
                    a[base + nvk - 2] = g[3]
                    a[base + nvk - 1] = g[4]
                else:
                    low[r] = -np.inf
                    for v in range(nvk):
                        a[base + v] = 0.0
                if k == 0:
                    c0 = err0[i] if ok else 0.0
                    mirror = mirror_off + r * nvk
                    for v in range(nvk):
                        a[mirror + v] = a[base + v]
                    a[mirror] += c0
                    a[base] -= c0
                elif hard_moving and not short and moving[k, i, q]:
                    a[soft_off + r - m] = 0.0
    return low


@numba.njit(cache=True)
def row_violation(a_csc: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                  dz: np.ndarray, lo: np.ndarray, up: np.ndarray) -> float:  # fmt: skip
    """Largest violation of ``lo ≤ A dz ≤ up`` (units of the rows; 0 if none), A in CSC
    form ``(a_csc, indices, indptr)``; infinite bounds never count."""
    ax = np.zeros(lo.shape[0])
    for j in range(dz.shape[0]):
        v = dz[j]
        for p in range(indptr[j], indptr[j + 1]):
            ax[indices[p]] += a_csc[p] * v
    worst = 0.0
    for r in range(lo.shape[0]):
        if lo[r] - ax[r] > worst:
            worst = lo[r] - ax[r]
        if ax[r] - up[r] > worst:
            worst = ax[r] - up[r]
    return worst


@numba.njit(cache=True)
def interp_scalar(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """``np.interp(x, xp, fp)`` for one value ``x`` (increasing ``xp``): the same
    arithmetic (NumPy's branches and slope formula), without its array allocations."""
    n = xp.shape[0]
    if np.isnan(x):
        return x
    if n == 1 or x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] <= x < xp[j + 1]
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if np.isnan(out):  # NaN in one direction: try the other
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@numba.njit(cache=True)
def path_preview(arc: np.ndarray, path: np.ndarray, sig: np.ndarray, tan_d: float,
                 theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Points ``(H, 2)`` (m), unit tangents ``(H, 2)`` and unwrapped headings ``(H,)``
    (rad) of the path ``(arc (K,), path (K, 2))`` at arc lengths ``sig (H,)``.

    Points are clipped to the path; tangents are central differences over ``±tan_d``
    (shifted to stay inside the path; ``theta``'s direction where the path has no
    length); headings are unwrapped starting near ``theta``. Same values as the
    controller's ``point`` / ``tangent`` (``np.interp``).
    """
    h = sig.shape[0]
    length = arc[-1]
    px, py = path[:, 0], path[:, 1]
    pts = np.empty((h, 2))
    tan = np.empty((h, 2))
    ref = np.empty(h)
    prev = theta
    for j in range(h):
        s = min(max(sig[j], 0.0), length)
        pts[j, 0] = interp_scalar(s, arc, px)
        pts[j, 1] = interp_scalar(s, arc, py)
        lo = min(max(sig[j] - tan_d, 0.0), max(length - 2.0 * tan_d, 0.0))
        hi = min(max(lo + 2.0 * tan_d, 0.0), length)
        dx = interp_scalar(hi, arc, px) - interp_scalar(lo, arc, px)
        dy = interp_scalar(hi, arc, py) - interp_scalar(lo, arc, py)
        nrm = math.sqrt(dx * dx + dy * dy)
        if nrm > 1e-9:
            tan[j, 0], tan[j, 1] = dx / nrm, dy / nrm
        else:
            tan[j, 0], tan[j, 1] = math.cos(theta), math.sin(theta)
        ang = math.atan2(tan[j, 1], tan[j, 0])
        # ang shifted by a multiple of 2π to lie within π of prev (math.remainder)
        d = ang - prev
        d -= 2.0 * math.pi * round(d / (2.0 * math.pi))
        ref[j] = prev + d
        prev = ref[j]
    return pts, tan, ref


@numba.njit(cache=True)
def near_obstacles(preview: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                   poly_vertices: np.ndarray, poly_start: np.ndarray,
                   distance: float) -> np.ndarray:  # fmt: skip
    """Sorted indices of the obstacles whose edge is within ``distance`` (m) of any
    preview point ``(H, 2)``: circles ``(M, 2)``, ``(M,)`` (m) numbered ``0 … M−1``,
    then the packed polygons (the numbering of
    :class:`~formation_opt.geometry.obstacles.Obstacles`; the same set as its ``near``)."""
    m = radii.shape[0]
    nq = poly_start.shape[0] - 1
    keep = np.zeros(m + nq, dtype=np.bool_)
    for o in range(m):
        for j in range(preview.shape[0]):
            d = point_circle_signed_distance(
                preview[j, 0], preview[j, 1], centres[o, 0], centres[o, 1], radii[o]
            )
            if d <= distance:
                keep[o] = True
                break
    for p in range(nq):
        for j in range(preview.shape[0]):
            d = point_polygon_signed_distance(
                preview[j, 0], preview[j, 1], poly_vertices, poly_start[p], poly_start[p + 1]
            )
            if d <= distance:
                keep[m + p] = True
                break
    return np.flatnonzero(keep)


@numba.njit(cache=True)
def gather_candidates(preview: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                      poly_vertices: np.ndarray, poly_start: np.ndarray,
                      moving_centres: np.ndarray, moving_radii: np.ndarray,
                      moving_reach: np.ndarray, moving_velocities: np.ndarray,
                      distance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                np.ndarray, int]:  # fmt: skip
    """The obstacles of one QP step, packed for :func:`clearance_rows`: the static
    circles ``(M, 2)``, ``(M,)`` and polygons within ``distance`` (m) of a preview
    point ``(H, 2)`` (:func:`near_obstacles`), then the moving circles (centres
    ``(M_mov, 2)`` at step 0's time, row radii ``(M_mov,)``, velocities) whose disc of
    radius ``moving_reach`` comes within ``distance`` of one.

    Returns
    -------
    centres, radii, velocities, poly_ids, n_moving
        The candidate circles (static first, velocities zero for them), the candidate
        polygons' indices and how many of the circles move (the last ones).
    """
    cand = near_obstacles(preview, centres, radii, poly_vertices, poly_start, distance)
    ms = radii.shape[0]
    mov = near_obstacles(preview, moving_centres, moving_reach, poly_vertices[:0],
                         poly_start[:1], distance)  # fmt: skip
    nc = 0
    while nc < cand.shape[0] and cand[nc] < ms:
        nc += 1
    nm = mov.shape[0]
    out_c = np.zeros((nc + nm, 2))
    out_r = np.empty(nc + nm)
    out_v = np.zeros((nc + nm, 2))
    for a in range(nc):
        out_c[a, 0] = centres[cand[a], 0]
        out_c[a, 1] = centres[cand[a], 1]
        out_r[a] = radii[cand[a]]
    for b in range(nm):
        o = mov[b]
        out_c[nc + b, 0] = moving_centres[o, 0]
        out_c[nc + b, 1] = moving_centres[o, 1]
        out_r[nc + b] = moving_radii[o]
        out_v[nc + b, 0] = moving_velocities[o, 0]
        out_v[nc + b, 1] = moving_velocities[o, 1]
    return out_c, out_r, out_v, cand[nc:] - ms, nm


@numba.njit(cache=True)
def shifted_plan(prev: np.ndarray, applied: np.ndarray, f: float, s_min: float,
                 s_max: float, bound: np.ndarray) -> np.ndarray:  # fmt: skip
    """Linearisation point ``(H, nvk)``: row 0 the applied command ``(nvk,)``, rows
    k ≥ 1 the previous solution ``prev (H, nvk)`` one control step later (linear
    interpolation ``(1 − f) prev_k + f prev_{k+1}``, the last row repeated; θ unwrapped
    along the horizon); scales clipped to ``[s_min, s_max]``, the shifts α, β to
    ``±bound[0]``, ``±bound[1]`` (m).
    An empty ``prev`` (0 rows) gives the applied command at every step."""
    nvk = applied.shape[0]
    h = prev.shape[0] if prev.shape[0] > 0 else 1
    out = np.empty((h, nvk))
    out[0] = applied
    for k in range(1, h):
        nxt = min(k + 1, h - 1)
        for v in range(nvk):
            out[k, v] = (1.0 - f) * prev[k, v] + f * prev[nxt, v]
        d = out[k, 0] - out[k - 1, 0]
        out[k, 0] = out[k - 1, 0] + d - 2.0 * math.pi * round(d / (2.0 * math.pi))
    for k in range(h):
        for v in range(1, nvk - 2):
            out[k, v] = min(max(out[k, v], s_min), s_max)
        for v in range(nvk - 2, nvk):
            b = bound[v - nvk + 2]
            out[k, v] = min(max(out[k, v], -b), b)
    return out


affine_points = affine_image_kernel


@numba.njit(cache=True)
def targets_clearance(cx: float, cy: float, offsets: np.ndarray, theta: float, s_par: float,
                      s_perp: float, centres: np.ndarray, radii: np.ndarray,
                      poly_vertices: np.ndarray,
                      poly_start: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:  # fmt: skip
    """The targets ``(N, 2)`` (m) of the command (centre ``(cx, cy)`` (m), θ (rad),
    scales; :func:`affine_points`), their signed distances ``(N,)`` (m) to the nearest
    of the obstacles (circles ``(M, 2)``, ``(M,)``, m, and the packed polygons) and the
    smallest of these (inf without targets or obstacles)."""
    targets = affine_image_kernel(cx, cy, offsets, theta, s_par, s_perp)
    clear = clearance_kernel(targets, centres, radii, poly_vertices, poly_start, 0.0)
    worst = math.inf
    for i in range(clear.shape[0]):
        worst = min(worst, clear[i])
    return targets, clear, worst
