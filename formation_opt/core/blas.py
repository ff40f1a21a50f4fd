"""One BLAS thread for a block of code: the dense linear algebra of the stability analysis
(matrices of a few hundred states) runs no faster on several threads, and on a machine
whose cores are busy a BLAS thread that waits for a core costs far more than it saves.
Environment variables such as ``OPENBLAS_NUM_THREADS`` only act before ``import numpy``;
``threadpoolctl`` changes the libraries already loaded (numpy's and scipy's own)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import threadpool_limits


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block (or, as a decorator, each call) with one thread in every loaded BLAS,
    then restore each library's thread count (also when the block raises).
    Process-wide: other threads' BLAS calls meanwhile run on one thread too."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
