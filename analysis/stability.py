"""Stability of a scenario's closed loops: poles, damping, natural frequencies, settling
times, the largest stable time step, the stabilising D and the gain from leader
acceleration to formation error.

The loops (all from :mod:`analysis.models`, each continuous and discretised at the
scenario's ``control.dt``):

- ``follower_exact``, ``follower_delayed``: the two feedforward laws;
- ``follower_no_feedforward_without_D`` (D = I) and ``follower_no_feedforward_with_D``
  (``control.d_gains`` if given, else the constructed D, i.e. what the simulator uses);
- ``leader``: the leader tracking loop.

The loops the scenario *runs* are its ``follower_law`` (for ``no_feedforward``: the
with-D loop) and the leader loop, in discrete time at ``control.dt`` (and continuous, as
the model the discretisation approximates). The top-level verdict is false if any of
them is unstable.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import control
import numpy as np

from analysis.models import (
    LoopMatrices,
    check_dt,
    error_loop_matrices,
    follower_law,
    leader_loop_matrices,
)
from formation_opt.dynamics import FollowerLaw
from formation_opt.formation import FormationGraph
from formation_opt.scenario import Scenario
from formation_opt.stabilize import (
    DiagonalStabilisation,
    analyse_diagonal_stabilisation,
    gain_scaled_d,
    min_d_scale,
)

log = logging.getLogger(__name__)

#: Continuous loop: stable when every pole has Re < −STABILITY_TOL (1/s); discrete: when
#: every |z| < 1 − STABILITY_TOL.
STABILITY_TOL = 1e-9
#: The dt scan for the largest stable step (s).
DT_SCAN = (1e-4, 10.0, 241)


# -- pole statistics --------------------------------------------------------------
def spectral_measure(a: np.ndarray, dt: float | None) -> float:
    """Max real part of eig(A) (continuous, 1/s) or spectral radius (discrete)."""
    ev = np.linalg.eigvals(a) if a.size else np.zeros(0)
    if ev.size == 0:
        return -math.inf if dt is None else 0.0
    return float(ev.real.max()) if dt is None else float(np.abs(ev).max())


def is_stable_measure(measure: float, dt: float | None) -> bool:
    """Asymptotic stability from :func:`spectral_measure` (marginal counts as unstable)."""
    if not math.isfinite(measure):
        return measure < 0
    return measure < -STABILITY_TOL if dt is None else measure < 1.0 - STABILITY_TOL


def pole_statistics(sys: control.StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poles, natural frequencies (rad/s) and damping ratios via :func:`control.damp`.

    A discrete pole at z = 0 (settles in one step) gets ω_n = inf and ζ = 1.
    """
    if sys.nstates == 0:
        return np.zeros(0, complex), np.zeros(0), np.zeros(0)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        wn, zeta, poles = control.damp(sys, doprint=False)
    zeta = np.where(np.isnan(zeta) & (np.abs(poles) == 0), 1.0, zeta)
    return np.asarray(poles, complex), np.asarray(wn, float), np.asarray(zeta, float)


def uniform_push(sys: control.StateSpace, inputs: list[str]) -> control.StateSpace:
    """``sys`` driven by one input equal to the sum of ``inputs``: e.g. every follower
    pushed by the same acceleration disturbance, or every leader target stepped by 1 m."""
    idx = [sys.input_labels.index(name) for name in inputs]
    b = np.asarray(sys.B)[:, idx].sum(axis=1, keepdims=True)
    d = np.asarray(sys.D)[:, idx].sum(axis=1, keepdims=True)
    return control.ss(
        sys.A, b, sys.C, d, sys.dt, inputs=["push"], outputs=sys.output_labels,
        states=sys.state_labels, name=f"{sys.name}_push",
    )  # fmt: skip


def settling_time(push: control.StateSpace) -> float | None:
    """2 % settling time (s) of the step response of a stable single-input system,
    worst output; via :func:`control.step_info`. None if it does not settle."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        info = control.step_info(push)
    rows = info if isinstance(info, list) else [[info]]
    times = [row[0]["SettlingTime"] for row in rows]
    finite = [t for t in times if t is not None and math.isfinite(t)]
    return max(finite) if finite else None


# -- the dt limit -----------------------------------------------------------------
def stable_dt_intervals(
    measure_at: Callable[[float], float],
    dt_min: float = DT_SCAN[0],
    dt_max: float = DT_SCAN[1],
    points: int = DT_SCAN[2],
) -> list[list[float]]:
    """Intervals of dt (s) in ``[dt_min, dt_max]`` where the discrete loop is stable.

    A log-spaced scan, each boundary refined by bisection to 1e-9 relative. An interval
    ending at ``dt_max`` means stable at least up to the end of the scan.
    """
    grid = np.geomspace(dt_min, dt_max, points)
    ok = np.array([is_stable_measure(measure_at(float(h)), h) for h in grid])

    def edge(lo: float, hi: float, lo_ok: bool) -> float:
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            if is_stable_measure(measure_at(mid), mid) == lo_ok:
                lo = mid
            else:
                hi = mid
            if hi / lo - 1 < 1e-9:
                break
        return lo if lo_ok else hi

    intervals: list[list[float]] = []
    start = grid[0] if ok[0] else None
    for k in range(1, len(grid)):
        if ok[k] and not ok[k - 1]:
            start = edge(grid[k - 1], grid[k], False)
        elif ok[k - 1] and not ok[k]:
            intervals.append([float(start), edge(grid[k - 1], grid[k], True)])
            start = None
    if start is not None:
        intervals.append([float(start), float(grid[-1])])
    return intervals


def max_stable_dt(intervals: list[list[float]]) -> tuple[float | None, str]:
    """The largest dt (s) such that the loop is stable for every step in (0, dt], and a
    sentence saying what it means."""
    lo, hi, _ = DT_SCAN
    if not intervals or intervals[0][0] > lo:
        return None, "unstable for the smallest step scanned (1e-4 s): no stable dt"
    end = intervals[0][1]
    note = f"stable for every dt up to {end:.6g} s"
    if end >= hi:
        note = f"stable for every dt scanned (up to {hi:g} s)"
    if len(intervals) > 1:
        later = ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in intervals[1:])
        note += f"; stable again in {later} s"
    return end, note


# -- gain from leader acceleration to formation error -------------------------------
def leader_to_error_gain(sys: control.StateSpace, n_leaders: int) -> dict:
    """H∞ norm (s², i.e. m of formation error per m/s² of leader acceleration) of the
    ``a_l → δp`` channel, its DC value, and the frequency of the peak.

    Exactly 0 when ``a_l`` does not enter the loop; None (unbounded) when unstable.
    """
    sub = control.ss(sys.A, np.asarray(sys.B)[:, :n_leaders], sys.C,
                     np.asarray(sys.D)[:, :n_leaders], sys.dt)  # fmt: skip
    b = np.asarray(sub.B)
    if not np.any(b):
        return {"hinf": 0.0, "dc": 0.0, "peak_frequency_rad_s": None,
                "note": "exactly 0: the leader acceleration does not enter the error dynamics"}  # fmt: skip
    dt = None if sys.dt == 0 else sys.dt
    if not is_stable_measure(spectral_measure(np.asarray(sys.A), dt), dt):
        return {"hinf": None, "dc": None, "peak_frequency_rad_s": None,
                "note": "unbounded: the loop is unstable"}  # fmt: skip
    top = 1e3 if dt is None else math.pi / dt
    omega = np.geomspace(1e-4, top, 600)
    sig = sigma_max(sub, omega)
    k = int(sig.argmax())
    fine = np.geomspace(omega[max(k - 1, 0)], omega[min(k + 1, len(omega) - 1)], 200)
    sig_fine = sigma_max(sub, fine)
    method = "peak of the largest singular value over a frequency grid"
    hinf = float(max(sig.max(), sig_fine.max()))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            hinf = max(hinf, float(control.system_norm(sub, p="inf")))
        method = "control.system_norm(p='inf')"
    except (control.ControlArgument, control.ControlSlycot, ValueError) as exc:
        log.debug("system_norm unavailable (%s); using the frequency grid", exc)
    dc = float(np.linalg.svd(np.asarray(control.dcgain(sub)).reshape(sub.noutputs, -1),
                             compute_uv=False)[0])  # fmt: skip
    return {
        "hinf": hinf,
        "dc": dc,
        "peak_frequency_rad_s": 0.0
        if dc >= hinf * (1 - 1e-6)
        else float(fine[int(sig_fine.argmax())]),
        "note": method,
    }


def sigma_max(sys: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    """Largest singular value of the frequency response at each ``omega`` (rad/s)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = control.frequency_response(sys, omega)
    mag = np.asarray(resp.complex).reshape(sys.noutputs, sys.ninputs, len(omega))
    return np.array([np.linalg.svd(mag[:, :, k], compute_uv=False)[0] for k in range(len(omega))])


# -- one loop ---------------------------------------------------------------------
@dataclass
class LoopResult:
    """Analysis of one closed loop in one time domain (the keys of a ``stability.json`` loop entry)."""

    name: str
    law: str
    time: str
    dt: float | None
    poles: np.ndarray
    stable: bool
    damping: np.ndarray
    natural_frequency_rad_s: np.ndarray
    settling_time_s: float | None
    spectral_measure: float
    runs_in_scenario: bool
    system: control.StateSpace
    max_stable_dt: float | None = None
    max_stable_dt_note: str = ""
    stable_dt_intervals: list[list[float]] = field(default_factory=list)
    leader_accel_to_error: dict | None = None
    note: str = ""

    def to_json(self) -> dict:
        """The ``stability.json`` loop entry (strict JSON: non-finite numbers become null)."""
        out = {
            "name": self.name,
            "law": self.law,
            "time": self.time,
            "dt": self.dt,
            "poles": [[_num(p.real), _num(p.imag)] for p in self.poles],
            "stable": self.stable,
            "damping": [_num(z) for z in self.damping],
            "settling_time_s": _num(self.settling_time_s),
            "natural_frequency_rad_s": [_num(w) for w in self.natural_frequency_rad_s],
            ("max_real_part_1_s" if self.time == "continuous" else "spectral_radius"): _num(
                self.spectral_measure
            ),
            "runs_in_scenario": self.runs_in_scenario,
            "states": list(self.system.state_labels),
            "inputs": list(self.system.input_labels),
            "outputs": list(self.system.output_labels),
        }
        if self.time == "discrete":
            out["max_stable_dt"] = _num(self.max_stable_dt)
            out["max_stable_dt_note"] = self.max_stable_dt_note
            out["stable_dt_intervals"] = [[_num(a), _num(b)] for a, b in self.stable_dt_intervals]
        if self.leader_accel_to_error is not None:
            out["leader_accel_to_error_gain_s2"] = {
                k: _num(v) if not isinstance(v, str) else v
                for k, v in self.leader_accel_to_error.items()
            }
        if self.note:
            out["note"] = self.note
        return out


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def analyse_loop(
    name: str,
    law: str,
    matrices_at: Callable[[float | None], LoopMatrices],
    dt: float | None,
    runs_in_scenario: bool,
    push_inputs: Callable[[control.StateSpace], list[str]],
    n_leaders: int | None = None,
    scan_dt: bool = True,
    note: str = "",
) -> LoopResult:
    """Analyse the loop given by ``matrices_at(dt)`` in one time domain.

    Parameters
    ----------
    name, law
        Labels of the loop.
    matrices_at
        Builds the loop's matrices for a step dt (s), or continuous for None.
    dt
        None: continuous; else the step (s).
    runs_in_scenario
        Whether this loop is one the scenario runs.
    push_inputs
        Which inputs the step response pushes together.
    n_leaders
        If given, the first ``n_leaders`` inputs are leader accelerations and the gain to
        the outputs is reported.
    scan_dt
        Scan dt for the largest stable step (discrete only).
    note
        Free text carried into the report.
    """
    m = matrices_at(dt)
    sys = m.to_ss(name)
    poles, wn, zeta = pole_statistics(sys)
    measure = spectral_measure(m.a, dt)
    stable = is_stable_measure(measure, dt)
    settle = settling_time(uniform_push(sys, push_inputs(sys))) if stable else None
    result = LoopResult(
        name=name, law=law, time="continuous" if dt is None else "discrete", dt=dt,
        poles=poles, stable=stable, damping=zeta, natural_frequency_rad_s=wn,
        settling_time_s=settle, spectral_measure=measure,
        runs_in_scenario=runs_in_scenario, system=sys, note=note,
    )  # fmt: skip
    if dt is not None and scan_dt:
        intervals = stable_dt_intervals(lambda h: spectral_measure(matrices_at(h).a, h))
        result.stable_dt_intervals = intervals
        result.max_stable_dt, result.max_stable_dt_note = max_stable_dt(intervals)
    if n_leaders is not None:
        result.leader_accel_to_error = leader_to_error_gain(sys, n_leaders)
    return result


# -- the whole scenario -------------------------------------------------------------
@dataclass
class StabilityAnalysis:
    """Everything :func:`analyse_scenario` computed."""

    scenario: Scenario
    graph: FormationGraph
    loops: list[LoopResult]
    stabilisation: DiagonalStabilisation
    d_used: np.ndarray | None
    d_source: str
    d_loop_scale: float | None
    jacobi_radius: float
    laws: dict[str, FollowerLaw]

    @property
    def stable(self) -> bool:
        """False if any loop the scenario runs is unstable (or cannot be built)."""
        running = [lp for lp in self.loops if lp.runs_in_scenario]
        return bool(running) and all(lp.stable for lp in running) and self._runnable

    @property
    def _runnable(self) -> bool:
        law = self.scenario.control.follower_law
        return law != "no_feedforward" or self.d_used is not None

    def loop(self, name: str, time: str) -> LoopResult:
        """The loop called ``name`` in ``time`` ("continuous" or "discrete")."""
        for lp in self.loops:
            if lp.name == name and lp.time == time:
                return lp
        raise KeyError(f"no loop {name!r} in {time} time")


def _w_inputs(sys: control.StateSpace) -> list[str]:
    return [s for s in sys.input_labels if s.startswith("w[")]


def _all_inputs(sys: control.StateSpace) -> list[str]:
    return list(sys.input_labels)


def analyse_scenario(scenario: Scenario, scan_dt: bool = True) -> StabilityAnalysis:
    """Build and analyse every loop of ``scenario`` (see the module docstring).

    Never raises for a scenario that loads: negative or zero gains give loops reported
    unstable; a missing stabilising D is reported, not raised.

    Parameters
    ----------
    scenario
        A validated scenario.
    scan_dt
        Also scan dt for each discrete loop's largest stable step (slower).
    """
    cs = scenario.control
    dt = check_dt(cs.dt)
    graph = FormationGraph.from_settings(scenario.formation)
    nl, nf = graph.n_leaders, graph.n_followers
    stab = analyse_diagonal_stabilisation(graph.l_ff)
    if cs.d_gains is not None:
        d_used, d_source = np.asarray(cs.d_gains, float), "control.d_gains"
    elif stab.d is not None:
        d_used = gain_scaled_d(stab.d, graph.l_ff, cs.kp, cs.kv)
        scaled = not np.array_equal(d_used, stab.d)
        d_source = "constructed (Ballantine)" + (", scaled up for k_p, k_v" if scaled else "")
    else:
        d_used, d_source = None, "none exists"
    laws: dict[str, FollowerLaw] = {
        "follower_exact": follower_law(graph, "exact"),
        "follower_delayed": follower_law(graph, "delayed"),
        "follower_no_feedforward_without_D": follower_law(graph, "no_feedforward_without_D"),
    }
    if d_used is not None:
        laws["follower_no_feedforward_with_D"] = follower_law(graph, "no_feedforward", d_used)
    lam = np.diag(np.diag(graph.l_ff))
    jacobi = float(np.abs(np.linalg.eigvals(np.linalg.solve(lam, graph.l_ff - lam))).max())
    d_scale = None
    if d_used is not None:
        d_scale = min_d_scale(np.linalg.eigvals(d_used[:, None] * graph.l_ff), cs.kp, cs.kv)

    running = {
        "exact": "follower_exact",
        "delayed": "follower_delayed",
        "no_feedforward": "follower_no_feedforward_with_D",
    }[cs.follower_law]
    loops: list[LoopResult] = []
    for name, law in laws.items():
        notes = {
            "continuous": (
                "the delayed law is inherently discrete-time; this is its dt → 0 limit "
                "(the slow modes, equal to the exact law's). Its fast modes tend to "
                f"eig(−Λ⁻¹(L_ff − Λ)), spectral radius {jacobi:.4g}: "
                + ("inside" if jacobi < 1 else "NOT inside")
                + " the unit circle, so see the discrete entry."
            )
            if name == "follower_delayed"
            else "",
            "discrete": "",
        }
        if name == "follower_no_feedforward_without_D":
            notes["continuous"] = notes["discrete"] = "D = I (no stabilising diagonal)"
        if name == "follower_no_feedforward_with_D":
            notes["continuous"] = notes["discrete"] = (
                f"D = {np.round(d_used, 6).tolist()} ({d_source})"
            )
        for step in (None, dt):
            loops.append(
                analyse_loop(
                    name, law.name,
                    lambda h, law=law: error_loop_matrices(graph, law, cs.kp, cs.kv, h),
                    step, name == running, _w_inputs, n_leaders=nl, scan_dt=scan_dt,
                    note=notes["continuous" if step is None else "discrete"],
                )
            )  # fmt: skip
    for step in (None, dt):
        loops.append(
            analyse_loop(
                "leader", "leader_tracking",
                lambda h: leader_loop_matrices(nl, cs.kj, h),
                step, True, _all_inputs, scan_dt=scan_dt,
            )
        )  # fmt: skip
    log.debug("analysed %d loops for %s (%d followers)", len(loops), scenario.name, nf)
    return StabilityAnalysis(scenario, graph, loops, stab, d_used, d_source, d_scale, jacobi, laws)
