"""Comparative studies: every scenario × every controller, run as independent tasks on a
local process pool or a Dask cluster, with an append-only ``runs.csv``, summary tables,
paired statistics, figures and the paper-claims check.

Entry points: :func:`collect_scenarios`, :func:`run_study`, :func:`paper_claims_markdown`.
"""

from formation_opt.study.claims import (
    Claim,
    evaluate_claims,
    paper_claims_markdown,
    write_paper_claims,
)
from formation_opt.study.orchestration import StudySummary, finish_study, run_study
from formation_opt.study.scenarios import collect_scenarios, obstacle_density
from formation_opt.study.store import read_runs

__all__ = [
    "Claim",
    "StudySummary",
    "collect_scenarios",
    "evaluate_claims",
    "finish_study",
    "obstacle_density",
    "paper_claims_markdown",
    "read_runs",
    "run_study",
    "write_paper_claims",
]
