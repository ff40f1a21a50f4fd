"""Run a scenario in IR-SIM (PyPI ``ir-sim``, import ``irsim``), an independent 2-D robot
simulator: IR-SIM integrates the robots and checks collisions itself, formation-opt only
sends velocity commands, through the same calls a user's robot loop makes.

The world
---------
:func:`world_description` turns the objects of a run
(:class:`~formation_opt.sim.run_objects.RunObjects`, built from the scenario by
:func:`~formation_opt.scenario.build.build_run`) into an IR-SIM world (the dictionary of
its YAML file): one robot per formation robot at the start positions formation-opt uses
(:func:`~formation_opt.scenario.build.initial_positions`, heading 0), a circle of
``formation.robot_radius``; ``"omni"`` kinematics for
``robots.model = "double_integrator"``, ``"diff"`` for ``"unicycle"``; IR-SIM's own
per-component limits set from ``[robots]`` (they contain formation-opt's norm limits, so
they never cut a command that respects those); static circles and convex polygons as
static obstacles, moving circles as omnidirectional obstacles driven at their constant
velocity. The world step is ``control.dt``.

The loop
--------
Every step at ``t = k · dt``, from the state IR-SIM reports (positions of the robots'
centres, or of the look-ahead points of diff-drive robots; velocities and accelerations
as finite differences of those positions):

1. the leader controller (built by :func:`~formation_opt.scenario.build.build_run`,
   ``.step(t, positions, velocities)``) gives the leader targets;
2. each leader runs the simulator's limited law towards its held target
   (:class:`~formation_opt.sim.leader_law.LeaderLaw`: the velocity ``−k_j (p − p^tar)``,
   capped at ``sqrt(2 a_max d)``, the speed from which it can still stop at its target
   ``d`` away, when ``a_max`` is finite, as the acceleration ``(v_wanted − v)/dt``
   limited by :func:`~formation_opt.safety.robots.limit_acceleration`);
3. each follower runs its own distributed law
   (:meth:`~formation_opt.control.dynamics.FollowerLaw.acceleration_of`, ``kind="delayed"``)
   from its neighbours' positions, velocities and accelerations: the leaders' of this
   step (acceleration and the velocity it gives), the followers' last measured ones;
4. optionally the :class:`~formation_opt.safety.filter.SafetyFilter` changes the commands;
5. the limits (:func:`~formation_opt.safety.robots.limit_acceleration`), then the velocity
   command ``v + a dt``: sent as ``[v_x, v_y]`` to an omnidirectional robot, or turned
   into ``[v, ω]`` by :func:`~formation_opt.safety.robots.unicycle_command` for a diff-drive
   robot;
6. ``env.step``: IR-SIM moves every robot and obstacle and sets each robot's own
   ``collision`` flag (its shapely geometry intersecting another object's).

The run ends as the simulator's does (:class:`~formation_opt.sim.goal.GoalMonitor`: settled
at the goal, diverged, or ``t_max``), when the controller is blocked, at IR-SIM's first
collision (with ``stop_at_collision``, IR-SIM's ``unobstructed_obstacles`` mode stops
colliding robots), when a robot leaves the ±``control.divergence_limit`` box, or at
``t_max``. Clearances are recomputed by formation-opt on the exact circles and polygons
after every step.

Rendering
---------
By default IR-SIM runs headless (no figure). ``render=True`` draws the world with
IR-SIM's own renderer every ``render_interval`` s of simulated time and shows it in a
window when matplotlib's backend is interactive (with the non-interactive Agg backend
the frames are drawn and nothing is shown). ``render="run.gif"`` saves those frames as
an animated GIF through IR-SIM's animation machinery (``save_ani``, frames buffered in
a temporary folder, assembled by ``env.end``), then moves it to the given path; IR-SIM
plays 10 frames per second. The robots are drawn with their trajectories.

IR-SIM is imported only by :func:`import_irsim` (``pip install '.[irsim]'`` from a clone).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import numpy as np

from formation_opt.control.dynamics import FollowerLaw
from formation_opt.control.reference import Reference
from formation_opt.geometry.obstacles import min_robot_gap_kernel
from formation_opt.safety.filter import SafetyFilter
from formation_opt.safety.robots import limit_acceleration, lookahead_points, unicycle_command
from formation_opt.scenario import build
from formation_opt.scenario.schema import Scenario
from formation_opt.sim.leader_law import LeaderLaw
from formation_opt.sim.run_objects import RunObjects

log = logging.getLogger(__name__)

#: Free space around the scenario's robots, start, goal and obstacles in the world (m).
WORLD_MARGIN = 10.0

#: What ``run_in_irsim`` draws: nothing (False), a window (True) or a GIF file (a path).
Render = bool | str | Path


@dataclass(frozen=True)
class IrsimCollision:
    """A robot IR-SIM flagged as colliding after a step."""

    t: float
    """Time at the end of the step (s)."""
    robot: int
    """Formation index of the robot (leaders first)."""
    others: tuple[str, ...]
    """IR-SIM names of the objects it intersects (``robot_j``, ``obstacle_k``)."""


@dataclass
class IrsimResult:
    """One run in IR-SIM.

    Attributes
    ----------
    t
        ``(K,)`` sample times (s), one per step.
    positions
        ``(K, N, 2)`` robot centres (m) as IR-SIM reports them (a diff-drive robot's axle
        centre).
    velocities
        ``(K, N, 2)`` velocities of the controlled points (m/s): centres, or look-ahead
        points of diff-drive robots.
    headings
        ``(K, N)`` headings (rad) of diff-drive robots, None for omnidirectional ones.
    min_clearance
        ``(K,)`` smallest robot–obstacle edge-to-edge clearance (m), recomputed by
        formation-opt on the exact shapes; +inf without obstacles.
    min_robot_gap
        ``(K,)`` smallest robot–robot edge-to-edge gap (m), recomputed by formation-opt.
    reached_goal, blocked, diverged
        How the run ended; ``reason`` in words.
    arrival_time
        Time the goal was reached (s), or None.
    collided
        IR-SIM flagged at least one robot as colliding at some step.
    collision_steps
        Steps after which IR-SIM flagged at least one robot.
    collisions
        The first flagged robots per step (at most 100 entries).
    irsim_status
        IR-SIM's world status at the end (``"Running"``, ``"Collision"``, ...).
    max_speed
        Largest robot speed (m/s; a diff-drive robot's linear speed).
    max_acceleration
        Largest measured acceleration of a controlled point (m/s²).
    max_omega
        Largest turn rate sent to a diff-drive robot (rad/s).
    max_command_clip
        Largest difference between a velocity command sent and the velocity IR-SIM
        applied after its own limits (m/s or rad/s); 0 when IR-SIM took every command.
    filter_stats
        :meth:`~formation_opt.safety.filter.SafetyFilter.stats` of the filter, or None.
    """

    scenario: Scenario
    controller: str
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    headings: np.ndarray | None
    min_clearance: np.ndarray
    min_robot_gap: np.ndarray
    reached_goal: bool
    blocked: bool
    diverged: bool
    reason: str
    collided: bool
    collision_steps: int
    collisions: list[IrsimCollision] = field(default_factory=list)
    irsim_status: str = ""
    max_speed: float = 0.0
    max_acceleration: float = 0.0
    max_omega: float = 0.0
    max_command_clip: float = 0.0
    filter_stats: dict | None = None
    steps: int = 0
    wall_time_s: float = 0.0

    @property
    def arrival_time(self) -> float | None:
        """Time the goal was reached (s), or None."""
        return float(self.t[-1]) if self.reached_goal else None

    @property
    def min_clearance_all(self) -> float:
        """Smallest robot–obstacle clearance over the run (m)."""
        return float(self.min_clearance.min(initial=np.inf))

    @property
    def min_robot_gap_all(self) -> float:
        """Smallest robot–robot gap over the run (m)."""
        return float(self.min_robot_gap.min(initial=np.inf))


def import_irsim() -> ModuleType:
    """The ``irsim`` module, imported without side effects on this process.

    Importing IR-SIM prints the matplotlib backends it tries and switches matplotlib to
    an interactive backend when one is available; the printout goes to this module's
    debug log and the backend in use before is restored.

    Raises
    ------
    ImportError
        When ``ir-sim`` is not installed, saying how to install it.
    """
    import matplotlib

    backend = matplotlib.get_backend()
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            import irsim
    except ImportError as exc:
        raise ImportError(
            "IR-SIM is not installed: pip install '.[irsim]' from a clone of formation-opt (PyPI ir-sim>=2.12)"
        ) from exc
    if out.getvalue():
        log.debug("importing irsim printed: %s", out.getvalue().strip())
    if matplotlib.get_backend().lower() != backend.lower():
        matplotlib.use(backend)
    return irsim


def world_description(
    run: RunObjects,
    positions: np.ndarray | None = None,
    stop_at_collision: bool = True,
    sample_time: float | None = None,
) -> dict[str, Any]:
    """The IR-SIM world of a run (the content of its YAML file; module docstring).

    Parameters
    ----------
    run
        The run's objects (formation, obstacles, robot model, step, start and goal).
    positions
        ``(N, 2)`` start positions of the robots' centres (m), leaders first; default
        the run's ``start_positions``.
    stop_at_collision
        IR-SIM's ``collision_mode``: ``"unobstructed_obstacles"`` (a robot that collides
        stops; obstacles pass through each other, as the scenario's overlapping circles
        do) when True, ``"unobstructed"`` (nothing stops, collisions are only flagged)
        when False.
    sample_time
        IR-SIM's ``sample_time``: the world is drawn every this many seconds (s);
        None: every step (``control.dt``).

    Returns
    -------
    dict
        ``{"world": ..., "robot": [...], "obstacle": [...]}``; robot ``i`` is the
        formation's robot ``i``, obstacles are the circles in file order, then the
        polygons.

    Raises
    ------
    ValueError
        For a ``positions`` array of the wrong shape or with non-finite entries.
    """
    p = np.asarray(run.start_positions if positions is None else positions, dtype=float)
    n = run.formation.n_robots
    if p.shape != (n, 2) or not np.all(np.isfinite(p)):
        raise ValueError(
            f"positions: expected finite ({n}, 2) start positions, got shape {p.shape}"
        )
    r = run.robots
    radius = float(run.formation.robot_radius)
    unicycle = r.model == "unicycle"
    if unicycle:
        kinematics = {"name": "diff"}
        v_hi = [float(r.v_max), float(r.omega_max)]
        acce = [math.inf, math.inf]  # formation-opt limits the look-ahead point's
    else:
        kinematics = {"name": "omni"}
        v_hi = [float(r.v_max), float(r.v_max)]
        acce = [float(r.a_max), float(r.a_max)]
    robots = [
        {
            "name": f"robot_{i}",
            "kinematics": dict(kinematics),
            "shape": {"name": "circle", "radius": radius},
            "state": [float(x), float(y), 0.0],
            "vel_max": list(v_hi),
            "vel_min": [-v for v in v_hi],
            "acce": list(acce),
            "plot": {"show_goal": False, "show_trajectory": True},
        }
        for i, (x, y) in enumerate(p)
    ]
    obstacles = []
    obs = run.obstacles
    for k, ((cx, cy), rad, (vx, vy)) in enumerate(
        zip(obs.centres, obs.radii, obs.velocities, strict=True)
    ):
        ob: dict[str, Any] = {
            "name": f"obstacle_{k}",
            "shape": {"name": "circle", "radius": float(rad)},
            "state": [float(cx), float(cy), 0.0],
        }
        if vx != 0.0 or vy != 0.0:
            ob.update(
                kinematics={"name": "omni"},
                vel_max=[math.inf, math.inf],
                vel_min=[-math.inf, -math.inf],
            )
        obstacles.append(ob)
    m = obs.n_circles
    for k, vertices in enumerate(obs.polygons):
        obstacles.append(
            {
                "name": f"obstacle_{m + k}",
                "shape": {"name": "polygon", "vertices": np.asarray(vertices).tolist()},
                "state": [0.0, 0.0, 0.0],
            }
        )
    lo, hi = _extent(run, p)
    world = {
        "offset": (lo - WORLD_MARGIN).tolist(),
        "width": float(hi[0] - lo[0] + 2 * WORLD_MARGIN),
        "height": float(hi[1] - lo[1] + 2 * WORLD_MARGIN),
        "step_time": float(run.settings.dt),
        "sample_time": float(run.settings.dt if sample_time is None else sample_time),
        "collision_mode": "unobstructed_obstacles" if stop_at_collision else "unobstructed",
    }
    return {"world": world, "robot": robots, "obstacle": obstacles}


def _extent(run: RunObjects, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(lo, hi)`` of the box around the robots, start, goal and obstacles."""
    pts = np.vstack([positions, [run.settings.start], [run.settings.goal]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    olo, ohi = run.obstacles.bounding_box()
    return np.minimum(lo, olo), np.maximum(hi, ohi)


def make_env(
    run: RunObjects, positions: np.ndarray | None = None, stop_at_collision: bool = True,
    render: Render = False, render_interval: float = 0.5,
) -> Any:  # fmt: skip
    """An IR-SIM environment of a run (:func:`world_description`, written to a
    temporary YAML file that is removed again), IR-SIM's log at ERROR level, seeded with
    the run's seed, no keyboard control: headless (no figure) with ``render=False``;
    else drawn every ``render_interval`` s (module docstring: a window when matplotlib's
    backend is interactive for ``True``, animation frames for a GIF path)."""
    import yaml

    irsim = import_irsim()
    drawn = render is not False
    sample = max(float(render_interval), run.settings.dt) if drawn else None
    desc = world_description(run, positions, stop_at_collision, sample)
    if drawn:
        desc["gui"] = {"keyboard": {"backend": "mpl"}}
    options: dict[str, Any] = {"headless": not drawn}
    if drawn:
        options.update(display=render is True and _interactive_backend(),
                       save_ani=render is not True)  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="formation_opt_irsim_") as tmp:
        path = Path(tmp) / f"{run.settings.name}.yaml"
        path.write_text(yaml.safe_dump(desc, sort_keys=False))
        return irsim.make(str(path), log_level="ERROR", seed=run.settings.seed, **options)


def _interactive_backend() -> bool:
    """Whether matplotlib's backend in use can show a window."""
    import matplotlib
    from matplotlib.backends import BackendFilter, backend_registry

    names = backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    return matplotlib.get_backend().lower() in {b.lower() for b in names}


def _end(env: Any, render: Render, buffer: Path | None) -> None:
    """End the environment; with a GIF path, assemble the frames and move the GIF
    there."""
    if render is False or render is True:
        env.end(0.0 if render is False else 3.0)
        return
    target = Path(render)
    frames = sorted((buffer / "frames").glob("*.png"))
    if len(frames) == 1:  # IR-SIM's GIF writer needs two frames: show the one twice
        shutil.copy(frames[0], frames[0].with_name(f"{frames[0].stem}_end.png"))
    with warnings.catch_warnings():  # IR-SIM reads its frames with imageio's v2 API
        warnings.filterwarnings("ignore", category=DeprecationWarning, module="irsim")
        env.end(0.0, ani_name=target.stem, suffix=".gif")
    made = buffer / "animation" / f"{target.stem}.gif"
    if made.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(made), target)
    else:
        log.warning("IR-SIM wrote no animation frames: no GIF at %s", target)


class _Robots:
    """The IR-SIM side of the loop: reads the robots' state, sends velocity commands
    and collects IR-SIM's collision flags."""

    def __init__(self, env: Any, run: RunObjects) -> None:
        self.env = env
        self.robots = list(env.robot_list)
        self.unicycle = run.robots.model == "unicycle"
        self.lookahead = run.robots.lookahead
        self.ids = [rb.id for rb in self.robots]
        vel = run.obstacles.velocities
        self.moving = [
            (obj.id, vel[k])
            for k, obj in enumerate(env.obstacle_list[: len(vel)])
            if np.any(vel[k] != 0.0)
        ]
        self.ids += [oid for oid, _ in self.moving]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres ``(N, 2)`` and headings ``(N,)`` as IR-SIM reports them."""
        s = np.array([rb.state[:3, 0] for rb in self.robots], dtype=float)
        return s[:, :2].copy(), s[:, 2].copy()

    def controlled_points(self, centres: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """The points the controllers steer: centres, or look-ahead points."""
        if not self.unicycle:
            return centres
        return lookahead_points(np.column_stack([centres, headings]), self.lookahead)

    def send(self, commands: np.ndarray) -> float:
        """Step IR-SIM with one ``(N, 2)`` command per robot (the moving obstacles at
        their velocity); returns the largest amount IR-SIM's own limits changed a
        command by."""
        actions = [c.reshape(2, 1) for c in commands]
        actions += [v.reshape(2, 1) for _, v in self.moving]
        self.env.step(actions, action_id=self.ids)
        applied = np.array([rb.velocity[:2, 0] for rb in self.robots], dtype=float)
        stopped = np.array([rb.stop_flag for rb in self.robots])
        diff = np.abs(applied - commands).max(axis=1)
        return float(diff[~stopped].max(initial=0.0))

    def collisions(self, t: float) -> list[IrsimCollision]:
        """The robots IR-SIM flags as colliding after the last step."""
        return [
            IrsimCollision(t, i, tuple(o.name for o in rb.collision_obj))
            for i, rb in enumerate(self.robots)
            if rb.collision
        ]


def run_in_irsim(
    scenario: Scenario,
    controller: Literal["mpc", "heuristic"] = "mpc",
    safety: bool | None = None,
    t_max: float | None = None,
    stop_at_collision: bool = True,
    render: Render = False,
    render_interval: float = 0.5,
) -> IrsimResult:
    """Drive the scenario's robots in IR-SIM with formation-opt's controller, follower law
    and (optionally) safety filter (the loop: module docstring).

    Parameters
    ----------
    scenario
        A validated scenario; ``[robots]`` gives the model and limits, ``[control]`` the
        gains and the step, ``[safety]`` the filter's settings.
    controller
        ``"mpc"`` or ``"heuristic"`` (built by :func:`~formation_opt.scenario.build.build_run`).
    safety
        Apply the CBF safety filter (True), not (False), or as ``safety.filter`` says
        (None).
    t_max
        End of the run (s); default ``control.t_max``.
    stop_at_collision
        End the run at the first step after which IR-SIM flags a collision (colliding
        robots stop in IR-SIM); False lets every robot go on and counts the steps.
    render
        False: headless; True: IR-SIM's own figure, shown in a window with an
        interactive matplotlib backend; a path (``"run.gif"``): that figure saved as
        an animated GIF there (module docstring, "Rendering").
    render_interval
        Simulated time between two drawn frames (s; at least one step).

    Returns
    -------
    IrsimResult
        Never raises for a failed mission: ``reached_goal``, ``blocked``, ``diverged``,
        ``collided`` and ``reason`` say what happened.

    Raises
    ------
    ValueError
        For an unknown controller, a non-positive ``t_max`` or ``render_interval``, or
        a ``render`` path that does not end in ``.gif``.
    ImportError
        When IR-SIM is not installed.
    """
    wall0 = time.perf_counter()
    if controller not in ("mpc", "heuristic"):
        raise ValueError(f"controller: must be 'mpc' or 'heuristic', got {controller!r}")
    cs = scenario.control
    horizon = cs.t_max if t_max is None else float(t_max)
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"t_max: must be a positive number of seconds, got {t_max!r}")
    use_filter = scenario.safety.filter == "cbf" if safety is None else bool(safety)
    filtered = scenario
    if use_filter and scenario.safety.filter != "cbf":
        filtered = scenario.with_overrides(["safety.filter=cbf"])
    if not (math.isfinite(render_interval) and render_interval > 0):
        raise ValueError(
            f"render_interval: must be a positive number of seconds, got {render_interval!r}"
        )
    if not isinstance(render, bool) and Path(render).suffix.lower() != ".gif":
        raise ValueError(f"render: a file to save must end in .gif, got {str(render)!r}")
    run = build.build_run(filtered, controller, follower_law="delayed")
    law = FollowerLaw(run.formation, cs.kp, cs.kv, kind="delayed")
    sfilter = run.safety if use_filter else None
    with tempfile.TemporaryDirectory(prefix="formation_opt_irsim_frames_") as tmp:
        env = make_env(run, None, stop_at_collision, render, render_interval)
        buffer = None
        if not isinstance(render, bool):
            buffer = Path(tmp)
            env.path_param.ani_buffer_path = str(buffer / "frames")
            env.path_param.ani_path = str(buffer / "animation")
        try:
            return _loop(scenario, run, env, law, sfilter, horizon, stop_at_collision, wall0,
                         render is not False)  # fmt: skip
        finally:
            _end(env, render, buffer)


def _loop(
    scenario: Scenario,
    run: RunObjects,
    env: Any,
    law: FollowerLaw,
    sfilter: SafetyFilter | None,
    t_max: float,
    stop_at_collision: bool,
    wall0: float,
    drawn: bool = False,
) -> IrsimResult:
    """The loop of :func:`run_in_irsim` (module docstring) on a fresh environment
    (``drawn``: IR-SIM renders after every step it samples)."""
    st, r, obstacles, ctl = run.settings, run.robots, run.obstacles, run.controller
    dt = st.dt
    formation = run.formation
    n, nl = formation.n_robots, formation.n_leaders
    radius = formation.robot_radius
    n_steps = int(np.floor(t_max / dt + 1e-9))
    robots = _Robots(env, run)
    goal = run.goal
    lead, zero = LeaderLaw(st.kj, r.v_max, r.a_max, dt, tau=dt), np.zeros((nl, 2))

    centres, headings = robots.state()
    p = robots.controlled_points(centres, headings)
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    log_t, log_c, log_v, log_h, log_clear, log_gap = [], [], [], [], [], []
    collisions: list[IrsimCollision] = []
    collision_steps = 0
    max_speed = max_acc = max_omega = max_clip = 0.0
    reached = blocked = diverged = False
    reason = ""
    halted: IrsimCollision | None = None
    k = 0
    if drawn:  # the first frame: the start
        env.render(interval=0.001)
    while True:
        t = k * dt
        cmd = ctl.step(t, p, v)
        log_t.append(t)
        log_c.append(centres)
        log_v.append(v)
        log_h.append(headings)
        log_clear.append(obstacles.at(t).min_clearance(centres, radius))
        log_gap.append(min_robot_gap_kernel(np.ascontiguousarray(centres), radius))
        if halted is not None:
            reason = (
                f"IR-SIM: robot {halted.robot} collided with {', '.join(halted.others)} at "
                f"t = {halted.t:.2f} s"
            )
            break
        if cmd.blocked:
            blocked, reason = True, cmd.reason
            break
        end = goal.check(k, t, p, v, float(formation.formation_error(p)), ctl.path_done)
        if end is not None:  # the simulator's own end test: settled, diverged or out of time
            reached = end.reached and ctl.path.reached
            diverged = end.diverged
            reason = end.reason
            break
        if k >= n_steps:
            reason = f"goal not reached within t_max = {t_max:g} s"
            break

        # leaders, then each follower's own law from its neighbours' rows
        al = lead.accelerations(p, v, Reference(t, cmd.targets, zero, zero))
        known_v, known_a = v.copy(), a.copy()
        known_v[:nl] = v[:nl] + dt * al
        known_a[:nl] = al
        a_cmd = np.empty((n, 2))
        a_cmd[:nl] = al
        for i in range(nl, n):
            a_cmd[i] = law.acceleration_of(i, p, known_v, known_a)
        if sfilter is not None:
            a_cmd = sfilter.filter(p, v, a_cmd, obstacles, t=t, headings=headings)
        applied = limit_acceleration(v, a_cmd, r.a_max, r.v_max, dt)
        wanted = v + dt * applied
        if robots.unicycle:
            poses = np.column_stack([centres, headings])
            lin, omega = unicycle_command(poses, wanted, r.lookahead, r.v_max, r.omega_max)
            commands = np.column_stack([lin, omega])
            max_speed = max(max_speed, float(np.abs(lin).max()))
            max_omega = max(max_omega, float(np.abs(omega).max()))
        else:
            commands = wanted
            max_speed = max(max_speed, float(np.sqrt((wanted**2).sum(axis=1)).max()))
        max_clip = max(max_clip, robots.send(commands))
        if drawn:
            env.render(interval=0.001)
        k += 1

        centres, headings = robots.state()
        p_new = robots.controlled_points(centres, headings)
        v_new = (p_new - p) / dt
        a = (v_new - v) / dt
        p, v = p_new, v_new
        max_acc = max(max_acc, float(np.sqrt((a**2).sum(axis=1)).max()))
        flagged = robots.collisions(k * dt)
        if flagged:
            collision_steps += 1
            collisions.extend(flagged[: max(0, 100 - len(collisions))])
            if stop_at_collision:
                halted = flagged[0]

    t_arr = np.asarray(log_t)
    return IrsimResult(
        scenario=scenario,
        controller=ctl.name,
        t=t_arr,
        positions=np.asarray(log_c),
        velocities=np.asarray(log_v),
        headings=np.asarray(log_h) if robots.unicycle else None,
        min_clearance=np.asarray(log_clear, dtype=float),
        min_robot_gap=np.asarray(log_gap, dtype=float),
        reached_goal=reached,
        blocked=blocked,
        diverged=diverged,
        reason=reason,
        collided=collision_steps > 0,
        collision_steps=collision_steps,
        collisions=collisions,
        irsim_status=str(env.status),
        max_speed=max_speed,
        max_acceleration=max_acc,
        max_omega=max_omega,
        max_command_clip=max_clip,
        filter_stats=sfilter.stats() if sfilter is not None else None,
        steps=k,
        wall_time_s=time.perf_counter() - wall0,
    )
