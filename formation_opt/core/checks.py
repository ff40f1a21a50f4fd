"""Argument checks of the plain-array API: one line naming the argument and the rule.

Every check raises :class:`ValueError` with a message ``"<name>: <rule>, got <value>"``.
:func:`typed` checks a value against a type hint with ``annotated_types`` bounds (the
settings' declarations).
"""

from __future__ import annotations

import math
import operator
import types
import typing
from typing import Any

import numpy as np
from annotated_types import Ge, Gt, Le, Lt

_FINITE_KERNEL = None


def all_finite(a: np.ndarray) -> bool:
    """Whether no entry of ``a`` is NaN or infinite (a compiled pass; numba is imported
    on the first array check, not with the settings)."""
    global _FINITE_KERNEL
    if _FINITE_KERNEL is None:
        from formation_opt.core.finite import all_finite_kernel

        _FINITE_KERNEL = all_finite_kernel
    return _FINITE_KERNEL(a)


def scalar(name: str, value, *, positive: bool = False, allow_inf: bool = True) -> float:
    """``value`` as a float that is not NaN and is ``>= 0`` (``> 0`` when ``positive``).

    Raises
    ------
    ValueError
        Naming ``name`` when the value is not a real number, is NaN, is negative (or zero
        with ``positive``), or is infinite while ``allow_inf`` is false.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a real number, got {value!r}") from None
    if math.isnan(x):
        raise ValueError(f"{name}: must not be NaN")
    if math.isinf(x) and not allow_inf:
        raise ValueError(f"{name}: must be finite, got {x}")
    if positive and not x > 0:
        raise ValueError(f"{name}: must be > 0, got {x}")
    if x < 0:
        raise ValueError(f"{name}: must be >= 0, got {x}")
    return x


def array(name: str, value, columns: int, rows: int | None = None) -> np.ndarray:
    """``value`` as a finite float array of shape ``(rows, columns)`` (any rows if None).

    Raises
    ------
    ValueError
        Naming ``name`` for a wrong shape or a NaN / infinite entry.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a numeric array of shape (N, {columns})") from None
    if a.ndim != 2 or a.shape[1] != columns or (rows is not None and a.shape[0] != rows):
        want = f"({'N' if rows is None else rows}, {columns})"
        raise ValueError(f"{name}: must have shape {want}, got {a.shape}")
    if not all_finite(a):
        raise ValueError(f"{name}: must be finite (no NaN or inf)")
    return a


def vector(name: str, value, rows: int) -> np.ndarray:
    """``value`` as a finite float array of shape ``(rows,)`` (a scalar is broadcast).

    Raises
    ------
    ValueError
        Naming ``name`` for a wrong shape or a NaN / infinite entry.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a numeric array of shape ({rows},)") from None
    if a.ndim == 0:
        a = np.full(rows, float(a))
    if a.shape != (rows,):
        raise ValueError(f"{name}: must have shape ({rows},), got {a.shape}")
    if not all_finite(a):
        raise ValueError(f"{name}: must be finite (no NaN or inf)")
    return a


#: The bounds a typed value may carry (``annotated_types``), with their comparison and
#: the words of the rule (the words pydantic uses, so a file and a keyword say the same).
_BOUNDS: dict[type, tuple[str, Any]] = {
    Gt: ("greater than", operator.gt),
    Ge: ("greater than or equal to", operator.ge),
    Lt: ("less than", operator.lt),
    Le: ("less than or equal to", operator.le),
}


def bound_value(bound: Any) -> Any:
    """The number of an ``annotated_types`` bound: ``Ge(10)`` → 10."""
    return getattr(bound, type(bound).__name__.lower())


def bound_rule(bound: Any) -> str:
    """The rule of an ``annotated_types`` bound in words: ``Ge(10)`` → ``"greater than or
    equal to 10"``."""
    words, _ = _BOUNDS[type(bound)]
    return f"{words} {bound_value(bound)}"


def bounds_of(metadata: tuple[Any, ...]) -> tuple[Any, ...]:
    """The bounds (``Gt``, ``Ge``, ``Lt``, ``Le``) among ``Annotated`` metadata.

    Raises
    ------
    TypeError
        For any other metadata: a rule this module cannot check must not pass silently.
    """
    for item in metadata:
        if type(item) not in _BOUNDS:
            raise TypeError(f"unsupported constraint {item!r} (use Gt, Ge, Lt or Le)")
    return tuple(metadata)


def typed(name: str, value: Any, hint: Any) -> None:
    """Check ``value`` against the type hint ``hint`` and the bounds it carries.

    ``hint`` is ``float`` (a finite int or float, not a bool), ``int`` (not a bool),
    ``bool``, ``str``, a ``Literal[...]`` of options, a class (an instance of it),
    ``X | None`` (None or an ``X``) or ``Annotated[X, bound, ...]`` with ``annotated_types``
    bounds (:func:`bounds_of`).

    Raises
    ------
    ValueError
        ``"<name>: <rule>, got <value>"`` for the first rule ``value`` breaks.
    """
    origin = typing.get_origin(hint)
    if origin is typing.Annotated:
        base, *metadata = typing.get_args(hint)
        typed(name, value, base)
        for bound in bounds_of(tuple(metadata)):
            if not _BOUNDS[type(bound)][1](value, bound_value(bound)):
                raise ValueError(f"{name}: must be {bound_rule(bound)}, got {value!r}")
    elif origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(options) != 1:
            raise TypeError(f"unsupported type hint {hint!r} (only X | None)")
        if value is not None:
            typed(name, value, options[0])
    elif origin is typing.Literal:
        options = typing.get_args(hint)
        if isinstance(value, bool) or value not in options:
            raise ValueError(f"{name}: must be one of {', '.join(options)}, got {value!r}")
    elif hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name}: must be true or false, got {value!r}")
    elif hint is int or hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{name}: must be a number, got {value!r}")
        if hint is int and not isinstance(value, int):
            raise ValueError(f"{name}: must be an integer, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be finite, got {value!r}")
    elif not isinstance(value, hint):
        raise ValueError(f"{name}: must be a {hint.__name__}, got {value!r}")
