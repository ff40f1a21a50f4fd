"""One BLAS thread for a block of code: the dense linear algebra of the stability analysis
(matrices of a few hundred states) runs no faster on several threads, and on a machine
whose cores are busy an OpenBLAS thread that waits for a core costs far more than it
saves.

The OpenBLAS libraries the process has loaded (numpy and scipy each bring their own) are
found in ``/proc/self/maps`` and called through their ``*openblas_set_num_threads*``
functions, as ``threadpoolctl`` does; elsewhere (no ``/proc``, another BLAS) nothing
changes. Environment variables such as ``OPENBLAS_NUM_THREADS`` only act when a library
is loaded, i.e. before ``import numpy``.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
from collections.abc import Callable, Iterator
from pathlib import Path

log = logging.getLogger(__name__)

#: ``(set, get)`` function names of the OpenBLAS builds numpy and scipy ship, and of a
#: plain OpenBLAS.
_NAMES = (
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
    ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
    ("openblas_set_num_threads", "openblas_get_num_threads"),
)


def _openblas_controls() -> list[tuple[Callable[[int], None], Callable[[], int]]]:
    """``(set_num_threads, get_num_threads)`` of every OpenBLAS loaded in this process."""
    maps = Path("/proc/self/maps")
    if not maps.exists():
        return []
    paths = sorted({
        line.split()[-1] for line in maps.read_text().splitlines()
        if "openblas" in line.lower() and ".so" in line and line.split()[-1].startswith("/")
    })  # fmt: skip
    controls = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in _NAMES:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes, setter.restype = [ctypes.c_int], None
                getter.argtypes, getter.restype = [], ctypes.c_int
                controls.append((setter, getter))
                break
    return controls


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with one thread in every loaded OpenBLAS, then restore each one's
    previous thread count. Process-wide: other threads' BLAS calls meanwhile run on one
    thread too."""
    controls = _openblas_controls()
    saved = [getter() for _, getter in controls]
    for setter, _ in controls:
        setter(1)
    log.debug("one BLAS thread in %d OpenBLAS libraries (were %s)", len(controls), saved)
    try:
        yield
    finally:
        for (setter, _), n in zip(controls, saved, strict=True):
            setter(n)
