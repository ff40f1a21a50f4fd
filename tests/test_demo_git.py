"""The demo's output is reproducible: regenerating a committed copy leaves `git status`
clean (wall-clock numbers only in the files its .gitignore lists)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import cli

ROOT = Path(__file__).resolve().parent.parent


def _git(*args: str, cwd: Path) -> str:
    proc = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True)
    return proc.stdout


@pytest.mark.slow
def test_demo_twice_leaves_git_status_clean(tmp_path):
    out = tmp_path / "reports"
    args = ("demo", "--out", str(out), "--study-size", "2", "--workers", "1")
    first = cli(*args, timeout=1200)
    assert first.returncode == 0, first.stderr[-2000:]
    _git("init", "-q", cwd=tmp_path)
    _git("-c", "user.email=t@t", "-c", "user.name=t", "add", "-A", cwd=tmp_path)
    _git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "demo", cwd=tmp_path)
    tracked = _git("ls-files", cwd=tmp_path).split()
    assert "reports/paper_claims.md" in tracked and "reports/study/summary.md" in tracked
    assert not any(p.endswith(("metrics.json", "runs.csv", "timings.md")) for p in tracked)
    second = cli(*args, timeout=1200)
    assert second.returncode == 0, second.stderr[-2000:]
    assert _git("status", "--porcelain", cwd=tmp_path) == ""


def test_pytest_m_slow_collects_the_slow_tests():
    """README: `pytest -m slow` runs the slow tests (the default run leaves them out)."""
    slow = subprocess.run([sys.executable, "-m", "pytest", "-m", "slow", "--collect-only", "-q",
                           "-p", "no:cacheprovider"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert "test_demo_twice_leaves_git_status_clean" in slow.stdout, slow.stdout[-2000:]
    default = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                              "-p", "no:cacheprovider", "tests/test_demo_git.py"], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)  # fmt: skip
    assert "test_demo_twice_leaves_git_status_clean" not in default.stdout
    assert "test_pytest_m_slow_collects_the_slow_tests" in default.stdout
