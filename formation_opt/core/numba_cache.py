"""A writable place for numba's on-disk cache of this package's compiled kernels.

``numba.njit(cache=True)`` looks for a cache folder when a kernel is *defined* (at
import): ``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` beside the source, else the
user's cache folder (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``), and raises if
none is writable. On a read-only install with a read-only home that would make every
command fail at import, so :func:`ensure_writable_cache` (run when the package is
imported, before numba is) points ``NUMBA_CACHE_DIR`` at a private folder under the
temporary directory when neither of numba's own places is writable. If even that
cannot be made, the kernels are compiled without a cache
(``formation_opt.core.numba_cache.NO_CACHE`` is then True; each process compiles them once).
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)

#: Package folders holding modules with cached numba kernels.
_KERNEL_DIRS = ("control", "control/mpc", "core", "geometry", "safety", "sim")

#: True when no writable cache folder exists and kernels are compiled without a cache.
NO_CACHE = False


def _writable(folder: Path) -> bool:
    """numba's own test: the folder can be made and a file created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _user_cache() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "numba"


def _set_cache_dir(folder: str) -> None:
    os.environ["NUMBA_CACHE_DIR"] = folder  # read by numba at import, inherited by workers
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba already imported: its config was read already
        config.CACHE_DIR = folder


def _disable_caching() -> None:
    """Let ``cache=True`` kernels compile without a cache (no folder is writable)."""
    global NO_CACHE
    NO_CACHE = True
    from numba.core import dispatcher

    original = dispatcher.Dispatcher.enable_caching

    def enable_caching(self) -> None:
        try:
            original(self)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            log.debug("numba cache unavailable for %s", self.py_func.__qualname__)

    dispatcher.Dispatcher.enable_caching = enable_caching


def ensure_writable_cache() -> str | None:
    """Make sure this package's ``cache=True`` kernels can be defined.

    Returns
    -------
    str or None
        The cache folder set in ``NUMBA_CACHE_DIR`` by this call, or None when numba's
        own choice works (or caching is off).
    """
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and _writable(Path(given)):
        return None
    package = Path(__file__).resolve().parent.parent
    in_tree = all(_writable(package / d / "__pycache__") for d in _KERNEL_DIRS)
    if in_tree or _writable(_user_cache()):  # numba's next places
        return None
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    fallback = Path(tempfile.gettempdir()) / f"formation-opt-numba-cache-{uid}"
    if _writable(fallback):
        log.info("numba cache: package folder and user cache not writable; using %s", fallback)
        _set_cache_dir(str(fallback))
        return str(fallback)
    log.warning("numba cache: no writable folder; compiled kernels are not cached")
    os.environ.pop("NUMBA_CACHE_DIR", None)
    _disable_caching()
    return None
