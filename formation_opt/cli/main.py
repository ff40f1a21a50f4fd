"""The ``formation-opt`` command line (README, "Command line").

Exit status: 0 success; 1 the run finished but the mission failed (contact with an
obstacle or between robots at any step, goal not reached, blocked, diverged), a study
lost tasks to its Dask cluster (``--resume`` finishes them), or every run of a study
failed (an error row each); 2 bad input (one line naming the field and the rule, no
traceback), a folder locked by another process, or a write the environment refused
(disk full, read-only); 3 an internal error (a bug: one line; ``FORMATION_OPT_DEBUG=1``
shows the traceback); 130 / 143 interrupted by SIGINT / SIGTERM.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from typer.exceptions import TyperException

from formation_opt.cli import ros2_commands
from formation_opt.core.errors import FormationOptError, ScenarioError
from formation_opt.runs.outputs import STUDY_FILES, STUDY_MARKER, output_folder
from formation_opt.scenario.schema import Scenario, builtin_names, load_scenario
from formation_opt.sim.metrics import exit_status, summary_line

if TYPE_CHECKING:
    from formation_opt.study.orchestration import StudySummary
    from formation_opt.study.tasks import Task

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
NoProgressOption = Annotated[
    bool, typer.Option("--no-progress", help="No progress report on stderr.")
]


def _print_version(value: bool) -> None:
    if value:
        from formation_opt._version import __version__

        print(f"formation-opt {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", help="Print the version and exit.", callback=_print_version, is_eager=True
        ),
    ] = False,
) -> None:
    """Options taken before any command (``--version``)."""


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
    html: Annotated[
        bool, typer.Option("--html", help="Also write replay.html, an interactive replay.")
    ] = False,
    force: ForceOption = False,
    no_progress: NoProgressOption = False,
) -> None:
    """Run one simulation and write its outputs."""
    from formation_opt.control import CONTROLLERS
    from formation_opt.core.progress import StageProgress
    from formation_opt.runs.cost_estimate import cost_warnings
    from formation_opt.runs.runner import preflight_warnings, run_scenario

    if controller not in CONTROLLERS:
        raise ScenarioError(
            "--controller", f"must be one of {', '.join(CONTROLLERS)}, got {controller!r}"
        )
    sc = _load(scenario, sets)
    if html:
        from formation_opt.runs.replay_page import require_plotly

        require_plotly()
    for warning in preflight_warnings(sc):
        typer.echo(f"formation-opt: warning: {warning} (see `formation-opt stability`)", err=True)
    for warning in cost_warnings(sc, controller):
        typer.echo(f"formation-opt: warning: {warning}", err=True)
    stages = 3 + (0 if no_plots else _run_figure_count()) + animate + html
    with (
        output_folder(out, f"{sc.name}-{controller}", force) as out_dir,
        StageProgress(f"{sc.name}/{controller}", stages, enabled=not no_progress) as bar,
    ):
        outcome = run_scenario(sc, controller, out_dir, plots=not no_plots, animate=animate,
                               progress=bar.stage)  # fmt: skip
        if html:
            from formation_opt.runs.replay_page import REPLAY_NAME, write_replay_page

            bar.stage(REPLAY_NAME)
            write_replay_page(out_dir)
    typer.echo(summary_line(outcome.metrics))
    typer.echo(f"outputs in {out_dir}")
    raise typer.Exit(exit_status(outcome.metrics))


def _run_figure_count() -> int:
    from formation_opt.runs.run_figures import RUN_FIGURES

    return len(RUN_FIGURES)


@app.command()
def stability(
    scenario: Annotated[str, typer.Argument(help="Built-in name or TOML file.")],
    out: OutOption = None,
    sets: SetOption = None,
    force: ForceOption = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the PNG figures.")] = False,
    no_progress: NoProgressOption = False,
) -> None:
    """Eigenvalue / stability report of the closed loops (stability.json, stability.md).

    Exit status 1 when a loop the scenario runs is unstable."""
    from analysis.stability_report import REPORT_STAGES, write_stability_report
    from formation_opt.core.progress import StageProgress

    sc = _load(scenario, sets)
    stale = ("stability.json", "stability.md")
    with (
        output_folder(out, f"{sc.name}-stability", force, stale=stale) as out_dir,
        StageProgress(f"{sc.name} stability", REPORT_STAGES, enabled=not no_progress) as bar,
    ):
        report = write_stability_report(sc, out_dir, progress=bar.stage, plots=not no_plots)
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
    field: Annotated[
        str,
        typer.Option("--field", help="Random fields: static, moving, polygons or mixed."),
    ] = "static",
    scenarios: Annotated[
        list[str] | None,
        typer.Option("--scenarios", help="Scenario files or built-in names (FILE ...)."),
    ] = None,
    controllers: Annotated[
        str | None,
        typer.Option(
            "--controllers",
            help="Comma-separated controllers or built-in arms (heuristic, mpc, heuristic-fair, "
            "heuristic-bounded, …); default heuristic,mpc, or only the --arms file's arms.",
        ),
    ] = None,
    arms_file: Annotated[
        Path | None, typer.Option("--arms", help="TOML file of [[arm]] tables.")
    ] = None,
    sweeps: Annotated[
        list[str] | None,
        typer.Option("--sweep", help="KEY=V1,V2,...: run the grid of values (repeatable)."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Local worker processes (default: cores).")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://host:port).")
    ] = None,
    out: OutOption = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume", help="Continue the study in --out: skip rows already in runs.csv."
        ),
    ] = False,
    worker_timeout: Annotated[
        float,
        typer.Option("--worker-timeout", help="Seconds to wait for a Dask worker (--scheduler)."),
    ] = 30.0,
    sets: SetOption = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="No progress bar.")] = False,
    html: Annotated[
        bool,
        typer.Option(
            "--html", help="Also write index.html and a replay page of every run (replays/)."
        ),
    ] = False,
    force: ForceOption = False,
) -> None:
    """Comparative Monte-Carlo study: every scenario (at every sweep point) with every arm."""
    from formation_opt.study import collect_scenarios, run_study
    from formation_opt.study.arms import load_arms, resolve_arms
    from formation_opt.study.design import design_study, parse_sweeps

    file_arms = load_arms(arms_file) if arms_file is not None else []
    if controllers is None:
        controllers = "" if file_arms else "heuristic,mpc"
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    arms = resolve_arms(names, file_arms)
    sweep = parse_sweeps(sweeps or [])
    if workers is not None and workers < 1:
        raise ScenarioError("--workers", "must be at least 1")
    if random < 0:
        raise ScenarioError("--random", "must be at least 0")
    if seed < 0:
        raise ScenarioError("--seed", f"must be at least 0, got {seed}")
    if not worker_timeout > 0:
        raise ScenarioError("--worker-timeout", "must be a positive number of seconds")
    scs = collect_scenarios(random, seed, scenarios or [], sets or [], field)
    design_study(scs[:1], arms, sweep)  # bad arm or sweep overrides: refused before any output
    if html:
        from formation_opt.runs.replay_page import require_plotly

        require_plotly()
    _warn_costs(scs, list(dict.fromkeys(a.controller for a in arms)))
    client = None
    if scheduler is not None:  # reach the cluster before anything is written
        from formation_opt.study.engines import close_dask, connect_dask

        if "FORMATION_OPT_LOG" not in os.environ:  # its failures are ours to report, once
            _quiet_distributed()
        client = connect_dask(scheduler, worker_timeout)
    try:
        with output_folder(
            out, "study", force, stale=STUDY_FILES, marker=STUDY_MARKER, resume=resume
        ) as out_dir:
            summary = run_study(
                scs, arms, out_dir, workers=workers, scheduler=client, resume=resume,
                progress=not no_progress, sweep=sweep, worker_timeout=worker_timeout,
            )  # fmt: skip
            if html:
                _study_pages(out_dir, design_study(scs, arms, sweep).tasks, summary, no_progress)
    finally:
        if client is not None:
            close_dask(client)
    typer.echo(summary.to_text())
    typer.echo(f"study in {out_dir}")
    if summary.all_failed:
        typer.echo(f"formation-opt: every one of the {len(summary.rows)} runs failed "
                   "(see the error column of runs.csv)", err=True)  # fmt: skip
    raise typer.Exit(1 if summary.all_failed else 0)


def _study_pages(
    out_dir: Path, tasks: list[Task], summary: StudySummary, no_progress: bool
) -> None:
    """``study --html``: a replay page of every task, then the study's ``index.html``."""
    from formation_opt.core.progress import StageProgress
    from formation_opt.study.study_page import write_replays, write_study_page

    with StageProgress("study", len(tasks), enabled=not no_progress) as bar:
        pages = write_replays(tasks, out_dir, progress=bar.stage)
    write_study_page(out_dir, summary.rows, summary.arms, pages)


def _warn_costs(scenarios: list[Scenario], controllers: list[str]) -> None:
    """Announce the runs estimated to run slower than real time or to log more than
    1 GB (the first few)."""
    from formation_opt.runs.cost_estimate import cost_warnings

    slow = [(f"{sc.name}/{c}", w) for sc in scenarios for c in controllers
            for w in cost_warnings(sc, c)]  # fmt: skip
    for name, warning in slow[:3]:
        typer.echo(f"formation-opt: warning: {name}: {warning}", err=True)
    if len(slow) > 3:
        typer.echo(f"formation-opt: warning: and {len(slow) - 3} more such runs", err=True)


def _quiet_distributed() -> None:
    """Silence Dask's own log records (connection tracebacks): the study reports a lost
    scheduler or worker itself, in one line."""
    import distributed  # noqa: F401  (creates its loggers)

    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]
    for name in ["distributed", *names]:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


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
    from formation_opt.cli.demo import run_demo

    if study_size < 1:
        raise ScenarioError("--study-size", "must be at least 1")
    if workers is not None and workers < 1:
        raise ScenarioError("--workers", "must be at least 1")
    index = run_demo(
        Path(out), study_size=study_size, workers=workers, echo=typer.echo, force=force
    )
    typer.echo(f"demo written; start at {index}")
    raise typer.Exit(0)


@app.command()
def report(
    reports: Annotated[
        Path, typer.Option("--reports", help="The reports folder (result folders inside).")
    ] = Path("reports"),
    root: Annotated[Path, typer.Option("--root", help="The folder of README.md and docs/.")] = Path(
        "."
    ),
    check: Annotated[
        bool,
        typer.Option("--check", help="Write nothing; exit 1 if a page's number differs."),
    ] = False,
) -> None:
    """Write the numbers of README.md, docs/ and the reports' pages from the result files:
    collect them into <reports>/numbers.json, then fill every marked number. With
    --check, list the marked numbers that differ from numbers.json and exit 1."""
    from formation_opt.runs import report_numbers

    if not reports.is_dir():
        raise ScenarioError("--reports", f"{reports} is not a folder")
    if check:
        if not (reports / report_numbers.NUMBERS_FILE).is_file():
            raise ScenarioError("--reports", f"{reports} has no {report_numbers.NUMBERS_FILE}")
        problems = report_numbers.check(root, reports)
        for line in problems:
            typer.echo(line, err=True)
        n = sum(
            1 for page in report_numbers.pages(root, reports) for _ in report_numbers.marks(page)
        )
        typer.echo(f"{n} marked numbers, {len(problems)} differ from their result files")
        raise typer.Exit(1 if problems else 0)
    try:
        numbers = report_numbers.collect(reports)
        changed = report_numbers.fill(root, reports)
    except (KeyError, ValueError) as err:
        raise ScenarioError("report", str(err.args[0])) from None
    typer.echo(
        f"{len(numbers)} result folders in {reports / report_numbers.NUMBERS_FILE}; "
        f"{len(changed)} pages updated"
    )
    raise typer.Exit(0)


ros2_commands.register(app)

MULTI_VALUE_OPTIONS = {"study": ("--scenarios",)}
"""Options that take several space-separated values (``--scenarios a.toml b.toml``)."""


def spread_values(argv: list[str]) -> list[str]:
    """Rewrite ``--scenarios a b c`` as ``--scenarios a --scenarios b --scenarios c``
    (the parser takes one value per option) for the commands of
    :data:`MULTI_VALUE_OPTIONS`; these commands have no positional arguments, so every
    bare word after such an option is one of its values."""
    command = next((a for a in argv if not a.startswith("-")), None)
    options = MULTI_VALUE_OPTIONS.get(command or "", ())
    if not options:
        return list(argv)
    out: list[str] = []
    current: str | None = None  # the multi-value option whose values are being read
    first = False  # the next word is the option's own (first) value
    for arg in argv:
        if arg.startswith("-"):
            name, eq, _ = arg.partition("=")
            current = name if name in options else None
            first = current is not None and not eq
            out.append(arg)
        elif current is not None and not first:
            out += [current, arg]
        else:
            first = False
            out.append(arg)
    return out


_TERMINATED = False


def _on_sigterm(signum: int, frame: object) -> None:
    """SIGTERM is handled like Ctrl-C: unwind (workers stopped, locks released, no
    half-written file), then exit 143."""
    global _TERMINATED
    _TERMINATED = True
    raise KeyboardInterrupt


#: errno values that mean the environment refused a write (not a bug): exit 2.
_ENVIRONMENT_ERRNOS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
}


def _environment_error(exc: BaseException) -> str | None:
    """One line for a write the environment refused (disk full, read-only, ...)."""
    while exc is not None:
        if isinstance(exc, OSError) and exc.errno in _ENVIRONMENT_ERRNOS:
            where = f" ({exc.filename})" if exc.filename else ""
            return f"{_ENVIRONMENT_ERRNOS[exc.errno]}{where}; outputs written so far are complete"
        exc = exc.__cause__ or exc.__context__
    return None


#: How log records are printed on stderr.
LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: maps errors to the exit statuses above."""
    logging.basicConfig(
        level=os.environ.get("FORMATION_OPT_LOG", "WARNING"),
        format=LOG_FORMAT,
    )
    global _TERMINATED
    _TERMINATED = False  # a fresh call (the command line may be called in-process again)
    args = spread_values(sys.argv[1:] if argv is None else list(argv))
    with contextlib.suppress(ValueError):  # only possible in the main thread
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        code = app(args=args, prog_name="formation-opt", standalone_mode=False)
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
        print(f"formation-opt: {'terminated' if _TERMINATED else 'interrupted'}", file=sys.stderr)
        sys.exit(143 if _TERMINATED else 130)
    except Exception as exc:  # a bug: one line (and the traceback on request), exit 3
        refused = _environment_error(exc)
        if refused is not None:
            print(f"formation-opt: error: {refused}", file=sys.stderr)
            sys.exit(2)
        if os.environ.get("FORMATION_OPT_DEBUG"):
            raise
        print(
            f"formation-opt: internal error: {type(exc).__name__}: {exc} "
            "(set FORMATION_OPT_DEBUG=1 for the traceback, and please report it)",
            file=sys.stderr,
        )
        sys.exit(3)
    if code == 130 or _TERMINATED:  # click turned the interrupt into exit status 130
        print(f"formation-opt: {'terminated' if _TERMINATED else 'interrupted'}", file=sys.stderr)
        sys.exit(143 if _TERMINATED else 130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
