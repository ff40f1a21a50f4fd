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
    first = cli(*args)
    assert first.returncode == 0, first.stderr[-2000:]
    _git("init", "-q", cwd=tmp_path)
    _git("-c", "user.email=t@t", "-c", "user.name=t", "add", "-A", cwd=tmp_path)
    _git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "demo", cwd=tmp_path)
    tracked = _git("ls-files", cwd=tmp_path).split()
    assert "reports/paper_claims.md" in tracked and "reports/study/summary.md" in tracked
    assert not any(p.endswith(("metrics.json", "runs.csv", "timings.md")) for p in tracked)
    second = cli(*args)
    assert second.returncode == 0, second.stderr[-2000:]
    assert _git("status", "--porcelain", cwd=tmp_path) == ""


def _collect(*args: str) -> str:
    """The test ids ``pytest --collect-only ARGS`` lists."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                           "-p", "no:cacheprovider", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    return proc.stdout


@pytest.mark.e2e
def test_pytest_m_slow_collects_the_slow_tests():
    """README: `pytest` leaves the slow and the e2e tests out, `pytest -m slow` runs the
    slow ones and `pytest -m e2e` the end-to-end ones."""
    slow = _collect("-m", "slow")
    assert "test_demo_twice_leaves_git_status_clean" in slow, slow[-2000:]
    files = ("tests/test_demo_git.py", "tests/test_outputs.py")
    default = _collect(*files)
    assert "test_demo_twice_leaves_git_status_clean" not in default
    assert "test_pytest_m_slow_collects_the_slow_tests" not in default
    assert "test_animate_writes_a_gif" not in default
    assert "test_interrupted_write_leaves_no_file_and_keeps_the_old_one" in default, default
    e2e = _collect("-m", "e2e", *files)
    assert "test_pytest_m_slow_collects_the_slow_tests" in e2e, e2e[-2000:]
    assert "test_animate_writes_a_gif" in e2e
    assert "test_demo_twice_leaves_git_status_clean" not in e2e
    assert "test_interrupted_write_leaves_no_file_and_keeps_the_old_one" not in e2e
