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
"""

from formation_opt.control.mpc.controller import MpcController

__all__ = ["MpcController"]
