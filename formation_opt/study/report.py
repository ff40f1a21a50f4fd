"""The study's tables: ``summary.csv``, ``comparisons.csv``, ``summary.json`` and the
human-readable ``summary.md``; each written atomically."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from formation_opt.outputs import atomic_write_text, write_json
from formation_opt.study.store import _line, encode
from formation_opt.study.summary import (
    ALPHA,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    COMPARISON_COLUMNS,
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


MD_METRICS = (
    ("min_clearance", "min clearance (m)"),
    ("min_inter_robot_distance", "min inter-robot gap (m)"),
    ("mean_formation_error", "mean formation error (m)"),
    ("max_formation_error", "max formation error (m)"),
    ("time_to_goal", "time to goal (s, reached runs)"),
    ("path_length", "path length (m)"),
    ("mean_deformation", "mean deformation 1 − s∥s⊥"),
    ("scale_min", "min scale"),
    ("solve_time_ms_median", "solve time median (ms)"),
    ("solve_time_ms_p99", "solve time p99 (ms)"),
    ("solve_time_ms_max", "solve time max (ms)"),
    ("wall_time_s", "wall time per run (s)"),
)


def _md_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def summary_markdown(
    per_controller: Sequence[Mapping[str, Any]],
    comps: Sequence[Mapping[str, Any]],
    by_density: Sequence[Mapping[str, Any]],
    n_scenarios: int,
    figures: Sequence[Path] = (),
) -> str:
    """``summary.md``: the per-controller table, the paired tests and the figures."""
    ctrls = [s["controller"] for s in per_controller]
    out = [f"# Study summary\n\n{n_scenarios} scenarios × {len(ctrls)} controllers "
           f"({', '.join(ctrls)}). Rates are over completed runs (rows without an error); "
           "success = goal reached and no collision; metric cells are "
           "mean ± std, median [min, max] (n).\n"]  # fmt: skip
    body = [
        ["runs"] + [str(s["runs"]) for s in per_controller],
        ["errors"] + [str(s["errors"]) for s in per_controller],
        ["success rate (95 % Wilson CI)"] + [
            f"{_pct(s['success_rate'])} ({_pct(s['success_ci_low'])}–{_pct(s['success_ci_high'])})"
            for s in per_controller
        ],
        ["success over all runs (errors = failures)"]
        + [_pct(s["success_rate_all_runs"]) for s in per_controller],
        ["goal reached"] + [_pct(s["reached_goal_rate"]) for s in per_controller],
        ["collision rate"] + [_pct(s["collision_rate"]) for s in per_controller],
        ["blocked rate"] + [_pct(s["blocked_rate"]) for s in per_controller],
        ["diverged rate"] + [_pct(s["diverged_rate"]) for s in per_controller],
        ["robot–robot overlap rate (not prevented by the method)"]
        + [_pct(s["robot_overlap_rate"]) for s in per_controller],
    ]  # fmt: skip
    for key, label in MD_METRICS:
        if all(s[f"{key}_n"] == 0 for s in per_controller):
            continue
        body.append([label] + [
            f"{_fmt(s[f'{key}_mean'])} ± {_fmt(s[f'{key}_std'])}, {_fmt(s[f'{key}_median'])} "
            f"[{_fmt(s[f'{key}_min'])}, {_fmt(s[f'{key}_max'])}] ({s[f'{key}_n']})"
            for s in per_controller
        ])  # fmt: skip
    out.append(_md_table(["", *ctrls], body))
    if comps:
        out.append(
            "\n## Paired comparisons\n\nOn the scenarios both controllers completed; "
            "difference = other − baseline. Continuous metrics: Wilcoxon signed-rank test and "
            f"BCa bootstrap 95 % CI of the mean difference ({BOOTSTRAP_RESAMPLES} resamples, "
            f"seed {BOOTSTRAP_SEED}); binary metrics: exact McNemar test. 'better' names the "
            f"controller significantly better at α = {ALPHA}, else 'none'.\n"
        )
        out.append(_md_table(
            ["metric", "baseline", "other", "pairs", "baseline mean", "other mean",
             "mean diff [95 % CI]", "test", "p", "better"],
            [[c["metric"], c["baseline"], c["other"], str(c["n_pairs"]),
              _fmt(c["baseline_mean"]), _fmt(c["other_mean"]),
              f"{_fmt(c['mean_diff'])} [{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}]",
              c["test"], _fmt(c["p_value"]), c["better"]] for c in comps],
        ))  # fmt: skip
        out.append(
            "\nReading the formation-error rows: under the `exact` follower law the "
            "formation error does not depend on what the leaders do (the stability report "
            "shows a gain of exactly 0 from leader acceleration to formation error), so it "
            "is the followers' initial error decaying. `mean_formation_error` (averaged "
            "over t ≥ settle_time) is then lower for the controller whose runs last longer, "
            "and `max_formation_error` is the same for both: neither says which controller "
            "keeps the formation better.\n"
        )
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
    out.append("\nRows: `runs.csv`; re-run any row alone with "
               "`formation-opt run scenarios/<name>.toml --controller <controller>`.\n")  # fmt: skip
    return "\n".join(out)


def write_tables(
    out_dir: Path,
    per_controller: Sequence[Mapping[str, Any]],
    comps: Sequence[Mapping[str, Any]],
    by_density: Sequence[Mapping[str, Any]],
    n_scenarios: int,
    figures: Sequence[Path] = (),
    meta: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write ``summary.csv``, ``comparisons.csv``, ``summary.json`` and ``summary.md``."""
    out_dir = Path(out_dir)
    files = [write_csv(out_dir / "summary.csv", summary_columns(), per_controller),
             write_csv(out_dir / "comparisons.csv", COMPARISON_COLUMNS, comps)]  # fmt: skip
    write_json(out_dir / "summary.json", {
        "meta": dict(meta or {}), "controllers": list(per_controller),
        "comparisons": list(comps), "success_by_density": list(by_density),
    })  # fmt: skip
    files.append(out_dir / "summary.json")
    atomic_write_text(
        out_dir / "summary.md",
        summary_markdown(per_controller, comps, by_density, n_scenarios, figures),
    )
    files.append(out_dir / "summary.md")
    return files
