"""Where along its path the optimised controller's plan is.

The centre of the formation moves *continuously* along the planned centroid path, by
arc length ``φ · speed · T`` per solve (T the time the solve covers, φ the lag
governor's throttle): no path-point jumps, since a jump of one path spacing in one
control step needs a shape change far beyond the rate limits.
"""

from __future__ import annotations

import math

import numpy as np

from formation_opt.control.mpc.model import path_preview


class PathProgress:
    """The path as arc-length functions, and the arc length the plan has reached.

    Parameters
    ----------
    points
        ``(K, 2)`` path points (m); repeated points are dropped.
    tangent_step
        Half the span of the central differences of the tangents (m; at least 1 mm is
        used).

    Attributes
    ----------
    points
        ``(K', 2)`` the distinct path points (m).
    arc
        ``(K',)`` arc length of each point (m).
    length
        Arc length of the whole path (m).
    tangent_step
        Half-span of the tangents' central differences (m).
    sigma
        Arc length the plan's centre has reached (m).
    index
        Index of the last path point at or before ``sigma``.
    """

    def __init__(self, points: np.ndarray, tangent_step: float) -> None:
        path = np.asarray(points, dtype=float)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        keep = np.r_[True, seg > 1e-12]
        self.points = np.ascontiguousarray(path[keep])
        self.arc = np.r_[0.0, np.cumsum(seg[seg > 1e-12])]
        self.length = float(self.arc[-1])
        self.tangent_step = max(tangent_step, 1e-3)
        self.sigma = 0.0
        self.index = 0

    @property
    def done(self) -> bool:
        """Whether the plan's centre is at the end of the path."""
        return self.sigma >= self.length

    def move_to(self, sigma: float) -> None:
        """Set the reached arc length to ``sigma`` (m) and the path index with it."""
        self.sigma = sigma
        self.index = int(np.searchsorted(self.arc, sigma + 1e-9, side="right") - 1)
        if sigma >= self.length:
            self.index = len(self.points) - 1

    def point(self, sigma: np.ndarray) -> np.ndarray:
        """Path points ``(K, 2)`` at arc lengths ``sigma (K,)`` (m), clipped to the path."""
        sg = np.clip(sigma, 0.0, self.length)
        return np.column_stack(
            [np.interp(sg, self.arc, self.points[:, 0]), np.interp(sg, self.arc, self.points[:, 1])]
        )

    def tangent(self, sigma: np.ndarray, theta: float) -> np.ndarray:
        """Unit path tangents ``(K, 2)`` at ``sigma (K,)`` (m): central differences over
        ``±tangent_step``; the heading ``theta`` (rad) where the path has no length."""
        step = self.tangent_step
        lo = np.clip(sigma - step, 0.0, max(self.length - 2 * step, 0.0))
        hi = np.clip(lo + 2 * step, 0.0, self.length)
        d = self.point(hi) - self.point(lo)
        norm = np.linalg.norm(d, axis=1)
        fallback = np.array([math.cos(theta), math.sin(theta)])
        return np.where(norm[:, None] > 1e-9, d / np.maximum(norm, 1e-12)[:, None], fallback)

    def preview(self, sigma: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points ``(H, 2)`` (m), unit tangents ``(H, 2)`` and unwrapped headings
        ``(H,)`` (rad, starting near ``theta``) at arc lengths ``sigma (H,)`` (m): the
        compiled equivalent of :meth:`point` and :meth:`tangent`."""
        return path_preview(self.arc, self.points, sigma, self.tangent_step, theta)
