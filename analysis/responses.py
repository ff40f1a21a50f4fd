"""Step, DC and frequency responses of the loops' state-space models, cheap for large
loops: the follower loops' ``A`` is sparse (a few entries per follower and row, from
the graph), so every response is computed with sparse matrices.

- step response, discrete: the recursion ``x[k+1] = A x[k] + b``, ``y = C x``;
- step response, continuous: :func:`control.step_response` (exact discretisation on the
  time grid);
- DC gain: ``C (−A)⁻¹ B + D`` (continuous), ``C (I − A)⁻¹ B + D`` (discrete);
- frequency response ``C (s I − A)⁻¹ B + D`` with ``s = jω`` or ``e^{jω dt}``: by block
  substitution over the strongly connected blocks of A's graph (:func:`triangular_blocks`;
  a follower loop whose followers form no cycle has one 2- or 3-state block per follower),
  every frequency at once; with a block larger than :data:`MAX_BLOCK_STATES`, one sparse
  LU per frequency.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

#: Entries of A below this, relative to its largest, are rounding (e.g. of L_ff⁻¹ L_ff)
#: and are dropped from the sparse matrix.
ROUNDING = 1e-15
#: :class:`FrequencyResponse` solves a strongly connected block of A of up to this many
#: states densely (all frequencies in one batched call); a larger one means one sparse LU
#: of the whole ``s I − A`` per frequency.
MAX_BLOCK_STATES = 64


def _abcd(sys) -> tuple[sp.csc_matrix, np.ndarray, sp.csr_matrix, np.ndarray, float | None]:
    a = np.array(sys.A, float)
    a[np.abs(a) < ROUNDING * max(1.0, float(np.abs(a).max(initial=0.0)))] = 0.0
    dt = None if sys.dt == 0 else float(sys.dt)
    return (sp.csc_matrix(a), np.asarray(sys.B, float), sp.csr_matrix(np.asarray(sys.C, float)),
            np.asarray(sys.D, float), dt)  # fmt: skip


def step_response(sys, t: np.ndarray) -> np.ndarray:
    """Response ``(n_out, len(t))`` of the single-input system ``sys`` to a unit step at
    t = 0 from rest; ``t`` must be the steps ``k·dt`` (discrete) or start at 0."""
    a, b, c, d, dt = _abcd(sys)
    n, k = a.shape[0], len(t)
    b = b[:, 0]
    if dt is not None:
        xs = np.empty((k, n))
        x = np.zeros(n)
        for j in range(k):
            xs[j] = x
            x = a @ x + b
        return np.asarray(c @ xs.T) + d[:, :1]
    import control

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = control.step_response(sys, T=t)
    return np.asarray(resp.outputs).reshape(c.shape[0], -1)


def dc_gain(sys) -> np.ndarray:
    """``(n_out, n_in)`` DC gain of a stable system."""
    a, b, c, d, dt = _abcd(sys)
    m = (sp.identity(a.shape[0], format="csc") - a) if dt is not None else -a
    if a.shape[0] == 0:
        return d
    x = spla.splu(sp.csc_matrix(m)).solve(b)
    return np.asarray(c @ x.reshape(a.shape[0], -1)) + d


def triangular_blocks(a: sp.spmatrix) -> list[np.ndarray] | None:
    """The strongly connected blocks of ``a``'s graph (state i depends on state j when
    ``a[i, j] ≠ 0``), ordered so that each block depends only on blocks before it: ``a``
    with its states in this order is block lower triangular. None when a block has more
    than :data:`MAX_BLOCK_STATES` states.

    Returns
    -------
    list of numpy.ndarray or None
        The state indices of each block (ascending), the blocks in that order.
    """
    n_blocks, label = csgraph.connected_components(a, directed=True, connection="strong")
    if np.bincount(label, minlength=n_blocks).max(initial=0) > MAX_BLOCK_STATES:
        return None
    coo = sp.coo_matrix(a)
    src, dst = label[coo.row], label[coo.col]
    other = src != dst
    deps = sp.csr_matrix(
        (np.ones(int(other.sum())), (src[other], dst[other])), shape=(n_blocks, n_blocks)
    )  # deps[i, j] ≠ 0: block i depends on block j
    deps.sum_duplicates()
    waiting = np.diff(deps.indptr)
    dependents = deps.T.tocsr()
    ready = sorted(np.flatnonzero(waiting == 0).tolist(), reverse=True)
    order: list[int] = []
    while ready:
        j = ready.pop()
        order.append(j)
        for i in dependents.indices[dependents.indptr[j] : dependents.indptr[j + 1]]:
            waiting[i] -= 1
            if waiting[i] == 0:
                ready.append(int(i))
    members = np.argsort(label, kind="stable")  # (the blocks' own graph has no cycle)
    starts = np.searchsorted(label[members], np.arange(n_blocks + 1))
    return [members[starts[j] : starts[j + 1]] for j in order]


def _block_rows(
    a: sp.csr_matrix, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rows ``idx`` (ascending) of ``a`` as ``(idx, cols, w, diag)``: ``a[idx]`` is
    ``w`` on the columns ``cols`` and zero elsewhere; ``diag = a[idx][:, idx]`` (dense)."""
    spans = [np.arange(a.indptr[r], a.indptr[r + 1]) for r in idx]
    entries = np.concatenate(spans)
    row = np.repeat(np.arange(len(idx)), [len(span) for span in spans])
    cols, where = np.unique(a.indices[entries], return_inverse=True)
    w = np.zeros((len(idx), len(cols)))
    w[row, where] = a.data[entries]
    own = np.isin(cols, idx)
    diag = np.zeros((len(idx), len(idx)))
    diag[:, np.searchsorted(idx, cols[own])] = w[:, own]
    return idx, cols, w, diag


class FrequencyResponse:
    """Frequency response ``H(s) = C (s I − A)⁻¹ B + D`` of a state-space system, with
    ``s = jω`` (continuous) or ``e^{jω dt}`` (discrete): block substitution over
    :func:`triangular_blocks` (each block's ``s I − A_bb`` solved for every frequency in
    one batched call), or one sparse LU per frequency when a block is too large."""

    def __init__(self, sys) -> None:
        self.a, self.b, self.c, self.d, self.dt = _abcd(sys)
        n = self.a.shape[0]
        self._blocks = triangular_blocks(self.a) if n else None
        if self._blocks is not None:
            rows = sp.csr_matrix(self.a)
            self._steps = [_block_rows(rows, idx) for idx in self._blocks]

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """``(len(omega), n_out, n_in)`` complex response at ``omega`` (rad/s)."""
        omega = np.asarray(omega, float)
        s = 1j * omega if self.dt is None else np.exp(1j * omega * self.dt)
        n = self.a.shape[0]
        out = np.empty((len(omega), *self.d.shape), complex)
        if n == 0:
            out[:] = self.d
            return out
        if self._blocks is not None:
            x = self._block_solve(s)
            n_out, m = self.d.shape
            y = np.asarray(self.c @ x).reshape(n_out, len(s), m)
            return y.transpose(1, 0, 2) + self.d
        eye = sp.identity(n, dtype=complex, format="csc")
        for k, sk in enumerate(s):
            x = spla.splu(sp.csc_matrix(sk * eye - self.a)).solve(self.b.astype(complex))
            out[k] = np.asarray(self.c @ x.reshape(n, -1)) + self.d
        return out

    def _block_solve(self, s: np.ndarray) -> np.ndarray:
        """``(s_k I − A)⁻¹ B`` for every shift ``s_k``, as ``(n, len(s) · n_in)`` (column
        ``k · n_in + j``: shift k, input j): block by block in dependency order, the
        blocks solved so far giving the right-hand side of the next."""
        n, m, f = self.a.shape[0], self.b.shape[1], len(s)
        x = np.zeros((n, f * m), complex)
        for idx, cols, w, diag in self._steps:
            k = len(idx)
            rhs = (w @ x[cols]).reshape(k, f, m) + self.b[idx][:, None, :]
            lhs = s[:, None, None] * np.eye(k) - diag  # (f, k, k)
            sol = np.linalg.solve(lhs, rhs.transpose(1, 0, 2))  # (f, k, m)
            x[idx] = sol.transpose(1, 0, 2).reshape(k, f * m)
        return x

    def sigma_max(self, omega: np.ndarray) -> np.ndarray:
        """Largest singular value of the response at each ``omega`` (rad/s)."""
        return np.linalg.svd(self(omega), compute_uv=False)[:, 0]
