"""Argument checks of the plain-array API: one line naming the argument and the rule.

Every check raises :class:`ValueError` with a message ``"<name>: <rule>, got <value>"``.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def scalar(name: str, value, *, positive: bool = False, allow_inf: bool = True) -> float:
    """``value`` as a float that is not NaN and is ``>= 0`` (``> 0`` when ``positive``).

    Raises
    ------
    ValueError
        Naming ``name`` when the value is not a real number, is NaN, is negative (or zero
        with ``positive``), or is infinite while ``allow_inf`` is false.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a real number, got {value!r}") from None
    if math.isnan(x):
        raise ValueError(f"{name}: must not be NaN")
    if math.isinf(x) and not allow_inf:
        raise ValueError(f"{name}: must be finite, got {x}")
    if positive and not x > 0:
        raise ValueError(f"{name}: must be > 0, got {x}")
    if x < 0:
        raise ValueError(f"{name}: must be >= 0, got {x}")
    return x


def array(name: str, value, columns: int, rows: int | None = None) -> np.ndarray:
    """``value`` as a finite float array of shape ``(rows, columns)`` (any rows if None).

    Raises
    ------
    ValueError
        Naming ``name`` for a wrong shape or a NaN / infinite entry.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a numeric array of shape (N, {columns})") from None
    if a.ndim != 2 or a.shape[1] != columns or (rows is not None and a.shape[0] != rows):
        want = f"({'N' if rows is None else rows}, {columns})"
        raise ValueError(f"{name}: must have shape {want}, got {a.shape}")
    if not _all_finite(a):
        raise ValueError(f"{name}: must be finite (no NaN or inf)")
    return a


def vector(name: str, value, rows: int) -> np.ndarray:
    """``value`` as a finite float array of shape ``(rows,)`` (a scalar is broadcast).

    Raises
    ------
    ValueError
        Naming ``name`` for a wrong shape or a NaN / infinite entry.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a numeric array of shape ({rows},)") from None
    if a.ndim == 0:
        a = np.full(rows, float(a))
    if a.shape != (rows,):
        raise ValueError(f"{name}: must have shape ({rows},), got {a.shape}")
    if not _all_finite(a):
        raise ValueError(f"{name}: must be finite (no NaN or inf)")
    return a


@numba.njit(cache=True)
def _all_finite(a: np.ndarray) -> bool:
    """Whether no entry of ``a`` is NaN or infinite (compiled: the per-call check of the
    robot loop's arrays)."""
    for x in a.flat:
        if not math.isfinite(x):
            return False
    return True
