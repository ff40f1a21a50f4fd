"""Backup-verified safety (the gatekeeper / backup-set family: Gurriet, Singletary, Reher,
Ciarletta, Feron & Ames 2018; Agrawal & Panagou, "gatekeeper", 2024): compiled kernels.

Backups
-------
A backup of a robot is a target velocity ``u`` (m/s) and a hold time ``T`` (s): from the
state ``(p, v)`` the robot accelerates at ``A``
(:attr:`~formation_opt.safety.filter.SafetyFilter.a_bound`) straight towards ``u`` in
velocity space, holds it until ``T``, then brakes at ``A`` to rest (``T = inf``: it holds
``u`` for ever). Each straight piece in velocity space is, in continuous time, with
``L = ‖u − v‖``, ``e = (u − v)/L`` and ``τ = L/A``,

.. math::

    p(s) = p + v s + \\tfrac12 A e s^2 \\quad (s \\le \\tau), \\qquad
    p(s) = p(\\tau) + u (s - \\tau) \\quad (s > \\tau)

(:func:`backup_state`). The sampled plant executes it with ``a = sat((u − v)/Δt, A)``;
its positions then differ from ``p(s)`` by at most ``Δt`` times the velocity change of
the backup (semi-implicit Euler shifts a constant-acceleration arc by ``½ A Δt s``, and
the arcs last ``ΔV/A``), the trajectory's *pad*. A straight velocity path between two
points of the speed disc stays within it, so a backup never needs the speed limit. The
library of one robot (:func:`library`) is: its committed target, brake (``u = 0``), for
its threat the retreat (away from it) and the evasions to either side of it
(perpendicular to the line to it and to its relative velocity), and ``COMPASS`` evenly
spread directions, all at the backup speed; each held for the horizon and stopped, and
then each held for ever. The committed backup, followed, keeps its hold time, which
shrinks by ``Δt`` per step (the shifted backup of the gatekeeper).

Verification
------------
An option is a command ``a`` for this step and a backup from the state it leads to. Its
trajectory is sampled at the times ``T_0 = 0`` (now), ``T_1 = Δt`` (after the step) and
``T_k = Δt + (k − 1) h`` up to ``T_H = Δt + T_b + t_stop`` (``h`` the sampling step,
``T_b`` the backup horizon, ``t_stop`` the time to stop from the backup speed). It is
*verified* when, between every two samples and after the last,

- against every circle (moving at its constant velocity): the relative motion, linear
  between samples up to ``A h²/8`` (the chord of an arc of acceleration at most ``A``), stays
  at least ``R_o + D_obs + pad + A h²/8`` from the centre;
- against every polygon: both ends of each chord at least ``D_obs + pad + A h²/8 +
  (chord length)/2`` from it (every point of a chord is within half its length of an
  end);
- against every other robot's trajectory (its committed backup; see the filter for the
  order): the relative motion at least ``D_pair + pad_i + pad_j + A h²/4`` apart;
- after ``T_H``, where every body moves at constant velocity (a backup at rest, or holding
  its target for ever): the closest approach of the remaining relative ray (robots,
  circles) and the distance of the robot's ray to each polygon stay above the same
  bounds — for a backup held for ever against the obstacles beyond the reach too
  (:func:`far_ray_margin`), since its ray runs on beyond it.

Unicycles (look-ahead ``ℓ > 0``): :func:`unicycle_trajectory` flies the option step by
step as the plant does (the limited point command turned into ``(v, ω)`` within
``v_max`` and ``omega_max``, the exact arcs), samples it at the same times (whole
steps), and pads it by the largest distance of a step's point from its samples' chord
at the same time plus the sagitta of a point arc, in place of the double integrator's pads and chord
bound.

The *margin* of an option is the smallest of those distances less its bound (m); it is
verified when the margin is >= 0. A new backup is taken at once when its margin is at
least :data:`COMMIT_SLACK`; the options are searched in order until one is, else the one
of largest margin is taken, which is no escape when that margin is negative. Where the bounding discs of the two trajectories (a
circle's: its centre's segment over the horizon grown by its radius) are at least the
bound apart, the sampled checks are skipped and the discs' gap stands for them (a lower
bound of the margin with the same sign: a sound cull by distance and speed, never by
count).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from formation_opt.geometry.obstacles import point_polygon_nearest
from formation_opt.safety.robots import limit_one, unicycle_point_step

#: Evenly spread backup directions in every robot's library.
COMPASS = 16
#: Options of one robot's library: committed, brake, retreat, four evasions, compass.
LIBRARY_SIZE = 7 + COMPASS
#: Margin (m) a new backup must verify with; the committed one, followed, needs only 0
#: (room for its re-verification from the next state, whose pads differ).
COMMIT_SLACK = 0.02
#: A threat kind: none, an obstacle, a robot.
NO_THREAT, OBSTACLE, ROBOT = 0, 1, 2


@numba.njit(cache=True)
def _toward(px, py, vx, vy, ux, uy, acc, s):
    """State ``(x, y, vx, vy)`` at time ``s`` (s) after accelerating at ``acc`` from
    ``(p, v)`` straight towards velocity ``u`` and then holding it."""
    dx, dy = ux - vx, uy - vy
    length = math.hypot(dx, dy)
    tau = length / acc
    if s >= tau:
        qx = px + 0.5 * (vx + ux) * tau
        qy = py + 0.5 * (vy + uy) * tau
        return qx + ux * (s - tau), qy + uy * (s - tau), ux, uy
    ex, ey = dx / length, dy / length
    return (px + vx * s + 0.5 * acc * ex * s * s, py + vy * s + 0.5 * acc * ey * s * s,
            vx + acc * ex * s, vy + acc * ey * s)  # fmt: skip


@numba.njit(cache=True)
def backup_state(px, py, vx, vy, ux, uy, hold, acc, s):
    """State ``(x, y, vx, vy)`` at time ``s`` (s) of the backup "towards velocity ``u``
    until ``hold``, then brake to rest" from ``(p, v)`` at acceleration ``acc`` (module
    docstring)."""
    if s <= hold:
        return _toward(px, py, vx, vy, ux, uy, acc, s)
    hx, hy, hvx, hvy = _toward(px, py, vx, vy, ux, uy, acc, hold)
    return _toward(hx, hy, hvx, hvy, 0.0, 0.0, acc, s - hold)


@numba.njit(cache=True)
def backup_command(vx, vy, ux, uy, acc, dt):
    """The sampled plant's command towards velocity ``u`` from velocity ``v``:
    ``sat((u − v)/Δt, acc)`` (m/s²)."""
    ax, ay = (ux - vx) / dt, (uy - vy) / dt
    norm = math.hypot(ax, ay)
    if norm > acc:
        ax, ay = ax * acc / norm, ay * acc / norm
    return ax, ay


@numba.njit(cache=True)
def first_step(px, py, vx, vy, ax, ay, dt):
    """Position and velocity ``(qx, qy, wx, wy)`` after the option's one step of command
    ``a`` from ``(p, v)`` (semi-implicit Euler)."""
    wx, wy = vx + ax * dt, vy + ay * dt
    return px + wx * dt, py + wy * dt, wx, wy


@numba.njit(cache=True)
def trajectory_pad(vx, vy, ax, ay, ux, uy, hold, acc, dt):
    """The pad (m) of the option "command ``a`` for one step from velocity ``v``, then the
    backup ``(u, hold)``": ``Δt`` times the velocity change of the backup."""
    _qx, _qy, wx, wy = first_step(0.0, 0.0, vx, vy, ax, ay, dt)
    if math.isinf(hold):
        return math.hypot(ux - wx, uy - wy) * dt
    _hx, _hy, hvx, hvy = _toward(0.0, 0.0, wx, wy, ux, uy, acc, hold)
    return (math.hypot(hvx - wx, hvy - wy) + math.hypot(hvx, hvy)) * dt


@numba.njit(cache=True)
def trajectory_point(px, py, vx, vy, ax, ay, ux, uy, hold, acc, dt, times, k):
    """Sample ``k`` ``(x, y)`` (m) of :func:`trajectory`'s option, alone."""
    if k == 0:
        return px, py
    qx, qy, wx, wy = first_step(px, py, vx, vy, ax, ay, dt)
    x, y, _ex, _ey = backup_state(qx, qy, wx, wy, ux, uy, hold, acc, times[k] - dt)
    return x, y


@numba.njit(cache=True)
def trajectory(px, py, vx, vy, ax, ay, ux, uy, hold, acc, dt, times, out):
    """Samples ``out (H+1, 2)`` at ``times`` of the option "command ``a`` for one step,
    then the backup ``(u, hold)``" from ``(p, v)``; returns ``(pad, radius, wx, wy)``:
    the trajectory's pad (``Δt`` times the velocity change of the backup, m), the radius
    of the disc about ``p`` holding every sample and the velocity at the last sample."""
    qx, qy, wx, wy = first_step(px, py, vx, vy, ax, ay, dt)
    out[0, 0], out[0, 1] = px, py
    radius = 0.0
    ex = ey = 0.0
    for k in range(1, times.shape[0]):
        x, y, ex, ey = backup_state(qx, qy, wx, wy, ux, uy, hold, acc, times[k] - dt)
        out[k, 0], out[k, 1] = x, y
        radius = max(radius, math.hypot(x - px, y - py))
    return trajectory_pad(vx, vy, ax, ay, ux, uy, hold, acc, dt), radius, ex, ey


@numba.njit(cache=True)
def unicycle_trajectory(px, py, vx, vy, heading, ax, ay, ux, uy, hold, acc, dt, times, robot,
                        path, out):  # fmt: skip
    """:func:`trajectory` of a unicycle's look-ahead point as the plant moves it: every
    step the command (``a`` first, then :func:`backup_command` towards ``u`` while the
    hold lasts, else towards rest, from the point's velocity over the last step) is
    limited (:func:`~formation_opt.safety.robots.limit_one`) and flown by
    :func:`~formation_opt.safety.robots.unicycle_point_step` from the axle pose behind
    ``p`` at ``heading`` (rad). ``robot = (lookahead, a_max, v_max, omega_max)``; the
    ``times`` are whole steps ``Δt``; ``path (S+1, 2)`` holds every step's point
    (``S = times[-1] / Δt``).

    The pad is the largest distance of a step's point from the point of its samples'
    chord at the same time (so that it bounds the relative motion against a circle
    moving at constant velocity too), plus the sagitta ``a_ℓ Δt²/8`` of a point arc (``a_ℓ = ω_max ‖(v_max,
    ℓ ω_max)‖`` bounds its centripetal acceleration); the velocity returned is the last
    step's."""
    ell, a_max, v_max, omega_max = robot[0], robot[1], robot[2], robot[3]
    c, s = math.cos(heading), math.sin(heading)
    x, y, th = px - ell * c, py - ell * s, heading
    qx, qy, wx, wy = px, py, vx, vy
    path[0, 0], path[0, 1] = px, py
    steps = path.shape[0] - 1
    for j in range(steps):
        if j > 0:
            tx, ty = (ux, uy) if (j - 1) * dt < hold else (0.0, 0.0)
            ax, ay = backup_command(wx, wy, tx, ty, acc, dt)
        bx, by = limit_one(wx, wy, ax, ay, a_max, v_max, dt)
        x, y, th = unicycle_point_step(x, y, th, wx + dt * bx, wy + dt * by, ell, v_max,
                                       omega_max, dt)  # fmt: skip
        nx, ny = x + ell * math.cos(th), y + ell * math.sin(th)
        wx, wy = (nx - qx) / dt, (ny - qy) / dt
        qx, qy = nx, ny
        path[j + 1, 0], path[j + 1, 1] = nx, ny
    radius = 0.0
    dev = 0.0
    prev = 0
    out[0, 0], out[0, 1] = px, py
    for k in range(1, times.shape[0]):
        idx = min(round(times[k] / dt), steps)
        out[k, 0], out[k, 1] = path[idx, 0], path[idx, 1]
        radius = max(radius, math.hypot(path[idx, 0] - px, path[idx, 1] - py))
        for q in range(prev + 1, idx):  # from the chord's point at the same time
            f = (q - prev) / (idx - prev)
            cx = path[prev, 0] + f * (path[idx, 0] - path[prev, 0])
            cy = path[prev, 1] + f * (path[idx, 1] - path[prev, 1])
            dev = max(dev, math.hypot(cx - path[q, 0], cy - path[q, 1]))
        prev = idx
    arc = omega_max * math.hypot(v_max, ell * omega_max) * dt * dt / 8.0
    return dev + arc, radius, wx, wy


@numba.njit(cache=True)
def option_trajectory(px, py, vx, vy, heading, ax, ay, ux, uy, hold, acc, dt, times, robot,
                      path, out):  # fmt: skip
    """:func:`unicycle_trajectory` for a unicycle (``robot[0]``, its look-ahead, > 0),
    else :func:`trajectory`."""
    if robot[0] > 0.0:
        return unicycle_trajectory(px, py, vx, vy, heading, ax, ay, ux, uy, hold, acc, dt,
                                   times, robot, path, out)  # fmt: skip
    return trajectory(px, py, vx, vy, ax, ay, ux, uy, hold, acc, dt, times, out)


@numba.njit(cache=True)
def segment_origin_distance(x0, y0, x1, y1):
    """Distance (m) from the origin to the segment ``(x0, y0)``–``(x1, y1)``."""
    dx, dy = x1 - x0, y1 - y0
    d2 = dx * dx + dy * dy
    t = 0.0 if d2 == 0.0 else min(max(-(x0 * dx + y0 * dy) / d2, 0.0), 1.0)
    return math.hypot(x0 + t * dx, y0 + t * dy)


@numba.njit(cache=True)
def ray_origin_distance(x0, y0, wx, wy):
    """Distance (m) from the origin to the ray ``x0 + s w``, ``s >= 0``."""
    w2 = wx * wx + wy * wy
    t = 0.0 if w2 == 0.0 else max(-(x0 * wx + y0 * wy) / w2, 0.0)
    return math.hypot(x0 + t * wx, y0 + t * wy)


@numba.njit(cache=True)
def _ray_segment_distance(x0, y0, wx, wy, ax, ay, bx, by):
    """Distance (m) between the ray ``x0 + s w`` (``s >= 0``, ``w != 0``) and the segment
    ``a``–``b``: zero when they cross, else the least of the distances of the segment's
    ends to the ray and of the ray's origin to the segment."""
    ex, ey = bx - ax, by - ay
    den = wx * ey - wy * ex
    if den != 0.0:
        s = ((ax - x0) * ey - (ay - y0) * ex) / den
        r = ((ax - x0) * wy - (ay - y0) * wx) / den
        if s >= 0.0 and 0.0 <= r <= 1.0:
            return 0.0
    d = ray_origin_distance(x0 - ax, y0 - ay, wx, wy)
    d = min(d, ray_origin_distance(x0 - bx, y0 - by, wx, wy))
    return min(d, segment_origin_distance(ax - x0, ay - y0, bx - x0, by - y0))


@numba.njit(cache=True)
def ray_polygon_distance(x0, y0, wx, wy, vertices, start, stop):
    """Signed distance (m) between the ray ``x0 + s w`` (``s >= 0``) and a convex polygon:
    the origin's signed distance when it is inside or ``w = 0``, else the least distance
    to an edge (zero when the ray crosses it)."""
    sd = point_polygon_nearest(x0, y0, vertices, start, stop)[4]
    if sd <= 0.0 or (wx == 0.0 and wy == 0.0):
        return sd
    best = sd
    for e in range(start, stop):
        f = e + 1 if e + 1 < stop else start
        d = _ray_segment_distance(x0, y0, wx, wy, vertices[e, 0], vertices[e, 1],
                                  vertices[f, 0], vertices[f, 1])  # fmt: skip
        best = min(best, d)
    return best


@numba.njit(cache=True)
def chord_curve(acc, times):
    """The bound (m) on a path's distance from its chord between two samples ``h`` apart
    at acceleration ``acc``: ``acc h² / 8`` (0 with fewer than three samples)."""
    return acc * (times[2] - times[1]) ** 2 / 8.0 if times.shape[0] >= 3 else 0.0


@numba.njit(cache=True)
def pair_need(d_pair, pad, o_pad, curve):
    """The distance (m) two robots' sampled motions keep: ``d_pair``, both pads and both
    chord bounds."""
    return d_pair + pad + o_pad + 2.0 * curve


@numba.njit(cache=True)
def pair_segment(ax, ay, bx, by, other, q):
    """Distance (m) from the origin of the relative segment ``q``–``q+1`` of a motion
    through ``a`` then ``b`` and ``other (H+1, 2)``."""
    return segment_origin_distance(ax - other[q, 0], ay - other[q, 1],
                                   bx - other[q + 1, 0], by - other[q + 1, 1])  # fmt: skip


@numba.njit(cache=True)
def pair_margin(traj, ux, uy, pad, radius, other, wx, wy, o_pad, o_radius, d_pair, curve):
    """Margin (m) of an option (samples ``traj``, end velocity ``u``, ``pad``, bounding
    ``radius``) against another robot's trajectory ``other (H+1, 2)`` (end velocity
    ``w``, its pad and bounding radius): the relative motion between samples and its
    ray after the last one, less ``d_pair`` and the pads (module docstring)."""
    h_last = traj.shape[0] - 1
    need = pair_need(d_pair, pad, o_pad, curve)
    rx, ry = traj[h_last, 0] - other[h_last, 0], traj[h_last, 1] - other[h_last, 1]
    low = ray_origin_distance(rx, ry, ux - wx, uy - wy)
    gap = math.hypot(traj[0, 0] - other[0, 0], traj[0, 1] - other[0, 1]) - radius - o_radius
    if gap >= need:
        return min(low, gap) - need
    for q in range(h_last):
        low = min(low, pair_segment(traj[q, 0], traj[q, 1], traj[q + 1, 0], traj[q + 1, 1],
                                    other, q))  # fmt: skip
    return low - need


@numba.njit(cache=True)
def closest_segment(traj, other):
    """Index ``q`` of the segment ``q``–``q+1`` of the relative motion of ``traj`` and
    ``other`` ``(H+1, 2)`` that comes closest to the origin (the pair's closest
    approach between samples)."""
    best, at = math.inf, 0
    for q in range(traj.shape[0] - 1):
        d = pair_segment(traj[q, 0], traj[q, 1], traj[q + 1, 0], traj[q + 1, 1], other, q)
        if d < best:
            best, at = d, q
    return at


@numba.njit(cache=True)
def option_margin(
    i, traj, ux, uy, pad, radius, others, o_u, o_pad, o_radius, sees_robot, centres, radii,
    cvel, poly_vertices, poly_start, obs_index, sees_obstacle, times, d_pair, d_obs, acc,
    floor=-math.inf, limit=-math.inf, first=-1,
):  # fmt: skip
    """Margin (m) of robot ``i``'s option (samples ``traj (H+1, 2)`` at ``times``,
    velocity ``u`` at the last sample, ``pad`` and bounding ``radius`` from
    :func:`trajectory`) against the other robots' trajectories ``others (N, H+1, 2)``
    (velocities at the last sample ``o_u``, pads ``o_pad``,
    bounding radii ``o_radius``; robot ``j`` counted where ``sees_robot[j]``) and the
    obstacles ``obs_index`` (circles at their position at ``times[0]``, velocities
    ``cvel``; counted where ``sees_obstacle``); the checks are the module docstring's.

    Returns ``(margin, kind, index)``: the margin and the body that sets it
    (``kind`` :data:`OBSTACLE` with its obstacle index, :data:`ROBOT` with its robot
    index, or :data:`NO_THREAT` when nothing is counted; margin ``inf`` then). The
    search stops early, with a margin that is an upper bound, once the margin is at most
    ``floor`` and below ``limit`` (the option can then be neither the best so far nor
    accepted); robot ``first`` (>= 0: the threat of the option tried before) is
    checked first, so that such an option is dropped early.
    """
    h_last = times.shape[0] - 1
    t_end = times[h_last]
    curve = chord_curve(acc, times)
    px, py = traj[0, 0], traj[0, 1]
    ex, ey = traj[h_last, 0], traj[h_last, 1]
    best, kind, which = math.inf, NO_THREAT, -1
    if first >= 0 and first != i and sees_robot[first]:
        best = pair_margin(traj, ux, uy, pad, radius, others[first], o_u[first, 0],
                           o_u[first, 1], o_pad[first], o_radius[first], d_pair, curve)  # fmt: skip
        kind, which = ROBOT, first
        if best <= floor and best < limit:
            return best, kind, which
    m = centres.shape[0]
    for s in range(obs_index.shape[0]):
        if not sees_obstacle[s]:
            continue
        k = obs_index[s]
        if k < m:
            need = radii[k] + d_obs + pad + curve
            cx, cy, wx, wy = centres[k, 0], centres[k, 1], cvel[k, 0], cvel[k, 1]
            sweep = math.hypot(wx, wy) * t_end
            # after the horizon: the relative ray
            rx, ry = ex - (cx + wx * t_end), ey - (cy + wy * t_end)
            low = ray_origin_distance(rx, ry, ux - wx, uy - wy)
            gap = math.hypot(px - cx, py - cy) - radius - sweep
            if gap >= need:  # no sample can come within need: gap bounds them all
                low = min(low, gap)
            else:
                for q in range(h_last):
                    d = segment_origin_distance(
                        traj[q, 0] - cx - wx * times[q], traj[q, 1] - cy - wy * times[q],
                        traj[q + 1, 0] - cx - wx * times[q + 1],
                        traj[q + 1, 1] - cy - wy * times[q + 1],
                    )  # fmt: skip
                    low = min(low, d)
            margin = low - need
        else:
            j0, j1 = poly_start[k - m], poly_start[k - m + 1]
            need = d_obs + pad + curve
            low = ray_polygon_distance(ex, ey, ux, uy, poly_vertices, j0, j1)
            prev = point_polygon_nearest(px, py, poly_vertices, j0, j1)[4]
            if prev - radius >= need:
                low = min(low, prev - radius)
            else:
                for q in range(h_last):
                    nxt = point_polygon_nearest(traj[q + 1, 0], traj[q + 1, 1], poly_vertices,
                                                j0, j1)[4]  # fmt: skip
                    half = 0.5 * math.hypot(traj[q + 1, 0] - traj[q, 0],
                                            traj[q + 1, 1] - traj[q, 1])  # fmt: skip
                    low = min(low, min(prev, nxt) - half)
                    prev = nxt
            margin = low - need
        if margin < best:
            best, kind, which = margin, OBSTACLE, k
            if best <= floor and best < limit:
                return best, kind, which
    for j in range(others.shape[0]):
        if j == i or j == first or not sees_robot[j]:
            continue
        margin = pair_margin(traj, ux, uy, pad, radius, others[j], o_u[j, 0], o_u[j, 1],
                             o_pad[j], o_radius[j], d_pair, curve)  # fmt: skip
        if margin < best:
            best, kind, which = margin, ROBOT, j
            if best <= floor and best < limit:
                return best, kind, which
    return best, kind, which


@numba.njit(cache=True)
def far_ray_margin(px, py, traj, ux, uy, pad, curve, times, far_index, sensing_range, centres,
                   radii, cvel, poly_vertices, poly_start, d_obs):  # fmt: skip
    """Margin (m) and obstacle of an endless option (samples ``traj``, velocity ``u`` at
    the last sample, ``pad``) against the obstacles ``far_index`` beyond the reach: they
    cannot come within the allowed distance of its samples, but its ray after the last
    one runs on for ever, so its closest approach to each of them (sensed within
    ``sensing_range`` of ``p``) is checked as in :func:`option_margin`. Returns
    ``(inf, -1)`` when none is counted."""
    h_last = times.shape[0] - 1
    t_end = times[h_last]
    ex, ey = traj[h_last, 0], traj[h_last, 1]
    m = centres.shape[0]
    best, which = math.inf, -1
    for s in range(far_index.shape[0]):
        k = far_index[s]
        if k < m:
            cx, cy, wx, wy = centres[k, 0], centres[k, 1], cvel[k, 0], cvel[k, 1]
            if math.hypot(px - cx, py - cy) - radii[k] > sensing_range:
                continue
            low = ray_origin_distance(ex - (cx + wx * t_end), ey - (cy + wy * t_end),
                                      ux - wx, uy - wy)  # fmt: skip
            margin = low - (radii[k] + d_obs + pad + curve)
        else:
            j0, j1 = poly_start[k - m], poly_start[k - m + 1]
            if point_polygon_nearest(px, py, poly_vertices, j0, j1)[4] > sensing_range:
                continue
            low = ray_polygon_distance(ex, ey, ux, uy, poly_vertices, j0, j1)
            margin = low - (d_obs + pad + curve)
        if margin < best:
            best, which = margin, k
    return best, which


@numba.njit(cache=True)
def library(ux, uy, px, py, vx, vy, kind, which, pos, vel, centres, cvel, poly_vertices,
            poly_start, speed, out):  # fmt: skip
    """Robot's library of backup targets into ``out (LIBRARY_SIZE, 2)`` (m/s): its
    committed target ``u``, brake, then for the threat ``(kind, which)`` (robots' and
    circles' positions and velocities ``pos, vel`` / ``centres, cvel``; a polygon's first
    vertex stands for its position) the retreat away from it and the evasions to either
    side of the line to it and of its relative velocity, then :data:`COMPASS` directions;
    all at ``speed``. Without a threat the threat entries repeat brake."""
    out[0, 0], out[0, 1] = ux, uy
    for r in range(1, 7):
        out[r, 0], out[r, 1] = 0.0, 0.0
    if kind != NO_THREAT:
        m = centres.shape[0]
        if kind == ROBOT:
            tx, ty, tvx, tvy = pos[which, 0], pos[which, 1], vel[which, 0], vel[which, 1]
        elif which < m:
            tx, ty, tvx, tvy = centres[which, 0], centres[which, 1], cvel[which, 0], cvel[which, 1]
        else:
            j0, j1 = poly_start[which - m], poly_start[which - m + 1]
            q = point_polygon_nearest(px, py, poly_vertices, j0, j1)
            tx, ty, tvx, tvy = q[0], q[1], 0.0, 0.0
        dx, dy = px - tx, py - ty
        d = math.hypot(dx, dy)
        if d > 0.0:
            dx, dy = dx / d, dy / d
            out[2, 0], out[2, 1] = speed * dx, speed * dy
            out[3, 0], out[3, 1] = -speed * dy, speed * dx
            out[4, 0], out[4, 1] = speed * dy, -speed * dx
        wx, wy = tvx - vx, tvy - vy
        w = math.hypot(wx, wy)
        if w > 0.0:
            wx, wy = wx / w, wy / w
            out[5, 0], out[5, 1] = -speed * wy, speed * wx
            out[6, 0], out[6, 1] = speed * wy, -speed * wx
    for c in range(COMPASS):
        angle = 2.0 * math.pi * c / COMPASS
        out[7 + c, 0], out[7 + c, 1] = speed * math.cos(angle), speed * math.sin(angle)


@numba.njit(cache=True)
def follow(vx, vy, ux, uy, hold, acc, dt):
    """The command ``(ax, ay)`` that follows the committed backup ``(u, hold)`` for one
    step from velocity ``v``, and the hold left after it (s)."""
    if hold > 0.0:
        ax, ay = backup_command(vx, vy, ux, uy, acc, dt)
    else:
        ax, ay = backup_command(vx, vy, 0.0, 0.0, acc, dt)
    return ax, ay, max(hold - dt, 0.0)


@numba.njit(cache=True)
def committed_trajectories(pos, vel, headings, u, hold, acc, dt, times, robot, path, others,
                           o_pad, o_radius, o_end):  # fmt: skip
    """Every robot's committed backup ``(u (N, 2), hold (N,))`` followed from its current
    state (:func:`follow`, :func:`option_trajectory`), sampled at ``times`` into
    ``others (N, H+1, 2)`` with its pad, bounding radius and end velocity
    ``o_end (N, 2)``."""
    for j in range(pos.shape[0]):
        ax, ay, left = follow(vel[j, 0], vel[j, 1], u[j, 0], u[j, 1], hold[j], acc, dt)
        o_pad[j], o_radius[j], o_end[j, 0], o_end[j, 1] = option_trajectory(
            pos[j, 0], pos[j, 1], vel[j, 0], vel[j, 1], headings[j], ax, ay, u[j, 0],
            u[j, 1], left, acc, dt, times, robot, path, others[j],
        )  # fmt: skip


@numba.njit(cache=True)
def _choose(
    i, first_phase, seen, pos, vel, headings, robot, path, cand, u, hold, horizon, acc, dt,
    times, speed,
    sensing_range, centres, radii, cvel, poly_vertices, poly_start, obs_index, far_index,
    d_pair, d_obs, others, o_pad, o_radius, o_end, traj, best_traj, targets, sees_robot,
    sees_obstacle,
):  # fmt: skip
    """Robot ``i``'s option (:func:`gatekeeper`), searched from phase ``first_phase``
    (0: the candidate with a backup, 1: the committed backup followed, 2: a fresh backup
    from now) against the robots ``j < seen`` and the obstacles it senses.

    Writes the chosen trajectory into ``best_traj``; returns ``(ax, ay, ux, uy, hold,
    pad, radius, ex, ey, verified, margin, kind, which)``: its command, backup, pad,
    bounding radius, end velocity, whether it verified, its margin and the threat (the
    body that sets the margin of the first option tried, the committed target, from
    which the library is built; of the chosen option when it was the only one)."""
    n = pos.shape[0]
    m = centres.shape[0]
    r2 = sensing_range * sensing_range
    curve_acc = 0.0 if robot[0] > 0.0 else acc  # a unicycle's pad holds its chords
    px, py, vx, vy = pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1]
    for j in range(n):
        dx, dy = px - pos[j, 0], py - pos[j, 1]
        sees_robot[j] = j != i and j < seen and dx * dx + dy * dy <= r2
    for s in range(obs_index.shape[0]):
        k = obs_index[s]
        if math.isinf(sensing_range):
            sees_obstacle[s] = True
        elif k < m:
            sees_obstacle[s] = (math.hypot(px - centres[k, 0], py - centres[k, 1])
                                - radii[k] <= sensing_range)  # fmt: skip
        else:
            sees_obstacle[s] = point_polygon_nearest(
                px, py, poly_vertices, poly_start[k - m], poly_start[k - m + 1]
            )[4] <= sensing_range  # fmt: skip
    best, b_kind, b_which = -math.inf, NO_THREAT, -1
    l_kind, l_which = NO_THREAT, -1
    p_kind, p_which = NO_THREAT, -1  # the threat of the option tried last
    b_ax = b_ay = b_ux = b_uy = b_hold = b_pad = b_rad = b_ex = b_ey = 0.0
    done = False
    built = False
    # a double integrator's options are sampled in closed form: one segment is cheap
    quick = robot[0] <= 0.0 and times.shape[0] >= 2
    curve = chord_curve(curve_acc, times)
    near, near_q = -1, -1  # the last option's threat robot and its closest segment
    for phase in range(first_phase, 3):
        for option in range(2 * LIBRARY_SIZE if phase != 1 else 1):
            r = option % LIBRARY_SIZE
            limit = 0.0 if phase == 1 else COMMIT_SLACK
            if option == 1 and (phase == 0 or first_phase == 2):
                l_kind, l_which = b_kind, b_which
                library(u[i, 0], u[i, 1], px, py, vx, vy, b_kind, b_which, pos, vel,
                        centres, cvel, poly_vertices, poly_start, speed,
                        targets)  # fmt: skip
                built = True
            if phase == 1:
                tx, ty = u[i, 0], u[i, 1]
                ax, ay, left = follow(vx, vy, tx, ty, hold[i], acc, dt)
            else:
                tx, ty = (u[i, 0], u[i, 1]) if r == 0 else (targets[r, 0], targets[r, 1])
                left = horizon if option < LIBRARY_SIZE else math.inf
                if phase == 0:
                    ax, ay = cand[i, 0], cand[i, 1]
                else:
                    ax, ay = backup_command(vx, vy, tx, ty, acc, dt)
            if near >= 0 and best > -math.inf:
                # the last option's threat, robot `near`, at its closest segment first: if
                # that segment alone leaves no more than `best` and less than `limit`, the
                # option's margin (at most this) can be neither the best nor accepted
                if near_q < 0:  # `traj` still holds the option that found `near`
                    near_q = closest_segment(traj, others[near])
                x0, y0 = trajectory_point(px, py, vx, vy, ax, ay, tx, ty, left, acc, dt,
                                          times, near_q)  # fmt: skip
                x1, y1 = trajectory_point(px, py, vx, vy, ax, ay, tx, ty, left, acc, dt,
                                          times, near_q + 1)  # fmt: skip
                d = pair_segment(x0, y0, x1, y1, others[near], near_q)
                pad = trajectory_pad(vx, vy, ax, ay, tx, ty, left, acc, dt)
                bound = d - pair_need(d_pair, pad, o_pad[near], curve)
                if bound <= best and bound < limit:
                    continue
            pad, rad, ex, ey = option_trajectory(px, py, vx, vy, headings[i], ax, ay, tx, ty,
                                                 left, acc, dt, times, robot, path,
                                                 traj)  # fmt: skip
            margin, kind, which = option_margin(
                i, traj, ex, ey, pad, rad, others, o_end, o_pad, o_radius, sees_robot,
                centres, radii, cvel, poly_vertices, poly_start, obs_index,
                sees_obstacle, times, d_pair, d_obs, curve_acc, best, limit,
                p_which if p_kind == ROBOT else -1,
            )  # fmt: skip
            p_kind, p_which = kind, which
            near, near_q = (which, -1) if quick and kind == ROBOT else (-1, -1)
            if math.isinf(left) and far_index.shape[0]:
                far, k_far = far_ray_margin(px, py, traj, ex, ey, pad, curve, times, far_index,
                                            sensing_range, centres, radii, cvel,
                                            poly_vertices, poly_start, d_obs)  # fmt: skip
                if far < margin:
                    margin, kind, which = far, OBSTACLE, k_far
            if margin > best:
                best, b_kind, b_which = margin, kind, which
                b_ax, b_ay, b_ux, b_uy, b_hold = ax, ay, tx, ty, left
                b_pad, b_rad, b_ex, b_ey = pad, rad, ex, ey
                best_traj[:, :] = traj
            if margin >= limit:
                done = True
                break
        if done:
            break
    kind, which = (l_kind, l_which) if built else (b_kind, b_which)
    return (b_ax, b_ay, b_ux, b_uy, b_hold, b_pad, b_rad, b_ex, b_ey, done or best >= 0.0,
            best, kind, which)  # fmt: skip


@numba.njit(cache=True)
def gatekeeper(
    pos, vel, headings, robot, cand, u, hold, fresh, horizon, acc, dt, times, speed, sensing_range, centres,
    radii, cvel, poly_vertices, poly_start, obs_index, far_index, d_pair, d_obs, out, no_escape,
    threat_kind, threat_index, margins,
):  # fmt: skip
    """The backup-verified step of every robot, in index order (maths in
    :mod:`formation_opt.safety.filter`, "Backups"): robot ``i`` applies its candidate
    ``cand[i]`` when some backup of its library (held for ``horizon`` and then braked to
    rest, or else held for ever) verifies from the state it leads to, else follows its
    committed backup ``(u[i], hold[i])`` when that still verifies, else a library backup
    that verifies from its current state, else (no escape) the option of largest margin.
    Writes the commands into ``out``, the chosen backups into ``u`` and ``hold`` (updated
    in place: the committed backups), the flags, each robot's threat (the body that sets
    the margin of its committed backup after its candidate, the option tried first) and
    the margin of the chosen option (m).

    ``fresh`` (the first call: no backup verified yet; ``u`` holds the robots' current
    velocities): first every robot, in index order, commits the first library backup
    that verifies from its current state against the obstacles and the backups the
    robots before it committed (else the one of largest margin), so that the step above
    starts from backups checked against each other, pair by pair, by the later robot;
    a robot is flagged by that step alone (when none of its options verifies there).

    ``sensing_range`` (m, ``inf`` for all): the robots (centre to centre) and obstacles
    (centre to surface) robot ``i`` counts. ``robot = (lookahead, a_max, v_max,
    omega_max)``: unicycles' look-ahead points at ``headings (N,)`` (rad) when
    ``lookahead > 0`` (:func:`unicycle_trajectory`), else double integrators (headings
    unused).
    """
    n = pos.shape[0]
    rows = times.shape[0]
    path = np.empty((round(times[-1] / dt) + 1 if robot[0] > 0.0 else 1, 2))
    others = np.empty((n, rows, 2))
    o_pad, o_radius, o_end = np.empty(n), np.empty(n), np.empty((n, 2))
    traj = np.empty((rows, 2))
    best_traj = np.empty((rows, 2))
    targets = np.empty((LIBRARY_SIZE, 2))
    sees_robot = np.empty(n, dtype=np.bool_)
    sees_obstacle = np.empty(obs_index.shape[0], dtype=np.bool_)
    if fresh:
        for i in range(n):
            res = _choose(
                i, 2, i, pos, vel, headings, robot, path, cand, u, hold, horizon, acc, dt, times, speed,
                sensing_range, centres, radii, cvel, poly_vertices, poly_start, obs_index,
                far_index, d_pair, d_obs, others, o_pad, o_radius, o_end, traj, best_traj, targets,
                sees_robot, sees_obstacle,
            )  # fmt: skip
            # committed so that following it (one step, hold shortened by dt) is the
            # option just verified
            u[i, 0], u[i, 1], hold[i] = res[2], res[3], res[4] + dt
            others[i, :, :] = best_traj
            o_pad[i], o_radius[i], o_end[i, 0], o_end[i, 1] = res[5], res[6], res[7], res[8]
    else:
        committed_trajectories(pos, vel, headings, u, hold, acc, dt, times, robot, path,
                               others, o_pad, o_radius, o_end)  # fmt: skip
    for i in range(n):
        res = _choose(
            i, 0, n, pos, vel, headings, robot, path, cand, u, hold, horizon, acc, dt, times, speed, sensing_range,
            centres, radii, cvel, poly_vertices, poly_start, obs_index, far_index, d_pair, d_obs,
            others, o_pad, o_radius, o_end, traj, best_traj, targets, sees_robot, sees_obstacle,
        )  # fmt: skip
        out[i, 0], out[i, 1] = res[0], res[1]
        u[i, 0], u[i, 1], hold[i] = res[2], res[3], res[4]
        others[i, :, :] = best_traj
        o_pad[i], o_radius[i], o_end[i, 0], o_end[i, 1] = res[5], res[6], res[7], res[8]
        threat_kind[i], threat_index[i] = res[11], res[12]
        no_escape[i] = not res[9]
        margins[i] = res[10]


@numba.njit(cache=True)
def gatekeeper_robot(
    i, pos, vel, headings, robot, cand, u, hold, cmds, horizon, acc, dt, times, speed,
    sensing_range, centres, radii, cvel, poly_vertices, poly_start, obs_index, far_index,
    d_pair, d_obs,
):  # fmt: skip
    """:func:`gatekeeper`'s step of robot ``i`` alone, on board: its candidate
    ``cand (2,)``, checked against the obstacles it senses and the committed backups
    ``(u, hold)`` its neighbours (within ``sensing_range``) broadcast, row ``i`` its
    own: a neighbour with a finite command ``cmds[j]`` chose it this step, and then the
    backup from the state it leads to (as :func:`gatekeeper` counts an earlier robot's
    choice), the others follow theirs (:func:`follow`). Returns ``(ax, ay, ux, uy, hold, verified, margin, kind, which)``: the command,
    the backup to commit and broadcast, whether it verified, its margin (m) and the
    threat."""
    n = pos.shape[0]
    rows = times.shape[0]
    path = np.empty((round(times[-1] / dt) + 1 if robot[0] > 0.0 else 1, 2))
    others = np.empty((n, rows, 2))
    o_pad, o_radius, o_end = np.empty(n), np.empty(n), np.empty((n, 2))
    committed_trajectories(pos, vel, headings, u, hold, acc, dt, times, robot, path, others,
                           o_pad, o_radius, o_end)  # fmt: skip
    for j in range(n):
        if j != i and math.isfinite(cmds[j, 0]) and math.isfinite(cmds[j, 1]):
            o_pad[j], o_radius[j], o_end[j, 0], o_end[j, 1] = option_trajectory(
                pos[j, 0], pos[j, 1], vel[j, 0], vel[j, 1], headings[j], cmds[j, 0],
                cmds[j, 1], u[j, 0], u[j, 1], hold[j], acc, dt, times, robot, path, others[j],
            )  # fmt: skip
    full = np.zeros((n, 2))
    full[i, 0], full[i, 1] = cand[0], cand[1]
    res = _choose(
        i, 0, n, pos, vel, headings, robot, path, full, u, hold, horizon, acc, dt, times,
        speed, sensing_range, centres, radii, cvel, poly_vertices, poly_start, obs_index,
        far_index, d_pair, d_obs, others, o_pad, o_radius, o_end, np.empty((rows, 2)),
        np.empty((rows, 2)), np.empty((LIBRARY_SIZE, 2)), np.empty(n, dtype=np.bool_),
        np.empty(obs_index.shape[0], dtype=np.bool_),
    )  # fmt: skip
    return res[0], res[1], res[2], res[3], res[4], res[9], res[10], res[11], res[12]
