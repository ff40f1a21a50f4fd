"""formation-opt: obstacle avoidance of multi-robot affine formations.

Data flows one way: scenario file → :class:`~formation_opt.scenario.Scenario` → APF path →
controller → :func:`~formation_opt.simulator.simulate` → :class:`SimResult` → metrics,
outputs, figures.
"""

from formation_opt.numba_cache import ensure_writable_cache

ensure_writable_cache()  # before any module defines a cached numba kernel

from formation_opt.scenario import Scenario, load_scenario  # noqa: E402

__version__ = "0.1.0"

__all__ = ["Scenario", "__version__", "load_scenario"]
