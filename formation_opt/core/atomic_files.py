"""Files written whole or not at all: each is written under a temporary name in the
target folder and renamed when complete, so an interrupted writer never leaves a
half-written file that looks complete; and strict JSON (no NaN)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _temporary_beside(path: Path) -> Iterator[str]:
    """A temporary file name beside ``path``, renamed onto ``path`` when the block ends
    without an exception (and removed otherwise). The file gets the mode an ordinary
    ``open`` would give it (``mkstemp`` alone would leave it private, 0600)."""
    path = Path(path)
    # keep the real extension last: writers such as Pillow pick the format from it
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=f".part{path.suffix}", dir=path.parent
    )
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; rename it to ``path`` on success only."""
    with _temporary_beside(path) as tmp:
        text = "b" not in mode
        with open(
            tmp, mode, encoding="utf-8" if text else None, newline="" if text else None
        ) as fh:
            yield fh


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path) as fh:
        fh.write(text)


def atomic_save(path: Path, save: Callable[[str], None]) -> None:
    """Call ``save(tmp_path)`` (e.g. a figure's ``savefig`` with an explicit ``format``)
    and rename the result onto ``path``."""
    with _temporary_beside(path) as tmp:
        save(tmp)


def json_clean(value: Any) -> Any:
    """Recursively replace NaN/inf by ``None`` and numpy scalars and arrays by Python
    values (dict keys become strings), so that strict JSON can be written."""
    if isinstance(value, dict):
        return {str(k): json_clean(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [json_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: Any) -> None:
    """Strict JSON (no NaN), indented, atomically."""
    atomic_write_text(path, json.dumps(json_clean(data), indent=2, allow_nan=False) + "\n")
