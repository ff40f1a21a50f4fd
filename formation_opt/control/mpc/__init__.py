"""The optimised controller (``--controller mpc``): the paper's affine parameters chosen
by a receding-horizon QP (``docs/method.md``, "The receding-horizon QP").

Modules, one job each:

- :mod:`~formation_opt.control.mpc.controller`: :class:`MpcController`, the
  orchestrator of the parts below;
- :mod:`~formation_opt.control.mpc.path_progress`: the path as arc-length functions and
  how far along it the plan is;
- :mod:`~formation_opt.control.mpc.step_state`: the state one QP step is built from
  (preview, references, linearisation point, candidate obstacles);
- :mod:`~formation_opt.control.mpc.qp`: the fixed-structure QP (layout, cost, data of
  one step);
- :mod:`~formation_opt.control.mpc.model`: the compiled kernels of the targets, their
  clearance rows and the path preview;
- :mod:`~formation_opt.control.mpc.casadi_model`: the same formulas as CasADi
  Functions, the model of record (``affine.model = "casadi"``);
- :mod:`~formation_opt.control.mpc.row_models`: the row model by name;
- :mod:`~formation_opt.control.mpc.backends`: persistent OSQP, DAQP and qpsolvers;
- :mod:`~formation_opt.control.mpc.attempts`: the QP attempts of a step as named values;
- :mod:`~formation_opt.control.mpc.solve`: running a ladder of attempts;
- :mod:`~formation_opt.control.mpc.verify`: the exact checks of a command or QP point;
- :mod:`~formation_opt.control.mpc.track`: the applied command and its interpolation
  towards the accepted solution;
- :mod:`~formation_opt.control.mpc.moving`: safe stops, giving way and the attempts
  with moving circles about; :mod:`~formation_opt.control.mpc.give_way`: the give-way
  grid;
- :mod:`~formation_opt.control.mpc.obstacle_state`: the obstacles as the controller sees
  them (velocities given or estimated);
- :mod:`~formation_opt.control.mpc.lag`: the lag governor;
- :mod:`~formation_opt.control.mpc.block_timer`: when the controller is blocked;
- :mod:`~formation_opt.control.mpc.geometry`: formation extents and the scale reference
  along the path;
- :mod:`~formation_opt.control.mpc.stats`: the counters and ``stats()``;
- :mod:`~formation_opt.control.mpc.kernels`: warm-up of the compiled kernels.

The controller is imported on first use (it loads the QP solvers).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from formation_opt.core.lazy import lazy_exports

if TYPE_CHECKING:
    from formation_opt.control.mpc.controller import MpcController

_EXPORTS = {"MpcController": "formation_opt.control.mpc.controller"}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "MpcController",
]
