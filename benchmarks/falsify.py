"""Falsification campaign of the backup-verified safety filter (prints a report; not a
timed test).

    python benchmarks/falsify.py [--episodes 2000] [--seed 0] [--seconds 6]
        [--mode centralized|decentralized] [--robots omni|unicycle] [--seeds 3,17,...]

``--mode`` and ``--robots`` keep only the episodes of that filter mode or robot model
(the others are drawn and skipped, so episode numbers stay those of the full campaign);
``--seeds`` runs those episode seeds only.

Each episode (:func:`episode_spec`, seeded by its number) is a short closed loop of the
filter and the sampled plant, not a mission: a cluster of 1–16 robots (radius 0.5 m,
``v_max = 2 m/s``, ``a_max = 3 m/s²``, ``Δt = 0.02 s``, separation 0.1 m) at rest or
cruising towards a goal through clutter (posts and boxes), and 1–6 moving circles at up to
0.95 × the speed the robots can outrun (:func:`~formation_opt.safety.outrun.outrun_speed`)
in one of four attacks: *random* crossings, *pursuers* aimed at a robot, *pincers* (two
circles closing on the cluster from opposite sides) and *rams* (a circle at the
cluster's centre, with a wall behind it). Both filter modes; in a third of the episodes
sensing noise on what the filter is given (positions σ ≤ 3 cm, velocities σ ≤ 5 cm/s);
in a fifth unicycles (``omega_max = 4 rad/s``; the filter on the look-ahead point, radius
grown by the look-ahead, told the headings; the plant of
:mod:`formation_opt.safety.robots`: the limited point command turned into ``(v, ω)`` by
``unicycle_command`` within ``v_max`` and ``omega_max``, flown along the exact arcs).

Contact is a robot–robot or robot–obstacle gap below 0 at a step's end or midpoint
(circles at that time). The *escape oracle* (:func:`oracle`) searches the robots'
reachable manoeuvres by sampling: 64 rigid manoeuvres of the whole cluster and 64 with
an independent manoeuvre per robot, each a target velocity held from the start and a
second one from a random switch time, reached at ``a_max cos(π/16)`` within the speed
limit (unicycles: the target velocity of the look-ahead point, flown by the unicycle
plant of the episode, within ``v_max`` and ``omega_max``, sampled every 0.04 s; their
gaps with the look-ahead point's grown radius); an episode is *escapable* when one
sampled manoeuvre keeps every gap at least the separation plus 0.1 m (the motion between
its 0.05 s samples) for the whole episode against the obstacles' true motion. The report gives the contacts in escapable episodes
(the goal is 0), the share of the unescapable episodes with a contact whose first
no-escape flag came at least 1 s before it, and the filter's time per call.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from formation_opt.geometry.obstacles import Obstacles, min_robot_gap_kernel
from formation_opt.safety.filter import SafetyFilter
from formation_opt.safety.outrun import outrun_speed
from formation_opt.safety.robots import (
    limit_acceleration,
    lookahead_points,
    unicycle_command,
    unicycle_step,
)

R, V_MAX, A_MAX, DT, SEP = 0.5, 2.0, 3.0, 0.02, 0.1
LOOKAHEAD, OMEGA_MAX = 0.2, 4.0
#: Oracle: samples per kind (rigid, independent), its step (s) and the extra gap (m).
ORACLE_SAMPLES, ORACLE_DT, ORACLE_PAD = 64, 0.05, 0.1
#: Oracle step for unicycles (s): every other plant step, at which they are flown.
UNICYCLE_ORACLE_DT = 2 * DT
ATTACKS = ("random", "pursuers", "pincer", "ram")


@dataclass
class Spec:
    """One episode: start positions and cruise velocities (m, m/s), obstacles, mode,
    noise, robot model."""

    p: np.ndarray
    cruise: np.ndarray
    obstacles: Obstacles
    mode: str
    attack: str
    noise: tuple[float, float]
    unicycle: bool
    seed: int


@dataclass
class Outcome:
    """What one episode gave."""

    spec: Spec
    escapable: bool
    contact_time: float | None
    flag_time: float | None
    times_ms: list[float] = field(default_factory=list)


def _clear(p, obs, radius, gap):
    """Robots at least ``gap`` apart and from every obstacle, edge to edge."""
    if min_robot_gap_kernel(p, radius) < gap:
        return False
    return obs.is_empty or obs.clearance(p, radius).min() >= gap


def episode_spec(seed: int) -> Spec:
    """The seeded episode ``seed`` (module docstring)."""
    rng = np.random.default_rng(seed)
    n = int(rng.choice([1, 1, 2, 3, 4, 6, 9, 12, 16]))
    unicycle = rng.random() < 0.2
    radius = R + (LOOKAHEAD if unicycle else 0.0)
    spacing = rng.uniform(2 * radius + 0.3, 2 * radius + 1.5)
    cols = math.ceil(math.sqrt(n))
    k = np.arange(n)
    p = spacing * np.column_stack([k % cols, k // cols]).astype(float)
    p += rng.normal(0.0, 0.05, p.shape) - p.mean(axis=0)
    heading = rng.uniform(0, 2 * np.pi)
    speed = rng.choice([0.0, rng.uniform(0.3, 1.6)])
    cruise = np.tile(speed * np.array([math.cos(heading), math.sin(heading)]), (n, 1))
    extent = spacing * cols / 2 + 1.0
    bound = outrun_speed(V_MAX, A_MAX, DT)
    attack = str(rng.choice(ATTACKS))
    circles, vels, polys = [], [], []
    for _ in range(int(rng.integers(0, 25))):  # posts
        c = rng.uniform(-extent - 8, extent + 8, 2)
        circles.append((tuple(c), float(rng.uniform(0.15, 0.4))))
        vels.append((0.0, 0.0))
    for _ in range(int(rng.integers(0, 4))):  # boxes
        c = rng.uniform(-extent - 8, extent + 8, 2)
        w, h = rng.uniform(0.3, 3.0, 2)
        polys.append(c + np.array([[0, 0], [w, 0], [w, h], [0, h]]))
    movers = int(rng.integers(1, 7))
    for m in range(movers):
        r = float(rng.uniform(0.3, 2.0))
        s = float(rng.uniform(0.3, 0.95) * bound)
        dist = extent + r + rng.uniform(3.0, 12.0)
        if attack == "pincer":
            ang = heading + (0.0 if m % 2 == 0 else np.pi) + rng.normal(0, 0.1)
            aim = np.zeros(2)
        elif attack == "pursuers":
            ang = rng.uniform(0, 2 * np.pi)
            aim = p[int(rng.integers(n))]
        elif attack == "ram":
            ang = heading + rng.normal(0, 0.3)
            aim = rng.normal(0, 0.3, 2)
        else:
            ang = rng.uniform(0, 2 * np.pi)
            aim = rng.uniform(-extent, extent, 2)
        start = aim + dist * np.array([math.cos(ang), math.sin(ang)])
        d = aim - start
        circles.append((tuple(start), r))
        vels.append(tuple(s * d / np.linalg.norm(d)))
    if attack == "ram":  # a wall behind the cluster, across the circle's path
        ux, uy = -math.cos(heading), -math.sin(heading)
        base = np.array([ux, uy]) * (extent + rng.uniform(0.3, 2.0))
        side = np.array([-uy, ux]) * (extent + 4.0)
        depth = np.array([ux, uy]) * 0.2
        polys.append(np.array([base - side, base + side, base + side + depth, base - side + depth]))
    obs = Obstacles(circles=circles, circle_velocities=vels, polygons=polys)
    keep_c = [i for i in range(obs.n_circles) if np.linalg.norm(obs.velocities[i]) > 0
              or obs.subset([i]).clearance(p, radius).min() >= SEP + 0.3]  # fmt: skip
    keep_p = [j for j in range(obs.n_polygons)
              if obs.subset([obs.n_circles + j]).clearance(p, radius).min() >= SEP + 0.3]  # fmt: skip
    obs = obs.subset([*keep_c, *(obs.n_circles + j for j in keep_p)])
    if not _clear(p, obs, radius, SEP + 0.05):  # a mover starting too close: push it out
        return episode_spec(seed + 1_000_003)
    mode = "centralized" if rng.random() < 0.5 else "decentralized"
    noise = (0.0, 0.0)
    if rng.random() < 1 / 3:
        noise = (float(rng.uniform(0.0, 0.03)), float(rng.uniform(0.0, 0.05)))
    return Spec(p, cruise, obs, mode, attack, noise, bool(unicycle), seed)


def _gaps(p, obs, t, radius):
    """Smallest robot–obstacle and robot–robot edge gaps (m) at positions ``p``, time t."""
    g = math.inf if obs.is_empty else float(obs.at(t).clearance(p, radius).min())
    return min(g, min_robot_gap_kernel(p, radius))


def _poses(spec: Spec) -> np.ndarray:
    """Unicycles' start poses ``(N, 3)``: axles at the start positions, heading along the
    cruise velocity (0 at rest)."""
    heading = math.atan2(spec.cruise[0, 1], spec.cruise[0, 0]) if spec.cruise.any() else 0.0
    return np.column_stack([spec.p, np.full(len(spec.p), heading)])


def run_filter(spec: Spec, seconds: float) -> tuple[float | None, float | None, list[float]]:
    """The closed loop of the filter and the plant: first contact time (s) or None, first
    no-escape flag time (s) or None, filter times per call (ms)."""
    rng = np.random.default_rng(spec.seed + 7)
    grow = LOOKAHEAD if spec.unicycle else 0.0
    radius = R + grow
    model = {"lookahead": LOOKAHEAD, "omega_max": OMEGA_MAX} if spec.unicycle else {}
    flt = SafetyFilter(radius, A_MAX, V_MAX, SEP, mode=spec.mode, dt=DT, **model)
    want = spec.cruise
    if spec.unicycle:
        poses = _poses(spec)
        p = lookahead_points(poses, LOOKAHEAD)
        centres = poses[:, :2]
    else:
        p = spec.p.copy()
        centres = p
    v = want.copy()
    contact = None
    times = []
    for k in range(round(seconds / DT)):
        t = k * DT
        pm = p + rng.normal(0.0, spec.noise[0], p.shape) if spec.noise[0] else p
        vm = v + rng.normal(0.0, spec.noise[1], v.shape) if spec.noise[1] else v
        t0 = time.perf_counter()
        heading = {"headings": poses[:, 2]} if spec.unicycle else {}
        a = flt.filter(pm, vm, 4.0 * (want - v), spec.obstacles, t, **heading)
        times.append((time.perf_counter() - t0) * 1e3)
        a = limit_acceleration(v, a, A_MAX, V_MAX, DT)
        old = centres.copy()
        if spec.unicycle:
            lin, omega = unicycle_command(poses, v + DT * a, LOOKAHEAD, V_MAX, OMEGA_MAX)
            poses = unicycle_step(poses, lin, omega, DT)
            p_new = lookahead_points(poses, LOOKAHEAD)
            v, p = (p_new - p) / DT, p_new
            centres = poses[:, :2]
        else:
            v = v + DT * a
            p = p + DT * v
            centres = p
        if contact is None:
            mid = _gaps(0.5 * (old + centres), spec.obstacles, t + 0.5 * DT, R)
            if min(mid, _gaps(centres, spec.obstacles, t + DT, R)) < 0.0:
                contact = t + DT
    flag = flt.stats()["first_no_escape_time"]
    return contact, flag, times


def _rollout(p0, v0, u1, u2, switch, steps, acc):
    """Positions ``(S, steps, N, 2)`` of sampled manoeuvres: target velocity ``u1 (S, N,
    2)`` until ``switch (S, N)`` s, then ``u2``, reached at ``acc`` (m/s²)."""
    s_count = u1.shape[0]
    p = np.broadcast_to(p0, u1.shape).copy()
    v = np.broadcast_to(v0, u1.shape).copy()
    out = np.empty((s_count, steps, *p0.shape))
    for k in range(steps):
        u = np.where((k * ORACLE_DT < switch)[..., None], u1, u2)
        dv = u - v
        norm = np.linalg.norm(dv, axis=-1, keepdims=True)
        step = np.minimum(norm, acc * ORACLE_DT)
        v = v + dv / np.maximum(norm, 1e-12) * step
        p = p + ORACLE_DT * v
        out[:, k] = p
    return out


def _rollout_unicycle(poses0, v0, u1, u2, switch, steps, acc):
    """Look-ahead points ``(S, steps, N, 2)`` of sampled manoeuvres of unicycles (poses
    ``poses0 (N, 3)``, point velocities ``v0``), every :data:`UNICYCLE_ORACLE_DT`: the plant of
    :func:`run_filter` at ``Δt`` asked for the point's target velocity ``u1 (S, N, 2)``
    until ``switch (S, N)`` s, then ``u2``, approached at ``acc`` (m/s²)."""
    s_count, n = u1.shape[0], u1.shape[1]
    q = np.broadcast_to(poses0, (s_count, n, 3)).reshape(-1, 3).copy()
    v = np.broadcast_to(v0, u1.shape).reshape(-1, 2).copy()
    p = lookahead_points(q, LOOKAHEAD)
    u1, u2, switch = u1.reshape(-1, 2), u2.reshape(-1, 2), switch.reshape(-1)
    every = round(UNICYCLE_ORACLE_DT / DT)
    out = np.empty((s_count, steps, n, 2))
    for k in range(steps * every):
        u = np.where((k * DT < switch)[:, None], u1, u2)
        dv = u - v
        norm = np.linalg.norm(dv, axis=-1, keepdims=True)
        a = dv / np.maximum(norm, 1e-12) * np.minimum(norm / DT, acc)
        a = limit_acceleration(v, a, A_MAX, V_MAX, DT)
        lin, omega = unicycle_command(q, v + DT * a, LOOKAHEAD, V_MAX, OMEGA_MAX)
        q = unicycle_step(q, lin, omega, DT)
        p_new = lookahead_points(q, LOOKAHEAD)
        v, p = (p_new - p) / DT, p_new
        if (k + 1) % every == 0:
            out[:, (k + 1) // every - 1] = p.reshape(s_count, n, 2)
    return out


def oracle(spec: Spec, seconds: float) -> bool:
    """Whether a sampled manoeuvre keeps every gap >= SEP + ORACLE_PAD for ``seconds``
    (module docstring)."""
    rng = np.random.default_rng(spec.seed + 11)
    n = len(spec.p)
    radius = R + (LOOKAHEAD if spec.unicycle else 0.0)
    step_dt = UNICYCLE_ORACLE_DT if spec.unicycle else ORACLE_DT
    steps = round(seconds / step_dt)
    speed = outrun_speed(V_MAX, A_MAX, DT)
    acc = A_MAX * math.cos(math.pi / 16)
    need = SEP + ORACLE_PAD
    for rigid in (True, False):
        shape = (ORACLE_SAMPLES, 1 if rigid else n)

        def targets(shape=shape):
            ang = rng.uniform(0, 2 * np.pi, shape)
            mag = speed * np.sqrt(rng.uniform(0, 1, shape))
            return np.stack([mag * np.cos(ang), mag * np.sin(ang)], axis=-1)

        u1, u2 = targets(), targets()
        switch = rng.uniform(0, seconds, shape)
        u1, u2 = (np.broadcast_to(u, (ORACLE_SAMPLES, n, 2)) for u in (u1, u2))
        switch = np.broadcast_to(switch, (ORACLE_SAMPLES, n))
        if spec.unicycle:
            traj = _rollout_unicycle(_poses(spec), spec.cruise, u1, u2, switch, steps, acc)
        else:
            traj = _rollout(spec.p, spec.cruise, u1, u2, switch, steps, acc)
        ok = np.ones(ORACLE_SAMPLES, dtype=bool)
        if not rigid and n > 1:
            iu = np.triu_indices(n, 1)
            d = np.linalg.norm(traj[:, :, :, None] - traj[:, :, None, :], axis=-1)[
                ..., iu[0], iu[1]
            ]
            ok &= (d.min(axis=(1, 2)) - 2 * radius) >= need
        obs = spec.obstacles
        for k in range(0, steps):
            if not ok.any():
                break
            if obs.is_empty:
                break
            pts = traj[ok, k].reshape(-1, 2)
            clear = obs.at((k + 1) * step_dt).clearance(pts, radius).reshape(-1, n)
            idx = np.flatnonzero(ok)
            ok[idx[clear.min(axis=1) < need]] = False
        if ok.any():
            return True
    return False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--mode", choices=("centralized", "decentralized"))
    ap.add_argument("--robots", choices=("omni", "unicycle"))
    ap.add_argument("--seeds", type=lambda text: [int(x) for x in text.split(",")])
    args = ap.parse_args()
    logging.getLogger("formation_opt.safety.filter").setLevel(logging.ERROR)  # one per episode
    episode_spec(0)  # warm-up of the geometry
    run_filter(episode_spec(1), 0.2)  # compile
    t_start = time.perf_counter()
    outcomes = []
    seeds = args.seeds or [args.seed * 1_000_000 + e for e in range(args.episodes)]
    for seed in seeds:
        spec = episode_spec(seed)
        if args.mode and spec.mode != args.mode:
            continue
        if args.robots and spec.unicycle != (args.robots == "unicycle"):
            continue
        escapable = oracle(spec, args.seconds)
        contact, flag, times = run_filter(spec, args.seconds)
        outcomes.append(Outcome(spec, escapable, contact, flag, times))
    wall = time.perf_counter() - t_start
    report(outcomes, wall, args)


def report(outcomes: list[Outcome], wall: float, args) -> None:
    """Print the campaign's figures."""

    def line(label, group):
        esc = [o for o in group if o.escapable]
        bad = [o for o in esc if o.contact_time is not None]
        une = [o for o in group if not o.escapable]
        hit = [o for o in une if o.contact_time is not None]
        early = [o for o in hit if o.flag_time is not None and o.flag_time <= o.contact_time - 1.0]
        flagged_any = [o for o in hit if o.flag_time is not None and o.flag_time <= o.contact_time]
        print(f"{label:34s} {len(group):6d} {len(esc):7d} {len(bad):9d} {len(une):7d} "
              f"{len(hit):6d} {len(early):6d} {len(flagged_any):6d}")  # fmt: skip

    print(f"{len(outcomes)} episodes of {args.seconds:g} s (seed {args.seed}), {wall:.0f} s wall")
    print(f"{'group':34s} {'count':>6s} {'escap.':>7s} {'contacts':>9s} {'unesc.':>7s} "
          f"{'hit':>6s} {'>=1s':>6s} {'before':>6s}")  # fmt: skip
    line("all", outcomes)
    for omni in (True, False):
        group = [o for o in outcomes if o.spec.unicycle != omni]
        line("omnidirectional" if omni else "unicycle", group)
    omni = [o for o in outcomes if not o.spec.unicycle]
    for mode in ("centralized", "decentralized"):
        line(f"  unicycle {mode}", [o for o in outcomes if o.spec.unicycle and o.spec.mode == mode])
    for mode in ("centralized", "decentralized"):
        line(f"  omni {mode}", [o for o in omni if o.spec.mode == mode])
    for noisy in (False, True):
        line(f"  omni {'with' if noisy else 'without'} sensing noise",
             [o for o in omni if (o.spec.noise != (0.0, 0.0)) == noisy])  # fmt: skip
    for attack in ATTACKS:
        line(f"  omni {attack}", [o for o in omni if o.spec.attack == attack])
    for lo, hi in ((1, 1), (2, 4), (6, 9), (12, 16)):
        line(f"  omni N {lo}-{hi}", [o for o in omni if lo <= len(o.spec.p) <= hi])
    print("columns: escapable episodes (oracle found a manoeuvre), contacts among them, "
          "unescapable ones, those with a contact, flagged >= 1 s before it, flagged "
          "before it at all")  # fmt: skip
    une = [o for o in omni if not o.escapable and o.contact_time is not None]
    early = [o for o in une if o.flag_time is not None and o.flag_time <= o.contact_time - 1.0]
    share = f"{len(early) / len(une):.1%}" if une else "– (none)"
    esc_hits = sum(o.escapable and o.contact_time is not None for o in omni)
    print(f"omnidirectional: {esc_hits} contacts in escapable episodes; unescapable with "
          f"contact flagged >= 1 s before it: {share}")  # fmt: skip
    for lo, hi in ((1, 4), (6, 9), (12, 16)):
        t = np.concatenate([o.times_ms for o in outcomes if lo <= len(o.spec.p) <= hi] or [[]])
        if t.size:
            print(f"filter time per call, N {lo}-{hi}: median {np.median(t):.3f} ms, "
                  f"p99 {np.percentile(t, 99):.3f} ms ({t.size} calls, wall time)")  # fmt: skip
    for o in [o for o in outcomes if o.escapable and o.contact_time is not None]:
        s = o.spec
        print(f"  escapable with contact: seed {s.seed} N={len(s.p)} {s.mode} {s.attack} "
              f"unicycle={s.unicycle} noise={s.noise} contact {o.contact_time:.2f} s "
              f"flag {o.flag_time}")  # fmt: skip


if __name__ == "__main__":
    main()
