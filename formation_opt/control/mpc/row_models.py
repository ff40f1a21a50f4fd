"""The clearance-row models a QP can be built with, by name (``affine.model``)."""

from __future__ import annotations

from formation_opt.control.mpc.model import RowModel, clearance_rows


def row_model(name: str) -> RowModel:
    """The clearance-row model named ``name``: ``"compiled"``
    (:func:`~formation_opt.control.mpc.model.clearance_rows`) or ``"casadi"``
    (:class:`~formation_opt.control.mpc.casadi_model.CasadiRows`; CasADi is imported
    here).

    Raises
    ------
    ValueError
        For any other name.
    """
    if name == "compiled":
        return clearance_rows
    if name == "casadi":
        from formation_opt.control.mpc.casadi_model import CasadiRows

        return CasadiRows()
    raise ValueError(f"model: must be one of compiled, casadi, got {name!r}")
