"""formation-opt: obstacle avoidance of multi-robot affine formations.

Data flows one way: scenario file → :class:`~formation_opt.scenario.Scenario` → APF path →
controller → :func:`~formation_opt.simulator.simulate` → :class:`SimResult` → metrics,
outputs, figures.
"""

from formation_opt.obstacles import Obstacles
from formation_opt.scenario import Scenario, load_scenario

__version__ = "0.1.0"

__all__ = ["Obstacles", "Scenario", "__version__", "load_scenario"]
