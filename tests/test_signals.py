"""A study killed by SIGTERM or SIGKILL leaves no worker process behind."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import BIN

psutil = pytest.importorskip("psutil")

pytestmark = pytest.mark.e2e


def _start_study(out) -> subprocess.Popen:
    exe = BIN / "formation-opt"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "formation_opt"]
    slow = ["--set", "control.dt=0.0001"]  # each task runs for many seconds
    return subprocess.Popen(
        [*cmd, "study", "--scenarios", "paper", "--scenarios", "corridor", "--controllers",
         "heuristic", "--workers", "2", "--no-progress", "--out", str(out), *slow],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _workers(proc: subprocess.Popen, n: int = 2, timeout: float = 60) -> list:
    """The study's child processes once ``n`` pool workers run (plus the resource tracker)."""
    parent = psutil.Process(proc.pid)
    t0 = time.monotonic()
    while True:
        kids = parent.children(recursive=True)
        workers = [k for k in kids if "resource_tracker" not in " ".join(k.cmdline())]
        if len(workers) >= n and all(k.cpu_times().user > 1.0 for k in workers):
            return kids  # the workers are busy running tasks
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.2)


def _all_gone(procs: list, timeout: float) -> bool:
    _, alive = psutil.wait_procs(procs, timeout=timeout)
    for p in alive:  # clean up after a failing run of this test
        p.kill()
    return not alive


def test_sigterm_stops_the_study_and_its_workers(tmp_path):
    proc = _start_study(tmp_path / "s")
    kids = _workers(proc)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 143
    assert stderr.strip().splitlines()[-1] == "formation-opt: terminated"
    assert _all_gone(kids, timeout=5)
    assert not (tmp_path / "s" / ".formation-opt.lock").exists()


def test_sigkill_of_the_study_ends_its_workers(tmp_path):
    proc = _start_study(tmp_path / "s")
    kids = _workers(proc)
    proc.kill()
    proc.communicate(timeout=30)
    assert _all_gone(kids, timeout=5)
