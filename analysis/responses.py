"""Step, DC and frequency responses of the loops' state-space models, cheap for large
loops: the follower loops' ``A`` is sparse (a few entries per follower and row, from
the graph), so every response is computed with sparse matrices.

- step response, discrete: the recursion ``x[k+1] = A x[k] + b``, ``y = C x``;
- step response, continuous: :func:`control.step_response` (exact discretisation on the
  time grid);
- DC gain: ``C (−A)⁻¹ B + D`` (continuous), ``C (I − A)⁻¹ B + D`` (discrete);
- frequency response ``C (s I − A)⁻¹ B + D`` with ``s = jω`` or ``e^{jω dt}``: one
  sparse LU per frequency.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Entries of A below this, relative to its largest, are rounding (e.g. of L_ff⁻¹ L_ff)
#: and are dropped from the sparse matrix.
ROUNDING = 1e-15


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


class FrequencyResponse:
    """Frequency response ``H(s) = C (s I − A)⁻¹ B + D`` of a state-space system, with
    ``s = jω`` (continuous) or ``e^{jω dt}`` (discrete); one sparse LU per frequency."""

    def __init__(self, sys) -> None:
        self.a, self.b, self.c, self.d, self.dt = _abcd(sys)

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """``(len(omega), n_out, n_in)`` complex response at ``omega`` (rad/s)."""
        omega = np.asarray(omega, float)
        s = 1j * omega if self.dt is None else np.exp(1j * omega * self.dt)
        n = self.a.shape[0]
        out = np.empty((len(omega), *self.d.shape), complex)
        if n == 0:
            out[:] = self.d
            return out
        eye = sp.identity(n, dtype=complex, format="csc")
        for k, sk in enumerate(s):
            x = spla.splu(sp.csc_matrix(sk * eye - self.a)).solve(self.b.astype(complex))
            out[k] = np.asarray(self.c @ x.reshape(n, -1)) + self.d
        return out

    def sigma_max(self, omega: np.ndarray) -> np.ndarray:
        """Largest singular value of the response at each ``omega`` (rad/s)."""
        return np.linalg.svd(self(omega), compute_uv=False)[:, 0]
