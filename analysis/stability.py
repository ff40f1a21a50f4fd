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

Each discrete follower loop also gets its delay margin and noise gain
(:mod:`analysis.imperfect_sensing`) and its verdict at the scenario's ``sensing.delay``: a loop
stable without delay but unstable at that delay is reported unstable. Poles come from
the modal blocks of :mod:`analysis.modes` (one small block per eigenvalue of a
follower-sized matrix), responses from sparse matrices (:mod:`analysis.responses`).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import control
import numpy as np

from analysis.imperfect_sensing import (
    DelayMargin,
    NoiseGain,
    delay_margin,
    noise_gain,
    stable_at_delay,
)
from analysis.models import (
    LoopMatrices,
    check_dt,
    error_loop_matrices,
    follower_law,
    leader_loop_matrices,
)
from analysis.modes import loop_modes, modal_poles, spectral_measure_of_blocks
from analysis.responses import FrequencyResponse, dc_gain
from analysis.responses import step_response as _step_response
from formation_opt.control.dynamics import FollowerLaw
from formation_opt.control.stabilize import (
    STABILITY_TOL,
    DiagonalStabilisation,
    StepChoiceOfD,
    analyse_diagonal_stabilisation,
    d_for_step,
    gain_scaled_d,
    min_d_scale,
)
from formation_opt.core.blas import one_blas_thread
from formation_opt.core.formation import Formation
from formation_opt.scenario.schema import Scenario

log = logging.getLogger(__name__)


#: The dt scan for the largest stable step (s).
DT_SCAN = (1e-4, 10.0, 241)
#: Step responses run for this many time constants of the slowest pole.
STEP_HORIZON = 10.0
#: Continuous step responses are sampled at this many points; discrete ones at every
#: step, at most this many.
STEP_POINTS = (1000, 20000)
#: control.system_norm(p='inf') refines the frequency-grid H∞ estimate up to this size.
MAX_NORM_STATES = 60
#: The H∞ frequency grid: log-spaced points over 1e-4 rad/s … 1e3 rad/s (continuous) or
#: π/dt (discrete), then points between the neighbours of the peak.
HINF_GRID = (200, 40)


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


def pole_statistics(poles: np.ndarray, dt: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies (rad/s) and damping ratios of ``poles``, as :func:`control.damp`
    defines them (a discrete pole z maps to s = ln(z)/dt; ω_n = |s|, ζ = −Re(s)/|s|).

    A discrete pole at z = 0 (settles in one step) gets ω_n = inf and ζ = 1.
    """
    poles = np.asarray(poles, complex)
    with np.errstate(all="ignore"):
        s = poles if dt is None else np.log(poles) / dt
        wn = np.abs(s)
        zeta = -s.real / wn
    zero = np.abs(poles) == 0 if dt is not None else np.zeros(len(poles), bool)
    wn = np.where(zero, np.inf, wn)
    zeta = np.where(zero | (np.isnan(zeta) & (wn == 0)), 1.0, zeta)
    return wn, zeta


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


def step_time_grid(poles: np.ndarray, dt: float | None) -> np.ndarray:
    """Times (s) for a step response of a stable loop: :data:`STEP_HORIZON` time
    constants of its slowest pole; every step in discrete time."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.asarray(poles, complex) if dt is None else np.log(np.asarray(poles, complex)) / dt
    decay = -s.real[np.isfinite(s.real)]
    slowest = float(decay.min()) if decay.size else 1.0
    horizon = STEP_HORIZON / max(slowest, 1e-6)
    if dt is None:
        return np.linspace(0.0, horizon, STEP_POINTS[0])
    return np.arange(min(math.ceil(horizon / dt), STEP_POINTS[1]) + 1) * dt


def step_response(push: control.StateSpace, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step response ``(t (K,), y (n_out, K))`` of a stable single-input system."""
    t = step_time_grid(poles, None if push.dt == 0 else push.dt)
    return t, _step_response(push, t)


def settling_time(push: control.StateSpace, t: np.ndarray, y: np.ndarray) -> float | None:
    """2 % settling time (s) of a step response ``y (n_out, K)`` at times ``t`` of the
    single-input system ``push``, worst output; via :func:`control.step_info`. None if it
    does not settle."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        final = dc_gain(push).reshape(-1)
        info = control.step_info(y[:, None, :], t, yfinal=[[v] for v in final])
    rows = info if isinstance(info, list) else [[info]]
    times = [row[0]["SettlingTime"] for row in rows]
    finite = [t for t in times if t is not None and math.isfinite(t)]
    return max(finite) if finite else None


# -- the dt limit -----------------------------------------------------------------
def stable_dt_intervals(
    measure_at: Callable[[np.ndarray], np.ndarray],
    dt_min: float = DT_SCAN[0],
    dt_max: float = DT_SCAN[1],
    points: int = DT_SCAN[2],
) -> list[list[float]]:
    """Intervals of dt (s) in ``[dt_min, dt_max]`` where the discrete loop is stable.

    ``measure_at`` maps an array of steps to their spectral radii (one batched call per
    scan, and one per bisection round for every boundary at once). A log-spaced scan,
    each boundary refined by bisection to 1e-9 relative. An interval ending at
    ``dt_max`` means stable at least up to the end of the scan.
    """
    grid = np.geomspace(dt_min, dt_max, points)
    ok = np.asarray(measure_at(grid)) < 1.0 - STABILITY_TOL
    cross = np.flatnonzero(ok[1:] != ok[:-1])
    lo, hi = grid[cross].copy(), grid[cross + 1].copy()
    lo_ok = ok[cross]
    for _ in range(60):
        if lo.size == 0 or np.all(hi / lo - 1 < 1e-9):
            break
        mid = np.sqrt(lo * hi)
        mid_ok = np.asarray(measure_at(mid)) < 1.0 - STABILITY_TOL
        same = mid_ok == lo_ok
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    edges = np.where(lo_ok, lo, hi)
    intervals: list[list[float]] = []
    start = grid[0] if ok[0] else None
    for k, edge in zip(cross, edges, strict=True):
        if ok[k + 1]:
            start = edge
        else:
            intervals.append([float(start), float(edge)])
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
def leader_to_error_gain(
    sys: control.StateSpace, n_leaders: int, stable: bool
) -> tuple[dict, tuple[np.ndarray, np.ndarray] | None]:
    """H∞ norm (s², i.e. m of formation error per m/s² of leader acceleration) of the
    ``a_l → δp`` channel, its DC value, and the frequency of the peak; and the curve
    ``(ω (rad/s), σ_max)`` it was read from (None when not computed).

    Exactly 0 when ``a_l`` does not enter the loop; None (unbounded) when unstable.
    """
    sub = control.ss(sys.A, np.asarray(sys.B)[:, :n_leaders], sys.C,
                     np.asarray(sys.D)[:, :n_leaders], sys.dt)  # fmt: skip
    b = np.asarray(sub.B)
    if not np.any(b):
        return {"hinf": 0.0, "dc": 0.0, "peak_frequency_rad_s": None,
                "note": "exactly 0: the leader acceleration does not enter the error dynamics"}, None  # fmt: skip
    dt = None if sys.dt == 0 else sys.dt
    if not stable:
        return {"hinf": None, "dc": None, "peak_frequency_rad_s": None,
                "note": "unbounded: the loop is unstable"}, None  # fmt: skip
    top = 1e3 if dt is None else math.pi / dt
    omega = np.geomspace(1e-4, top, HINF_GRID[0])
    response = FrequencyResponse(sub)
    sig = response.sigma_max(omega)
    k = int(sig.argmax())
    fine = np.geomspace(omega[max(k - 1, 0)], omega[min(k + 1, len(omega) - 1)], HINF_GRID[1])
    sig_fine = response.sigma_max(fine)
    method = "peak of the largest singular value over a frequency grid"
    hinf = float(max(sig.max(), sig_fine.max()))
    if sub.nstates <= MAX_NORM_STATES:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                hinf = max(hinf, float(control.system_norm(sub, p="inf")))
            method = "control.system_norm(p='inf')"
        except (control.ControlArgument, control.ControlSlycot, ValueError) as exc:
            log.debug("system_norm unavailable (%s); using the frequency grid", exc)
    dc = float(np.linalg.svd(dc_gain(sub), compute_uv=False)[0])
    hinf = max(hinf, dc)  # ω = 0 is part of the frequency axis
    order = np.argsort(np.r_[omega, fine])
    curve = (np.r_[omega, fine][order], np.r_[sig, sig_fine][order])
    return {
        "hinf": hinf,
        "dc": dc,
        "peak_frequency_rad_s": 0.0
        if dc >= hinf * (1 - 1e-6)
        else float(fine[int(sig_fine.argmax())]),
        "note": method,
    }, curve


def sigma_max(sys: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    """Largest singular value of the frequency response at each ``omega`` (rad/s)."""
    return FrequencyResponse(sys).sigma_max(omega)


# -- one loop ---------------------------------------------------------------------
@dataclass
class LoopSpec:
    """How to build one loop: its matrices at a step (None: continuous) and, when the
    loop reduces (:mod:`analysis.modes`), its modal blocks and their multiplicities."""

    name: str
    law: str
    matrices_at: Callable[[float | None], LoopMatrices]
    blocks_at: Callable[[float | np.ndarray | None], np.ndarray] | None = None
    count: np.ndarray | None = None

    def poles(self, dt: float | None) -> np.ndarray:
        """Every pole at ``dt`` (with multiplicity)."""
        if self.blocks_at is None:
            a = self.matrices_at(dt).a
            return np.linalg.eigvals(a) if a.size else np.zeros(0, complex)
        return modal_poles(self.blocks_at(dt), self.count)

    def measures(self, dts: np.ndarray) -> np.ndarray:
        """Spectral radius at each step of ``dts`` (s)."""
        dts = np.asarray(dts, float)
        if self.blocks_at is None:
            return np.array([spectral_measure(self.matrices_at(float(h)).a, float(h))
                             for h in dts])  # fmt: skip
        return spectral_measure_of_blocks(self.blocks_at(dts[:, None]), 1.0)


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
    step: tuple[np.ndarray, np.ndarray] | None = None
    leader_gain_curve: tuple[np.ndarray, np.ndarray] | None = None
    delay_margin: DelayMargin | None = None
    noise: NoiseGain | None = None
    sensing_delay_s: float = 0.0
    stable_at_sensing_delay: bool | None = None
    stable_without_delay: bool | None = None
    sensing_note: str = ""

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
        if self.delay_margin is not None:
            out.update(self.delay_margin.to_json())
            out["sensing_delay_s"] = self.sensing_delay_s
            out["stable_without_delay"] = self.stable_without_delay
            out["stable_at_sensing_delay"] = self.stable_at_sensing_delay
        if self.noise is not None:
            out["noise_gain"] = _num(self.noise.rms)
            out["noise_h2"] = _num(self.noise.h2)
            out["noise_gain_note"] = self.noise.note
        if self.leader_accel_to_error is not None:
            out["leader_accel_to_error_gain_s2"] = {
                k: _num(v) if not isinstance(v, str) else v
                for k, v in self.leader_accel_to_error.items()
            }
        note = "; ".join(filter(None, [self.note, self.sensing_note]))
        if note:
            out["note"] = note
        return out


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def analyse_loop(
    spec: LoopSpec,
    dt: float | None,
    runs_in_scenario: bool,
    push_inputs: Callable[[control.StateSpace], list[str]],
    n_leaders: int | None = None,
    scan_dt: bool = True,
    note: str = "",
) -> LoopResult:
    """Analyse the loop ``spec`` in one time domain.

    Parameters
    ----------
    spec
        The loop (name, law, matrices, modal blocks).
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
    m = spec.matrices_at(dt)
    sys = m.to_ss(spec.name)
    poles = spec.poles(dt)
    wn, zeta = pole_statistics(poles, dt)
    if poles.size == 0:
        measure = -math.inf if dt is None else 0.0
    else:
        measure = float(poles.real.max()) if dt is None else float(np.abs(poles).max())
    stable = is_stable_measure(measure, dt)
    settle, step = None, None
    if stable:
        push = uniform_push(sys, push_inputs(sys))
        t, y = step_response(push, poles)
        settle, step = settling_time(push, t, y), (t, y)
    result = LoopResult(
        name=spec.name, law=spec.law, time="continuous" if dt is None else "discrete",
        dt=dt, poles=poles, stable=stable, damping=zeta, natural_frequency_rad_s=wn,
        settling_time_s=settle, spectral_measure=measure,
        runs_in_scenario=runs_in_scenario, system=sys, note=note, step=step,
    )  # fmt: skip
    if dt is not None and scan_dt:
        intervals = stable_dt_intervals(spec.measures)
        result.stable_dt_intervals = intervals
        result.max_stable_dt, result.max_stable_dt_note = max_stable_dt(intervals)
    if n_leaders is not None:
        result.leader_accel_to_error, result.leader_gain_curve = leader_to_error_gain(
            sys, n_leaders, stable
        )
    return result


def add_sensing(
    result: LoopResult,
    graph: Formation,
    law: FollowerLaw,
    kp: float,
    kv: float,
    delay_steps: int,
) -> None:
    """Add the delay margin, the noise gain (at the scenario's delay) and the verdict at
    ``sensing.delay`` to a discrete follower loop's ``result`` (in place): a loop
    unstable at the scenario's delay is reported unstable."""
    h = result.dt
    result.delay_margin = delay_margin(graph, law, kp, kv, h)
    result.sensing_delay_s = delay_steps * h
    result.stable_without_delay = result.stable
    at_delay = result.stable
    if delay_steps > 0 and result.stable:
        at_delay, _ = stable_at_delay(graph, law, kp, kv, h, delay_steps, result.delay_margin)
    result.stable_at_sensing_delay = at_delay
    result.noise = noise_gain(graph, law, kp, kv, h, delay_steps)
    if at_delay is False and result.stable:
        margin = result.delay_margin
        result.stable, result.settling_time_s = False, None
        what = (f"its delay margin {margin.seconds:.4g} s" if margin.seconds is not None
                else "no delay margin")  # fmt: skip
        result.sensing_note = (
            f"unstable at sensing.delay = {result.sensing_delay_s:g} s, beyond {what} (the "
            "poles listed are those without delay)"
        )
    elif at_delay is None:
        result.sensing_note = (
            f"not checked at sensing.delay = {result.sensing_delay_s:g} s (model too large)"
        )


# -- the whole scenario -------------------------------------------------------------
@dataclass
class StabilityAnalysis:
    """Everything :func:`analyse_scenario` computed."""

    scenario: Scenario
    graph: Formation
    loops: list[LoopResult]
    stabilisation: DiagonalStabilisation
    d_used: np.ndarray | None
    d_source: str
    d_loop_scale: float | None
    jacobi_radius: float
    laws: dict[str, FollowerLaw]
    d_step: StepChoiceOfD | None = None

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


def follower_spec(name: str, graph: Formation, law: FollowerLaw, kp: float, kv: float) -> LoopSpec:
    """The :class:`LoopSpec` of a follower error loop (modal when it reduces)."""
    modes = loop_modes(graph, law)
    return LoopSpec(
        name, law.name,
        lambda h: error_loop_matrices(graph, law, kp, kv, h),
        None if modes is None else (lambda h: modes.a(kp, kv, h)),
        None if modes is None else modes.count,
    )  # fmt: skip


def choose_d(
    graph: Formation, stab: DiagonalStabilisation, cs
) -> tuple[np.ndarray | None, str, StepChoiceOfD | None]:
    """The D the simulator uses (``control.d_gains``, else the constructed D scaled for
    the gains and chosen for ``control.dt``: what
    :func:`~formation_opt.control.dynamics.make_follower_law` builds), where it came from, and
    the step choice (None for a given D)."""
    if cs.d_gains is not None:
        return np.asarray(cs.d_gains, float), "control.d_gains", None
    if stab.d is None:
        return None, "none exists", None
    scaled_d = gain_scaled_d(stab.d, graph.l_ff, cs.kp, cs.kv)
    choice = d_for_step(scaled_d, graph.l_ff, cs.kp, cs.kv, cs.dt)
    source = "constructed (Ballantine)"
    if not np.array_equal(scaled_d, stab.d):
        source += ", scaled up for k_p, k_v"
    if choice.changed or not choice.stable:
        source += f"; for dt: {choice.how}"
    return choice.d, source, choice


@one_blas_thread()
def analyse_scenario(
    scenario: Scenario, scan_dt: bool = True, sensing: bool = True
) -> StabilityAnalysis:
    """Build and analyse every loop of ``scenario`` (see the module docstring), on one
    BLAS thread (:func:`~formation_opt.core.blas.one_blas_thread`).

    Never raises for a scenario that loads: negative or zero gains give loops reported
    unstable; a missing stabilising D is reported, not raised.

    Parameters
    ----------
    scenario
        A validated scenario.
    scan_dt
        Also scan dt for each discrete loop's largest stable step.
    sensing
        Also compute each discrete follower loop's delay margin and noise gain, and its
        stability at ``sensing.delay``.
    """
    cs = scenario.control
    dt = check_dt(cs.dt)
    graph = Formation.from_settings(scenario.formation)
    nl, nf = graph.n_leaders, graph.n_followers
    stab = analyse_diagonal_stabilisation(graph.l_ff)
    d_used, d_source, d_step = choose_d(graph, stab, cs)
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
    done: dict[tuple, LoopResult] = {}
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
        spec = follower_spec(name, graph, law, cs.kp, cs.kv)
        key = (law.name, law.gain.tobytes(), law.ff_followers.tobytes(), law.ff_leaders.tobytes())
        for step in (None, dt):
            time = "continuous" if step is None else "discrete"
            if (key, step) in done:  # the same matrices under another name (e.g. D = I)
                result = replace(done[key, step], name=name, runs_in_scenario=name == running,
                                 note=notes[time], system=spec.matrices_at(step).to_ss(name))  # fmt: skip
            else:
                result = analyse_loop(spec, step, name == running, _w_inputs, n_leaders=nl,
                                      scan_dt=scan_dt, note=notes[time])  # fmt: skip
                if step is not None and sensing:
                    add_sensing(result, graph, law, cs.kp, cs.kv, scenario.delay_steps)
                done[key, step] = result
            loops.append(result)
    leader = LoopSpec("leader", "leader_tracking", lambda h: leader_loop_matrices(nl, cs.kj, h))
    for step in (None, dt):
        loops.append(analyse_loop(leader, step, True, _all_inputs, scan_dt=scan_dt))
    log.debug("analysed %d loops for %s (%d followers)", len(loops), scenario.name, nf)
    return StabilityAnalysis(scenario, graph, loops, stab, d_used, d_source, d_scale, jacobi,
                             laws, d_step)  # fmt: skip
