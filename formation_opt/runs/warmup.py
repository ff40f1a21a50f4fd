"""Compile the numba kernels a run needs before the run is timed.

The kernels are compiled (or loaded from numba's cache) on their first call in a
process; without a warm-up that cost lands in the first run's ``wall_time_s``. A warm-up
simulates a few steps of the same scenario with the same controller, once per process
and (controller, follower law, scaling), and is timed on its own.
"""

from __future__ import annotations

import logging
import time

from formation_opt.scenario.schema import Scenario

log = logging.getLogger(__name__)

_WARM: dict[tuple[str, str, str], float] = {}

WARMUP_STEPS = 10
"""Simulator steps of a warm-up run (beyond two controller periods)."""


def warm_up(scenario: Scenario, controller: str) -> float:
    """Run a few steps of ``scenario`` with ``controller`` unless this process already did
    for the same controller, follower law and scaling.

    Parameters
    ----------
    scenario
        The scenario about to be run.
    controller
        Controller name.

    Returns
    -------
    float
        Wall time of the warm-up (s): numba compilation or cache loading, planning of the
        short run; 0.0 when nothing was done.
    """
    from formation_opt.scenario.build import build_run
    from formation_opt.sim.simulator import simulate

    key = (controller, scenario.control.follower_law, scenario.affine.scaling)
    if key in _WARM:
        return 0.0
    dt = scenario.control.dt
    period = scenario.affine.control_period
    t_max = (WARMUP_STEPS + 1) * dt + 2 * period
    t0 = time.perf_counter()
    short = scenario.with_overrides([f"control.t_max={t_max!r}"])
    simulate(build_run(short, controller))
    _WARM[key] = elapsed = time.perf_counter() - t0
    log.info("warm-up of %s (%s law): %.2f s", controller, key[1], elapsed)
    return elapsed
