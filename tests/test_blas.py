"""one_blas_thread: every loaded BLAS runs the block on one thread and gets its thread
count back afterwards, also when the block raises."""

from __future__ import annotations

import pytest
import scipy.linalg  # noqa: F401  (loads scipy's own BLAS)
from threadpoolctl import threadpool_info, threadpool_limits

from formation_opt.core.blas import one_blas_thread


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_one_blas_thread_sets_one_thread_and_restores_the_counts():
    if not _blas_threads():
        pytest.skip("no BLAS that threadpoolctl can control is loaded")
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        with one_blas_thread():
            assert _blas_threads() == [1] * len(before)
        assert _blas_threads() == before
        with pytest.raises(RuntimeError), one_blas_thread():
            raise RuntimeError("inside")
        assert _blas_threads() == before
