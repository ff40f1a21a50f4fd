"""One run end to end: scenario → simulation → metrics → files (used by the CLI, the
demo and the studies)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_opt.runs.outputs import write_run
from formation_opt.runs.warmup import warm_up
from formation_opt.scenario.build import make_controller
from formation_opt.scenario.schema import Scenario
from formation_opt.sim.metrics import compute_metrics
from formation_opt.sim.simulator import SimResult, simulate

log = logging.getLogger(__name__)


@dataclass
class RunOutcome:
    """A finished run: the result, its metrics and the files written (if any)."""

    result: SimResult
    metrics: dict[str, Any]
    files: list[Path]


def preflight_warnings(scenario: Scenario) -> list[str]:
    """One line per loop the run will run that is unstable (undamped, or unstable at
    ``sensing.delay``); checked before the run (:func:`analysis.preflight.loop_warnings`)."""
    from analysis.preflight import loop_warnings

    return loop_warnings(scenario)


def run_scenario(
    scenario: Scenario,
    controller: str = "heuristic",
    out_dir: Path | None = None,
    plots: bool = True,
    animate: bool = False,
) -> RunOutcome:
    """Simulate ``scenario`` with the named controller; write outputs into ``out_dir``.

    Parameters
    ----------
    scenario
        A validated scenario.
    controller
        ``"heuristic"`` or ``"mpc"``.
    out_dir
        Existing folder for the run outputs (README, "Outputs of a run"), or None to write nothing.
    plots, animate
        Also write the PNG figures / ``animation.gif``.

    The numba kernels are warmed up first (:func:`formation_opt.runs.warmup.warm_up`), so
    ``wall_time_s`` never counts their compilation.
    """
    warm_up(scenario, controller)
    result = simulate(scenario, make_controller(scenario, controller))
    metrics = compute_metrics(result)
    files: list[Path] = []
    if out_dir is not None:
        files += write_run(out_dir, result, metrics)
        if plots:
            from formation_opt.runs.run_figures import write_run_figures  # matplotlib import cost

            files += write_run_figures(result, out_dir)
        if animate:
            from formation_opt.runs.run_figures import write_animation

            files.append(write_animation(result, Path(out_dir) / "animation.gif"))
    log.info("%s/%s: %s", scenario.name, controller, metrics["reason"] or "goal reached")
    return RunOutcome(result, metrics, files)
