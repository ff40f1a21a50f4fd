"""The finiteness check of the robot loop's arrays, compiled (one pass, no temporaries)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def all_finite_kernel(a: np.ndarray) -> bool:
    """Whether no entry of ``a`` is NaN or infinite."""
    for x in a.flat:
        if not math.isfinite(x):
            return False
    return True
