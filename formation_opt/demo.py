"""``formation-opt demo``: the paper scenario with both controllers, the corridor, the
stability report and a small study, all into one folder (default ``reports/``) with an
index page ``README.md``."""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable
from pathlib import Path

from formation_opt.errors import ScenarioError
from formation_opt.locking import FolderLock
from formation_opt.metrics import exit_status, summary_line
from formation_opt.outputs import atomic_write_text
from formation_opt.runner import RunOutcome, run_scenario
from formation_opt.scenario import load_scenario

log = logging.getLogger(__name__)

#: Scenario and controllers the demo runs, in order.
DEMO_RUNS = (
    ("paper", "heuristic"),
    ("paper", "mpc"),
    ("corridor", "heuristic"),
    ("corridor", "mpc"),
)
#: Seed of the demo study's random scenarios.
STUDY_SEED = 2025
#: Marks a folder as the demo's output: it may be refreshed without ``--force``.
MARKER = ".formation-opt-demo"


def _claim(out: Path, force: bool) -> FolderLock:
    """Make ``out`` the demo's folder and lock it (the caller releases the lock): refuse
    a folder another process holds, and a non-empty folder that holds no earlier demo
    output (no :data:`MARKER`) unless ``force``."""
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(
            "--out", f"cannot create or write {out} ({exc.strerror or exc})"
        ) from None
    lock = FolderLock(out)
    lock.acquire()
    try:
        visible = any(not e.name.startswith(".") for e in out.iterdir())
        if visible and not (out / MARKER).exists() and not force:
            raise ScenarioError(
                "--out", f"{out} is not empty and holds no earlier demo output; use --force"
            )
        (out / MARKER).write_text(
            "written by `formation-opt demo`; it may replace this folder's demo parts\n"
        )
    except OSError as exc:
        lock.release()
        raise ScenarioError(
            "--out", f"cannot create or write {out} ({exc.strerror or exc})"
        ) from None
    except BaseException:
        lock.release()
        raise
    return lock


def _fresh(folder: Path) -> Path:
    """An empty ``folder`` (one of the demo's own parts: its previous contents go)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    return folder


def _row(name: str, controller: str, m: dict) -> str:
    def f(x, fmt):
        return "–" if x is None else format(x, fmt)

    solve = m.get("solve_time_ms") or {}
    return (
        f"| [{name} / {controller}]({name}-{controller}/) | "
        f"{'✅' if exit_status(m) == 0 else '❌'} | {f(m['time_to_goal'], '.1f')} | "
        f"{m['collision']} | {f(m['min_clearance'], '.2f')} | "
        f"{f(m['mean_formation_error'], '.4f')} | {m['scale_min']:.2f}–{m['scale_max']:.2f} | "
        f"{m['theta_min_deg']:.1f}–{m['theta_max_deg']:.1f} | {m['max_theta_rate']:.2f} | "
        f"{f(solve.get('median'), '.3f')} |"
    )


def run_demo(
    out: Path,
    study_size: int = 40,
    workers: int | None = None,
    echo: Callable[[str], None] = lambda s: None,
    force: bool = False,
) -> Path:
    """Write the demo into ``out``; returns the index page's path.

    Parameters
    ----------
    out
        Output folder (created; the demo's own subfolders in it are replaced).
    study_size
        Number of random scenarios in the study (each run with both controllers).
    workers
        Worker processes of the study (default: the number of cores).
    echo
        Progress messages (the CLI passes ``typer.echo``).
    force
        Write into a non-empty folder that holds no earlier demo output.

    Raises
    ------
    ScenarioError
        (``--out``) for a non-empty foreign folder without ``force``, or one that
        cannot be written.
    """
    out = Path(out)
    lock = _claim(out, force)
    try:
        return _run_demo(out, study_size, workers, echo)
    finally:
        lock.release()


def _run_demo(out: Path, study_size: int, workers: int | None, echo: Callable[[str], None]) -> Path:
    outcomes: dict[tuple[str, str], RunOutcome] = {}
    rows = []
    for name, controller in DEMO_RUNS:
        folder = _fresh(out / f"{name}-{controller}")
        outcome = run_scenario(load_scenario(name), controller, folder, plots=True)
        outcomes[name, controller] = outcome
        rows.append(_row(name, controller, outcome.metrics))
        echo(summary_line(outcome.metrics))

    from formation_opt.plots import plot_comparison

    for name in ("paper", "corridor"):
        plot_comparison(
            [outcomes[name, c].result for c in ("heuristic", "mpc")], out / f"{name}_comparison.png"
        )

    from analysis.report import write_stability_report

    stab_dir = _fresh(out / "stability")
    runs = {c: outcomes["paper", c].result for c in ("heuristic", "mpc")}
    report = write_stability_report(load_scenario("paper"), stab_dir, runs=runs)
    echo(f"stability: {'stable' if report['stable'] else 'UNSTABLE'}")

    from formation_opt.random_field import random_scenarios
    from formation_opt.study import run_study
    from formation_opt.study.claims import write_paper_claims

    study_dir = _fresh(out / "study")
    summary = run_study(
        random_scenarios(study_size, STUDY_SEED),
        ["heuristic", "mpc"],
        study_dir,
        workers=workers,
        scheduler=None,
        resume=False,
        progress=True,
    )
    echo(summary.to_text())
    paper_metrics = {c: outcomes["paper", c].metrics for c in ("heuristic", "mpc")}
    claims = write_paper_claims(out / "paper_claims.md", paper_metrics, summary.rows)

    index = out / "README.md"
    atomic_write_text(index, _index_text(rows, study_size, claims))
    return index


def _index_text(rows: list[str], study_size: int, claims: Path) -> str:
    return "\n".join(
        [
            "# formation-opt demo report",
            "",
            "Regenerate with `formation-opt demo` (this folder is its output). Large CSVs are",
            "not committed; every run folder has its `scenario.toml`, so any run can be",
            "repeated with `formation-opt run <folder>/scenario.toml --controller ...`.",
            "",
            "## Runs",
            "",
            "| run | ok | time to goal (s) | collision | min clearance (m) | mean formation "
            "error (m) | scale | θ (deg) | max θ rate (rad/s) | QP solve median (ms) |",
            "|---|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
            "![paper: heuristic vs mpc](paper_comparison.png)",
            "",
            "![corridor: heuristic vs mpc](corridor_comparison.png)",
            "",
            "Per-run figures (the paper's Figs. 7, 8a–c, 9a–b) are in each run folder, e.g.",
            "[paper-heuristic/fig8a_trajectories.png](paper-heuristic/fig8a_trajectories.png).",
            "",
            "## Paper claims, checked",
            "",
            f"[{claims.name}]({claims.name})",
            "",
            "## Stability of the closed loops",
            "",
            "[stability/stability.md](stability/stability.md)",
            "",
            f"## Study: {study_size} random scenarios × heuristic, mpc",
            "",
            "[study/summary.md](study/summary.md)",
            "",
        ]
    )
