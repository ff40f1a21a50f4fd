"""one_blas_thread: every loaded OpenBLAS runs the block on one thread and gets its
thread count back afterwards, also when the block raises."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS)

from formation_opt.blas import _openblas_controls, one_blas_thread


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps")
def test_one_blas_thread_sets_one_thread_and_restores_the_counts():
    controls = _openblas_controls()
    if "openblas" not in str(np.show_config(mode="dicts")).lower():
        pytest.skip("numpy is not built with OpenBLAS")
    assert len(controls) >= 1
    original = [get() for _, get in controls]
    try:
        for setter, _ in controls:
            setter(2)
        with one_blas_thread():
            assert [get() for _, get in controls] == [1] * len(controls)
        assert [get() for _, get in controls] == [2] * len(controls)
        with pytest.raises(RuntimeError), one_blas_thread():
            raise RuntimeError("inside")
        assert [get() for _, get in controls] == [2] * len(controls)
    finally:
        for (setter, _), n in zip(controls, original, strict=True):
            setter(n)
