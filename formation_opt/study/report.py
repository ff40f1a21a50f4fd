"""The study's tables: ``summary.csv``, ``comparisons.csv``, ``ablation.csv``,
``sweep.csv`` (with a sweep), ``stalls.csv`` (the runs that stalled), ``summary.json``, the human-readable ``summary.md`` and
``timings.md``; each written atomically.

Every number measured on the wall clock (run wall time, QP solve times) goes to
``timings.md`` (and the CSV/JSON tables), never to ``summary.md``: re-running a study
gives the same ``summary.md`` byte for byte.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from formation_opt.core.atomic_files import atomic_write_text, write_json
from formation_opt.sim.stall import CAUSES
from formation_opt.study.stalls import QUANTITIES, STALLED_RUN_COLUMNS, rules_markdown
from formation_opt.study.store import _line, encode
from formation_opt.study.summary import (
    ABLATION_COLUMNS,
    ALPHA,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    COMPARISON_COLUMNS,
    SWEEP_FAILURES,
    summary_columns,
)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """A CSV table with exact values (see :func:`formation_opt.study.store.encode`)."""
    atomic_write_text(
        path, _line(columns) + "".join(_line([encode(r.get(c)) for c in columns]) for r in rows)
    )
    return Path(path)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != 0 and (abs(value) < 10 ** -(digits - 1) or abs(value) >= 1e5):
            return f"{value:.{digits}g}"
        return f"{value:.{digits}f}"
    return str(value)


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


SUCCESS_TEXT = (
    "success = goal reached and settled with no contact of any kind: no robot–obstacle "
    "and no robot–robot contact at any simulated step, tested on each step's swept motion "
    "(not only at the logged samples). A failed run is counted in every failure class that "
    "applies (a contact and a timeout, say): `collision` (robot–obstacle contact), "
    "`robot_contact` (two robots touched), `blocked` (the controller or the planner gave "
    "up), `stalled` (ran to `control.t_max` with its path index not advancing over the "
    "final window), `diverged`, `timeout` (ran to `control.t_max` while still advancing, "
    "or at the path's end without settling)."
)
"""What ``success`` and the failure classes mean (the summary's opening paragraph)."""

FAILURE_LABELS = (
    ("collision", "collision (robot–obstacle contact)"),
    ("robot_contact", "robot contact (robot–robot)"),
    ("blocked", "blocked"),
    ("stalled", "stalled (no progress at t_max)"),
    ("diverged", "diverged"),
    ("timeout", "timeout (progressing at t_max)"),
)
"""The per-arm table's row of each failure class, in the order of
:data:`~formation_opt.sim.metrics.FAILURE_CLASSES`."""


MD_METRICS = (
    ("min_clearance", "min clearance (m)"),
    ("min_inter_robot_distance", "min inter-robot gap (m)"),
    ("mean_formation_error", "mean formation error (m)"),
    ("max_formation_error", "max formation error (m)"),
    ("time_to_goal", "time to goal (s, reached runs)"),
    ("path_length", "path length (m)"),
    ("mean_deformation", "mean deformation 1 − s∥s⊥"),
    ("scale_min", "min scale"),
    ("control_effort", "control effort Σ ∫‖a‖² dt (m²/s³)"),
    ("jerk_rms", "jerk RMS (m/s³)"),
    ("max_speed", "max speed (m/s)"),
    ("max_acceleration", "max acceleration (m/s²)"),
    ("saturated_fraction", "robot-steps at a limit (fraction)"),
    ("qp_failures", "QP failures"),
)
"""Metric rows of ``summary.md`` (deterministic: no wall-clock numbers)."""

TIMING_METRICS = (
    ("solve_time_ms_median", "solve time median (ms)"),
    ("solve_time_ms_p99", "solve time p99 (ms)"),
    ("solve_time_ms_max", "solve time max (ms)"),
    ("wall_time_s", "wall time per run (s)"),
)
"""Metric rows of ``timings.md`` (measured on the wall clock)."""


def _md_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def _stat_rows(per_arm: Sequence[Mapping[str, Any]], metrics: Sequence[tuple[str, str]]) -> list:
    body = []
    for key, label in metrics:
        if all(s.get(f"{key}_n", 0) == 0 for s in per_arm):
            continue
        body.append([label] + [
            f"{_fmt(s[f'{key}_mean'])} ± {_fmt(s[f'{key}_std'])}, {_fmt(s[f'{key}_median'])} "
            f"[{_fmt(s[f'{key}_min'])}, {_fmt(s[f'{key}_max'])}] ({s[f'{key}_n']})"
            for s in per_arm
        ])  # fmt: skip
    return body


def _arms_section(arms: Sequence[Any], names: Sequence[str]) -> str:
    from formation_opt.study.arms import factors

    by_name = {a.name: a for a in arms}
    body = []
    for name in names:
        arm = by_name.get(name)
        if arm is None:
            body.append([f"`{name}`", "–", "–", "–"])
            continue
        sets = " ".join(f"`--set {s}`" for s in arm.set_strings) or "–"
        fs = factors(arm)
        body.append([f"`{name}`", arm.controller, sets,
                     "–" if fs is None else (", ".join(sorted(fs)) or "none")])  # fmt: skip
    return ("\n## Arms\n\nThe first arm is the reference of the paired comparisons. Re-run a "
            "row with `formation-opt run scenarios/<name>.toml --controller <controller>` and "
            "the arm's `--set` options (and, in a sweep, the row's swept values).\n\n"
            + _md_table(["arm", "controller", "overrides", "ablation factors"], body))  # fmt: skip


def _ablation_section(abl: Sequence[Mapping[str, Any]]) -> str:
    from formation_opt.study.arms import FACTORS

    if not abl:
        return ""

    def diff(e: Mapping[str, Any]) -> str:
        if e["diff"] is None:
            return "–"
        return (f"{100 * e['diff']:+.1f} pp [{_pct_signed(e['ci_low'])}, "
                f"{_pct_signed(e['ci_high'])}]")  # fmt: skip

    labels = "; ".join(f"**{f.name}**: {f.label}" for f in FACTORS)
    steps = [e for e in abl if e["kind"] in ("step", "total")]
    alone = [e for e in abl if e["kind"] == "alone"]
    n = steps[-1]["n_pairs"] if steps else 0
    text = [
        "\n## Ablation: what explains the success gap\n\n"
        f"From the paper's heuristic to the mpc, one factor at a time ({labels}). Over the "
        f"{n} units every arm of the chain completed, so the steps add up to the total. "
        "Difference = success rate of the step's arm − the previous arm's, in percentage "
        f"points, with a paired BCa bootstrap 95 % CI (by scenario; {BOOTSTRAP_RESAMPLES} "
        f"resamples, seed {BOOTSTRAP_SEED}) and the exact McNemar p (Holm-adjusted over this "
        "table). The share of the gap is the step's difference / the total difference; the "
        "order of the steps matters where factors interact. With few discordant scenarios "
        "the bootstrap interval is narrower than the exact test implies (it cannot reach "
        "beyond the differences observed): read it together with the McNemar p.\n\n",
        _md_table(
            ["step", "adds", "success before → after", "difference [95 % CI]", "p (Holm)",
             "share of the gap"],
            [[f"{e['from_arm']} → {e['to_arm']}" if e["kind"] == "step"
              else f"**total: {e['from_arm']} → {e['to_arm']}**", e["adds"],
              f"{_pct(e['from_success'])} → {_pct(e['to_success'])}", diff(e),
              _fmt(e["p_holm"]), _pct(e["share_of_gap"])] for e in steps],
        ),
    ]  # fmt: skip
    if alone:
        text.append(
            "\nEach factor alone, added to the paper's heuristic (paired on the units both "
            "completed):\n\n"
            + _md_table(
                ["arm", "adds", "success before → after", "difference [95 % CI]", "p (Holm)"],
                [[e["to_arm"], e["adds"], f"{_pct(e['from_success'])} → {_pct(e['to_success'])}",
                  diff(e), _fmt(e["p_holm"])] for e in alone],
            )
        )  # fmt: skip
    return "".join(text)


def _pct_signed(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:+.1f}"


def _sweep_section(sweep: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> str:
    if not sweep:
        return ""
    return (
        "\n## Sweep\n\nPer sweep point and arm (completed runs): success, the rate of each "
        "failure class (a run may be in several) and the mean formation error (mean, median "
        "over runs). Heat maps: `sweep_*.png`.\n\n"
        + _md_table(
            [*keys, "arm", "runs", "success", *(c.replace("_", " ") for c in SWEEP_FAILURES),
             "mean formation error (m)"],
            [[_fmt(e[k]) if not isinstance(e[k], str) else e[k] for k in keys]
             + [e["arm"], str(e["completed"]), _pct(e["success_rate"]),
                *(_pct(e.get(f"{c}_rate")) for c in SWEEP_FAILURES),
                f"{_fmt(e['mean_formation_error_mean'], 4)} ({_fmt(e['mean_formation_error_median'], 4)})"]
             for e in sweep],
        )
    )  # fmt: skip


def _stalls_section(tables: Mapping[str, Any]) -> str:
    rates = tables.get("stall_rates") or []
    if not rates:
        return ""
    text = ["\n## Runs that stall\n\n" + rules_markdown() + "\n"]
    present = [name for name, _ in CAUSES if any(e[name] for e in rates)]
    text.append(_md_table(
        ["arm", "completed", "stalled (95 % Wilson CI)", *present],
        [[e["arm"], str(e["completed"]),
          f"{e['stalled']} = {_pct(e['stalled_rate'])} ({_pct(e['ci_low'])}–{_pct(e['ci_high'])})",
          *(str(e[name]) for name in present)] for e in rates],
    ))  # fmt: skip
    causes = tables.get("stall_causes") or []
    if not causes:
        return "".join(text) + "\nNo run stalled.\n"
    text.append(
        "\nMedians over the stalled runs of each arm and cause (the `final_` quantities "
        "over the final window); one line per stalled run in `stalls.csv`.\n\n"
    )

    def cell(e: Mapping[str, Any], q: str, factor: float) -> str:
        v = e[f"{q}_median"]
        if v is None:
            return "–"
        return f"{factor * v:.1f}" if factor != 1.0 else _fmt(v, 2)

    text.append(_md_table(
        ["arm", "cause", "runs", *(label for _, label, _ in QUANTITIES)],
        [[e["arm"], e["cause"], str(e["runs"]), *(cell(e, q, f) for q, _, f in QUANTITIES)]
         for e in causes],
    ))  # fmt: skip
    return "".join(text)


def summary_markdown(
    tables: Mapping[str, Any], n_scenarios: int, figures: Sequence[Path] = ()
) -> str:
    """``summary.md``: the arms, the per-arm table, the runs that stall and why, the
    ablation, the paired tests, the sweep, success by density and the figures (no
    wall-clock numbers).

    ``tables`` holds ``per_arm``, ``comparisons``, ``ablation``, ``sweep``,
    ``by_density`` and ``arms``, and optionally ``stall_rates``, ``stall_causes`` and
    ``stalled_runs`` (:mod:`formation_opt.study.stalls`; see
    :func:`~formation_opt.study.orchestration.finish_study`).
    """
    per_arm = tables["per_arm"]
    comps = tables["comparisons"]
    by_density = tables["by_density"]
    ctrls = [s["arm"] for s in per_arm]
    keys = [k for k in (tables["sweep"][0] if tables["sweep"] else {}) if "." in k]
    points = len({tuple(e[k] for k in keys) for e in tables["sweep"]}) if keys else 1
    grid = f" × {points} sweep points ({', '.join(keys)})" if keys else ""
    out = [f"# Study summary\n\n{n_scenarios} scenarios{grid} × {len(ctrls)} arms "
           f"({', '.join(ctrls)}). Rates are over completed runs (rows without an error); "
           f"{SUCCESS_TEXT} Metric cells are "
           "mean ± std, median [min, max] (n). Wall-clock numbers (run and solve times) are "
           "in [timings.md](timings.md).\n"]  # fmt: skip
    out.append(_arms_section(tables.get("arms", ()), ctrls))
    body = [
        ["runs"] + [str(s["runs"]) for s in per_arm],
        ["errors"] + [str(s["errors"]) for s in per_arm],
        ["success rate (95 % Wilson CI)"] + [
            f"{_pct(s['success_rate'])} ({_pct(s['success_ci_low'])}–{_pct(s['success_ci_high'])})"
            for s in per_arm
        ],
        ["success over all runs (errors = failures)"]
        + [_pct(s["success_rate_all_runs"]) for s in per_arm],
        ["goal reached"] + [_pct(s["reached_goal_rate"]) for s in per_arm],
        *([f"failed: {label}"] + [_pct(s[f"{name}_rate"]) for s in per_arm]
          for name, label in FAILURE_LABELS),
        ["contact of any kind (obstacle or robot, at any step)"]
        + [_pct(s.get("contact_rate")) for s in per_arm],
    ]  # fmt: skip
    out_of_time = {e["arm"]: e["stalled_rate"] for e in tables.get("stall_rates") or []}
    if out_of_time:
        body.append(["ran out of time (stalled or timeout; see below)"]
                    + [_pct(out_of_time.get(a)) for a in ctrls])  # fmt: skip
    body += _stat_rows(per_arm, MD_METRICS)
    out.append("\n## Per arm\n\n" + _md_table(["", *ctrls], body))
    out.append(_stalls_section(tables))
    out.append(_ablation_section(tables["ablation"]))
    if comps:
        out.append(
            "\n## Paired comparisons\n\nEach arm against the reference arm "
            f"`{comps[0]['baseline']}`, on the units (scenario, sweep point) both completed; "
            "difference = other − reference. Continuous metrics: Wilcoxon signed-rank test and "
            f"BCa bootstrap 95 % CI of the mean difference ({BOOTSTRAP_RESAMPLES} resamples, "
            f"seed {BOOTSTRAP_SEED}); binary metrics: exact McNemar test. p (Holm): the "
            "p-value adjusted by Holm's step-down method over every test of this table "
            f"(family-wise error rate α = {ALPHA}); 'better' names the arm significantly better "
            "by the adjusted p, else 'none'. 'not run': the metric cannot differ between the "
            "arms (see the note below).\n"
        )
        out.append(_md_table(
            ["metric", "reference", "other", "pairs", "reference mean", "other mean",
             "mean diff [95 % CI]", "test", "p", "p (Holm)", "better"],
            [[c["metric"], c["baseline"], c["other"], str(c["n_pairs"]),
              _fmt(c["baseline_mean"]), _fmt(c["other_mean"]),
              f"{_fmt(c['mean_diff'])} [{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}]",
              c["test"], _fmt(c["p_value"]), _fmt(c["p_holm"]), c["better"]] for c in comps],
        ))  # fmt: skip
        out.append(
            "\nReading the formation-error rows: under the `exact` follower law, with exact "
            "sensing, no robot limits and no safety filter, the formation error does not "
            "depend on what the leaders do (the stability report shows a gain of exactly 0 "
            "from leader acceleration to formation error): it is the followers' initial error "
            "decaying, the same for every arm. `mean_formation_error` (averaged over t ≥ "
            "settle_time) is then lower for the arm whose runs last longer, and "
            "`max_formation_error` is the same for all: no test is run on them (`not run`). "
            "Where the error can depend on the leaders (the `delayed` law, noise, delays, "
            "limits, a filter) they are tested like the other metrics.\n"
        )
    out.append(_sweep_section(tables["sweep"], keys))
    if by_density:
        out.append("\n## Success by obstacle density\n\nDensity = obstacle area / area of "
                   "the start–goal box widened by the APF influence range; bins are "
                   "quantiles of the scenarios' densities.\n")  # fmt: skip
        out.append(_md_table(
            ["density", *[f"{c} success (n)" for c in ctrls]],
            [[f"{_fmt(b['density_low'])}–{_fmt(b['density_high'])}"]
             + [f"{_pct(b[f'{c}_success_rate'])} ({b[f'{c}_n']})" for c in ctrls]
             for b in by_density],
        ))  # fmt: skip
    if figures:
        out.append("\n## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n\n" for p in figures))
    out.append("\nRows: `runs.csv`; tables: `summary.csv`, `comparisons.csv`, `ablation.csv`"
               + (", `sweep.csv`" if tables["sweep"] else "")
               + (", `stalls.csv`" if "stalled_runs" in tables else "")
               + ", `summary.json`.\n")  # fmt: skip
    return "\n".join(out)


def timings_markdown(per_arm: Sequence[Mapping[str, Any]]) -> str:
    """``timings.md``: the wall-clock numbers of a study, per arm."""
    ctrls = [s["arm"] for s in per_arm]
    body = _stat_rows(per_arm, TIMING_METRICS)
    return (
        "# Study timings\n\nMeasured on the wall clock, so they differ from run to run "
        "(the rest of the study does not; see [summary.md](summary.md)). Cells: mean ± std, "
        "median [min, max] (n). The numba kernels are compiled before a run is timed.\n\n"
        + (_md_table(["", *ctrls], body) if body else "No timings recorded.\n")
    )


def write_tables(
    out_dir: Path,
    tables: Mapping[str, Any],
    n_scenarios: int,
    figures: Sequence[Path] = (),
    rows: Sequence[Mapping[str, Any]] = (),
    meta: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write ``summary.csv``, ``comparisons.csv``, ``ablation.csv``, ``sweep.csv`` (with
    a sweep), ``stalls.csv`` (with ``stalled_runs``), ``summary.json``, ``summary.md`` and
    ``timings.md``; returns their paths."""
    out_dir = Path(out_dir)
    per = tables["per_arm"]
    files = [write_csv(out_dir / "summary.csv", summary_columns(), per),
             write_csv(out_dir / "comparisons.csv", COMPARISON_COLUMNS, tables["comparisons"]),
             write_csv(out_dir / "ablation.csv", ABLATION_COLUMNS, tables["ablation"])]  # fmt: skip
    if tables["sweep"]:
        cols = list(tables["sweep"][0])
        files.append(write_csv(out_dir / "sweep.csv", cols, tables["sweep"]))
    if "stalled_runs" in tables:
        files.append(write_csv(out_dir / "stalls.csv", STALLED_RUN_COLUMNS, tables["stalled_runs"]))
    write_json(out_dir / "summary.json", {
        "meta": dict(meta or {}), "arms": list(per), "comparisons": list(tables["comparisons"]),
        "ablation": list(tables["ablation"]), "sweep": list(tables["sweep"]),
        "success_by_density": list(tables["by_density"]),
        "stall_rates": list(tables.get("stall_rates", ())),
        "stall_causes": list(tables.get("stall_causes", ())),
        "stalled_runs": list(tables.get("stalled_runs", ())),
    })  # fmt: skip
    files.append(out_dir / "summary.json")
    atomic_write_text(out_dir / "summary.md", summary_markdown(tables, n_scenarios, figures))
    atomic_write_text(out_dir / "timings.md", timings_markdown(per))
    files += [out_dir / "summary.md", out_dir / "timings.md"]
    return files
