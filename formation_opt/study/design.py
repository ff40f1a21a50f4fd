"""The grid a study runs: scenarios × sweep points × arms, as validated tasks.

A sweep (``--sweep KEY=V1,V2,...``, repeatable) varies scenario keys over the grid of
their values; every grid point is one combination, applied to every scenario after the
arm's own overrides. Each task's scenario is built and validated here, so a bad key or
value is reported (naming the arm or the sweep) before anything runs.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from formation_opt.core.errors import ScenarioError
from formation_opt.scenario.overrides import parse_override
from formation_opt.scenario.schema import Scenario
from formation_opt.study.arms import Arm, format_override
from formation_opt.study.tasks import Task, point_label

Point = tuple[tuple[str, Any], ...]
"""One sweep point: ``(dotted key, value)`` per swept key, in the order of the sweep."""


def _split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets, braces and quotes."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur).strip())
    return parts


def parse_sweeps(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["KEY=V1,V2", ...]`` → ``{KEY: [v1, v2], ...}`` (values in TOML syntax; a bare
    word is a string, as with ``--set``).

    Raises
    ------
    ScenarioError
        (``--sweep``) for a missing ``=``, an empty value, a key swept twice or a
        repeated value.
    """
    sweep: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not p for p in key.split(".")):
            raise ScenarioError(
                "--sweep", f"expected KEY=V1,V2,... with a dotted key, got {item!r}"
            )
        if key in sweep:
            raise ScenarioError("--sweep", f"{key} is swept twice; give its values once")
        texts = _split_values(raw)
        if any(not t for t in texts):
            raise ScenarioError("--sweep", f"{key}: empty value in {raw!r}")
        values = [parse_override(f"{key}={t}", "--sweep")[1] for t in texts]
        if len({format_override(key, v) for v in values}) != len(values):
            raise ScenarioError("--sweep", f"{key}: a value is repeated in {raw!r}")
        sweep[key] = values
    return sweep


def sweep_points(sweep: Mapping[str, Sequence[Any]]) -> list[Point]:
    """Every combination of the swept values (the first key varies slowest); ``[()]``
    without a sweep."""
    keys = list(sweep)
    return [tuple(zip(keys, combo, strict=True)) for combo in itertools.product(*sweep.values())]


@dataclass(frozen=True)
class StudyDesign:
    """A study's validated grid.

    Attributes
    ----------
    scenarios
        The base scenarios (saved as ``scenarios/<name>.toml``).
    arms
        The arms, reference arm first.
    sweep
        Swept keys and their values (empty without a sweep).
    tasks
        One per scenario × sweep point × arm, sorted by key.
    """

    scenarios: list[Scenario]
    arms: list[Arm]
    sweep: dict[str, list[Any]]
    tasks: list[Task]

    @property
    def points(self) -> list[Point]:
        """The sweep points."""
        return sweep_points(self.sweep)


def design_study(
    scenarios: Sequence[Scenario],
    arms: Sequence[Arm],
    sweep: Mapping[str, Sequence[Any]] | None = None,
) -> StudyDesign:
    """Build and validate every task of a study.

    Raises
    ------
    ScenarioError
        A swept key the arm also sets (``--sweep``), or any override that does not
        validate on some scenario (naming the arm, the scenario, the key and the rule).
    """
    sweep = {k: list(v) for k, v in (sweep or {}).items()}
    for arm in arms:
        both = sorted(set(arm.keys) & set(sweep))
        if both:
            raise ScenarioError("--sweep", f"{both[0]} is also set by arm {arm.name!r}; "
                                "sweep another key or drop it from the arm")  # fmt: skip
    points = sweep_points(sweep)
    if sweep and scenarios:
        for point in points:
            try:
                scenarios[0].with_overrides([format_override(k, v) for k, v in point])
            except ScenarioError as exc:
                raise ScenarioError(exc.field, exc.rule, f"--sweep {point_label(point)}") from None
    tasks = []
    for sc in scenarios:
        for point in points:
            extra = [format_override(k, v) for k, v in point]
            for arm in arms:
                tasks.append(Task(arm.apply(sc, extra), arm.controller, arm.name, point))
    tasks.sort(key=lambda t: t.key)
    return StudyDesign(list(scenarios), list(arms), sweep, tasks)
