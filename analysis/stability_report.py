"""``stability.json`` and ``stability.md`` (with PNG figures beside them) for a scenario.

Entry point: :func:`write_stability_report`. Every file is written to a temporary name in
the output folder and renamed when complete, so an interrupted run never leaves a
half-written file.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from analysis import stability_figures as figs
from analysis.compare import LAWS, RunComparison, compare_runs
from analysis.regions import (
    default_dt_axis,
    default_gain_axes,
    dt_sweep,
    gain_region,
)
from analysis.stability import StabilityAnalysis, analyse_scenario
from formation_opt.control.dynamics import exact_law_dt_limit, leader_dt_limit
from formation_opt.control.stabilize import loop_stable_for_mu
from formation_opt.core.atomic_files import atomic_write_text, json_clean, write_json
from formation_opt.core.blas import one_blas_thread
from formation_opt.scenario.schema import Scenario
from formation_opt.sim.simulator import SimResult

log = logging.getLogger(__name__)


# -- helpers --------------------------------------------------------------------
def _pairs(values) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.atleast_1d(values)]


def _fmt(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{digits}g}"


def _fmt_complex(z: complex, digits: int = 4) -> str:
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return _fmt(z.real, digits)
    sign = "+" if z.imag >= 0 else "−"
    return f"{_fmt(z.real, digits)} {sign} {_fmt(abs(z.imag), digits)}j"


def distinct_poles(poles: np.ndarray, digits: int = 4, rel_tol: float = 1e-4) -> str:
    """Poles grouped with multiplicities: poles closer than ``rel_tol`` (relative, or
    absolute below 1) are one repeated pole. Repeated eigenvalues of a defective matrix
    are computed only to about ε^(1/m) for a Jordan block of size m, so without grouping
    a fourfold pole would print as four slightly different complex numbers."""
    if len(poles) == 0:
        return "—"
    groups: list[list[complex]] = []
    for p in sorted(np.asarray(poles, complex), key=lambda z: (z.real, z.imag)):
        for grp in groups:
            centre = np.mean(grp)
            if abs(p - centre) <= rel_tol * max(1.0, abs(centre)):
                grp.append(p)
                break
        else:
            groups.append([p])
    parts = []
    for grp in groups:
        centre = complex(np.mean(grp))
        scale = rel_tol * max(1.0, abs(centre))
        centre = complex(0.0 if abs(centre.real) < scale else centre.real,
                         0.0 if abs(centre.imag) < scale else centre.imag)  # fmt: skip
        key = _fmt_complex(centre, digits)
        parts.append(key if len(grp) == 1 else f"{key} (×{len(grp)})")
    return ", ".join(parts)


# -- JSON ---------------------------------------------------------------------------
def stability_json(analysis: StabilityAnalysis, extra: dict | None = None) -> dict:
    """The ``stability.json`` dict (the README's shape plus this package's additions)."""
    sc, cs = analysis.scenario, analysis.scenario.control
    stab = analysis.stabilisation
    d = analysis.d_used
    with_d = None
    if d is not None:
        with_d = loop_stable_for_mu(np.linalg.eigvals(d[:, None] * analysis.graph.l_ff),
                                    cs.kp, cs.kv)  # fmt: skip
    out = {
        "stable": analysis.stable,
        "scenario": sc.name,
        "follower_law": cs.follower_law,
        "dt": cs.dt,
        "gains": {"kp": cs.kp, "kv": cs.kv, "kj": cs.kj},
        "loops": [lp.to_json() for lp in analysis.loops],
        "D": None if d is None else d.tolist(),
        "D_source": analysis.d_source,
        "stabilisation": {
            "exists": stab.exists,
            "reason": stab.reason,
            "leading_minors": stab.minors.tolist(),
            "order": stab.order,
            "ordered_leading_minors": None
            if stab.ordered_minors is None
            else stab.ordered_minors.tolist(),
            "eig_l_ff": _pairs(stab.eig_l_ff),
            "eig_d_l_ff": None
            if d is None
            else _pairs(np.linalg.eigvals(d[:, None] * analysis.graph.l_ff)),
            "no_feedforward_loop_stable_with_D": with_d,
            "min_d_scale_for_loop": analysis.d_loop_scale,
            "discrete": None
            if analysis.d_step is None
            else {
                "dt": cs.dt,
                "stable": analysis.d_step.stable,
                "spectral_radius": analysis.d_step.spectral_radius,
                "changed_for_dt": analysis.d_step.changed,
                "how": analysis.d_step.how,
            },
        },
        "sensing": {**sc.sensing.model_dump(), "delay_steps": sc.delay_steps},
        "delayed_jacobi_spectral_radius": analysis.jacobi_radius,
        "closed_form_dt_limits": {
            "exact": exact_law_dt_limit(cs.kp, cs.kv),
            "leader": leader_dt_limit(cs.kj),
        },
        "verdict": verdict(analysis),
    }
    if extra:
        out.update(extra)
    return json_clean(out)


def verdict(analysis: StabilityAnalysis) -> str:
    """One paragraph: stable or not, and which running loop fails."""
    cs = analysis.scenario.control
    running = [lp for lp in analysis.loops if lp.runs_in_scenario]
    bad = [f"{lp.name} ({lp.time})" for lp in running if not lp.stable]
    if cs.follower_law == "no_feedforward" and analysis.d_used is None:
        bad.append("no_feedforward has no stabilising D: " + analysis.stabilisation.reason)
    names = ", ".join(sorted({lp.name for lp in running}))
    for lp in running:
        if lp.stable_at_sensing_delay is False and lp.stable_without_delay:
            bad[bad.index(f"{lp.name} ({lp.time})")] += (
                f" at sensing.delay = {lp.sensing_delay_s:g} s (delay margin "
                f"{_fmt(lp.delay_margin.seconds)} s)"
            )
    if not bad:
        delay = analysis.scenario.sensing.delay
        return (f"Stable: every loop the scenario runs ({names}) is asymptotically stable, "
                f"in continuous time and discretised at dt = {cs.dt:g} s"
                + (f", with neighbour states {delay:g} s old." if delay else "."))  # fmt: skip
    return "Unstable: " + "; ".join(bad) + "."


# -- Markdown ----------------------------------------------------------------------
def _loops_table(analysis: StabilityAnalysis) -> list[str]:
    rows = [
        "| loop | time | runs | stable | poles (one coordinate) | min ζ | ω_n (rad/s) | "
        "settling 2 % (s) | largest stable dt (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for lp in analysis.loops:
        wn = lp.natural_frequency_rad_s[np.isfinite(lp.natural_frequency_rad_s)]
        wn_txt = "—" if wn.size == 0 else (
            _fmt(wn.min()) if np.isclose(wn.min(), wn.max()) else
            f"{_fmt(wn.min())} – {_fmt(wn.max())}"
        )  # fmt: skip
        zeta = lp.damping[np.isfinite(lp.damping)]
        dt_txt = "—"
        if lp.time == "discrete":
            dt_txt = _fmt(lp.max_stable_dt, 5) if lp.max_stable_dt is not None else "none"
            if lp.max_stable_dt is not None and lp.max_stable_dt >= 10.0:
                dt_txt = "≥ 10"
        rows.append(
            f"| {lp.name} | {lp.time}{'' if lp.dt is None else f', dt = {lp.dt:g} s'} | "
            f"{'yes' if lp.runs_in_scenario else ''} | "
            f"{'**yes**' if lp.stable else '**NO**'} | {distinct_poles(lp.poles)} | "
            f"{_fmt(zeta.min(), 3) if zeta.size else '—'} | {wn_txt} | "
            f"{_fmt(lp.settling_time_s, 3)} | {dt_txt} |"
        )
    return rows


def _d_section(analysis: StabilityAnalysis) -> list[str]:
    stab, cs = analysis.stabilisation, analysis.scenario.control
    lines = [
        "## The stabilising D (no-feedforward law, Eqs. 7–9)",
        "",
        "Without neighbour-acceleration feedforward the error obeys "
        "δp̈ = −D L_ff (k_p δp + k_v δṗ). With μ an eigenvalue of D L_ff the poles are the "
        "roots of λ² + k_v μ λ + k_p μ, so D L_ff needs Re μ > 0 and, for complex μ, "
        "k_v² Re(μ)|μ|² > k_p Im(μ)². Fisher–Fuller: a diagonal D with Re eig(D L_ff) > 0 "
        "exists when every leading principal minor of L_ff is nonzero (possibly after "
        "reordering the followers); Ballantine's construction picks d_1, d_2, … in turn, "
        "each with the sign of Δ_k/Δ_{k−1} and small enough to keep the eigenvalues "
        "already placed in the right half-plane.",
        "",
        f"- eigenvalues of L_ff: {distinct_poles(stab.eig_l_ff)}"
        + (
            "  (**some with negative real part**: without D the loop is unstable)"
            if stab.eig_l_ff.real.min() < 0
            else ""
        ),
        f"- leading principal minors of L_ff: {', '.join(_fmt(m) for m in stab.minors)}",
    ]
    if stab.order is not None and stab.order != list(range(len(stab.minors))):
        lines.append(
            f"- reordered followers {stab.order}; minors "
            f"{', '.join(_fmt(m) for m in stab.ordered_minors)}"
        )
    lines.append(f"- result: {stab.reason}")
    if analysis.d_used is not None:
        d = analysis.d_used
        mu = np.linalg.eigvals(d[:, None] * analysis.graph.l_ff)
        ok = loop_stable_for_mu(mu, cs.kp, cs.kv)
        lines += [
            f"- D used ({analysis.d_source}): {', '.join(_fmt(x) for x in d)}",
            f"- eigenvalues of D L_ff: {distinct_poles(mu)}",
            f"- no-feedforward loop with this D at k_p = {cs.kp:g}, k_v = {cs.kv:g}: "
            + ("**stable**" if ok else "**unstable**"),
        ]
        if analysis.d_step is not None:
            step = analysis.d_step
            lines.append(
                f"- discrete loop at dt = {cs.dt:g} s: "
                + ("**stable**" if step.stable else "**unstable**")
                + f" (spectral radius {step.spectral_radius:.6g}): {step.how}."
            )
        scale = analysis.d_loop_scale
        if not ok and scale is not None:
            lines.append(
                f"- the eigenvalues of D L_ff are in the right half-plane but complex: the "
                f"loop needs D scaled by more than {scale:.4g} (e.g. set control.d_gains)."
            )
    else:
        lines.append("- **no D is available**, so the no-feedforward law cannot be used "
                     "with this graph.")  # fmt: skip
    return [*lines, ""]


def _gain_section(analysis: StabilityAnalysis) -> list[str]:
    cs = analysis.scenario.control
    g_norm = float(np.linalg.norm(analysis.graph.target_map, 2))
    rows = [
        "## Leader acceleration → formation error",
        "",
        "The H∞ norm of the channel a_l → δp (the peak over frequency of the largest "
        "singular value; m of formation error per m/s² of leader acceleration, i.e. s²).",
        "",
        "| loop | continuous H∞ (s²) | discrete H∞ (s²) | discrete DC gain (s²) |",
        "| --- | --- | --- | --- |",
    ]
    for name in dict.fromkeys(lp.name for lp in analysis.loops):
        if name == "leader":
            continue
        c, d = analysis.loop(name, "continuous"), analysis.loop(name, "discrete")
        gc, gd = c.leader_accel_to_error or {}, d.leader_accel_to_error or {}
        rows.append(
            f"| {name} | {_fmt(gc.get('hinf')) if c.stable else 'unbounded'} | "
            f"{_fmt(gd.get('hinf')) if d.stable else 'unbounded'} | "
            f"{_fmt(gd.get('dc')) if d.stable else '—'} |"
        )
    rows += [
        "",
        "- **exact**: the feedforward −L_ff⁻¹L_fl a_l is exactly the targets' acceleration "
        "G a_l, so a_l cancels from the error dynamics in continuous time; the simulator "
        "applies it as a velocity jump before ė is evaluated, so it cancels exactly in "
        "discrete time too. Under this law the formation error is *only* the decay of the "
        "initial error (the followers' random start), whatever the leaders do.",
        "- **delayed**: the same cancellation holds as dt → 0 (continuous gain 0). At a "
        "finite step the followers' ė uses this step's leader velocity with last step's "
        "follower velocity, a one-step lag: a constant leader acceleration leaves "
        f"δp = (k_v dt / k_p) G a_l (k_v dt / k_p = {cs.kv * cs.dt / cs.kp:.3g}, "
        f"‖G‖₂ = {g_norm:.3g}), so the gain is O(dt).",
        "- **no feedforward**: nothing cancels −G a_l, and the loop has only the "
        "feedback to resist it: the DC gain is ‖(k_p D L_ff)⁻¹ G‖, large for these gains.",
        "",
        "![gain](leader_gain.png)",
        "",
    ]
    return rows


def _sensing_section(analysis: StabilityAnalysis) -> list[str]:
    sc = analysis.scenario
    rows = [
        "## Sensing: delay margin and noise gain",
        "",
        "**Delay margin**: the largest age of the neighbours' states (a whole number of "
        "steps of dt; a follower's own position and velocity are always current) for which "
        "the discrete loop is stable at every delay up to it, from the exact discrete model "
        "with delay states. **Noise gain**: the stationary RMS formation error per follower "
        "and coordinate per metre of white noise (std per sample) on every robot's measured "
        "position, so the RMS error is about noise gain × sensing.position_noise.",
        "",
        f"Scenario: sensing.delay = {sc.sensing.delay:g} s ({sc.delay_steps} steps), "
        f"sensing.position_noise = {sc.sensing.position_noise:g} m.",
        "",
        "| loop | runs | delay margin (s) | steps | stable at sensing.delay | "
        "noise gain (m/m) | noise H2 (m/m) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for lp in analysis.loops:
        if lp.delay_margin is None:
            continue
        dm = lp.delay_margin
        margin = "none" if dm.seconds is None else ("≥ " if dm.capped else "") + _fmt(dm.seconds)
        at = {True: "yes", False: "**NO**", None: "not checked"}[lp.stable_at_sensing_delay]
        noise = lp.noise
        rows.append(
            f"| {lp.name} | {'yes' if lp.runs_in_scenario else ''} | {margin} | "
            f"{'—' if dm.steps is None else dm.steps} | {at} | "
            f"{_fmt(noise.rms) if noise and noise.rms is not None else '—'} | "
            f"{_fmt(noise.h2) if noise and noise.h2 is not None else '—'} |"
        )
    capped = [lp for lp in analysis.loops if lp.delay_margin and lp.delay_margin.capped]
    if capped:
        rows += ["", f"≥: stable at every delay searched, up to the cap "
                     f"{_fmt(capped[0].delay_margin.cap_steps * capped[0].delay_margin.dt)} s."]  # fmt: skip
    return [*rows, ""]


def _comparison_section(comps: list[RunComparison], notes: list[str]) -> list[str]:
    lines = [
        "## Update rules compared",
        "",
        "Runs: " + ", ".join(f"`{c.label}` ({c.stats['controller']})" for c in comps) + ".",
        "",
        "Each run's measured leader accelerations and initial formation error were "
        "replayed through the discrete error-loop model of the run's follower law. "
        "*Free* = the initial error decaying with zero input; *forced* = the error the "
        "leader accelerations alone excite. Leaders do not listen to followers, so a run's "
        "a_l is a valid input for every law: the forced columns say how strongly each "
        "update rule's leader motion would excite each law.",
        "",
    ]
    if notes:
        lines += ["**Not like for like:** " + "; ".join(notes) + ".", ""]
    keys = [
        ("controller", "controller", None),
        ("follower law", "follower_law", None),
        ("reached goal", "reached_goal", None),
        ("θ range (deg)", None, lambda s: f"{s['theta_min_deg']:.1f} … {s['theta_max_deg']:.1f}"),
        ("max \\|θ̇\\| (deg/s)", "max_theta_rate_deg_s", 4),
        ("RMS θ̇ (deg/s)", "rms_theta_rate_deg_s", 4),
        ("samples with \\|θ̇\\| above θ̇_max", "theta_rate_over_limit_samples", None),
        ("s range", None, lambda s: f"{s['scale_min']:.3f} … {s['scale_max']:.3f}"),
        ("max \\|ṡ\\| (1/s)", "max_scale_rate_1_s", 4),
        ("max ‖a_l‖ (m/s²)", "max_leader_accel_m_s2", 4),
        ("RMS ‖a_l‖ (m/s²)", "rms_leader_accel_m_s2", 4),
        ("mean formation error after settle (m)", "mean_formation_error_m", 4),
        ("max formation error after settle (m)", "max_formation_error_after_settle_m", 4),
        ("model vs observed, max \\|Δ\\| (m)", "model_vs_observed_max_abs_m", 3),
        ("free response, max (m)", "free_response_max_m", 4),
    ]
    head = "| | " + " | ".join(c.label for c in comps) + " |"
    lines += [head, "| --- |" + " --- |" * len(comps)]
    for title, key, how in keys:
        cells = []
        for c in comps:
            s = c.stats
            if callable(how):
                cells.append(how(s))
            elif key not in s:
                cells.append("—")
            elif isinstance(how, int):
                cells.append(_fmt(s[key], how))
            else:
                cells.append(str(s[key]))
        lines.append(f"| {title} | " + " | ".join(cells) + " |")
    for law in LAWS:
        for what, key in (("max", "forced_error_max_m"),
                          ("mean after settle", "forced_error_mean_after_settle_m")):  # fmt: skip
            cells = [_fmt(c.stats.get(key, {}).get(law), 4) for c in comps]
            lines.append(f"| forced error under {law}, {what} (m) | " + " | ".join(cells) + " |")
    lines += ["", *_comparison_reading(comps), "",
              "![comparison](comparison.png)", ""]  # fmt: skip
    return lines


def _comparison_reading(comps: list[RunComparison]) -> list[str]:
    """Sentences drawn from the numbers (no claim without a number behind it)."""
    out = []
    replayed = [c for c in comps if c.error_model is not None]
    if replayed:
        worst = max(c.stats["model_vs_observed_max_abs_m"] or 0.0 for c in replayed)
        out.append(
            f"- The model reproduces every observed formation-error trace to within "
            f"{worst:.2g} m: the discrete models are the simulator's dynamics, not an "
            "approximation of them."
        )
    if len(comps) >= 2:
        a, b = comps[0], comps[1]
        for label, key, unit in (
            ("peak leader acceleration", "max_leader_accel_m_s2", "m/s²"),
            ("peak |θ̇|", "max_theta_rate_deg_s", "deg/s"),
        ):
            va, vb = a.stats[key], b.stats[key]
            out.append(f"- {label}: {a.label} {va:.4g} {unit}, {b.label} {vb:.4g} {unit}.")
        for law in LAWS:
            fa = a.stats.get("forced_error_max_m", {}).get(law)
            fb = b.stats.get("forced_error_max_m", {}).get(law)
            if fa is None or fb is None:
                continue
            if fa == 0.0 and fb == 0.0:
                out.append(
                    f"- Under the {law} law the leader motion excites no formation error at "
                    "all (forced part exactly 0): the two rules differ only in what the "
                    "leaders do, not in formation accuracy; any error is the initial transient."
                )
            else:
                out.append(
                    f"- Under the {law} law the leader accelerations excite at most "
                    f"{fa:.3g} m ({a.label}) vs {fb:.3g} m ({b.label})."
                )
    return out


#: A figure's line in ``stability.md`` (left out when no figures are drawn).
_FIGURE_LINE = re.compile(r"^!\[[^\]]*\]\([^)]*\.png\)$")

#: Stages :func:`write_stability_report` reports without ``runs`` (one more with them).
REPORT_STAGES = 8


@one_blas_thread()
def write_stability_report(
    scenario: Scenario,
    out_dir: Path,
    runs: dict[str, SimResult] | None = None,
    progress: Callable[[str], None] | None = None,
    plots: bool = True,
) -> dict:
    """Analyse ``scenario`` and write ``stability.json``, ``stability.md`` and the PNG
    figures into ``out_dir`` (created if needed), on one BLAS thread
    (:func:`~formation_opt.core.blas.one_blas_thread`).

    Parameters
    ----------
    scenario
        A validated scenario.
    out_dir
        Output folder.
    runs
        Optional simulation runs of this scenario by name (e.g. ``{"heuristic": r1,
        "mpc": r2}``): adds the update-rule comparison.
    progress
        Called with the name of each stage as it starts
        (:data:`REPORT_STAGES` of them, one more with ``runs``).
    plots
        Draw the figures (False: the same analysis and ``stability.json``, no PNG files,
        and ``stability.md`` without its figures).

    Returns
    -------
    dict
        The ``stability.json`` content (strict JSON: no NaN or inf).
    """
    stage = progress or (lambda name: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stage("eigenvalues of the loops")
    analysis = analyse_scenario(scenario)
    cs = scenario.control
    graph = analysis.graph
    follower_laws = analysis.laws
    figures: list[str] = []

    def fig(name: str) -> Path | None:
        """The path to draw figure ``name`` to, or None without plots."""
        if not plots:
            return None
        figures.append(name)
        return out_dir / name

    stage("poles.png")
    if path := fig("poles.png"):
        figs.plot_pole_maps(analysis, path)
    stage("step_responses.png")
    if path := fig("step_responses.png"):
        figs.plot_step_responses(analysis, path)
    kp_axis, kv_axis = default_gain_axes(cs.kp, cs.kv)
    regions = {}
    fractions: dict[str, dict[str, float]] = {}
    for time, step in (("continuous", None), ("discrete", cs.dt)):
        stage(f"gain regions, {time} time")
        regions[time] = {
            name: gain_region(graph, law, kp_axis, kv_axis, step)
            for name, law in follower_laws.items()
        }
        fractions[time] = {n: r.stable_fraction for n, r in regions[time].items()}
        title = ("Follower loops over (k_p, k_v), continuous time" if step is None
                 else f"Follower loops over (k_p, k_v), discrete at dt = {cs.dt:g} s")  # fmt: skip
        if path := fig(f"gain_region_{time}.png"):
            figs.plot_gain_regions(regions[time], (cs.kp, cs.kv), path, title)
    stage("time-step sweep")
    dt_axis = default_dt_axis(cs.dt)
    sweep = dt_sweep(graph, follower_laws, cs.kp, cs.kv, cs.kj, dt_axis)
    limits = {lp.name: lp.max_stable_dt for lp in analysis.loops if lp.time == "discrete"}
    if path := fig("dt_sweep.png"):
        figs.plot_dt_sweep(sweep, dt_axis, cs.dt, limits, path)
    stage("leader_gain.png")
    if path := fig("leader_gain.png"):
        figs.plot_leader_gain(analysis, path)

    comparison = None
    comp_lines: list[str] = []
    if runs:
        stage("update-rule comparison")
        comps, notes = compare_runs(runs)
        if path := fig("comparison.png"):
            plot_comparison(comps, path)
        comparison = {"runs": {c.label: c.stats for c in comps}, "notes": notes}
        comp_lines = _comparison_section(comps, notes)

    extra = {
        "gain_regions": {
            "kp_range": [float(kp_axis[0]), float(kp_axis[-1])],
            "kv_range": [float(kv_axis[0]), float(kv_axis[-1])],
            "stable_fraction": fractions,
        },
        "comparison": comparison,
        "figures": figures,
    }
    stage("stability.json, stability.md")
    data = stability_json(analysis, extra)
    write_json(out_dir / "stability.json", data)
    page = _markdown(analysis, data, comp_lines)
    if not plots:  # no figure lines
        page = "\n".join(x for x in page.splitlines() if not _FIGURE_LINE.match(x)) + "\n"
    atomic_write_text(out_dir / "stability.md", page)
    log.info("stability report for %s written to %s", scenario.name, out_dir)
    return data


def plot_comparison(comps: list[RunComparison], path: Path) -> Path:
    """θ, s, leader acceleration and formation error (observed and model) of each run."""
    fig, axes = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, c in enumerate(comps):
        col = colours[k % len(colours)]
        axes[0].plot(c.t, np.degrees(c.theta), color=col, label=c.label)
        axes[1].plot(c.t, c.scale, color=col, label=c.label)
        axes[2].semilogy(c.t, np.maximum(c.leader_accel_norm, 1e-6), color=col, lw=0.8,
                         label=c.label)  # fmt: skip
        axes[3].semilogy(c.t, np.maximum(c.error_observed, 1e-12), color=col,
                         label=f"{c.label}: observed")  # fmt: skip
        if c.error_model is not None:
            axes[3].semilogy(c.t, np.maximum(c.error_model, 1e-12), "--", color="k", lw=0.8,
                             label="model replay" if k == 0 else None)  # fmt: skip
        for law, style in zip(LAWS, ("-", "--", ":"), strict=True):
            if law in c.error_forced and law != "exact":
                axes[4].plot(c.t, c.error_forced[law], style, color=col,
                             label=f"{c.label}: {law}")  # fmt: skip
    axes[0].set_ylabel("θ (deg)")
    axes[1].set_ylabel("s (–)")
    axes[2].set_ylabel("max ‖a_l‖ (m/s²)")
    top = max((float(c.leader_accel_norm.max()) for c in comps), default=1.0)
    axes[2].set_ylim(max(1e-3, 1e-4 * top), 2 * max(top, 1e-3))
    axes[3].set_ylabel("formation error (m)")
    axes[4].set_ylabel("forced error (m)")
    axes[4].set_xlabel("t (s)")
    axes[4].set_title("error excited by the leader accelerations alone, per law "
                      "(exact: exactly 0, not drawn)", fontsize=9)  # fmt: skip
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("Update rules compared")
    fig.tight_layout()
    return figs.save(fig, path)


def _markdown(analysis: StabilityAnalysis, data: dict, comp_lines: list[str]) -> str:
    sc, cs, graph = analysis.scenario, analysis.scenario.control, analysis.graph
    ex = analysis.loop("follower_exact", "discrete")
    lead = analysis.loop("leader", "discrete")
    cf = data["closed_form_dt_limits"]
    lines = [
        f"# Stability report: scenario `{sc.name}`",
        "",
        f"**{data['verdict']}**",
        "",
        f"{graph.n_robots} robots ({graph.n_leaders} leaders, {graph.n_followers} followers); "
        f"follower law `{cs.follower_law}`; gains k_p = {cs.kp:g} 1/s², k_v = {cs.kv:g} 1/s, "
        f"k_j = {cs.kj:g} 1/s; step dt = {cs.dt:g} s.",
        "",
        "Every model here is built from the scenario (graph, weights, gains, law, dt) and "
        "is for one coordinate: x and y obey identical, decoupled equations, so in the "
        "plane each pole occurs twice. The discrete models are the simulator's update "
        "exactly (leaders explicit Euler, followers semi-implicit Euler, the exact law's "
        "feedforward as a velocity jump, leader acceleration a backward difference); the "
        "test suite checks the one-step map against the simulator's `plant_step`.",
        "",
        "## Loops",
        "",
        "Follower loops: input leader accelerations a_l and an acceleration disturbance "
        "w on each follower, output the formation (tracking) error δp = p_f − G p_l. "
        "Leader loop: input the leader targets, output the leader positions. *runs* marks "
        "the loops this scenario actually runs. Damping and ω_n of discrete poles are "
        "those of s = ln(z)/dt (a pole at z ≈ 0 settles in one step, hence a huge ω_n); "
        "settling is the 2 % time of the step response below. Poles that agree to 1e-4 "
        "are listed once with their multiplicity (the exact values are in the JSON).",
        "",
        *_loops_table(analysis),
        "",
        "- follower_delayed (continuous) is the dt → 0 limit of the delayed law's slow "
        "modes; the delayed law's verdict is its discrete entry. Its fast modes tend to "
        "the eigenvalues of the Jacobi-type recursion −Λ⁻¹(L_ff − Λ) on last step's "
        f"accelerations, spectral radius {analysis.jacobi_radius:.4g}"
        + (" (< 1)." if analysis.jacobi_radius < 1 else " (≥ 1: unstable for small dt)."),
        "",
        "![poles](poles.png)",
        "",
        "![step responses](step_responses.png)",
        "",
        "## Time step",
        "",
        "The largest stable dt is the end of the stable interval that starts at small "
        "steps, from a scan of 1e-4 … 10 s refined by bisection. Closed forms as a check: "
        f"the leader loop's explicit Euler needs k_j dt < 2, dt < {_fmt(cf['leader'], 6)} s "
        f"(scan: {_fmt(lead.max_stable_dt, 6)} s); the exact law's semi-implicit Euler has "
        "characteristic polynomial z² − (2 − dt k_v − dt² k_p) z + (1 − dt k_v), stable iff "
        f"dt k_v < 2 and dt² k_p + 2 dt k_v < 4, dt < {_fmt(cf['exact'], 6)} s "
        f"(scan: {_fmt(ex.max_stable_dt, 6)} s).",
        "",
        "![dt sweep](dt_sweep.png)",
        "",
        *_d_section(analysis),
        "## Gain regions",
        "",
        "Coloured: stable, by the smallest damping ratio of the poles; grey: unstable; "
        "the star is the scenario's (k_p, k_v).",
        "",
        "![gain region continuous](gain_region_continuous.png)",
        "",
        "![gain region discrete](gain_region_discrete.png)",
        "",
        *_gain_section(analysis),
        *_sensing_section(analysis),
    ]
    if comp_lines:
        lines += comp_lines
    else:
        lines += [
            "## Update rules compared",
            "",
            "Not included: no simulation runs were given "
            "(`formation-opt demo` runs both controllers and adds this section).",
            "",
        ]
    lines += [
        "## Reproduce",
        "",
        f"`formation-opt stability {sc.name}` (with the same `--set` overrides); the "
        "numbers are in `stability.json` beside this file.",
        "",
    ]
    return "\n".join(lines)
