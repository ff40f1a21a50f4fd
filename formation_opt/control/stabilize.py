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

The discrete loop needs D chosen with the step
-----------------------------------------------
The simulator integrates with semi-implicit Euler at step h, so each eigenvalue μ of
D L_ff gives a pair of discrete poles, the roots of
``z² − (2 − h k_v μ − h² k_p μ) z + (1 − h k_v μ)`` (:func:`discrete_mode_radius`). D too
small leaves the continuous condition above unmet; D too large puts ``h k_v μ`` beyond
what the step allows. The two can conflict, so :func:`d_for_step` keeps the constructed D
when its discrete loop is stable, and otherwise searches: first scalings ``c D``, then a
local search over the magnitudes ``|d_i|`` (Nelder–Mead on ``log |d_i|`` with the signs
of the construction and, for up to :data:`MAX_SIGN_PATTERN_FOLLOWERS` followers, every
other sign pattern; the smallest spectral radius wins, or the first D whose stability
margin is half the exact law's). When nothing is found it says so: no D
found does not prove that none exists.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from formation_opt.core.errors import FormationGraphError

#: A principal minor counts as zero when its block's condition number exceeds 1/MINOR_TOL
#: (leading minors: when the elimination's pivot is below MINOR_TOL relative to what
#: remains to be eliminated).
MINOR_TOL = 1e-10
#: Orderings are searched exhaustively up to this many followers, greedily beyond.
MAX_EXHAUSTIVE = 8
#: A discrete loop is stable when its spectral radius is below 1 − STABILITY_TOL (a
#: continuous one when every pole has real part below −STABILITY_TOL, 1/s).
STABILITY_TOL = 1e-9
#: Scalings c of D tried by :func:`d_for_step` (log-spaced over this range, then refined).
D_SCALE_RANGE = (1e-3, 1e3)
#: Every sign pattern of D is tried by the local search up to this many followers.
MAX_SIGN_PATTERN_FOLLOWERS = 6


def leading_minors(matrix: np.ndarray) -> np.ndarray:
    """Leading principal minors ``det M[:k, :k]`` for k = 1..n (see
    :func:`leading_minors_and_zeros`)."""
    return leading_minors_and_zeros(matrix)[0]


def leading_minors_and_zeros(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leading principal minors and which of them count as zero.

    One Gaussian elimination without row exchanges: ``Δ_k`` is the product of its first
    k pivots (O(n³) for all of them), and ``Δ_k`` counts as zero when the k-th pivot is
    below :data:`MINOR_TOL` relative to the largest entry still to be eliminated (the
    k × k block is then numerically singular). From the first zero on, the minors are
    determinants and the zeros condition-number tests (:func:`_is_zero_minor`).
    """
    a = np.array(matrix, dtype=float)
    n = len(a)
    minors, zero = np.empty(n), np.zeros(n, bool)
    prod = 1.0
    for k in range(n):
        piv = a[k, k]
        if abs(piv) <= MINOR_TOL * max(float(np.abs(a[k:, k:]).max()), 1e-300):
            for j in range(k, n):
                sub = np.asarray(matrix, float)[: j + 1, : j + 1]
                minors[j], zero[j] = np.linalg.det(sub), _is_zero_minor(sub)
            return minors, zero
        prod *= piv
        minors[k] = prod
        a[k + 1 :, k + 1 :] -= np.outer(a[k + 1 :, k] / piv, a[k, k + 1 :])
    return minors, zero


def _is_zero_minor(sub: np.ndarray) -> bool:
    """Whether the principal submatrix ``sub`` is numerically singular (condition
    number above 1 / :data:`MINOR_TOL`), i.e. its minor counts as zero."""
    return not np.isfinite(c := np.linalg.cond(sub)) or c > 1.0 / MINOR_TOL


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


def find_minor_ordering(l_ff: np.ndarray) -> list[int] | None:
    """A symmetric reordering of the followers whose leading principal minors are all
    nonzero (the identity when it works), or None if there is none.

    Exhaustive for up to :data:`MAX_EXHAUSTIVE` followers; depth-first with pruning
    beyond (each prefix must already have a nonzero minor), which is also exhaustive but
    stops at the first success.
    """
    n = len(l_ff)

    def ok(prefix: list[int]) -> bool:
        return not _is_zero_minor(l_ff[np.ix_(prefix, prefix)])

    if not leading_minors_and_zeros(l_ff)[1].any():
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
    for k in range(1, n + 1):
        subsets = itertools.combinations(range(n), k)
        if n > 16:
            return None
        if all(_is_zero_minor(l_ff[np.ix_(s, s)]) for s in subsets):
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
            triangular = not np.any(np.triu(block, 1))  # e.g. a graph without cycles
            re_min = float((np.diag(block) if triangular else np.linalg.eigvals(block)).real.min())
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
    if _is_zero_minor(l_ff):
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


def discrete_mode_radius(mu: np.ndarray, kp: float, kv: float, dt: float) -> np.ndarray:
    """Spectral radius of each mode of the discrete no-feedforward loop.

    Each eigenvalue μ of D L_ff gives the 2 × 2 block ``δv⁺ = δv − h μ (k_p δp + k_v δv)``,
    ``δp⁺ = δp + h δv⁺``, whose poles are the roots of
    ``z² − (2 − h k_v μ − h² k_p μ) z + (1 − h k_v μ)`` (μ = 1 is the exact law).

    Parameters
    ----------
    mu
        Eigenvalues of D L_ff (any shape, complex).
    kp, kv
        Gains k_p (1/s²), k_v (1/s).
    dt
        Step h (s).

    Returns
    -------
    numpy.ndarray
        ``max |z|`` of each mode, the shape of ``mu``.
    """
    mu = np.asarray(mu, dtype=complex)
    b = 2.0 - dt * kv * mu - dt * dt * kp * mu
    c = 1.0 - dt * kv * mu
    root = np.sqrt(b * b - 4.0 * c)
    # the larger root without cancellation, the other from the product of the roots
    q = np.where(np.abs(b + root) >= np.abs(b - root), b + root, b - root) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        other = np.where(q != 0, c / np.where(q != 0, q, 1.0), 0.0)
    return np.maximum(np.abs(q), np.abs(other))


def discrete_loop_radius(d: np.ndarray, l_ff: np.ndarray, kp: float, kv: float, dt: float) -> float:
    """Spectral radius of the discrete no-feedforward loop with diagonal ``d`` at step
    ``dt`` (s): the largest :func:`discrete_mode_radius` over the eigenvalues of D L_ff."""
    mu = np.linalg.eigvals(np.asarray(d, dtype=float)[:, None] * l_ff)
    return float(discrete_mode_radius(mu, kp, kv, dt).max())


@dataclass(frozen=True)
class StepChoiceOfD:
    """What :func:`d_for_step` chose.

    Attributes
    ----------
    d
        ``(N_f,)`` diagonal of D to use (the best found even when none is stable).
    spectral_radius
        Of the discrete no-feedforward loop with this D.
    stable
        ``spectral_radius < 1 − STABILITY_TOL``.
    changed
        Whether ``d`` differs from the D given to :func:`d_for_step`.
    how
        One sentence a person reads: which D, and why.
    """

    d: np.ndarray
    spectral_radius: float
    stable: bool
    changed: bool
    how: str


def d_for_step(d: np.ndarray, l_ff: np.ndarray, kp: float, kv: float, dt: float) -> StepChoiceOfD:
    """A D whose *discrete* no-feedforward loop is stable at step ``dt``, starting from
    ``d`` (see the module docstring for the search).

    ``d`` is returned unchanged when its discrete loop is already stable. Otherwise the
    first stable D of: the scaling ``c d`` with the smallest spectral radius (c in
    :data:`D_SCALE_RANGE`), then a Nelder–Mead search over ``log |d_i|``. When none is
    stable the one with the smallest spectral radius is returned with ``stable=False``.

    Parameters
    ----------
    d
        ``(N_f,)`` a stabilising D (e.g. :func:`gain_scaled_d` of :func:`stabilising_d`).
    l_ff
        ``(N_f, N_f)`` follower block of the signed Laplacian.
    kp, kv
        Gains k_p (1/s²), k_v (1/s).
    dt
        Step h (s).
    """
    d = np.asarray(d, dtype=float)
    limit = 1.0 - STABILITY_TOL
    radius0 = discrete_loop_radius(d, l_ff, kp, kv, dt)
    if radius0 < limit:
        return StepChoiceOfD(d, radius0, True, False,
                             f"the constructed D is stable at dt = {dt:g} s")  # fmt: skip
    before = f"the constructed D has spectral radius {radius0:.6g} at dt = {dt:g} s"
    if kp <= 0 or kv <= 0:
        return StepChoiceOfD(d, radius0, False, False,
                             f"{before}; no D helps while k_p or k_v is not positive")  # fmt: skip
    scales = np.geomspace(*D_SCALE_RANGE, 121)
    radii = np.array([discrete_loop_radius(c * d, l_ff, kp, kv, dt) for c in scales])
    k = int(radii.argmin())
    best_c, best_r = float(scales[k]), float(radii[k])
    fine = np.geomspace(scales[max(k - 1, 0)], scales[min(k + 1, len(scales) - 1)], 41)
    for c in fine:
        r = discrete_loop_radius(c * d, l_ff, kp, kv, dt)
        if r < best_r:
            best_c, best_r = float(c), r
    if best_r < limit:  # refine the stable scaling (its own signs only: cheap)
        best_d, best = _search_magnitudes([best_c * d], l_ff, kp, kv, dt, all_signs=False)
        if best < best_r:
            return StepChoiceOfD(best_d, best, True, True,
                                 f"{before}; scaled by {best_c:.4g} (spectral radius "
                                 f"{best_r:.6g}), then refined by a local search over |d_i| "
                                 f"(spectral radius {best:.6g})")  # fmt: skip
        return StepChoiceOfD(best_c * d, best_r, True, True,
                             f"{before}; scaled by {best_c:.4g} (spectral radius {best_r:.6g})")  # fmt: skip
    starts = [d] if best_c in (scales[0], scales[-1]) else [d, best_c * d]
    best_d, best = _search_magnitudes(starts, l_ff, kp, kv, dt)
    if best < limit:
        return StepChoiceOfD(best_d, best, True, True,
                             f"{before} and no scaling of it is stable; a local search over "
                             f"|d_i| found one with spectral radius {best:.6g}")  # fmt: skip
    if best_r <= best:
        best_d, best = best_c * d, best_r
    return StepChoiceOfD(
        best_d, best, False, True,
        f"impossible at this dt: {before}, and no scaling of it nor any D found by a local "
        f"search over |d_i| is stable (best spectral radius {best:.6g}); a smaller "
        "control.dt, other gains or the exact or delayed law may be",
    )  # fmt: skip


def _search_magnitudes(
    starts: list[np.ndarray],
    l_ff: np.ndarray,
    kp: float,
    kv: float,
    dt: float,
    all_signs: bool = True,
) -> tuple[np.ndarray, float]:
    """Nelder–Mead over ``log |d_i|`` for the smallest discrete spectral radius, from each
    of ``starts`` with its signs and (``all_signs``, few followers only) every other sign
    pattern; the best of all, or the first whose stability margin ``1 − radius`` is at
    least half the exact law's at this step."""
    from scipy.optimize import minimize  # import cost paid only when the search runs

    n = len(starts[0])
    signs = [np.where(starts[0] < 0, -1.0, 1.0)]
    if all_signs and n <= MAX_SIGN_PATTERN_FOLLOWERS:
        signs += [np.array(p, float) for p in itertools.product((1.0, -1.0), repeat=n)
                  if not np.array_equal(p, signs[0])]  # fmt: skip
    best_d, best = starts[0], discrete_loop_radius(starts[0], l_ff, kp, kv, dt)
    # good enough: half the stability margin of the exact law (D L_ff = I) at this step
    enough = 1.0 - 0.5 * (1.0 - float(discrete_mode_radius(1.0, kp, kv, dt)))
    for start in starts:
        x0 = np.log(np.maximum(np.abs(start), 1e-12))
        for sign in signs:
            res = minimize(
                lambda x, s=sign: discrete_loop_radius(s * np.exp(x), l_ff, kp, kv, dt),
                x0, method="Nelder-Mead",
                options={"xatol": 1e-4, "fatol": 1e-9, "maxfev": 200 * n + 200},
            )  # fmt: skip
            if res.fun < best:
                best_d, best = sign * np.exp(res.x), float(res.fun)
            if best <= enough:
                return best_d, best
    return best_d, best
