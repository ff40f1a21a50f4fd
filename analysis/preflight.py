"""Before a run: the loops it will run, each checked in one pass, and a one-line warning
for every one that is unstable (or undamped, or unstable at ``sensing.delay``).

Checked, in discrete time at ``control.dt`` and with exactly the law the simulator builds
(:func:`formation_opt.scenario.build.follower_law_of`, the dt-aware D included): the leader
loop (its closed-form step limit), the follower loop of ``control.follower_law`` from its
modal blocks (:mod:`analysis.modes`), and — when ``sensing.delay`` > 0 — the same loop
with neighbour states that old (:mod:`analysis.imperfect_sensing`). Costs a few milliseconds for
the paper scenario; imports nothing heavy (no python-control).
"""

from __future__ import annotations

from analysis.imperfect_sensing import cap_steps, delay_margin, stable_at_delay
from analysis.modes import follower_loop_radius
from formation_opt.control.dynamics import step_warnings
from formation_opt.control.stabilize import STABILITY_TOL, d_for_step, gain_scaled_d, stabilising_d
from formation_opt.core.errors import FormationOptError
from formation_opt.core.formation import Formation
from formation_opt.scenario.build import follower_law_of, formation_of
from formation_opt.scenario.schema import Scenario

#: The delayed loop is checked before a run only up to this many states (a larger one is
#: reported as not checked; `formation-opt stability` checks up to
#: :data:`analysis.imperfect_sensing.MAX_DELAY_STATES`).
MAX_STATES = 600


def loop_warnings(scenario: Scenario) -> list[str]:
    """One line per unstable loop the run will run (empty when all are stable).

    Parameters
    ----------
    scenario
        A validated scenario.

    Returns
    -------
    list of str
        e.g. ``"follower loop (exact law) is undamped: k_v = 0 …"``, ``"sensing.delay
        0.3 s exceeds the delay margin 0.12 s of the follower loop (exact law) …"``. A
        scenario whose follower law cannot be built at all gets no warning here: the run
        itself reports that error.
    """
    cs = scenario.control
    # the leader loop (closed form; "leader" asks step_warnings for the leader line only)
    out = step_warnings(cs.kp, cs.kv, cs.kj, cs.dt, "leader")
    graph = formation_of(scenario)
    try:
        law = follower_law_of(scenario, graph)
    except FormationOptError:
        return out
    name = f"follower loop ({cs.follower_law} law)"
    radius = follower_loop_radius(graph, law, cs.kp, cs.kv, cs.dt)
    if cs.kv == 0:
        out.append(
            f"{name} is undamped: k_v = 0 (discrete poles at |z| = {radius:.6g}, the "
            "formation error oscillates and never settles)"
        )
    elif radius >= 1.0 - STABILITY_TOL:
        why = ""
        if cs.kp <= 0 or cs.kv < 0:
            why = f"; k_p = {cs.kp:g} and k_v = {cs.kv:g} must both be > 0"
        elif cs.follower_law == "no_feedforward" and cs.d_gains is None:
            why = "; " + _d_story(graph, cs.kp, cs.kv, cs.dt)
        out.append(
            f"{name} is unstable at control.dt = {cs.dt:g} s (spectral radius "
            f"{radius:.6g}){why}: the formation error will grow"
        )
    elif scenario.delay_steps > 0:
        steps = scenario.delay_steps
        margin = delay_margin(graph, law, cs.kp, cs.kv, cs.dt, cap=min(steps, cap_steps(cs.dt)))
        at_delay, _ = stable_at_delay(graph, law, cs.kp, cs.kv, cs.dt, steps, margin, MAX_STATES)
        if at_delay is False and not margin.capped:
            out.append(
                f"sensing.delay {scenario.sensing.delay:g} s exceeds the delay margin "
                f"{margin.seconds:.4g} s of the {name}: it is unstable with neighbour "
                "states that old"
            )
        elif at_delay is False:
            out.append(
                f"{name} is unstable at sensing.delay {scenario.sensing.delay:g} s (stable "
                f"at every delay up to {margin.seconds:.4g} s)"
            )
        elif at_delay is None:
            out.append(
                f"sensing.delay {scenario.sensing.delay:g} s: the {name} was not checked at "
                "this delay before the run (model too large; see `formation-opt stability`)"
            )
    return out


def _d_story(graph: Formation, kp: float, kv: float, dt: float) -> str:
    """Why the constructed D leaves the no-feedforward loop unstable at ``dt``."""
    d = gain_scaled_d(stabilising_d(graph.l_ff), graph.l_ff, kp, kv)
    return d_for_step(d, graph.l_ff, kp, kv, dt).how
