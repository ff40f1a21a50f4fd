"""What the optimised controller knows about the obstacles: the static part (circles
and convex polygons, packed for the compiled kernels), the moving circles with their
velocities (given, or estimated from successive observations), where they are at a
given time, and the exact clearance of points.

Velocities (``affine.obstacle_velocity``):

- ``"known"``: the velocities of the :class:`~formation_opt.geometry.obstacles.Obstacles`
  given (to the constructor or to ``update_obstacles``); circle j is at
  ``c_j + v_j (T − obstacles.time)`` at time T.
- ``"estimated"``: the given velocities are ignored. Every observation (the obstacles
  the controller is built with, and each ``update_obstacles`` call) is stamped with its
  ``Obstacles.time``; circles are matched by their index. When an observation is later
  than the latest one kept, every circle's velocity becomes the finite difference of
  its centre between the two, ``v̂_j = (c_j(t_n) − c_j(t_{n−1})) / (t_n − t_{n−1})``,
  and the new observation is kept; circle j is at ``c_j(t_n) + v̂_j (T − t_n)`` at time
  T. An observation at the same time as the latest replaces its positions and keeps
  v̂; an earlier one is refused (``ValueError``). Until a second observation, and
  whenever the number of circles changes, every v̂ is zero (the circles are taken as
  static where they were last seen). The intended use is
  ``update_obstacles(obs.at(t))`` (or ``Obstacles(..., time=t)``) with fresh positions
  before each ``step(t, …)``.

A circle is *moving* when its velocity (given or estimated) is not zero; the other
circles and every polygon are *static*.

A moving circle of speed |v| is inflated by ``|v| · hold`` in every row and check, hold
being the time a command stays applied (the controller passes max(control_period, the
interval since the previous call)): the inflated disc at time T holds every position of
the circle during ``[T − hold, T + hold]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_opt.control.mpc.model import gather_candidates
from formation_opt.geometry.obstacles import (
    Obstacles,
    clearance_kernel,
    swept_circles_clearance_kernel,
    timed_clearance_kernel,
)

#: Two observation times closer than this are the same instant (s).
TIME_EPS = 1e-9

_NO_VERTICES = np.zeros((0, 2))
_NO_START = np.zeros(1, dtype=np.int64)
_NO_RADII = np.zeros(0)


@dataclass(frozen=True)
class Candidates:
    """The obstacles one QP step gets rows for.

    Attributes
    ----------
    centres, radii, velocities
        Circles: ``(M, 2)`` centres at the time of the step's first horizon step (m),
        ``(M,)`` radii (m; moving ones inflated by |v| · hold) and ``(M, 2)`` velocities
        (m/s); the static circles first, then the moving ones.
    poly_ids
        ``(Q,)`` int64 indices of the candidate polygons in the pack.
    n_moving
        How many of the circles move (the last ``n_moving``).
    """

    centres: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray
    poly_ids: np.ndarray
    n_moving: int


class ObstacleState:
    """The obstacles as the optimised controller sees them (module docstring).

    Parameters
    ----------
    velocity_mode
        ``"known"`` or ``"estimated"``.

    Attributes
    ----------
    time
        Time (s) the circle centres refer to.
    centres, radii, velocities
        All circles: ``(M, 2)`` centres at ``time`` (m), ``(M,)`` radii (m), ``(M, 2)``
        velocities (m/s; given or estimated).
    static_centres, static_radii
        The static circles (m).
    poly_vertices, poly_start
        The packed convex polygons (as in :class:`~formation_opt.geometry.obstacles.Obstacles`).
    has_moving
        Whether any circle moves.
    saw_moving
        Whether a circle has moved in any observation so far.
    static_version
        How many times the static part has changed since the first observation (0: the
        static obstacles are those the controller was built with).
    """

    def __init__(self, velocity_mode: str) -> None:
        if velocity_mode not in ("known", "estimated"):
            raise ValueError(
                f"obstacle_velocity: must be one of known, estimated, got {velocity_mode!r}"
            )
        self.mode = velocity_mode
        self.time = 0.0
        self.centres = np.zeros((0, 2))
        self.radii = np.zeros(0)
        self.velocities = np.zeros((0, 2))
        self.static_centres = self.centres
        self.static_radii = self.radii
        self.poly_vertices = _NO_VERTICES
        self.poly_start = _NO_START
        self.has_moving = False
        self.saw_moving = False
        self.static_version = 0
        self._moving_centres = self.centres
        self._moving_radii = self.radii
        self._moving_velocities = self.velocities
        self._moving_speeds = self.radii
        self._observed = False
        none = (math.nan, self.centres)
        self._centres_at: tuple[tuple[float, np.ndarray], ...] = (none, none)
        self._radii_for: tuple[float, np.ndarray] = (math.nan, self.radii)

    # -- observations -------------------------------------------------------------------
    def observe(self, obstacles: Obstacles) -> bool:
        """Take in a new obstacle set; returns whether the static part (static circles
        or polygons) changed.

        Raises
        ------
        ValueError
            In ``"estimated"`` mode, for an observation earlier than the latest.
        """
        if self.mode == "known":
            velocities = obstacles.velocities
        else:
            velocities = self._estimate(obstacles)
        old = (self.static_centres, self.static_radii, self.poly_vertices, self.poly_start)
        first = not self._observed
        self._observed = True
        self.time = obstacles.time
        self.centres = np.ascontiguousarray(obstacles.centres, dtype=float)
        self.radii = np.ascontiguousarray(obstacles.radii, dtype=float)
        self.velocities = np.ascontiguousarray(velocities, dtype=float)
        self.poly_vertices = np.ascontiguousarray(obstacles.poly_vertices, dtype=float)
        self.poly_start = np.ascontiguousarray(obstacles.poly_start, dtype=np.int64)
        self._centres_at = ((math.nan, self.centres), (math.nan, self.centres))
        self._radii_for = (math.nan, self.radii)
        moving = np.any(self.velocities != 0.0, axis=1)
        self.has_moving = bool(moving.any())
        self.saw_moving |= self.has_moving
        if self.has_moving:
            still = ~moving
            self.static_centres = np.ascontiguousarray(self.centres[still])
            self.static_radii = np.ascontiguousarray(self.radii[still])
            self._moving_centres = np.ascontiguousarray(self.centres[moving])
            self._moving_radii = np.ascontiguousarray(self.radii[moving])
            self._moving_velocities = np.ascontiguousarray(self.velocities[moving])
            self._moving_speeds = np.hypot(*self._moving_velocities.T)
        else:
            self.static_centres, self.static_radii = self.centres, self.radii
        new = (self.static_centres, self.static_radii, self.poly_vertices, self.poly_start)
        changed = not all(a is b or np.array_equal(a, b) for a, b in zip(old, new, strict=True))
        self.static_version += changed and not first
        return first or changed

    def _estimate(self, obstacles: Obstacles) -> np.ndarray:
        """Finite-difference velocities (module docstring)."""
        m = obstacles.n_circles
        if not self._observed or len(self.radii) != m:
            return np.zeros((m, 2))
        dt = obstacles.time - self.time
        if dt < -TIME_EPS:
            raise ValueError(
                f"obstacles: time went backwards ({obstacles.time:g} s after "
                f"{self.time:g} s); obstacle_velocity = 'estimated' needs each "
                "observation's time (Obstacles.at(t) or Obstacles(..., time=t))"
            )
        if dt <= TIME_EPS:
            return self.velocities
        return (obstacles.centres - self.centres) / dt

    # -- where the moving circles are --------------------------------------------------
    def moving_centres(self, t: float) -> np.ndarray:
        """``(M_mov, 2)`` centres of the moving circles at time ``t`` (s)."""
        return self._moving_centres + self._moving_velocities * (t - self.time)

    @property
    def moving_velocities(self) -> np.ndarray:
        """``(M_mov, 2)`` velocities of the moving circles (m/s)."""
        return self._moving_velocities

    def moving_at(self, t: float, hold: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres at ``t`` and radii inflated by ``|v| · hold`` of the moving circles
        (the centres of the last two times and the radii of the last hold are kept)."""
        a, b = self._centres_at
        if a[0] == t:
            centres = a[1]
        elif b[0] == t:
            centres = b[1]
        else:
            centres = self.moving_centres(t)
            self._centres_at = ((t, centres), a)
        if hold == 0.0:
            return centres, self._moving_radii
        if self._radii_for[0] != hold:
            self._radii_for = (hold, self._moving_radii + self._moving_speeds * hold)
        return centres, self._radii_for[1]

    # -- exact clearance ---------------------------------------------------------------
    def static_clearance(self, points: np.ndarray) -> np.ndarray:
        """``(P,)`` signed distance (m) of every point ``(P, 2)`` to the nearest static
        obstacle edge; inf without one."""
        return clearance_kernel(
            points, self.static_centres, self.static_radii, self.poly_vertices,
            self.poly_start, 0.0,
        )  # fmt: skip

    def moving_clearance(self, points: np.ndarray, t: float, hold: float) -> np.ndarray:
        """``(P,)`` signed distance (m) of every point ``(P, 2)`` to the nearest moving
        circle at time ``t`` (s), inflated by ``|v| · hold`` (hold in s); inf without
        one."""
        centres, radii = self.moving_at(t, hold)
        return clearance_kernel(points, centres, radii, _NO_VERTICES, _NO_START, 0.0)

    def clearance(self, points: np.ndarray, t: float, hold: float) -> np.ndarray:
        """``(P,)`` signed distance (m) to the nearest obstacle edge of any kind, the
        moving circles at time ``t`` inflated by ``|v| · hold``."""
        out = self.static_clearance(points)
        if self.has_moving:
            np.minimum(out, self.moving_clearance(points, t, hold), out=out)
        return out

    def swept_clearance(
        self, points: np.ndarray, t: float, duration: float, hold: float
    ) -> np.ndarray:
        """``(P,)`` smallest signed distance (m) of every point ``(P, 2)`` to any moving
        circle during ``[t, t + duration]`` (s), inflated by ``|v| · hold``; inf without
        one."""
        if not self.has_moving:
            return np.full(len(points), np.inf)
        centres, radii = self.moving_at(t, hold)
        return swept_circles_clearance_kernel(
            points, centres, radii, self._moving_velocities, duration
        )

    def timed_clearance(self, points: np.ndarray, times: np.ndarray, grow: float) -> np.ndarray:
        """``(P,)`` signed distance (m) of point i ``(P, 2)`` to the nearest moving circle
        where it is at time ``times[i]`` (s), inflated by ``|v| · grow`` (grow in s);
        inf without one."""
        if not self.has_moving:
            return np.full(len(points), np.inf)
        return timed_clearance_kernel(
            points, times - self.time, self._moving_centres,
            self._moving_radii + self._moving_speeds * grow, self._moving_velocities,
        )  # fmt: skip

    def moving_near(self, point: np.ndarray, distance: float, t: float, duration: float) -> bool:
        """Whether a moving circle comes within ``distance`` (m) of ``point (2,)``
        during ``[t, t + duration]`` (s)."""
        if not self.has_moving:
            return False
        return bool(self.swept_clearance(point[None], t, duration, 0.0)[0] <= distance)

    # -- the obstacles of one QP step ----------------------------------------------------
    def candidates(
        self,
        preview: np.ndarray,
        distance: float,
        t0: float,
        t1: float,
        hold: float,
        with_moving: bool = True,
    ) -> Candidates:
        """The obstacles whose edge comes within ``distance`` (m) of a preview point
        ``(H, 2)`` while the horizon runs from ``t0`` to ``t1`` (s): static ones by
        their true distance, moving ones by their disc at t0 grown by
        ``|v| (t1 − t0 + hold)`` (:func:`~.model.gather_candidates`); the moving
        circles' centres are those at t0 and their radii inflated by ``|v| · hold``.
        ``with_moving = False`` leaves the moving ones out."""
        if with_moving and self.has_moving:
            centres, radii = self.moving_at(t0, hold)
            reach = radii + self._moving_speeds * (t1 - t0)
            velocities = self._moving_velocities
        else:
            centres, radii, reach, velocities = _NO_VERTICES, _NO_RADII, _NO_RADII, _NO_VERTICES
        return Candidates(
            *gather_candidates(
                preview, self.static_centres, self.static_radii, self.poly_vertices,
                self.poly_start, centres, radii, reach, velocities, distance,
            )
        )  # fmt: skip
