"""The stabilising diagonal D of the no-feedforward follower law (paper Eqs. 7–9).

Without neighbour-acceleration feedforward the follower error obeys
``δp̈ = −D L_ff (k_p δp + k_v δṗ)``, which needs every eigenvalue of ``D L_ff`` in the
open right half-plane.

Construction (Fisher–Fuller 1958; Ballantine's constructive proof, 1970)
------------------------------------------------------------------------
If every leading principal minor ``Δ_k = det L[:k, :k]`` of L_ff is nonzero (possibly
after a symmetric reordering ``P L_ff Pᵀ`` of the followers), choose ``d_1, d_2, …`` one
at a time: for the ``k × k`` block ``D_k L_k`` with ``d_k → 0`` the ``k − 1`` eigenvalues
already placed stay where they were while the new one is ``≈ d_k Δ_k / Δ_{k−1}``. So
``d_k`` takes the sign of ``Δ_k / Δ_{k−1}`` and a magnitude halved until every eigenvalue
of the block has a positive real part (at least a quarter of the smaller of the previous
block's smallest real part and the new eigenvalue's predicted real part). D is finally
scaled to ``max |d_i| = 1``.

When no D exists
----------------
The condition is sufficient, not necessary. A certificate that *no* diagonal D works:
the characteristic polynomial of ``D L_ff`` has coefficients
``E_k(D L_ff) = Σ_{|S|=k} (Π_{i∈S} d_i) det L_ff[S, S]``, and all eigenvalues in the right
half-plane needs every ``E_k > 0``. If every ``k × k`` principal minor of L_ff is zero,
``E_k = 0`` for every D, so none exists. :func:`analyse_diagonal_stabilisation` reports
which case holds.

Loop stability needs more than ``Re μ > 0``
-------------------------------------------
For an eigenvalue μ of D L_ff the loop's poles are the roots of ``λ² + k_v μ λ + k_p μ``.
With k_p > 0, these are in the left half-plane iff ``Re μ > 0`` and
``k_v² Re(μ) |μ|² > k_p Im(μ)²`` (Hurwitz test for complex coefficients). A complex μ
therefore needs D large enough; :func:`min_d_scale` gives the factor.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from formation_opt.errors import FormationGraphError

#: Every eigenvalue of D L_ff must have real part at least this (relative to ‖L_ff‖).
MIN_REAL_PART = 1e-3
#: A principal minor below this (relative to ‖L_ff‖^k) counts as zero.
MINOR_TOL = 1e-10
#: Orderings are searched exhaustively up to this many followers, greedily beyond.
MAX_EXHAUSTIVE = 8


def leading_minors(matrix: np.ndarray) -> np.ndarray:
    """Leading principal minors ``det M[:k, :k]`` for k = 1..n."""
    return np.array([np.linalg.det(matrix[:k, :k]) for k in range(1, len(matrix) + 1)])


@dataclass(frozen=True)
class DiagonalStabilisation:
    """What :func:`analyse_diagonal_stabilisation` found.

    Attributes
    ----------
    exists
        True: a D was constructed; False: proven impossible; None: the Fisher–Fuller
        condition fails in every ordering and no certificate of impossibility was found.
    d
        ``(N_f,)`` diagonal of D in the followers' own order, or None.
    order
        The follower ordering (0-based, within the followers) whose leading minors are
        all nonzero, or None.
    minors
        Leading principal minors of L_ff in its given order.
    ordered_minors
        Leading principal minors in ``order`` (None without an ordering).
    eig_l_ff, eig_d_l_ff
        Eigenvalues of L_ff and of D L_ff (the latter None without D).
    reason
        One sentence a person reads: how D was built, or why there is none.
    """

    exists: bool | None
    d: np.ndarray | None
    order: list[int] | None
    minors: np.ndarray
    ordered_minors: np.ndarray | None
    eig_l_ff: np.ndarray
    eig_d_l_ff: np.ndarray | None
    reason: str


def _scale(l_ff: np.ndarray) -> float:
    return float(max(np.abs(l_ff).max(), 1e-12))


def _is_zero_minor(value: float, k: int, scale: float) -> bool:
    return abs(value) < MINOR_TOL * scale**k


def find_minor_ordering(l_ff: np.ndarray) -> list[int] | None:
    """A symmetric reordering of the followers whose leading principal minors are all
    nonzero (the identity when it works), or None if there is none.

    Exhaustive for up to :data:`MAX_EXHAUSTIVE` followers; depth-first with pruning
    beyond (each prefix must already have a nonzero minor), which is also exhaustive but
    stops at the first success.
    """
    n = len(l_ff)
    scale = _scale(l_ff)

    def ok(prefix: list[int]) -> bool:
        sub = l_ff[np.ix_(prefix, prefix)]
        return not _is_zero_minor(float(np.linalg.det(sub)), len(prefix), scale)

    if all(ok(list(range(k))) for k in range(1, n + 1)):
        return list(range(n))
    if n <= MAX_EXHAUSTIVE:
        for perm in itertools.permutations(range(n)):
            if all(ok(list(perm[:k])) for k in range(1, n + 1)):
                return list(perm)
        return None

    def extend(prefix: list[int]) -> list[int] | None:
        if len(prefix) == n:
            return prefix
        for j in range(n):
            if j not in prefix and ok([*prefix, j]):
                found = extend([*prefix, j])
                if found is not None:
                    return found
        return None

    return extend([])


def _zero_minor_order(l_ff: np.ndarray) -> int | None:
    """Smallest k for which every k × k principal minor of L_ff is zero (None if no such
    k, or if there are too many subsets to check)."""
    n = len(l_ff)
    scale = _scale(l_ff)
    for k in range(1, n + 1):
        subsets = itertools.combinations(range(n), k)
        if n > 16:
            return None
        if all(_is_zero_minor(float(np.linalg.det(l_ff[np.ix_(s, s)])), k, scale) for s in subsets):
            return k
    return None


def _ballantine(l_ff: np.ndarray, max_halvings: int) -> np.ndarray:
    """Ballantine's sequential construction for a matrix whose leading minors are all
    nonzero (in the given order). Returns D's diagonal, ``max |d| = 1``."""
    n = len(l_ff)
    minors = leading_minors(l_ff)
    ratios = minors / np.r_[1.0, minors[:-1]]
    d = np.zeros(n)
    prev_min = np.inf
    for k in range(n):
        magnitude = 1.0
        for _ in range(max_halvings):
            d[k] = np.sign(ratios[k]) * magnitude
            block = d[: k + 1, None] * l_ff[: k + 1, : k + 1]
            re_min = float(np.linalg.eigvals(block).real.min())
            wanted = 0.25 * min(prev_min, magnitude * abs(ratios[k]))
            if re_min > wanted:
                prev_min = re_min
                break
            magnitude /= 2.0
        else:
            raise FormationGraphError(
                "formation.edges",
                f"could not place eigenvalue {k + 1} of D L_ff in the right half-plane "
                f"after {max_halvings} halvings (L_ff is badly conditioned)",
            )
    return d / np.abs(d).max()


def analyse_diagonal_stabilisation(
    l_ff: np.ndarray, max_halvings: int = 60
) -> DiagonalStabilisation:
    """Check the Fisher–Fuller condition, construct D, verify ``eig(D L_ff)``.

    Never raises for a square finite matrix: when no D can be built, ``exists`` is
    False or None and ``reason`` says why.

    Parameters
    ----------
    l_ff
        ``(N_f, N_f)`` follower block of the signed Laplacian.
    max_halvings
        How many times the magnitude of each new ``d_k`` may be halved.

    Raises
    ------
    ValueError
        When ``l_ff`` is not a finite square matrix.
    """
    l_ff = np.asarray(l_ff, dtype=float)
    if l_ff.ndim != 2 or l_ff.shape[0] != l_ff.shape[1] or not np.isfinite(l_ff).all():
        raise ValueError(f"L_ff must be a finite square matrix, got shape {l_ff.shape}")
    n = len(l_ff)
    minors = leading_minors(l_ff)
    eig_l = np.linalg.eigvals(l_ff)
    scale = _scale(l_ff)
    if _is_zero_minor(float(np.linalg.det(l_ff)), n, scale):
        return DiagonalStabilisation(
            False, None, None, minors, None, eig_l, None,
            "L_ff is singular, so D L_ff has a zero eigenvalue for every D: no "
            "stabilising D exists (and the follower targets are not defined).",
        )  # fmt: skip
    order = find_minor_ordering(l_ff)
    if order is None:
        k = _zero_minor_order(l_ff)
        if k is not None:
            reason = (
                f"every {k}×{k} principal minor of L_ff is zero, so the coefficient E_{k} "
                f"of the characteristic polynomial of D L_ff is zero for every diagonal D; "
                "a matrix with all eigenvalues in the right half-plane needs E_k > 0, so "
                "no stabilising D exists."
            )
            exists: bool | None = False
        else:
            reason = (
                "no ordering of the followers has all leading principal minors nonzero, "
                "so the Fisher–Fuller construction does not apply; this condition is "
                "only sufficient, and no certificate of impossibility was found either."
            )
            exists = None
        return DiagonalStabilisation(exists, None, None, minors, None, eig_l, None, reason)
    p = np.asarray(order)
    d_perm = _ballantine(l_ff[np.ix_(p, p)], max_halvings)
    d = np.empty(n)
    d[p] = d_perm
    eig_dl = np.linalg.eigvals(d[:, None] * l_ff)
    ordered = leading_minors(l_ff[np.ix_(p, p)])
    how = (
        "in the followers' own order"
        if order == list(range(n))
        else f"after reordering the followers as {order}"
    )
    reason = (
        f"all leading principal minors of L_ff are nonzero {how}, so D was built by "
        f"Ballantine's construction; min Re eig(D L_ff) = {eig_dl.real.min():.4g} > 0."
    )
    return DiagonalStabilisation(True, d, order, minors, ordered, eig_l, eig_dl, reason)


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
        ``(N_f,)`` diagonal of D, scaled to ``max |d_i| = 1``.

    Raises
    ------
    FormationGraphError
        When no ordering of the followers has all leading principal minors nonzero (the
        message says whether a D is provably impossible), or L_ff is singular.
    """
    result = analyse_diagonal_stabilisation(l_ff, max_halvings)
    if result.d is None:
        raise FormationGraphError(
            "formation.edges",
            f"no stabilising diagonal D for the no_feedforward law: {result.reason} "
            'Use follower_law = "exact" or "delayed", or change the graph.',
        )
    return result.d


def loop_stable_for_mu(mu: np.ndarray, kp: float, kv: float) -> bool:
    """True when every root of ``λ² + k_v μ λ + k_p μ`` is in the open left half-plane,
    for every μ in ``mu`` (computed from the roots, not the closed-form test)."""
    for m in np.atleast_1d(mu):
        if np.roots([1.0, kv * m, kp * m]).real.max() >= 0:
            return False
    return True


def min_d_scale(mu: np.ndarray, kp: float, kv: float) -> float | None:
    """Smallest factor c such that ``c D`` makes the no-feedforward loop stable, given
    the eigenvalues μ of D L_ff (every eigenvalue of ``c D L_ff`` is ``c μ``).

    Returns 0 when any c > 0 works (all μ real and positive), None when no c does
    (some ``Re μ ≤ 0``, or ``k_p ≤ 0`` or ``k_v ≤ 0``). Derived from
    ``k_v² c Re(μ) |μ|² > k_p Im(μ)²``.
    """
    mu = np.atleast_1d(np.asarray(mu, dtype=complex))
    if kp <= 0 or kv <= 0 or mu.real.min() <= 0:
        return None
    need = kp * mu.imag**2 / (kv**2 * mu.real * np.abs(mu) ** 2)
    return float(need.max())


def gain_scaled_d(d: np.ndarray, l_ff: np.ndarray, kp: float, kv: float) -> np.ndarray:
    """``d`` scaled up, if the gains need it, so the no-feedforward loop is stable.

    Re eig(D L_ff) > 0 is not enough when an eigenvalue μ is complex: the loop also needs
    ``k_v² Re(μ)|μ|² > k_p Im(μ)²``, which scaling D by c > :func:`min_d_scale` gives.
    ``d`` is returned unchanged when it already satisfies it (or no scale can help);
    otherwise it is scaled by twice the minimum, for margin.
    """
    need = min_d_scale(np.linalg.eigvals(d[:, None] * l_ff), kp, kv)
    if need is None or need < 1.0:
        return d
    return d * 2.0 * need
