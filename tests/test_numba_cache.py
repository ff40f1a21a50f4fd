"""A read-only install (package folder and ~/.cache not writable) still imports and runs:
numba's cache falls back to a private temporary folder, or to no cache at all.

Tests run as root here, where permission bits do not stop writes, so "not writable" is
made the way it also fails for root: a plain file stands where numba would make its
cache folders.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import formation_opt

SNIPPET = (
    "import numpy as np\n"
    "from formation_opt.control.dynamics import formation_error\n"
    "p = np.zeros((4, 2)); p[3] = 1.0\n"
    "print('err', formation_error(p, 3, np.zeros((1, 3))))\n"
)


def _read_only_copy(tmp_path: Path) -> tuple[Path, dict]:
    src = Path(formation_opt.__file__).parent
    root = tmp_path / "site"
    shutil.copytree(src, root / "formation_opt", ignore=shutil.ignore_patterns("__pycache__"))
    for folder in ("", "control", "control/mpc", "core", "geometry", "safety", "sim", "study"):
        (root / "formation_opt" / folder / "__pycache__").write_text("not a folder")
    home = tmp_path / "home"
    home.mkdir()
    (home / ".cache").write_text("not a folder")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(home), PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1")
    return root, env


@pytest.mark.e2e
def test_read_only_install_falls_back_to_a_temporary_cache(tmp_path):
    _, env = _read_only_copy(tmp_path)
    env["TMPDIR"] = str(tmp_path / "tmp")
    (tmp_path / "tmp").mkdir()
    res = subprocess.run([sys.executable, "-c", SNIPPET], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "err 1.414" in res.stdout
    cache = list((tmp_path / "tmp").glob("formation-opt-numba-cache-*"))
    assert cache and any(cache[0].rglob("*.nbi"))  # the kernel was cached there


@pytest.mark.e2e
def test_nothing_writable_compiles_without_a_cache(tmp_path):
    _, env = _read_only_copy(tmp_path)
    blocked = tmp_path / "tmpfile"
    blocked.write_text("a file, so no temporary folder can be made in it")
    env["TMPDIR"] = str(blocked)  # tempfile falls back to /tmp unless that is unusable…
    snippet = (
        "import tempfile; tempfile.tempdir = " + repr(str(blocked / "x")) + "\n" + SNIPPET
    )  # …so pin an impossible temporary folder before the package is imported
    res = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "err 1.414" in res.stdout
