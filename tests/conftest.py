"""Shared fixtures: small known problems and the real console script."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from formation_opt.core.catalogue import paper_formation
from formation_opt.scenario.schema import Scenario, scenario_from_dict

BIN = Path(sys.executable).parent


def cli(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the installed ``formation-opt`` console script."""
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
