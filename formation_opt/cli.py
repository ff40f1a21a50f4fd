"""The ``formation-opt`` command line (contract: "Command line").

Exit status: 0 success; 1 the run finished but the mission failed (collision, goal not
reached, blocked); 2 bad input (one line naming the field and the rule, no traceback);
3 an internal error (a bug: one line; ``FORMATION_OPT_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from typer.exceptions import TyperException

from formation_opt.errors import FormationOptError, ScenarioError
from formation_opt.metrics import exit_status, summary_line
from formation_opt.outputs import prepare_out_dir, remove_if_empty
from formation_opt.scenario import Scenario, builtin_names, load_scenario

app = typer.Typer(
    name="formation-opt",
    help="Obstacle avoidance of multi-robot affine formations (APF + affine heuristic, "
    "and a receding-horizon QP variant).",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override one scenario value: KEY=VALUE, e.g. affine.s_min=0.5."),
]
OutOption = Annotated[Path | None, typer.Option("--out", help="Output folder.")]
ForceOption = Annotated[bool, typer.Option("--force", help="Write into a non-empty --out.")]


def _load(spec: str, sets: list[str] | None) -> Scenario:
    return load_scenario(spec, sets or [])


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="Built-in name or TOML file.")],
    controller: Annotated[str, typer.Option("--controller", help="heuristic | mpc")] = "heuristic",
    out: OutOption = None,
    sets: SetOption = None,
    animate: Annotated[bool, typer.Option("--animate", help="Also write animation.gif.")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the PNG figures.")] = False,
    force: ForceOption = False,
) -> None:
    """Run one simulation and write its outputs."""
    from formation_opt.controllers import CONTROLLERS
    from formation_opt.runner import preflight_warnings, run_scenario

    if controller not in CONTROLLERS:
        raise ScenarioError(
            "--controller", f"must be one of {', '.join(CONTROLLERS)}, got {controller!r}"
        )
    sc = _load(scenario, sets)
    for warning in preflight_warnings(sc):
        typer.echo(f"formation-opt: warning: {warning} (see `formation-opt stability`)", err=True)
    out_dir = prepare_out_dir(out, f"{sc.name}-{controller}", force)
    try:
        outcome = run_scenario(sc, controller, out_dir, plots=not no_plots, animate=animate)
    except BaseException:
        remove_if_empty(out_dir)
        raise
    typer.echo(summary_line(outcome.metrics))
    typer.echo(f"outputs in {out_dir}")
    raise typer.Exit(exit_status(outcome.metrics))


@app.command()
def stability(
    scenario: Annotated[str, typer.Argument(help="Built-in name or TOML file.")],
    out: OutOption = None,
    sets: SetOption = None,
    force: ForceOption = False,
) -> None:
    """Eigenvalue / stability report of the closed loops (stability.json, stability.md).

    Exit status 1 when a loop the scenario runs is unstable."""
    from analysis.report import write_stability_report

    sc = _load(scenario, sets)
    out_dir = prepare_out_dir(
        out, f"{sc.name}-stability", force, stale=("stability.json", "stability.md")
    )
    report = write_stability_report(sc, out_dir)
    for loop in report["loops"]:
        where = "continuous" if loop["time"] == "continuous" else f"discrete, dt = {loop['dt']:g} s"
        typer.echo(f"{'stable  ' if loop['stable'] else 'UNSTABLE'}  {loop['name']} ({where})")
    verdict = "stable" if report["stable"] else "UNSTABLE"
    typer.echo(f"overall: {verdict}; report in {out_dir / 'stability.md'}")
    raise typer.Exit(0 if report["stable"] else 1)


@app.command()
def study(
    random: Annotated[int, typer.Option("--random", help="Number of random scenarios.")] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random scenario set.")] = 0,
    scenarios: Annotated[
        list[str] | None, typer.Option("--scenarios", help="Scenario files or built-in names.")
    ] = None,
    controllers: Annotated[
        str, typer.Option("--controllers", help="Comma-separated controllers.")
    ] = "heuristic,mpc",
    workers: Annotated[
        int | None, typer.Option("--workers", help="Local worker processes (default: cores).")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://host:port).")
    ] = None,
    out: OutOption = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Skip rows already in runs.csv.")
    ] = False,
    sets: SetOption = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="No progress bar.")] = False,
    force: ForceOption = False,
) -> None:
    """Comparative Monte-Carlo study: every scenario with every controller."""
    from formation_opt.controllers import CONTROLLERS
    from formation_opt.study import collect_scenarios, run_study

    names = [c.strip() for c in controllers.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if not names or bad:
        raise ScenarioError("--controllers", f"must list controllers from {', '.join(CONTROLLERS)}")
    if workers is not None and workers < 1:
        raise ScenarioError("--workers", "must be at least 1")
    if random < 0:
        raise ScenarioError("--random", "must be at least 0")
    scs = collect_scenarios(random, seed, scenarios or [], sets or [])
    out_dir = prepare_out_dir(out, "study", force or resume)
    summary = run_study(
        scs, names, out_dir, workers=workers, scheduler=scheduler, resume=resume,
        progress=not no_progress,
    )  # fmt: skip
    typer.echo(summary.to_text())
    typer.echo(f"study in {out_dir}")
    raise typer.Exit(0)


@app.command("scenarios")
def list_scenarios() -> None:
    """List the built-in scenarios."""
    for name in builtin_names():
        sc = load_scenario(name)
        typer.echo(
            f"{name:12s} {sc.n_robots} robots, {len(sc.obstacles):2d} obstacles  {sc.description}"
        )


@app.command()
def demo(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("reports"),
    study_size: Annotated[
        int, typer.Option("--study-size", help="Random scenarios in the demo study.")
    ] = 40,
    workers: Annotated[int | None, typer.Option("--workers", help="Study workers.")] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Write into a non-empty folder that is no demo output.")
    ] = False,
) -> None:
    """The main job: paper scenario with both controllers, stability report and a small
    study, all into reports/ (or --out). A folder holding an earlier demo is refreshed."""
    from formation_opt.demo import run_demo

    if study_size < 1:
        raise ScenarioError("--study-size", "must be at least 1")
    if workers is not None and workers < 1:
        raise ScenarioError("--workers", "must be at least 1")
    index = run_demo(
        Path(out), study_size=study_size, workers=workers, echo=typer.echo, force=force
    )
    typer.echo(f"demo written; start at {index}")
    raise typer.Exit(0)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: maps errors to the contract's exit statuses."""
    logging.basicConfig(
        level=os.environ.get("FORMATION_OPT_LOG", "WARNING"),
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code = app(args=argv, prog_name="formation-opt", standalone_mode=False)
    except TyperException as exc:  # usage errors: unknown option, missing argument, ...
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `formation-opt`: show help
            print(message, file=sys.stderr)
            sys.exit(2)
        print(f"formation-opt: error: {message}", file=sys.stderr)
        sys.exit(getattr(exc, "exit_code", 2) or 2)
    except FormationOptError as exc:
        print(f"formation-opt: error: {exc}", file=sys.stderr)
        sys.exit(2 if isinstance(exc, ScenarioError) else 1)
    except (typer.Abort, KeyboardInterrupt):
        print("formation-opt: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:  # a bug: one line (and the traceback on request), exit 3
        if os.environ.get("FORMATION_OPT_DEBUG"):
            raise
        print(
            f"formation-opt: internal error: {type(exc).__name__}: {exc} "
            "(set FORMATION_OPT_DEBUG=1 for the traceback, and please report it)",
            file=sys.stderr,
        )
        sys.exit(3)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
