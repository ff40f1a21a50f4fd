"""The paper's headline claims, checked on the paper scenario and on a study.

The claims (Zhang et al., abstract and conclusion): mean formation tracking error below
0.05 m; 100 % collision-free obstacle avoidance; scaling coefficient within 60–100 %;
rotation angle within ±45°; and the paper scenario's run lasting about 140 s (its
Figs. 8–9 time axis). Each is evaluated per controller on the paper scenario's metrics,
and over the completed runs of a study (where it "holds" only if it holds in every run;
the duration claim is specific to the paper scenario).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_opt.outputs import atomic_write_text

Metrics = Mapping[str, Any]


@dataclass(frozen=True)
class Claim:
    """One claim evaluated in one place.

    Attributes
    ----------
    name
        Short id (``formation_error``, ``collision_free``, ``scale_range``,
        ``rotation_range``, ``duration``).
    statement
        What the paper claims, in words.
    where
        ``"paper scenario"`` or ``"study (N scenarios)"``.
    controller
        Controller name.
    value
        The measured numbers, as text.
    holds
        True / False, or None when it cannot be evaluated (run missing or failed, or the
        claim does not apply).
    """

    name: str
    statement: str
    where: str
    controller: str
    value: str
    holds: bool | None

    @property
    def verdict(self) -> str:
        """``holds``, ``does not hold`` or ``n/a``."""
        return {True: "holds", False: "does not hold", None: "n/a"}[self.holds]


TOL = 1e-9


def _num(m: Metrics, key: str) -> float | None:
    v = m.get(key)
    return None if v is None or isinstance(v, str | bool) else float(v)


def _single(name: str, m: Metrics, duration_s: float, rel_tol: float) -> tuple[str, bool | None]:
    """Value text and verdict of claim ``name`` for one run's metrics."""
    if name == "formation_error":
        e = _num(m, "mean_formation_error")
        return ("–", None) if e is None else (f"{e:.4f} m", e < 0.05)
    if name == "collision_free":
        c = _num(m, "min_clearance")
        return (f"collision {'yes' if m.get('collision') else 'no'}, min clearance "
                f"{'–' if c is None else f'{c:.3f} m'}", not bool(m.get("collision")))  # fmt: skip
    if name == "scale_range":
        lo, hi = _num(m, "scale_min"), _num(m, "scale_max")
        if lo is None or hi is None:
            return ("–", None)
        return (f"s ∈ [{100 * lo:.1f} %, {100 * hi:.1f} %]", lo >= 0.6 - TOL and hi <= 1.0 + TOL)
    if name == "rotation_range":
        lo, hi = _num(m, "theta_min_deg"), _num(m, "theta_max_deg")
        if lo is None or hi is None:
            return ("–", None)
        return (f"θ ∈ [{lo:.1f}°, {hi:.1f}°]", lo >= -45 - TOL and hi <= 45 + TOL)
    if name == "duration":
        t = _num(m, "time_to_goal")
        if t is None:
            return ("goal not reached", False)
        band = (duration_s * (1 - rel_tol), duration_s * (1 + rel_tol))
        return (f"{t:.1f} s (band {band[0]:.0f}–{band[1]:.0f} s)", band[0] <= t <= band[1])
    raise ValueError(f"unknown claim {name!r}")


CLAIMS: dict[str, str] = {
    "formation_error": "mean formation error < 0.05 m",
    "collision_free": "100 % collision-free",
    "scale_range": "scaling s within 60–100 %",
    "rotation_range": "rotation θ within ±45°",
    "duration": "run duration ≈ 140 s",
}


def _study_claim(
    name: str, rows: Sequence[Metrics], duration_s: float, rel_tol: float
) -> tuple[str, bool | None]:
    if name == "duration":
        return ("mission lengths differ per scenario", None)
    if not rows:
        return ("no completed runs", None)
    verdicts = [_single(name, r, duration_s, rel_tol)[1] for r in rows]
    known = [v for v in verdicts if v is not None]
    k, n = sum(known), len(known)
    extra: dict[str, Callable[[], str]] = {
        "formation_error": lambda: _range(rows, "mean_formation_error", "{:.4f} m"),
        "collision_free": lambda: f"{n - k} of {n} runs collided",
        "scale_range": lambda: _range(rows, "scale_min", "{:.3f}", "min s"),
        "rotation_range": lambda: (
            f"θ min {_stat(rows, 'theta_min_deg', min):.1f}°, "
            f"max {_stat(rows, 'theta_max_deg', max):.1f}°"
        ),
    }
    text = f"holds in {k}/{n} runs ({100 * k / n:.1f} %); {extra[name]()}" if n else "–"
    return (text, (k == n) if n else None)


def _stat(rows: Sequence[Metrics], key: str, fn: Callable[..., float]) -> float:
    vals = [v for r in rows if (v := _num(r, key)) is not None]
    return fn(vals) if vals else float("nan")


def _range(rows: Sequence[Metrics], key: str, fmt: str, label: str | None = None) -> str:
    vals = sorted(v for r in rows if (v := _num(r, key)) is not None)
    if not vals:
        return "–"
    med = (
        vals[len(vals) // 2]
        if len(vals) % 2
        else (vals[len(vals) // 2 - 1] + vals[len(vals) // 2]) / 2
    )
    label = label or key
    return (
        f"{label} median {fmt.format(med)}, range [{fmt.format(vals[0])}, {fmt.format(vals[-1])}]"
    )


def evaluate_claims(
    paper: Mapping[str, Metrics | None],
    study_rows: Sequence[Metrics] | None = None,
    duration_s: float = 140.0,
    duration_rel_tol: float = 0.10,
) -> list[Claim]:
    """Every claim for every controller, on the paper scenario and on the study.

    Parameters
    ----------
    paper
        ``{controller: metrics}`` of the paper scenario (``metrics.json`` contents or a
        ``runs.csv`` row); None or a dict with a non-empty ``error`` marks a failed run.
    study_rows
        Rows of a study's ``runs.csv`` (:func:`~formation_opt.study.read_runs`), or None.
    duration_s, duration_rel_tol
        The duration claim holds when ``time_to_goal`` is within ±rel_tol of duration_s.

    Returns
    -------
    list of Claim
        Ordered by claim, then place (paper scenario first), then controller.
    """
    out: list[Claim] = []
    study_rows = list(study_rows or [])
    ctrls = list(paper) + [c for c in dict.fromkeys(r["controller"] for r in study_rows)
                           if c not in paper]  # fmt: skip
    n_sc = len({r["scenario"] for r in study_rows})
    for name, statement in CLAIMS.items():
        for c in paper:
            m = paper[c]
            if not m or m.get("error"):
                why = (m or {}).get("error") or "not run"
                out.append(Claim(name, statement, "paper scenario", c, f"run failed: {why}", None))
                continue
            value, holds = _single(name, m, duration_s, duration_rel_tol)
            out.append(Claim(name, statement, "paper scenario", c, value, holds))
        if study_rows:
            for c in ctrls:
                mine = [r for r in study_rows if r["controller"] == c]
                done = [r for r in mine if not r.get("error")]
                value, holds = _study_claim(name, done, duration_s, duration_rel_tol)
                if len(done) < len(mine):
                    value += f" ({len(mine) - len(done)} runs failed, not counted)"
                out.append(Claim(name, statement, f"study ({n_sc} scenarios)", c, value, holds))
    return out


def claims_markdown(claims: Sequence[Claim]) -> str:
    """The claims table as Markdown."""
    lines = [
        "| claim (paper) | where | controller | value | verdict |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {c.statement} | {c.where} | {c.controller} | {c.value} | **{c.verdict}** |"
              for c in claims]  # fmt: skip
    return "\n".join(lines) + "\n"


def paper_claims_markdown(
    paper: Mapping[str, Metrics | None],
    study_rows: Sequence[Metrics] | None = None,
    duration_s: float = 140.0,
    duration_rel_tol: float = 0.10,
) -> str:
    """The ``reports/paper_claims.md`` page: a short preamble and the claims table.

    Parameters are those of :func:`evaluate_claims`.
    """
    claims = evaluate_claims(paper, study_rows, duration_s, duration_rel_tol)
    held = sum(c.holds is True for c in claims)
    failed = sum(c.holds is False for c in claims)
    return (
        "# The paper's claims, checked\n\n"
        "Headline claims of Zhang et al. (abstract and conclusion), evaluated on our runs of "
        "the paper scenario and, where given, on the random study (a claim holds on the study "
        "only if it holds in every completed run). Definitions: formation error = mean over "
        "followers of ‖δp‖, averaged over t ≥ settle_time; collision = min clearance < 0; "
        "s over the whole run; θ unwrapped, relative to the nominal orientation; duration = "
        f"time to goal, within ±{100 * duration_rel_tol:.0f} % of {duration_s:.0f} s.\n\n"
        f"{held} hold, {failed} do not hold, {len(claims) - held - failed} n/a.\n\n"
        + claims_markdown(claims)
        + _overlap_note(paper)
    )


def _overlap_note(paper: Mapping[str, Metrics | None]) -> str:
    """ "Collision-free" in the paper concerns obstacles; say how close robots came to
    each other, which its method does not control."""
    lines = []
    for name, m in paper.items():
        gap = (
            None
            if not m
            else m.get("min_inter_robot_distance_all_steps", m.get("min_inter_robot_distance"))
        )
        if gap is not None:
            verdict = "robots overlap" if gap < 0 else "no overlap"
            lines.append(f"- {name}: min robot–robot gap {gap:.3f} m ({verdict})")
    if not lines:
        return ""
    return (
        '\n"Collision-free" above concerns obstacles, as in the paper. Neither the paper\'s '
        "follower law nor the controllers avoid robot–robot contact; on the paper scenario "
        "(edge-to-edge gap, every simulated step):\n\n" + "\n".join(lines) + "\n"
    )


def write_paper_claims(path: Path, paper: Mapping[str, Metrics | None],
                       study_rows: Sequence[Metrics] | None = None, **kwargs: Any) -> Path:  # fmt: skip
    """Write :func:`paper_claims_markdown` to ``path`` atomically; returns the path."""
    atomic_write_text(Path(path), paper_claims_markdown(paper, study_rows, **kwargs))
    return Path(path)
