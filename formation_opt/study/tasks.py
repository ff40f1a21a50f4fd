"""One study task: (scenario, controller) → one ``runs.csv`` row (a flat dict).

A task never raises: any exception of the run becomes a row whose ``error`` column holds
the exception's type and message.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from formation_opt.scenario import Scenario
from formation_opt.study.scenarios import obstacle_density

log = logging.getLogger(__name__)

KEY_COLUMNS = ("scenario", "controller")
"""The stable key of a row: unique within a study, and the sort order of ``runs.csv``."""


@dataclass(frozen=True)
class Task:
    """One independent unit of work of a study."""

    scenario: Scenario
    controller: str

    @property
    def key(self) -> tuple[str, str]:
        """``(scenario name, controller)``."""
        return (self.scenario.name, self.controller)


def scenario_columns(scenario: Scenario) -> dict[str, Any]:
    """The columns that describe the scenario of a row (known before it runs)."""
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "scenario_file": f"scenarios/{scenario.name}.toml",
        "n_obstacles": len(scenario.obstacles),
        "obstacle_density": obstacle_density(scenario),
    }


def flatten_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Flatten nested metric dicts one level: ``solve_time_ms: {median: …}`` becomes
    ``solve_time_ms_median``; lists become ``;``-joined text."""
    flat: dict[str, Any] = {}
    for key, value in metrics.items():
        if isinstance(value, Mapping):
            for sub, v in value.items():
                flat[f"{key}_{sub}"] = v
        elif isinstance(value, list | tuple):
            flat[key] = ";".join(str(v) for v in value)
        else:
            flat[key] = value
    return flat


def one_line(text: str, limit: int = 500) -> str:
    """``text`` on one line (CSV rows are one line each), at most ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def run_task(scenario: Scenario, controller: str) -> dict[str, Any]:
    """Run one scenario with one controller and return its row.

    Parameters
    ----------
    scenario
        The scenario (as saved in ``scenarios/<name>.toml``).
    controller
        Controller name.

    Returns
    -------
    dict
        Scenario columns, ``controller``, every metric (flattened), ``error`` (empty on
        success, else ``"ExceptionType: message"``) and ``task_wall_s``.
    """
    from formation_opt.runner import run_scenario  # keep worker start-up imports lazy

    row = scenario_columns(scenario)
    row["controller"] = controller
    t0 = time.perf_counter()
    try:
        outcome = run_scenario(scenario, controller, out_dir=None, plots=False)
    except Exception as exc:  # a failed run is a row, never an exception in the study
        log.debug("%s/%s failed", scenario.name, controller, exc_info=True)
        row["error"] = one_line(f"{type(exc).__name__}: {exc}")
    else:
        metrics = flatten_metrics(outcome.metrics)
        metrics.pop("scenario", None)
        metrics.pop("controller", None)
        row.update(metrics)
        row["error"] = ""
    row["task_wall_s"] = time.perf_counter() - t0
    return row


def run_task_obj(task: Task) -> dict[str, Any]:
    """:func:`run_task` on a :class:`Task` (the callable the engines submit)."""
    return run_task(task.scenario, task.controller)
