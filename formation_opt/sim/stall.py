"""Why a run that ran out of time did not get there: its *cause*, from the quantities the
run measured (:func:`formation_opt.sim.metrics.progress_metrics`: how far the path index
got, and over the run's final window the path index's advance, θ's reversals, how often a
limit changed a leader's acceleration and how often the safety filter changed a command).

A run *ran out of time* when it ended at ``control.t_max`` without having failed
otherwise: it completed (no error), did not reach the goal, was not blocked and did not
diverge. Its cause is the first rule of :data:`CAUSES` that holds. The same rules name
the cause in a single run's ``metrics.json`` (``stall_cause``, and its ``reason``) and
count the causes in a study's summary.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: Length of the final window of a run over which
#: :func:`~formation_opt.sim.metrics.progress_metrics` measures what the formation was
#: doing when the run ended (s).
FINAL_WINDOW_S = 60.0
#: θ reverses when it turns back by more than this from its last extreme (deg).
THETA_REVERSAL_DEG = 10.0

#: Held by the filter: it changed some robot's command in at least this fraction of the
#: final window's steps.
FILTER_ACTIVE_FRACTION = 0.5
#: θ oscillates: it reverses at least this many times a minute in the final window.
REVERSALS_PER_MIN = 6.0
#: Leaders at their limits: a limit changed some leader's acceleration in at least this
#: fraction of the final window's steps.
LEADERS_LIMITED_FRACTION = 0.5

FINISHED = "path finished, not settled"
HELD_FILTER = "held by the safety filter"
HELD = "held, filter mostly inactive"
OSCILLATION_LIMITED = "θ oscillation, leaders at their limits"
OSCILLATION_LIMITED_FILTER = "θ oscillation, leaders at their limits, filter active"
OSCILLATION = "θ oscillation, leaders within their limits"
SLOW_FILTER = "slow progress, filter active"
SLOW = "slow progress, no θ oscillation, filter mostly inactive"
NOT_MEASURED = "not measured"

_F = f"{100 * FILTER_ACTIVE_FRACTION:.0f} %"
_L = f"{100 * LEADERS_LIMITED_FRACTION:.0f} %"
_R = f"{REVERSALS_PER_MIN:g}"
CAUSES: tuple[tuple[str, str], ...] = (
    (FINISHED, "the path index is at the path's last point (`path_progress` = 1): the "
     "formation did not settle at the goal in time"),
    (HELD_FILTER, "the path index did not advance in the final window "
     "(`final_path_advance_m` = 0) and the safety filter changed some robot's command in "
     f"≥ {_F} of its steps (`final_filter_active_fraction`)"),
    (HELD, "the path index did not advance in the final window; the filter changed "
     f"commands in < {_F} of its steps (or there is no filter)"),
    (OSCILLATION_LIMITED, "the path index advances, but θ reverses (turns back by more "
     f"than {THETA_REVERSAL_DEG:g}° from its last extreme) ≥ {_R} times a minute "
     "(`final_theta_reversals_per_min`) while a limit changed some leader's acceleration "
     f"in ≥ {_L} of the steps (`final_leaders_limited_fraction`); the filter changed "
     f"commands in < {_F} of the steps (or there is no filter)"),
    (OSCILLATION_LIMITED_FILTER, f"as rule 4, but the filter changed commands in ≥ {_F} "
     "of the steps"),
    (OSCILLATION, f"the path index advances, θ reverses ≥ {_R} times a minute, the leaders "
     f"were limited in < {_L} of the steps"),
    (SLOW_FILTER, f"the path index advances, θ reverses < {_R} times a minute, and the "
     f"filter changed commands in ≥ {_F} of the steps"),
    (SLOW, f"the path index advances, θ reverses < {_R} times a minute, the filter changed "
     f"commands in < {_F} of the steps (or there is no filter): the formation moves along "
     "its path, too slowly to finish in time"),
    (NOT_MEASURED, "the row lacks one of these metrics (written before they existed)"),
)  # fmt: skip
"""Causes in the order they are tried, each with its rule (markdown)."""


def is_stall(row: Mapping[str, Any]) -> bool:
    """Whether a run (its ``metrics.json`` or ``runs.csv`` row) ran out of time:
    completed, goal not reached, not blocked, not diverged."""
    if row.get("error"):
        return False
    return not (row.get("reached_goal") or row.get("blocked") or row.get("diverged"))


def _value(row: Mapping[str, Any], key: str) -> float | None:
    v = row.get(key)
    return None if v is None or isinstance(v, str) else float(v)


def stall_cause(row: Mapping[str, Any]) -> str:
    """The cause of a run that ran out of time (its ``metrics.json`` or ``runs.csv``
    row): the name of the first rule of :data:`CAUSES` that holds."""
    progress = _value(row, "path_progress")
    advance = _value(row, "final_path_advance_m")
    reversals = _value(row, "final_theta_reversals_per_min")
    if progress is None or advance is None or reversals is None:
        return NOT_MEASURED
    if progress >= 1.0:
        return FINISHED
    active = _value(row, "final_filter_active_fraction")
    filtered = active is not None and active >= FILTER_ACTIVE_FRACTION
    if advance <= 0.0:
        return HELD_FILTER if filtered else HELD
    if reversals >= REVERSALS_PER_MIN:
        limited = _value(row, "final_leaders_limited_fraction")
        if limited is None:
            return NOT_MEASURED
        if limited < LEADERS_LIMITED_FRACTION:
            return OSCILLATION
        return OSCILLATION_LIMITED_FILTER if filtered else OSCILLATION_LIMITED
    return SLOW_FILTER if filtered else SLOW


def stall_detail(metrics: Mapping[str, Any]) -> str:
    """The quantities behind a run's cause, in words: how far its path got and, over the
    final window, the path index's advance, θ's reversals, and how often the leaders'
    limits and the safety filter changed a command (those measured)."""
    parts = []
    advance, window = _value(metrics, "final_path_advance_m"), _value(metrics, "final_window_s")
    if advance is not None and window:
        parts.append(f"over the last {window:.0f} s the path index advanced {advance:.1f} m")
    reversals = _value(metrics, "final_theta_reversals_per_min")
    if reversals is not None:
        parts.append(f"θ reversed {reversals:.1f} times a minute")
    for key, what in (
        ("final_leaders_limited_fraction", "a limit changed a leader's command"),
        ("final_filter_active_fraction", "the safety filter changed a command"),
    ):
        share = _value(metrics, key)
        if share is not None:
            parts.append(f"{what} in {100 * share:.0f} % of the steps")
    progress = _value(metrics, "path_progress")
    if progress is not None:
        parts.append(f"path {100 * progress:.1f} % done")
    return ", ".join(parts)
