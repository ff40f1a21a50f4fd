"""Modal reduction of the follower loops: their poles from small blocks, one per
eigenvalue of a follower-sized matrix, instead of one eigenvalue problem of the whole loop.

Every block of a follower loop's ``A`` (:func:`analysis.models.loop_a`,
:func:`analysis.models.delay_step_matrices`) is a polynomial in the law's matrices. When
all of them are polynomials in **one** ``N_f × N_f`` matrix X, a Schur form
``X = U T U*`` makes ``A`` unitarily similar to a block-triangular matrix whose diagonal
blocks are the same polynomials evaluated at the eigenvalues x of X. So ``eig(A)`` is
the union of the eigenvalues of ``N_f`` blocks of size 2 or 3 (or ``2 + 2m``,
``3 + 3m`` with a delay of m steps), exactly — no diagonalisability needed.

Which X (checked on the matrices, not assumed from the law's name; ``Λ = diag L_ff``,
``O = L_ff − Λ``):

- no delay: with ``F_f = 0`` (exact, no-feedforward) X = ``M L_ff``; with
  ``M L_ff = I − F_f`` (delayed) X = ``F_f``;
- with a delay: ``M Λ = c I`` and ``F_f = α M O`` (delayed; no-feedforward when ``D Λ``
  is a multiple of I) X = ``M O``; ``F_f = 0`` and ``M Λ + M O = c I`` (exact) X = ``M Λ``.
  Otherwise (no-feedforward with a general D) no reduction applies and callers use the
  full model.

Eigenvalues of X: when the followers' graph has no cycle, X is triangular in a
topological order of the followers, and its eigenvalues are its diagonal — exactly,
where a general eigenvalue routine would smear a repeated (defective) eigenvalue over a
circle of radius ~ε^(1/k). Equal eigenvalues (to 1e-9 relative) are grouped, so a
200-robot grid needs one block where the full loop has 394 states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.models import delay_step_matrices, loop_a
from formation_opt.control.dynamics import FollowerLaw
from formation_opt.core.formation import Formation

#: Two matrices agree when every entry differs by at most this, relative to the larger.
MATCH_TOL = 1e-12
#: Eigenvalues closer than this (relative to the largest, or absolute below 1) are grouped.
GROUP_TOL = 1e-9


@dataclass(frozen=True)
class LoopModes:
    """The modal blocks of a follower loop without delay: block i has ``M L_ff → ml[i]``
    and ``F_f → ff[i]`` (1 × 1) and occurs ``count[i]`` times."""

    ml: np.ndarray
    ff: np.ndarray
    count: np.ndarray
    a_prev: bool

    def a(self, kp, kv, h) -> np.ndarray:
        """Blocks ``(..., q, s, s)`` of :func:`~analysis.models.loop_a` (``kp``, ``kv``,
        ``h`` broadcast as there, against ``(..., q)``)."""
        return loop_a(self.ml[:, None, None], self.ff[:, None, None], kp, kv, h, self.a_prev)


@dataclass(frozen=True)
class DelayModes:
    """The modal blocks of a follower loop with delayed neighbour states: block i has
    ``M Λ → own[i]``, ``M O → nb[i]``, ``F_f → ff[i]`` and occurs ``count[i]`` times."""

    own: np.ndarray
    nb: np.ndarray
    ff: np.ndarray
    count: np.ndarray
    impulse: bool

    @property
    def delay_free(self) -> bool:
        """Every block's delayed neighbour terms vanish (every ``M O`` and ``F_f`` mode is
        0, e.g. the exact law on followers whose graph has no cycle: the delayed terms
        then only feed forward down the chain): the delay lines only add poles at z = 0,
        so the loop is stable at every delay iff it is without delay. (Its responses
        still depend on the delay.)"""
        return not np.any(self.nb) and not np.any(self.ff)

    def block_size(self, steps: int) -> int:
        """States of one block at a delay of ``steps``."""
        return (3 if np.any(self.ff) else 2) * (steps + 1)

    def a(self, kp: float, kv: float, h: float, steps: int) -> np.ndarray:
        """Blocks ``(q, n_x, n_x)`` of :func:`~analysis.models.delay_step_matrices`."""
        own, nb, ff = (x[:, None, None] for x in (self.own, self.nb, self.ff))
        a, _ = delay_step_matrices(own, nb, ff, np.zeros((1, 0)), kp, kv, h, steps, self.impulse)
        return a


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    scale = max(1.0, float(np.abs(a).max(initial=0.0)), float(np.abs(b).max(initial=0.0)))
    return bool(np.abs(a - b).max(initial=0.0) <= MATCH_TOL * scale)


def _scalar_multiple_of_identity(a: np.ndarray) -> float | None:
    c = float(np.mean(np.diag(a)))
    return c if _close(a, c * np.eye(len(a))) else None


def follower_order(l_ff: np.ndarray) -> list[int] | None:
    """A topological order of the followers (each after every follower it listens to),
    or None when their graph has a cycle. Weights below :data:`MATCH_TOL` relative to the
    largest count as no edge (a neighbour a barycentric weight gives ~1e-16)."""
    n = len(l_ff)
    edge = np.abs(l_ff) > MATCH_TOL * max(1.0, float(np.abs(l_ff).max(initial=0.0)))
    np.fill_diagonal(edge, False)
    waiting = edge.sum(axis=1)  # followers each one listens to and that are not placed
    listeners = [np.flatnonzero(edge[:, j]) for j in range(n)]
    order: list[int] = []
    ready = np.flatnonzero(waiting == 0).tolist()
    while ready:  # the last one ready is placed next; those it frees queue in index order
        i = ready.pop()
        order.append(i)
        waiting[listeners[i]] -= 1
        ready += [int(j) for j in listeners[i] if waiting[j] == 0]
    return order if len(order) == n else None


def eigenvalues(x: np.ndarray, order: list[int] | None) -> np.ndarray:
    """Eigenvalues of ``x``: its diagonal when it is triangular (to :data:`MATCH_TOL`) in
    the follower ``order``, else :func:`numpy.linalg.eigvals`."""
    if order is not None:
        xp = x[np.ix_(order, order)]
        if _close(np.triu(xp, 1), np.zeros_like(xp)):
            return np.diag(x).astype(complex)
    return np.linalg.eigvals(x).astype(complex)


def _group(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct values (to :data:`GROUP_TOL`) and how often each occurs."""
    values = np.asarray(values, complex)
    scale = max(1.0, float(np.abs(values).max(initial=0.0)))
    keys = np.round(values.real / (GROUP_TOL * scale)) + 1j * np.round(
        values.imag / (GROUP_TOL * scale)
    )
    _, first, counts = np.unique(keys, return_index=True, return_counts=True)
    return values[first], counts


def loop_modes(graph: Formation, law: FollowerLaw) -> LoopModes | None:
    """The modal blocks of the loop without delay, or None when no single X exists."""
    ml, ff = law.gain @ graph.l_ff, law.ff_followers
    order = follower_order(graph.l_ff)
    if not np.any(ff != 0):
        x, count = _group(eigenvalues(ml, order))
        return LoopModes(x, np.zeros_like(x), count, False)
    if _close(ml, np.eye(len(ml)) - ff):
        x, count = _group(eigenvalues(ff, order))
        return LoopModes(1.0 - x, x, count, True)
    return None


def delay_modes(graph: Formation, law: FollowerLaw) -> DelayModes | None:
    """The modal blocks of the loop with delayed neighbour states, or None when no
    single X exists (then use the full :func:`~analysis.models.delay_loop_matrices`)."""
    lam = np.diag(np.diag(graph.l_ff))
    own, nb, ff = law.gain @ lam, law.gain @ (graph.l_ff - lam), law.ff_followers
    order = follower_order(graph.l_ff)
    c = _scalar_multiple_of_identity(own)
    if c is not None:
        nb_norm = float(np.vdot(nb, nb).real)
        alpha = float(np.vdot(nb, ff).real) / nb_norm if nb_norm > 0 else 0.0
        if _close(ff, alpha * nb) and (nb_norm > 0 or not np.any(ff != 0)):
            x, count = _group(eigenvalues(nb, order))
            x = _snap_zero(x, nb)
            return DelayModes(np.full_like(x, c), x, alpha * x, count, law.impulse)
    total = _scalar_multiple_of_identity(own + nb)
    if total is not None and not np.any(ff != 0):
        x, count = _group(eigenvalues(own, order))
        return DelayModes(x, _snap_zero(total - x, own), np.zeros_like(x), count, law.impulse)
    return None


def _snap_zero(values: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``values`` with those below :data:`MATCH_TOL` relative to ``matrix`` set to 0
    (rounding, e.g. 1 − diag(L_ff⁻¹ Λ) for a triangular L_ff)."""
    scale = max(1.0, float(np.abs(matrix).max(initial=0.0)))
    return np.where(np.abs(values) <= MATCH_TOL * scale, 0.0, values)


def modal_poles(blocks: np.ndarray, count: np.ndarray) -> np.ndarray:
    """All poles from blocks ``(q, s, s)``: each block's eigenvalues ``count`` times."""
    ev = np.linalg.eigvals(blocks)
    return np.repeat(ev, count, axis=0).ravel()


def spectral_measure_of_blocks(blocks: np.ndarray, dt: float | None) -> np.ndarray:
    """Max real part (continuous, 1/s) or spectral radius (discrete) over the last three
    axes ``(q, s, s)`` of ``blocks``."""
    ev = np.linalg.eigvals(blocks)
    return ev.real.max(axis=(-1, -2)) if dt is None else np.abs(ev).max(axis=(-1, -2))


def follower_loop_radius(
    graph: Formation, law: FollowerLaw, kp: float, kv: float, dt: float
) -> float:
    """Spectral radius of the discrete follower loop at step ``dt`` (s), exactly as the
    simulator integrates it, with gains ``kp`` (1/s²) and ``kv`` (1/s): from the modal
    blocks (:func:`loop_modes`), or from the whole loop when no reduction applies.

    The loop is asymptotically stable iff the radius is below 1; ``k_v = 0`` gives
    exactly 1 (undamped).
    """
    modes = loop_modes(graph, law)
    if modes is None:
        from analysis.models import error_loop_matrices

        a = error_loop_matrices(graph, law, kp, kv, dt).a
        return float(np.abs(np.linalg.eigvals(a)).max())
    return float(spectral_measure_of_blocks(modes.a(kp, kv, dt), dt))
