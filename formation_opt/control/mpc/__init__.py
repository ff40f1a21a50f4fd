"""The optimised controller (``--controller mpc``): the paper's affine parameters chosen
by a receding-horizon QP (``docs/method.md``, "The receding-horizon QP").

Modules, one job each:

- :mod:`~formation_opt.control.mpc.geometry`: formation extents, the planning
  inflation, obstacle selection and the exact clearance check;
- :mod:`~formation_opt.control.mpc.model`: the CasADi model (targets and their
  derivatives) and the compiled kernel of the same formulas used in the loop;
- :mod:`~formation_opt.control.mpc.qp`: the fixed-structure QP (layout, cost, data
  of one step, verification of a returned point);
- :mod:`~formation_opt.control.mpc.backends`: persistent OSQP, DAQP and qpsolvers;
- :mod:`~formation_opt.control.mpc.controller`: :class:`MpcController`.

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
