"""Dask failures: no worker, unreachable scheduler, workers or scheduler lost mid-study.
Each ends within a timeout with one line and a non-zero exit; rows lost to the cluster
are never written as results, and ``--resume`` finishes them."""

from __future__ import annotations

import asyncio
import csv
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from formation_opt.scenario.schema import load_scenario
from tests.conftest import BIN, console_script

distributed = pytest.importorskip("distributed")

pytestmark = pytest.mark.e2e


def _cluster(n_workers: int):
    return distributed.LocalCluster(
        n_workers=n_workers, threads_per_worker=1, processes=False, host="127.0.0.1",
        protocol="tcp", dashboard_address=None,
    )  # fmt: skip


def _scenarios(folder: Path, n: int = 4) -> list[str]:
    """``n`` copies of the paper scenario, each ~1-2 s of work."""
    files = []
    for k in range(n):
        sc = load_scenario("paper", [f"name=slow{k}", "control.dt=0.01"])
        path = folder / f"slow{k}.toml"
        path.write_text(sc.to_toml())
        files += ["--scenarios", str(path)]
    return files


def _study(*args: str) -> subprocess.Popen:
    exe = BIN / "formation-opt"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "formation_opt"]
    return subprocess.Popen([*cmd, "study", "--controllers", "heuristic", "--no-progress", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def _rows(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _wait_rows(path: Path, proc: subprocess.Popen, n: int, timeout: float = 60) -> None:
    t0 = time.monotonic()
    while not (path.exists() and len(_rows(path)) >= n):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.1)


def test_no_worker_exits_2_before_writing_anything(tmp_path):
    out = tmp_path / "study"
    with _cluster(0) as cluster:
        t0 = time.monotonic()
        res = console_script("study", "--scenarios", "paper", "--controllers", "heuristic",
                  "--scheduler", cluster.scheduler_address, "--worker-timeout", "2",
                  "--out", str(out), "--no-progress", timeout=60)  # fmt: skip
        elapsed = time.monotonic() - t0
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Dask worker connected" in lines[0]
    assert not out.exists()
    assert elapsed < 20


def test_unreachable_scheduler_fails_fast_and_writes_nothing(tmp_path):
    with socket.socket() as s:  # a free port: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "study"
    res = console_script("study", "--scenarios", "paper", "--controllers", "heuristic", "--scheduler",
              f"tcp://127.0.0.1:{port}", "--out", str(out), "--no-progress")  # fmt: skip
    assert res.returncode == 2
    assert "cannot reach a Dask scheduler" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()  # no header-only runs.csv: the same command works later
    from formation_opt.core.errors import ScenarioError
    from formation_opt.study.engines import connect_dask

    t0 = time.monotonic()  # the failure itself, without the interpreter's start-up
    with pytest.raises(ScenarioError, match="cannot reach"):
        connect_dask(f"tcp://127.0.0.1:{port}")
    assert time.monotonic() - t0 < 5


def _assert_incomplete(proc: subprocess.Popen, runs: Path, total: int) -> int:
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError("the study did not end within 60 s") from None
    assert proc.returncode == 1, stdout + stderr
    assert "--resume" in stderr and "lost to the Dask cluster" in stderr
    assert "Traceback" not in stderr
    rows = _rows(runs)
    assert all(r["error"] == "" for r in rows)  # no CancelledError rows
    assert len(rows) < total
    return len(rows)


def test_workers_lost_mid_study_end_it_and_resume_finishes(tmp_path):
    files = _scenarios(tmp_path)
    out = tmp_path / "study"
    with _cluster(1) as cluster:
        args = [*files, "--scheduler", cluster.scheduler_address, "--worker-timeout", "2",
                "--out", str(out)]  # fmt: skip
        proc = _study(*args)
        _wait_rows(out / "runs.csv", proc, 1)
        cluster.scale(0)  # every worker gone
        t0 = time.monotonic()
        _assert_incomplete(proc, out / "runs.csv", 4)
        assert time.monotonic() - t0 < 60
        cluster.scale(1)
        done = console_script(
            "study", "--controllers", "heuristic", "--no-progress", "--resume", *args
        )
    assert done.returncode == 0, done.stderr
    rows = _rows(out / "runs.csv")
    assert sorted(r["scenario"] for r in rows) == [f"slow{k}" for k in range(4)]
    assert all(r["error"] == "" for r in rows)


def test_workers_lost_while_a_row_is_fetched_end_it_and_resume_finishes(tmp_path):
    """Every worker leaves while the study fetches a finished row (its data goes with
    the worker, and Dask would recompute it on a worker that is left)."""
    files = _scenarios(tmp_path)
    out = tmp_path / "study"
    with _cluster(1) as cluster:
        scheduler = cluster.scheduler
        gather = scheduler.handlers["gather"]
        raced = []

        async def gather_after_losing_workers(*args, **kwargs):
            scheduler.handlers["gather"] = gather  # once
            raced.append(time.monotonic())
            cluster.scale(0)
            while scheduler.workers:
                await asyncio.sleep(0.05)
            return await gather(*args, **kwargs)

        scheduler.handlers["gather"] = gather_after_losing_workers
        args = [*files, "--scheduler", cluster.scheduler_address, "--worker-timeout", "2",
                "--out", str(out)]  # fmt: skip
        proc = _study(*args)
        _assert_incomplete(proc, out / "runs.csv", 4)
        assert raced, "the study fetched no row through the scheduler"
        assert time.monotonic() - raced[0] < 60
        cluster.scale(1)
        done = console_script(
            "study", "--controllers", "heuristic", "--no-progress", "--resume", *args
        )
    assert done.returncode == 0, done.stderr
    rows = _rows(out / "runs.csv")
    assert sorted(r["scenario"] for r in rows) == [f"slow{k}" for k in range(4)]
    assert all(r["error"] == "" for r in rows)


def test_scheduler_killed_mid_study_ends_with_resumable_folder(tmp_path):
    files = _scenarios(tmp_path)
    out = tmp_path / "study"
    cluster = _cluster(1)
    try:
        proc = _study(*files, "--scheduler", cluster.scheduler_address, "--out", str(out))
        _wait_rows(out / "runs.csv", proc, 1)
    finally:
        cluster.close()
    t0 = time.monotonic()
    n = _assert_incomplete(proc, out / "runs.csv", 4)
    assert time.monotonic() - t0 < 60
    done = console_script("study", "--controllers", "heuristic", "--no-progress", "--resume", *files,
               "--out", str(out), "--workers", "1")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"kept {n} from runs.csv" in done.stdout
    assert len(_rows(out / "runs.csv")) == 4
