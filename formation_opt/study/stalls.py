"""A study's runs that ran out of time, and why, from the rows of ``runs.csv`` only: per
arm the counts of each cause and the medians of the quantities behind them, and one line
per such run. The causes and their rules are :mod:`formation_opt.sim.stall`'s (the same
a single run's ``metrics.json`` names); they are written into the study summary with
the counts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from formation_opt.sim.stall import CAUSES, FINAL_WINDOW_S, is_stall, stall_cause
from formation_opt.study.summary import arm_of, describe, wilson_interval

ALL = "all stalled runs"
"""The group of :func:`stall_causes` over all of an arm's stalled runs."""

QUANTITIES: tuple[tuple[str, str, float], ...] = (
    ("final_goal_distance", "distance left to the goal (m)", 1.0),
    ("path_progress", "path progress (%)", 100.0),
    ("path_length", "centroid travelled (m)", 1.0),
    ("time_since_path_advance_s", "since the last index advance (s)", 1.0),
    ("final_path_advance_m", "index advance in the final window (m)", 1.0),
    ("final_theta_reversals_per_min", "θ reversals (/min)", 1.0),
    ("final_theta_swing_rate_deg_s", "θ swing (°/s)", 1.0),
    ("final_leaders_limited_fraction", "leaders limited (%)", 100.0),
    ("final_filter_active_fraction", "filter active (%)", 100.0),
    ("final_scale_mean", "mean scale", 1.0),
)
"""Per-run quantities reported for the stalled runs: ``(column, label, factor)``; the
``final_`` ones are over the run's final window."""

STALLED_RUN_COLUMNS = ("scenario", "arm", "sweep_point", "cause", "t_end",
                       *(q for q, _, _ in QUANTITIES))  # fmt: skip
"""Columns of ``stalls.csv`` (one line per stalled run)."""


def stalled_runs(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One entry per stalled row (:data:`STALLED_RUN_COLUMNS`), in the rows' order."""
    return [
        {"scenario": r.get("scenario"), "arm": arm_of(r), "sweep_point": r.get("sweep_point") or "",
         "cause": stall_cause(r), "t_end": r.get("t_end"),
         **{q: r.get(q) for q, _, _ in QUANTITIES}}
        for r in rows if is_stall(r)
    ]  # fmt: skip


def stall_rates(rows: Sequence[Mapping[str, Any]], arms: Sequence[str]) -> list[dict[str, Any]]:
    """Per arm: ``completed`` runs, ``stalled`` runs, ``stalled_rate`` (of the completed)
    with its Wilson 95 % interval (``ci_low``, ``ci_high``), and the count per cause
    (one key per cause of :data:`CAUSES`)."""
    out = []
    for arm in arms:
        done = [r for r in rows if arm_of(r) == arm and not r.get("error")]
        stalled = [r for r in done if is_stall(r)]
        ci = wilson_interval(len(stalled), len(done))
        entry: dict[str, Any] = {
            "arm": arm, "completed": len(done), "stalled": len(stalled),
            "stalled_rate": len(stalled) / len(done) if done else None,
            "ci_low": ci[0] if ci else None, "ci_high": ci[1] if ci else None,
        }  # fmt: skip
        causes = [stall_cause(r) for r in stalled]
        entry.update({name: causes.count(name) for name, _ in CAUSES})
        out.append(entry)
    return out


def stall_causes(rows: Sequence[Mapping[str, Any]], arms: Sequence[str]) -> list[dict[str, Any]]:
    """Per arm with stalled runs: one entry over all of them (cause :data:`ALL`), then
    one per cause with at least one: ``arm``, ``cause``, ``runs`` and ``<q>_median``,
    the median of each quantity ``q`` of :data:`QUANTITIES` over them."""
    out = []
    for arm in arms:
        stalled = [r for r in rows if arm_of(r) == arm and is_stall(r)]
        groups = [(ALL, stalled)] if stalled else []
        for name, _ in CAUSES:
            groups.append((name, [r for r in stalled if stall_cause(r) == name]))
        for name, mine in groups:
            if not mine:
                continue
            entry: dict[str, Any] = {"arm": arm, "cause": name, "runs": len(mine)}
            for q, _, _ in QUANTITIES:
                entry[f"{q}_median"] = describe([r.get(q) for r in mine])["median"]
            out.append(entry)
    return out


def rules_markdown() -> str:
    """The stall definition and the cause rules, as a markdown list."""
    lines = [
        f"A run runs out of time when it ends at `control.t_max`: no error, goal not "
        f"reached, not blocked, not diverged (failure class `stalled` for causes 2 and 3, "
        f"`timeout` for the others). Its cause is the first rule below that holds, on quantities "
        f"the run measured; the final window is the run's last {FINAL_WINDOW_S:g} s "
        '(metrics `final_*`, README "Outputs of a run").\n'
    ]
    lines += [f"{k}. **{name}**: {rule}." for k, (name, rule) in enumerate(CAUSES, start=1)]
    return "\n".join(lines) + "\n"
