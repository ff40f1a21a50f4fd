"""Settings of the core objects: small frozen dataclasses, validated on construction.

Each setting is declared once, here, as a dataclass field: its name (the scenario file's
key), its type and bounds (the ``Annotated`` hint, with ``annotated_types`` bounds such as
``Gt(0)``), its default, and its unit and meaning (the field's metadata, :func:`setting`).
Constructing a dataclass checks every field against its hint
(:func:`formation_opt.core.checks.typed`) and the cross-field rules (``ordered``); the
class docstring (``help(MpcSettings)``) lists every key with its type, bounds, default,
unit and meaning. The scenario file's tables are generated from these declarations, so
``MpcController(..., s_min=0.5, horizon=12)`` means what ``affine.s_min = 0.5`` and
``affine.horizon = 12`` mean in a scenario.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import textwrap
import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from typing import Annotated, Any, ClassVar, Literal, TypeVar

from annotated_types import Ge, Gt, Le, Lt

from formation_opt.core.checks import bound_value, bounds_of, typed

#: The unit of a dimensionless setting.
DIMENSIONLESS = "1"


def setting(default: Any, meaning: str, unit: str = "") -> Any:
    """A settings field: its default, its meaning (one sentence) and its unit (``"m"``,
    ``"rad/s"``, :data:`DIMENSIONLESS`; ``""`` for flags, options and text)."""
    return field(default=default, metadata={"meaning": meaning, "unit": unit})


@dataclass(frozen=True)
class Declaration:
    """One setting as declared: the dataclass field and its resolved type hint."""

    field: dataclasses.Field
    hint: Any

    @property
    def name(self) -> str:
        """The key name."""
        return self.field.name

    @property
    def default(self) -> Any:
        """The default value."""
        if self.field.default_factory is not dataclasses.MISSING:
            return self.field.default_factory()
        return self.field.default

    @property
    def meaning(self) -> str:
        """What the setting means (one sentence)."""
        return self.field.metadata.get("meaning", "")

    @property
    def unit(self) -> str:
        """Its unit (``""`` for flags, options and text)."""
        return self.field.metadata.get("unit", "")

    @property
    def bounds(self) -> tuple[Any, ...]:
        """Its ``annotated_types`` bounds (``Gt(0)``, …), outside any ``| None``."""
        hint = _without_none(self.hint)
        if typing.get_origin(hint) is Annotated:
            return bounds_of(typing.get_args(hint)[1:])
        return ()

    def describe(self) -> str:
        """The numpydoc entry: ``name : type bounds, default D, in UNIT`` and the meaning."""
        factory = self.field.default_factory
        default = (
            f"{factory.__name__}()" if factory is not dataclasses.MISSING else repr(self.default)
        )
        head = f"{self.name} : {_type_words(self.hint)}, default {default}"
        if self.unit == DIMENSIONLESS:
            head += ", dimensionless"
        elif self.unit:
            head += f", in {self.unit}"
        indent = " " * 4
        return f"{head}\n{textwrap.fill(self.meaning, 88, initial_indent=indent, subsequent_indent=indent)}"


def _without_none(hint: Any) -> Any:
    """``X`` of ``X | None``; any other hint as it is."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        (hint,) = [a for a in typing.get_args(hint) if a is not type(None)]
    return hint


#: How a bound reads in a docstring's type line.
_SIGNS = {Gt: ">", Ge: "≥", Lt: "<", Le: "≤"}


def _type_words(hint: Any) -> str:
    """``Annotated[float, Gt(0)] | None`` → ``"float > 0 or None"``."""
    inner = _without_none(hint)
    if inner is not hint:
        return f"{_type_words(inner)} or None"
    origin = typing.get_origin(hint)
    if origin is Annotated:
        base, *meta = typing.get_args(hint)
        parts = [f"{_SIGNS[type(b)]} {bound_value(b)}" for b in bounds_of(tuple(meta))]
        return f"{_type_words(base)} {' and '.join(parts)}"
    if origin is Literal:
        return "{" + ", ".join(repr(o) for o in typing.get_args(hint)) + "}"
    return hint.__name__


@cache
def declarations(cls: type) -> dict[str, Declaration]:
    """Every setting of the settings class ``cls`` (inherited ones included), by name."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return {f.name: Declaration(f, hints[f.name]) for f in dataclasses.fields(cls)}


def check_ordered(values: Any, pairs: Iterable[tuple[str, str]]) -> None:
    """The cross-field rule ``low <= high`` for each ``(low, high)`` name pair.

    Parameters
    ----------
    values
        Any object with the named attributes (a settings dataclass, a scenario table).
    pairs
        ``(low, high)`` attribute names.

    Raises
    ------
    ValueError
        ``"s_min (0.9) must not exceed s_max (0.8)"`` for the first pair out of order.
    """
    for low, high in pairs:
        a, b = getattr(values, low), getattr(values, high)
        if a > b:
            raise ValueError(f"{low} ({a}) must not exceed {high} ({b})")


class _Validated:
    """Mixin: check every field against its declaration in ``__post_init__``."""

    #: ``(low, high)`` pairs of settings with ``low <= high``.
    ordered: ClassVar[tuple[tuple[str, str], ...]] = ()

    def __post_init__(self) -> None:
        for d in declarations(type(self)).values():
            typed(d.name, getattr(self, d.name), d.hint)
        check_ordered(self, type(self).ordered)


C = TypeVar("C", bound=type)


def _settings_class(cls: C) -> C:
    """``cls`` as a frozen dataclass whose docstring lists every setting."""
    cls = dataclass(frozen=True)(cls)
    entries = "\n".join(d.describe() for d in declarations(cls).values())
    cls.__doc__ = f"{inspect.cleandoc(cls.__doc__ or '')}\n\nParameters\n----------\n{entries}\n"
    return cls


@_settings_class
class PlannerSettings(_Validated):
    """The centroid path planners: the paper's APF (the ``[apf]`` keys) and the
    formation-aware planner of the optimised controller (``plan_inflate``, ``planner``,
    ``grid_resolution``, ``grid_centre_weight`` of ``[affine]``)."""

    k_att: Annotated[float, Gt(0)] = setting(
        5.0, "APF attraction gain k_att: f_att = k_att (goal − p).", "force/m"
    )
    k_obs: Annotated[float, Ge(0)] = setting(
        100.0, "APF repulsion gain k_obs: k_obs (1/ρ − 1/μ) / ρ² per obstacle.", "force·m³"
    )
    influence: Annotated[float, Gt(0)] = setting(
        15.0, "Influence range μ of an obstacle, measured from its edge.", "m"
    )
    step: Annotated[float, Gt(0)] = setting(0.5, "Fixed step length Δ of the path.", "m")
    max_points: Annotated[int, Ge(10)] = setting(
        20000, "Hard cap on path points: the planner never loops forever.", "points"
    )
    stall_window: Annotated[int, Ge(4)] = setting(
        40, "Path steps over which net progress is measured to detect a local minimum "
        "or an oscillation.", "steps",
    )  # fmt: skip
    stall_progress: Annotated[float, Gt(0)] = setting(
        0.25, "Stuck when the window's net displacement is below this × stall_window × "
        "step.", DIMENSIONLESS,
    )  # fmt: skip
    escape_attempts: Annotated[int, Ge(0)] = setting(
        8, "Escape manoeuvres (boundary following) tried before 'goal unreachable'.",
        DIMENSIONLESS,
    )  # fmt: skip
    inflate: Annotated[float, Ge(0)] = setting(
        0.0, "Extra radius added to every obstacle for planning only.", "m"
    )
    plan_inflate: bool = setting(
        True, "Plan the formation-aware path against obstacles inflated by the "
        "formation's smallest half-width at s_min plus robot_radius + margin + "
        "lag_allowance.",
    )  # fmt: skip
    planner: Literal["auto", "apf", "grid"] = setting(
        "auto", "Formation-aware planner: 'apf' (the potential field on the inflated "
        "obstacles), 'grid' (grid shortest path in the inflated configuration space) or "
        "'auto' (the APF path unless it needed a local-minimum escape or failed; then the "
        "grid path if that reaches the goal).",
    )  # fmt: skip
    grid_resolution: Annotated[float, Gt(0)] = setting(
        0.25, "Grid spacing of the grid planner.", "m"
    )
    grid_centre_weight: Annotated[float, Ge(0)] = setting(
        0.1, "Grid planner's extra cost per metre of path run at the smallest admissible "
        "clearance (the formation fully shrunk), falling quadratically to zero where the "
        "formation fits at s_max: larger values prefer the middle of passages and wide "
        "detours (metres of detour per metre).", DIMENSIONLESS,
    )  # fmt: skip


@_settings_class
class ControllerSettings(_Validated):
    """The settings both leader controllers share (the base of
    :class:`HeuristicSettings` and :class:`MpcSettings`)."""

    ordered = (("s_min", "s_max"),)

    k_dmax: Annotated[float, Gt(0)] | None = setting(
        None, "Clearance threshold of the scale rule; None: leader centroid to the "
        "farthest nominal robot (12.69 m for the paper's formation).", "m",
    )  # fmt: skip
    s_min: Annotated[float, Gt(0)] = setting(
        0.6, "Lower scale bound (mpc; the heuristic only with heuristic_bounds).",
        DIMENSIONLESS,
    )  # fmt: skip
    s_max: Annotated[float, Gt(0)] = setting(1.0, "Upper scale bound.", DIMENSIONLESS)
    margin: Annotated[float, Ge(0)] = setting(
        0.5, "Clearance beyond robot_radius required of every target (mpc; the "
        "radius-aware heuristic adds it to k_dmax).", "m",
    )  # fmt: skip
    lag_allowance: Annotated[float, Ge(0)] = setting(
        0.3, "Extra clearance every target keeps for the robots' lag behind their "
        "targets: the lag governor slows the targets when a robot's lag would use up "
        "more than its target's clearance beyond robot_radius + margin (the inflated "
        "planning obstacles include it).", "m",
    )  # fmt: skip
    goal_tolerance: Annotated[float, Gt(0)] = setting(
        0.5, "The goal counts as reached when the leader centroid is this close.", "m"
    )
    planning: PlannerSettings = field(
        default_factory=PlannerSettings,
        metadata={"meaning": "The path planner's settings (its keys are accepted flat by "
                  "settings_from_keywords; see PlannerSettings).", "unit": ""},
    )  # fmt: skip


#: The paper's index-advance distance p_tar,min (m), for its ideal robots.
IDEAL_PTAR_MIN = 0.05


def limited_ptar_min(v_max: float, a_max: float, kj: float, step: float) -> float:
    """The heuristic's index-advance distance for robots with limits (m): the distance a
    leader needs to stop from the speed it approaches a path point at,

    .. math::

        p_{tar,min} = \\max\\left(0.05,\\ \\frac{v^2}{2 a_{max}}\\right), \\qquad
        v = \\min(v_{max},\\ k_j \\Delta),

    ``k_j Δ`` being the leader law's speed towards a target one path step ``Δ`` away.
    With the paper's 0.05 m a limited leader brakes to a near stop at every path point
    before the next one is released (stop-and-go, and on long paths no arrival in
    ``t_max``); released within its braking distance, it keeps moving. A deviation from
    the paper, whose ideal robots keep :data:`IDEAL_PTAR_MIN` (also when ``a_max`` is
    infinite: a speed change is instant, there is nothing to brake).

    Parameters
    ----------
    v_max
        Speed limit (m/s), ``inf`` for none.
    a_max
        Acceleration limit (m/s²), ``inf`` for none.
    kj
        Leader gain k_j (1/s).
    step
        Path step Δ (m).

    Returns
    -------
    float
        The distance (m), at least :data:`IDEAL_PTAR_MIN`.
    """
    if math.isinf(a_max):
        return IDEAL_PTAR_MIN
    v = min(v_max, abs(kj) * step)
    return max(IDEAL_PTAR_MIN, v * v / (2.0 * a_max))


@_settings_class
class HeuristicSettings(ControllerSettings):
    """The paper's heuristic (``HeuristicController``)."""

    ptar_min: Annotated[float, Gt(0)] | None = setting(
        None, "The path index advances when the centroid is this close to the current "
        "path point; None: the paper's 0.05 m (IDEAL_PTAR_MIN) for ideal robots, and in a "
        "scenario whose [robots] limits are finite the leaders' braking distance "
        "(limited_ptar_min).", "m",
    )  # fmt: skip
    heuristic_bounds: bool = setting(
        False, "Clip the paper's heuristic scale to [s_min, s_max] (the paper has no bound)."
    )
    heuristic_path: Literal["apf", "formation"] = setting(
        "apf", "Path of the heuristic: 'apf' (the paper's APF) or 'formation' (the "
        "optimised controller's formation-aware planner: inflated obstacles, APF then grid).",
    )  # fmt: skip
    heuristic_radius_aware: bool = setting(
        False, "The heuristic's scale threshold counts robot size: k_dmax + robot_radius "
        "+ margin instead of k_dmax.",
    )  # fmt: skip


@_settings_class
class MpcSettings(ControllerSettings):
    """The optimised controller (``MpcController``)."""

    theta_rate_max: Annotated[float, Gt(0)] = setting(0.8, "Rotation rate limit.", "rad/s")
    scaling: Literal["uniform", "nonuniform"] = setting(
        "uniform", "Uniform s, or s_par ≠ s_perp in the formation's own axes."
    )
    horizon: Annotated[int, Ge(1), Le(200)] = setting(10, "MPC horizon.", "steps")
    horizon_dt: Annotated[float, Gt(0)] = setting(
        0.5, "Length of one horizon step h; the preview spans horizon · horizon_dt.", "s"
    )
    tube: Annotated[float, Ge(0)] = setting(
        1.0, "Half-width of the box (along and across the path) the centroid target may "
        "be shifted off the path.", "m",
    )  # fmt: skip
    s_rate_max: Annotated[float, Gt(0)] = setting(
        0.5, "Scale rate limit |ds/dt| on every scale.", "1/s"
    )
    theta_trust: Annotated[float, Gt(0)] = setting(
        0.3, "Trust region |θ_k − θ̄_k| of the rotation linearisation per solve.", "rad"
    )
    obstacle_slots: Annotated[int, Ge(1), Le(16)] = setting(
        3, "Clearance rows per robot and horizon step: its nearest candidate obstacles.",
        DIMENSIONLESS,
    )  # fmt: skip
    envelope: bool = setting(
        False, "Also impose the paper's envelope rule: centroid clearance ≥ s · k_dmax."
    )
    speed: Annotated[float, Gt(0)] = setting(
        1.0, "Nominal speed of the centroid target along the path: the centre moves by "
        "φ · speed · dt per step, φ the lag governor's throttle.", "m/s",
    )  # fmt: skip
    shift_rate_max: Annotated[float, Gt(0)] = setting(
        1.0, "Rate limit of each component of the centroid shift.", "m/s"
    )
    control_period: Annotated[float, Gt(0)] = setting(
        0.1, "Time between two QP solves; between solves the command moves towards the "
        "accepted solution linearly in time, every intermediate command verified exactly "
        "and held if it fails.", "s",
    )  # fmt: skip
    block_time: Annotated[float, Gt(0)] = setting(
        10.0, "The run ends blocked when the path index has not advanced for this long.", "s"
    )
    w_heading: Annotated[float, Ge(0)] = setting(
        10.0, "Cost weight of (θ_k − path heading)².", "1/rad²"
    )
    w_scale: Annotated[float, Ge(0)] = setting(
        10.0, "Cost weight of (s − 1)² per scale.", DIMENSIONLESS
    )
    w_shift: Annotated[float, Ge(0)] = setting(
        1.0, "Cost weight of the squared centroid shift.", "1/m²"
    )
    w_dtheta: Annotated[float, Ge(0)] = setting(
        10.0, "Cost weight of squared rotation changes between steps.", "1/rad²"
    )
    w_dscale: Annotated[float, Ge(0)] = setting(
        10.0, "Cost weight of squared scale changes between steps.", DIMENSIONLESS
    )
    w_dshift: Annotated[float, Ge(0)] = setting(
        1.0, "Cost weight of squared shift changes between steps.", "1/m²"
    )
    w_soft: Annotated[float, Gt(0)] = setting(
        1000.0, "Exact-penalty weight of the slack of the predicted steps' clearance rows "
        "(step 0's rows are hard).", "1/m",
    )  # fmt: skip
    qp_solver: str = setting(
        "osqp", "QP backend: 'osqp' (one persistent solver, updated and warm-started), "
        "'daqp' (dense active set, called directly) or 'qpsolvers:NAME' (any installed "
        "qpsolvers backend, set up on every call: for cross-checks).",
    )  # fmt: skip
    qp_eps: Annotated[float, Gt(0)] = setting(
        1e-6, "Absolute and relative tolerance of OSQP (in the units of the offsets).",
        "m, rad",
    )  # fmt: skip
    qp_max_iter: Annotated[int, Ge(10)] = setting(
        50, "Iteration limit of OSQP's ADMM (DAQP uses at least 4000 active-set "
        "iterations); low on purpose: the few steps that would need hundreds are re-solved "
        "exactly by qp_rescue, sooner.", "iterations",
    )  # fmt: skip
    qp_rescue: Literal["daqp", "none"] = setting(
        "daqp", "What re-solves a QP that OSQP ends unsolved: 'daqp' (exact dense active "
        "set, same data; its duals warm-start OSQP's next step) or 'none' (the step falls "
        "back as a failed solve).",
    )  # fmt: skip
    dt: Annotated[float, Gt(0)] | None = setting(
        None, "Expected call period, used only for the first call's interval (how long "
        "its command is held; above control_period, the first call also solves the "
        "period ahead); None: control_period.", "s",
    )  # fmt: skip
    settle_time: Annotated[float, Ge(0)] = setting(
        20.0, "Averages over time (the formation error, the controller's lag statistics) "
        "start here.", "s",
    )  # fmt: skip
    obstacle_velocity: Literal["known", "estimated"] = setting(
        "known", "Velocities the moving circles are predicted with: 'known' (their given "
        "constant velocities) or 'estimated' (the finite difference of each circle's "
        "centre between the two latest observations with different times, circles "
        "matched by index; zero until a second observation).",
    )  # fmt: skip
    model: Literal["compiled", "casadi"] = setting(
        "compiled", "What evaluates the QP's clearance rows: 'compiled' (the numba kernels) "
        "or 'casadi' (CasADi Functions of the symbolic model, the model of record).",
    )  # fmt: skip


S = TypeVar("S", bound=ControllerSettings)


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
