"""The affine map of the formation, in one place (``docs/method.md``, "Affine map").

Every robot's target is the image of its nominal offset r_i from the nominal leader
centroid: ``x_i = c + R(θ) diag(s_par, s_perp) r_i``. The followers' targets
``−L_ff⁻¹ L_fl p_l`` are that same image, because ``L r = 0`` is invariant under affine
maps. :func:`affine_image` is the reference; :func:`affine_image_kernel` its compiled
twin for compiled loops (tested equal).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Directions sampled when looking for the formation's narrowest side.
_N_DIRECTIONS = 360


def formation_offsets(nominal: np.ndarray, n_leaders: int) -> np.ndarray:
    """Every robot's nominal offset r_i from the nominal leader centroid, ``(N, 2)`` (m)."""
    r = np.asarray(nominal, dtype=float)
    return r - r[:n_leaders].mean(axis=0)


def min_half_width(offsets: np.ndarray) -> float:
    """Smallest one-sided extent of the formation about its leader centroid (m).

    ``min over unit u of max_i |u · r_i|``: the formation placed on a path, rotated to
    its best heading, reaches at least this far to one side of the path.
    """
    ang = np.linspace(0.0, np.pi, _N_DIRECTIONS, endpoint=False)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    return float(np.abs(offsets @ u.T).max(axis=0).min())


def max_reach(offsets: np.ndarray) -> float:
    """Leader centroid to the farthest nominal robot (m): the default threshold
    ``k_dmax`` of the paper's scale rule."""
    return float(np.max(np.linalg.norm(offsets, axis=1)))


def affine_image(
    centre: np.ndarray, offsets: np.ndarray, theta: float, s_par: float, s_perp: float
) -> np.ndarray:
    """``centre + R(θ) diag(s_par, s_perp) r`` for offsets ``(K, 2)`` → ``(K, 2)`` (m).

    Parameters
    ----------
    centre
        ``(2,)`` image of the leader centroid (m).
    offsets
        ``(K, 2)`` nominal offsets r (m).
    theta
        Rotation θ (rad).
    s_par, s_perp
        Scales along and across the formation's own x axis.
    """
    c, s = math.cos(theta), math.sin(theta)
    x = offsets[:, 0] * s_par
    y = offsets[:, 1] * s_perp
    return np.column_stack([centre[0] + c * x - s * y, centre[1] + s * x + c * y])


@numba.njit(cache=True)
def affine_image_kernel(
    cx: float, cy: float, offsets: np.ndarray, theta: float, s_par: float, s_perp: float
) -> np.ndarray:
    """Compiled twin of :func:`affine_image` (centre given as ``cx, cy``)."""
    c, s = math.cos(theta), math.sin(theta)
    out = np.empty((offsets.shape[0], 2))
    for i in range(offsets.shape[0]):
        x, y = offsets[i, 0] * s_par, offsets[i, 1] * s_perp
        out[i, 0] = cx + c * x - s * y
        out[i, 1] = cy + s * x + c * y
    return out


@numba.njit(cache=True)
def leader_centroid(positions: np.ndarray, n_leaders: int) -> tuple[float, float]:
    """The leaders' centroid p_cm ``(cx, cy)`` (m): the mean of the first ``n_leaders``
    points of ``positions (N, 2)`` (m), summed in order as NumPy's ``mean(axis=0)`` does
    (NaN for ``n_leaders = 0``)."""
    if n_leaders == 0:
        return math.nan, math.nan
    cx, cy = positions[0, 0], positions[0, 1]
    for i in range(1, n_leaders):
        cx += positions[i, 0]
        cy += positions[i, 1]
    return cx / n_leaders, cy / n_leaders
