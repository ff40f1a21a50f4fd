"""Shared fixtures: small known problems, the command line in this process, the real
console script, and runs that several test files read."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import pytest

matplotlib.use("Agg")

from formation_opt.core.catalogue import paper_formation
from formation_opt.scenario.schema import Scenario, scenario_from_dict

if TYPE_CHECKING:
    from formation_opt.runs.runner import RunOutcome

BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class CliResult:
    """What a command-line call left: its exit status and its printed text."""

    returncode: int
    stdout: str
    stderr: str


def cli(*args: str, cwd: Path | None = None) -> CliResult:
    """Run ``formation-opt ARGS`` in this process through
    :func:`formation_opt.cli.main.main`, as the console script does.

    The exit status is the code of the ``SystemExit`` that ``main`` raises; stdout,
    stderr and the log records at ``FORMATION_OPT_LOG`` level (default WARNING) and
    above, formatted as ``main`` formats them, are captured as text. ``cwd`` is the working folder for the call; the
    previous folder and SIGTERM handler are restored afterwards.
    """
    from formation_opt.cli.main import LOG_FORMAT, main

    out, err = io.StringIO(), io.StringIO()
    records = logging.StreamHandler(err)
    records.setFormatter(logging.Formatter(LOG_FORMAT))
    records.setLevel(os.environ.get("FORMATION_OPT_LOG", "WARNING"))
    root = logging.getLogger()
    here, sigterm = Path.cwd(), signal.getsignal(signal.SIGTERM)
    root.addHandler(records)
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main(list(args))
            except SystemExit as exc:
                code = exc.code
            else:
                code = 0
    finally:
        root.removeHandler(records)
        os.chdir(here)
        signal.signal(signal.SIGTERM, sigterm)
    if not isinstance(code, int):
        code = 0 if code is None else 1
    return CliResult(code, out.getvalue(), err.getvalue())


def console_script(
    *args: str, cwd: Path | None = None, timeout: float = 300
) -> subprocess.CompletedProcess:
    """Run the installed ``formation-opt`` console script in a new process."""
    exe = BIN / "formation-opt"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "formation_opt"]
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [*cmd, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env
    )


def make_scenario(**tables) -> Scenario:
    """A small valid scenario (paper formation, free field, the paper's ideal robots
    without limits) with tables overridden."""
    data = {
        "name": "test",
        "formation": paper_formation().as_table(),
        "mission": {"start": [0.0, 0.0], "goal": [40.0, 0.0]},
        "robots": {"v_max": float("inf"), "a_max": float("inf")},
    }
    for key, value in tables.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return scenario_from_dict(data)


@pytest.fixture
def small_scenario() -> Scenario:
    return make_scenario()


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory) -> Callable[[str], Path]:
    """``paper_run(controller)``: the folder of ``formation-opt run paper --controller
    CONTROLLER`` (figures included), run once per controller for the whole session and
    shared by the tests that read it; tests must not write into it."""
    folders: dict[str, Path] = {}

    def get(controller: str = "heuristic") -> Path:
        if controller not in folders:
            out = tmp_path_factory.mktemp(f"paper-{controller}") / "run"
            proc = cli("run", "paper", "--controller", controller, "--out", str(out))
            # the paper's followers start at random and touch while they assemble: a
            # robot contact, so the run (goal reached) is no success and exits 1
            assert proc.returncode == 1, proc.stdout + proc.stderr
            assert "goal reached" in proc.stdout
            folders[controller] = out
        return folders[controller]

    return get


@pytest.fixture(scope="session")
def unstable_dt_stability(tmp_path_factory) -> tuple[CliResult, Path]:
    """``formation-opt stability paper --set control.dt=0.5 --no-plots`` (a step beyond
    the leader loop's stable limit), run once for the session: its result and its
    folder; tests must not write into the folder."""
    out = tmp_path_factory.mktemp("stability-dt") / "st"
    args = ("stability", "paper", "--set", "control.dt=0.5", "--no-plots", "--out", str(out))
    return cli(*args), out


@pytest.fixture(scope="session")
def builtin_outcome() -> Callable[[str, str], RunOutcome]:
    """``builtin_outcome(name, controller)``: the built-in scenario ``name`` simulated
    once per controller for the whole session (``run_scenario`` without outputs), shared
    by the tests that read it; tests must not modify it."""
    from formation_opt.runs.runner import run_scenario
    from formation_opt.scenario.schema import load_scenario

    outcomes: dict[tuple[str, str], RunOutcome] = {}

    def get(name: str, controller: str) -> RunOutcome:
        if (name, controller) not in outcomes:
            outcomes[name, controller] = run_scenario(load_scenario(name), controller, plots=False)
        return outcomes[name, controller]

    return get


@contextlib.contextmanager
def studies_in_process() -> Iterator[None]:
    """Within the block, studies run their tasks one after the other in this process
    instead of on a pool of spawned workers (each costs seconds of start-up): for tests
    whose point is a study's rows and files, not the pool. The task function and the row
    callback are the pool's."""
    from formation_opt.study import orchestration
    from formation_opt.study.tasks import run_task_obj

    def serial(tasks, on_row, workers=None, max_restarts=2, fn=run_task_obj):
        for task in tasks:
            on_row(fn(task))

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(orchestration, "run_local", serial)
        yield


@pytest.fixture
def study_in_process() -> Iterator[None]:
    """The test's studies run in this process (:func:`studies_in_process`)."""
    with studies_in_process():
        yield
