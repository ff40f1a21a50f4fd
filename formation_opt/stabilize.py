"""The stabilising diagonal D of the no-feedforward follower law (paper Eqs. 7–9).

Without neighbour-acceleration feedforward the follower error obeys
``δp̈ = −D L_ff (k_p δp + k_v δṗ)``, which needs every eigenvalue of ``D L_ff`` in the
open right half-plane. By Fisher–Fuller (and Ballantine's constructive proof), such a
diagonal D exists when every leading principal minor of L_ff is nonzero: choose
``d_1, d_2, …`` one at a time, the sign of ``d_k`` that of ``det L_k / det L_{k−1}`` and
its magnitude small enough that the ``k − 1`` eigenvalues already placed stay in the
right half-plane while the new one enters it.
"""

from __future__ import annotations

import numpy as np

from formation_opt.errors import FormationGraphError

#: Every eigenvalue of D L_ff must have real part at least this (relative to ‖L_ff‖).
MIN_REAL_PART = 1e-3


def leading_minors(matrix: np.ndarray) -> np.ndarray:
    """Leading principal minors ``det M[:k, :k]`` for k = 1..n."""
    return np.array([np.linalg.det(matrix[:k, :k]) for k in range(1, len(matrix) + 1)])


def stabilising_d(l_ff: np.ndarray, max_halvings: int = 60) -> np.ndarray:
    """Construct a diagonal D (returned as its diagonal) with ``Re eig(D L_ff) > 0``.

    Parameters
    ----------
    l_ff
        ``(N_f, N_f)`` follower block of the signed Laplacian.
    max_halvings
        How many times the magnitude of each new ``d_k`` may be halved.

    Returns
    -------
    numpy.ndarray
        ``(N_f,)`` diagonal of D.

    Raises
    ------
    FormationGraphError
        When a leading principal minor is (numerically) zero, so the construction does
        not apply in this ordering of the followers.
    """
    n = len(l_ff)
    minors = leading_minors(l_ff)
    scale = max(np.abs(l_ff).max(), 1e-12)
    for k, m in enumerate(minors):
        if abs(m) < 1e-10 * scale ** (k + 1):
            raise FormationGraphError(
                "formation.edges",
                f"leading principal minor {k + 1} of L_ff is zero, so no stabilising "
                "diagonal D can be built by the Fisher–Fuller construction in this order",
            )
    d = np.zeros(n)
    ratios = minors / np.r_[1.0, minors[:-1]]
    for k in range(n):
        magnitude = 1.0
        for _ in range(max_halvings):
            d[k] = np.sign(ratios[k]) * magnitude
            block = d[: k + 1, None] * l_ff[: k + 1, : k + 1]
            if np.linalg.eigvals(block).real.min() > MIN_REAL_PART * scale * magnitude:
                break
            magnitude /= 2.0
        else:
            raise FormationGraphError(
                "formation.edges", f"could not place eigenvalue {k + 1} of D L_ff in the RHP"
            )
    return d / np.abs(d).max()
