"""The follower loops under imperfect sensing: the delay margin and the noise gain.

Both use the discrete loop with delayed neighbour states and noisy positions of
:func:`analysis.models.delay_loop_matrices` (its module docstring says exactly which
signals are delayed: a follower's own position and velocity are current, every
neighbour's position, velocity and acceleration and the leaders' accelerations are m
steps old).

Delay margin
------------
The largest delay ``m·dt`` such that the loop is stable for every delay of 0, 1, …, m
steps. Found by doubling m (1, 2, 4, …) until the loop is unstable or the cap
(:data:`DELAY_CAP_S`, at most :data:`DELAY_CAP_STEPS` steps) is reached, then bisecting
between the last stable and the first unstable m: exact when, as in every loop we have
seen, a delay that destabilises the loop also destabilises it for every longer delay
(the scenario's own ``sensing.delay`` is always checked directly, not inferred). The
loop is stable at m when every pole of the model has ``|z| < 1 − STABILITY_TOL``: from
the modal blocks of :func:`analysis.modes.delay_modes` when they exist (size ``2 + 2m``
or ``3 + 3m`` each), else from the full model when it has at most
:data:`MAX_DELAY_STATES` states. When the delayed neighbour terms vanish in every block
(``DelayModes.delay_free``, e.g. the exact law on a graph whose followers form no
cycle: the delayed terms only feed forward down the chain) the loop is stable at every
delay iff it is without one.

Noise gain
----------
White Gaussian noise of standard deviation σ (m) on every measured position — one
sample per robot and step, leaders included — drives the formation error to a
stationary spread. ``noise_gain`` is its RMS over the followers per coordinate, per
unit σ: ``sqrt(trace(C P Cᵀ) / N_f)`` with ``P = A P Aᵀ + B Bᵀ`` (discrete Lyapunov
equation, python-control ``dlyap``), dimensionless (m of RMS formation error per m of
noise). ``noise_h2`` is the H2 norm of the whole noise → δp channel,
``sqrt(trace(C P Cᵀ))``. Multiply by σ: RMS error per follower and coordinate is
``noise_gain · σ``; the mean of ``‖δp_i‖`` (the run's formation-error metric) is then
about ``noise_gain · σ · sqrt(π/2)``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from analysis.models import check_dt, delay_loop_matrices, delay_step_matrices
from analysis.modes import DelayModes, delay_modes
from formation_opt.control.dynamics import FollowerLaw
from formation_opt.control.stabilize import STABILITY_TOL
from formation_opt.core.formation import Formation

#: The delay margin is searched up to this delay (s) ...
DELAY_CAP_S = 2.0
#: ... and at most this many steps.
DELAY_CAP_STEPS = 128
#: A full (not modally reduced) delayed model is built only up to this many states.
MAX_DELAY_STATES = 2500
#: The noise gain is computed only for models with at most this many states.
MAX_NOISE_STATES = 2500


def cap_steps(dt: float) -> int:
    """The delay-margin search's cap for step ``dt`` (s), in steps (at least 1)."""
    return max(1, min(DELAY_CAP_STEPS, math.floor(DELAY_CAP_S / dt + 1e-9)))


def delayed_radius(
    graph: Formation,
    law: FollowerLaw,
    kp: float,
    kv: float,
    dt: float,
    steps: int,
    modes: DelayModes | bool | None = None,
    max_states: int = MAX_DELAY_STATES,
) -> float | None:
    """Spectral radius of the discrete follower loop with neighbour states ``steps``
    steps old, or None when the model (a modal block, or the full model) would have more
    than ``max_states`` states. ``modes``: the loop's
    :func:`~analysis.modes.delay_modes` if known (False: none)."""
    if modes is None:
        modes = delay_modes(graph, law) or False
    if modes is not False:
        if modes.delay_free:  # the delay lines only add poles at z = 0
            steps = 0
        if modes.block_size(steps) > max_states:
            return None
        return float(np.abs(np.linalg.eigvals(modes.a(kp, kv, dt, steps))).max())
    nf = graph.n_followers
    lam = np.diag(np.diag(graph.l_ff))
    per_step = 2 + (1 if np.any(law.ff_followers != 0) else 0)
    if nf * per_step * (steps + 1) > max_states:
        return None
    a, _ = delay_step_matrices(law.gain @ lam, law.gain @ (graph.l_ff - lam), law.ff_followers,
                               np.zeros((nf, 0)), kp, kv, dt, steps, law.impulse)  # fmt: skip
    return float(np.abs(np.linalg.eigvals(a)).max())


def is_stable_radius(radius: float | None) -> bool | None:
    """Stable (True), unstable (False) or not computed (None) from a spectral radius."""
    return None if radius is None else bool(radius < 1.0 - STABILITY_TOL)


@dataclass(frozen=True)
class DelayMargin:
    """What :func:`delay_margin` found.

    Attributes
    ----------
    steps, seconds
        The largest delay (steps, s) with the loop stable for every delay up to it; None
        when the loop is unstable without delay.
    capped
        True: stable up to the search's cap (the true margin is at least this).
    cap_steps, dt
        The cap (steps) and the step (s).
    radius_at_margin, radius_beyond
        Spectral radius at ``steps`` and at ``steps + 1`` (None when not computed).
    note
        One sentence a person reads.
    """

    steps: int | None
    seconds: float | None
    capped: bool
    cap_steps: int
    dt: float
    radius_at_margin: float | None
    radius_beyond: float | None
    note: str

    def to_json(self) -> dict:
        """The report's entry (units in the keys)."""
        return {
            "delay_margin_s": self.seconds,
            "delay_margin_steps": self.steps,
            "delay_margin_capped": self.capped,
            "delay_margin_cap_s": self.cap_steps * self.dt,
            "delay_margin_note": self.note,
        }


def delay_margin(
    graph: Formation,
    law: FollowerLaw,
    kp: float,
    kv: float,
    dt: float,
    cap: int | None = None,
) -> DelayMargin:
    """The delay margin of the discrete follower loop (module docstring).

    Parameters
    ----------
    graph, law
        The formation graph and the follower law.
    kp, kv
        Gains k_p (1/s²), k_v (1/s).
    dt
        Step (s).
    cap
        Largest delay searched (steps); default :func:`cap_steps`.
    """
    h = check_dt(dt)
    cap = cap_steps(h) if cap is None else int(cap)
    radius: dict[int, float | None] = {}
    modes = delay_modes(graph, law) or False

    def stable(m: int) -> bool | None:
        if m not in radius:
            radius[m] = delayed_radius(graph, law, kp, kv, h, m, modes)
        return is_stable_radius(radius[m])

    if not stable(0):
        return DelayMargin(None, None, False, cap, h, radius[0], None,
                           "unstable without delay: no delay margin")  # fmt: skip
    if modes and modes.delay_free:
        return DelayMargin(cap, cap * h, True, cap, h, radius[0], radius[0],
                           "stable at every delay: the delayed neighbour terms only feed "
                           "forward along the followers' graph (their modal part vanishes), "
                           "so the poles are those without delay and z = 0")  # fmt: skip
    lo, hi = 0, None
    m = 1
    while hi is None:
        m = min(m, cap)
        ok = stable(m)
        if ok is None:  # the model grew too large: report what was checked
            return DelayMargin(lo, lo * h, True, lo, h, radius[lo], None,
                               f"stable for every delay up to {lo * h:.4g} s ({lo} steps); "
                               "longer delays were not checked (model too large)")  # fmt: skip
        if ok:
            lo = m
            if m == cap:
                break
            m *= 2
        else:
            hi = m
    if hi is None:
        return DelayMargin(cap, cap * h, True, cap, h, radius[cap], None,
                           f"stable for every delay up to the search's cap {cap * h:.4g} s "
                           f"({cap} steps); the margin is at least this")  # fmt: skip
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if stable(mid):
            lo = mid
        else:
            hi = mid
    stable(lo + 1)
    return DelayMargin(
        lo, lo * h, False, cap, h, radius[lo], radius[lo + 1],
        f"stable with neighbour states up to {_steps(lo)} ({lo * h:.4g} s) old, unstable "
        f"at {_steps(lo + 1)} (spectral radius {radius[lo + 1]:.6g})",
    )  # fmt: skip


def _steps(m: int) -> str:
    return f"{m} step" + ("" if m == 1 else "s")


def stable_at_delay(
    graph: Formation,
    law: FollowerLaw,
    kp: float,
    kv: float,
    dt: float,
    steps: int,
    margin: DelayMargin,
    max_states: int = MAX_DELAY_STATES,
) -> tuple[bool | None, str]:
    """Whether the loop is stable with neighbour states ``steps`` steps old, and how that
    was decided: from the model's poles when it has at most ``max_states`` states; else
    unstable when ``steps`` is beyond a (not capped) ``margin``; else None (unknown)."""
    radius = delayed_radius(graph, law, kp, kv, dt, steps, max_states=max_states)
    if radius is not None:
        return bool(is_stable_radius(radius)), f"spectral radius {radius:.6g}"
    if margin.steps is not None and not margin.capped and steps > margin.steps:
        return False, "beyond the delay margin (the model at this delay is too large to check)"
    return None, "not checked: the model at this delay is too large"


@dataclass(frozen=True)
class NoiseGain:
    """What :func:`noise_gain` found: ``rms`` (m per m: RMS formation error per follower
    and coordinate per unit noise std), ``h2`` (m per m: H2 norm of the noise → δp
    channel), and a note; both None when unstable or not computed."""

    rms: float | None
    h2: float | None
    note: str


def noise_gain(
    graph: Formation,
    law: FollowerLaw,
    kp: float,
    kv: float,
    dt: float,
    steps: int = 0,
) -> NoiseGain:
    """The gain from position-measurement noise to formation error (module docstring),
    at a neighbour-state delay of ``steps`` steps.

    Parameters
    ----------
    graph, law
        The formation graph and the follower law.
    kp, kv
        Gains k_p (1/s²), k_v (1/s).
    dt
        Step (s).
    steps
        Neighbour-state delay (steps).
    """
    import control  # import cost paid by the report only

    nf, nl = graph.n_followers, graph.n_leaders
    size = nf * (2 + 2 * steps) + (nf * (steps + 1) if np.any(law.ff_followers) else 0)
    size += nl * steps
    if size > MAX_NOISE_STATES:
        return NoiseGain(None, None, f"not computed: the model would have {size} states")
    model = delay_loop_matrices(graph, law, kp, kv, dt, steps)
    if not is_stable_radius(delayed_radius(graph, law, kp, kv, dt, steps)):
        return NoiseGain(None, None, "unbounded: the loop is unstable")
    split = _kronecker_split(model.a, model.b, nf)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if split is not None:  # A = A_s ⊗ I, B = b ⊗ F: P = P_s ⊗ F Fᵀ
            a_s, b_s, f = split
            total = float(np.asarray(control.dlyap(a_s, np.outer(b_s, b_s)))[0, 0]) * float(
                np.sum(f * f)
            )
        else:
            p = np.asarray(control.dlyap(model.a, model.b @ model.b.T))
            total = float(np.trace(model.c @ p @ model.c.T))
    if not math.isfinite(total) or total < 0:
        return NoiseGain(None, None, "not computed: the Lyapunov solution is not valid")
    return NoiseGain(
        math.sqrt(total / nf), math.sqrt(total),
        "stationary RMS formation error per follower and coordinate per unit std of "
        "white position noise on every robot (dimensionless, m per m)",
    )  # fmt: skip


def _kronecker_split(
    a: np.ndarray, b: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(A_s, b, F)`` with ``A = A_s ⊗ I_n`` and ``B = b ⊗ F`` (to 1e-12 relative), or
    None. Then every follower's loop is the same small one driven by its own row of F
    (e.g. the exact law without delay), and the Lyapunov equation splits into
    ``P = P_s ⊗ F Fᵀ`` with ``P_s = A_s P_s A_sᵀ + b bᵀ`` of the small size."""
    s = a.shape[0] // n
    if s * n != a.shape[0] or s > 4:
        return None
    a_s = a[::n, ::n]
    scale = max(1.0, float(np.abs(a).max()))
    if np.abs(a - np.kron(a_s, np.eye(n))).max() > 1e-12 * scale:
        return None
    blocks = b.reshape(s, n, -1)
    ref = int(np.argmax([np.sum(x * x) for x in blocks]))
    f = blocks[ref]
    norm = float(np.sum(f * f))
    if norm == 0:
        return None
    b_s = np.array([float(np.sum(x * f)) / norm for x in blocks])
    if np.abs(blocks - b_s[:, None, None] * f).max() > 1e-12 * max(1.0, float(np.abs(b).max())):
        return None
    return a_s, b_s, f
