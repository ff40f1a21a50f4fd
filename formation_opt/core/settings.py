"""Settings of the core objects: small frozen dataclasses, validated on construction.

The field names are the scenario file's key names (``[apf]``, ``[affine]``, the
``[control]`` and ``[mission]`` keys a controller uses) with the same defaults, so
``MpcController(..., s_min=0.5, horizon=12)`` means what ``affine.s_min = 0.5`` and
``affine.horizon = 12`` mean in a scenario. The scenario module builds these from a
validated file; library users pass keywords.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar


def _num(default: float | int | None, rule: str, doc: str = "") -> Any:
    """A numeric dataclass field with a validation rule (see :func:`_check_value`)."""
    return field(default=default, metadata={"rule": rule, "doc": doc})


def _choice(default: str, options: tuple[str, ...]) -> Any:
    return field(default=default, metadata={"options": options})


def _flag(default: bool) -> Any:
    return field(default=default, metadata={"rule": "bool"})


def _check_value(name: str, value: Any, meta: Any) -> None:
    """Raise ``ValueError`` naming ``name`` if ``value`` breaks its field's rule."""
    if "options" in meta:
        if value not in meta["options"]:
            raise ValueError(f"{name}: must be one of {', '.join(meta['options'])}, got {value!r}")
        return
    rule = meta.get("rule")
    if rule is None:
        return
    if rule == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{name}: must be true or false, got {value!r}")
        return
    if value is None and rule.endswith("?"):
        return
    rule = rule.rstrip("?")
    is_int = rule.startswith("int")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name}: must be a number, got {value!r}")
    if is_int and not isinstance(value, int):
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    bound = rule.removeprefix("int")
    if bound.startswith(">="):
        if value < float(bound[2:]):
            raise ValueError(f"{name}: must be ≥ {bound[2:]}, got {value!r}")
    elif bound.startswith(">") and value <= float(bound[1:]):
        raise ValueError(f"{name}: must be > {bound[1:]}, got {value!r}")


class _Validated:
    """Mixin: validate every field in ``__post_init__``."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            _check_value(f.name, getattr(self, f.name), f.metadata)


@dataclass(frozen=True)
class PlannerSettings(_Validated):
    """The centroid path planners: the paper's APF (the ``[apf]`` keys) and the
    formation-aware planner of the optimised controller (``plan_inflate``, ``planner``,
    ``grid_resolution``, ``grid_centre_weight`` of ``[affine]``)."""

    k_att: float = _num(5.0, ">0", "attraction gain k_att")
    k_obs: float = _num(100.0, ">=0", "repulsion gain k_obs")
    influence: float = _num(15.0, ">0", "influence range μ from an obstacle's edge (m)")
    step: float = _num(0.5, ">0", "path step Δ (m)")
    max_points: int = _num(20000, "int>=10", "hard cap on path points")
    stall_window: int = _num(40, "int>=4", "steps over which progress is measured")
    stall_progress: float = _num(0.25, ">0", "stalled below this × window × step")
    escape_attempts: int = _num(8, "int>=0", "boundary-following escapes before giving up")
    inflate: float = _num(0.0, ">=0", "extra obstacle radius for planning only (m)")
    plan_inflate: bool = _flag(True)
    planner: Literal["auto", "apf", "grid"] = _choice("auto", ("auto", "apf", "grid"))
    grid_resolution: float = _num(0.25, ">0", "grid spacing (m)")
    grid_centre_weight: float = _num(0.1, ">=0", "grid cost of running near a wall")


@dataclass(frozen=True)
class HeuristicSettings(_Validated):
    """The paper's heuristic (``HeuristicController``)."""

    ptar_min: float = _num(0.05, ">0", "path index advances within this distance (m)")
    k_dmax: float | None = _num(None, ">0?", "scale rule threshold (m); None: from the shape")
    s_min: float = _num(0.6, ">0", "lower scale bound (with heuristic_bounds)")
    s_max: float = _num(1.0, ">0", "upper scale bound (with heuristic_bounds)")
    heuristic_bounds: bool = _flag(False)
    heuristic_path: Literal["apf", "formation"] = _choice("apf", ("apf", "formation"))
    heuristic_radius_aware: bool = _flag(False)
    margin: float = _num(0.5, ">=0", "clearance beyond robot_radius (m)")
    lag_allowance: float = _num(0.3, ">=0", "planning allowance for tracking lag (m)")
    goal_tolerance: float = _num(0.5, ">0", "goal reached within this distance (m)")
    planning: PlannerSettings = field(default_factory=PlannerSettings)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.s_min > self.s_max:
            raise ValueError(f"s_min: ({self.s_min}) must not exceed s_max ({self.s_max})")


@dataclass(frozen=True)
class MpcSettings(_Validated):
    """The optimised controller (``MpcController``); the meaning of each key is in the
    scenario module's ``AffineSettings`` (the same names). ``model``: what evaluates the
    QP's clearance rows, ``"compiled"`` (numba kernel) or ``"casadi"`` (CasADi model)."""

    s_min: float = _num(0.6, ">0")
    s_max: float = _num(1.0, ">0")
    k_dmax: float | None = _num(None, ">0?")
    theta_rate_max: float = _num(0.8, ">0", "rad/s")
    scaling: Literal["uniform", "nonuniform"] = _choice("uniform", ("uniform", "nonuniform"))
    horizon: int = _num(10, "int>=1", "horizon steps")
    horizon_dt: float = _num(0.5, ">0", "s per horizon step")
    margin: float = _num(0.5, ">=0", "m")
    tube: float = _num(1.0, ">=0", "m")
    s_rate_max: float = _num(0.5, ">0", "1/s")
    theta_trust: float = _num(0.3, ">0", "rad")
    obstacle_slots: int = _num(3, "int>=1")
    envelope: bool = _flag(False)
    speed: float = _num(1.0, ">0", "m/s")
    shift_rate_max: float = _num(1.0, ">0", "m/s")
    lag_allowance: float = _num(0.3, ">=0", "m")
    control_period: float = _num(0.1, ">0", "s between QP solves")
    block_time: float = _num(10.0, ">0", "s")
    w_heading: float = _num(10.0, ">=0")
    w_scale: float = _num(10.0, ">=0")
    w_shift: float = _num(1.0, ">=0")
    w_dtheta: float = _num(10.0, ">=0")
    w_dscale: float = _num(10.0, ">=0")
    w_dshift: float = _num(1.0, ">=0")
    w_soft: float = _num(1000.0, ">0")
    qp_solver: str = "osqp"
    qp_eps: float = _num(1e-6, ">0")
    qp_max_iter: int = _num(50, "int>=10")
    qp_rescue: Literal["daqp", "none"] = _choice("daqp", ("daqp", "none"))
    dt: float | None = _num(
        None,
        ">0?",
        "expected call period (s): only the first call's interval; None: control_period",
    )
    settle_time: float = _num(20.0, ">=0", "s: lag statistics from here on")
    goal_tolerance: float = _num(0.5, ">0", "m")
    obstacle_velocity: Literal["known", "estimated"] = _choice("known", ("known", "estimated"))
    model: Literal["compiled", "casadi"] = _choice("compiled", ("compiled", "casadi"))
    planning: PlannerSettings = field(default_factory=PlannerSettings)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.s_min > self.s_max:
            raise ValueError(f"s_min: ({self.s_min}) must not exceed s_max ({self.s_max})")
        if self.horizon > 200:
            raise ValueError(f"horizon: must be ≤ 200, got {self.horizon}")
        if self.obstacle_slots > 16:
            raise ValueError(f"obstacle_slots: must be ≤ 16, got {self.obstacle_slots}")


S = TypeVar("S", HeuristicSettings, MpcSettings)


def settings_from_keywords(cls: type[S], keywords: dict[str, Any]) -> S:
    """``cls`` built from flat keyword names: the planner's names go to its nested
    :class:`PlannerSettings` (field ``planning``).

    Raises
    ------
    ValueError
        For an unknown keyword (naming it and listing the known ones) or a bad value.
    """
    own = {f.name for f in dataclasses.fields(cls)} - {"planning"}
    plan = {f.name for f in dataclasses.fields(PlannerSettings)}
    unknown = sorted(set(keywords) - own - plan)
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown setting of {cls.__name__}; known: "
            f"{', '.join(sorted(own | plan))}"
        )
    pk = {k: v for k, v in keywords.items() if k in plan}
    ok = {k: v for k, v in keywords.items() if k in own}
    return cls(**ok, planning=PlannerSettings(**pk))
