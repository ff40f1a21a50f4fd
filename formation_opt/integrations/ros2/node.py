"""The formation node: the scenario's controller, follower law, limits and safety filter
driving real (or simulated) robots over ROS 2 topics.

It waits for the first odometry of every robot, then, every ``control.dt`` seconds of
wall-clock time, from the latest odometry:

1. every ``1 / rate`` seconds, the controller's :meth:`~formation_opt.control.base.
   Controller.step` and a status message; at every step the leader targets are its plan
   sampled at the step's time (:meth:`~formation_opt.control.base.Controller.reference`:
   the targets move between calls as if the controller were called every step, instead
   of jumping at each call);
2. the end test of the simulator: blocked, or :class:`~formation_opt.sim.goal.
   GoalMonitor` (settled at the goal, diverged, ``t_max``);
3. the simulator's per-step law (:class:`~formation_opt.sim.plant.Plant`): the leaders'
   tracking law, the followers' law, the safety filter and the ``[robots]`` limits give
   each robot's velocity for the next step, which is sent as its ``cmd_vel``.

Every exit sends every robot a zero command. The node never copies the simulator's code:
its :class:`~formation_opt.sim.plant.Plant` is set to the measured state each step and
advanced once, and the velocity it reaches is the command.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from formation_opt.control.base import Command
from formation_opt.control.dynamics import formation_errors
from formation_opt.integrations.ros2.dds import (
    CMD_TYPES,
    STATUS_TOPIC,
    Participant,
    cmd_topic,
    odom_topic,
    sleep_until_step,
    take_all,
)
from formation_opt.integrations.ros2.frames import (
    command_message,
    control_points,
    poses_and_twists,
    rotate,
    stamp_ns,
    twist,
)
from formation_opt.integrations.ros2.messages import Odometry, String, Twist
from formation_opt.integrations.ros2.recorder import Recorder
from formation_opt.safety.robots import unicycle_command
from formation_opt.sim.plant import Plant
from formation_opt.sim.run_objects import RunObjects

#: How often the node looks for the robots' first odometry (s).
DISCOVERY_POLL = 0.01
#: How long the zero commands of an exit may wait for the robots' acknowledgement (s).
STOP_FLUSH = 1.0


@dataclass(frozen=True)
class NodeOptions:
    """How the node talks to the robots.

    Attributes
    ----------
    robots
        The robots' namespaces, in the scenario's order (leaders first).
    rate
        Control rate: controller steps per second (Hz).
    timeout
        Longest wait for the first odometry, and largest odometry age mid-run (s).
    cmd_type
        ``"twist"`` or ``"twist_stamped"``: the ``cmd_vel`` message type.
    record
        The MCAP file to record every topic into, or None.
    """

    robots: tuple[str, ...]
    rate: float = 10.0
    timeout: float = 10.0
    cmd_type: str = "twist"
    record: Path | None = None


@dataclass
class NodeResult:
    """How the node ended.

    Attributes
    ----------
    status
        Exit status: 0 goal reached and settled; 1 blocked, a robot lost, the goal not
        reached or the run diverged; 2 a robot never heard from.
    reason
        One line saying why.
    t
        Control time at the end (s).
    control_steps
        Controller steps made.
    latency_ms
        Per command step: from taking the odometry off the readers to the last
        ``cmd_vel`` published (ms).
    odom_age_ms
        Per command step: from the stamp of the oldest odometry used to the last
        ``cmd_vel`` published (ms); includes the transport and the wait for the step.
    """

    status: int
    reason: str
    t: float = 0.0
    control_steps: int = 0
    latency_ms: list[float] = field(default_factory=list)
    odom_age_ms: list[float] = field(default_factory=list)


class RobotLink:
    """The robots' topics: one odometry reader and one ``cmd_vel`` writer per robot, and
    the latest odometry of each with the time it was taken.

    Parameters
    ----------
    participant
        The DDS participant.
    robots
        The robots' namespaces.
    cmd_type
        The ``cmd_vel`` message type (a :data:`~formation_opt.integrations.ros2.dds.
        CMD_TYPES` key).
    """

    def __init__(self, participant: Participant, robots: tuple[str, ...], cmd_type: str) -> None:
        self.robots = robots
        self.cmd_type = CMD_TYPES[cmd_type]
        self.readers = [participant.reader(odom_topic(ns), Odometry) for ns in robots]
        self.writers = [participant.writer(cmd_topic(ns), self.cmd_type) for ns in robots]
        self.latest: list[Odometry | None] = [None] * len(robots)
        self.received = np.full(len(robots), -np.inf)
        """Monotonic time (s) each robot's latest odometry was taken."""

    def poll(self) -> list[tuple[str, Odometry]]:
        """Take every waiting odometry message; returns them as ``(topic, message)``."""
        now = time.monotonic()
        taken = []
        for i, reader in enumerate(self.readers):
            samples = take_all(reader)
            if samples:
                self.latest[i] = samples[-1]
                self.received[i] = now
                taken += [(odom_topic(self.robots[i]), s) for s in samples]
        return taken

    def silent(self, max_age: float) -> list[str]:
        """The robots whose latest odometry is older than ``max_age`` (s), or missing."""
        age = time.monotonic() - self.received
        return [
            ns
            for ns, a, msg in zip(self.robots, age, self.latest, strict=True)
            if msg is None or a > max_age
        ]

    def send(self, commands: list[Twist]) -> list[tuple[str, object]]:
        """Publish one ``cmd_vel`` per robot; returns what was sent as ``(topic, message)``."""
        sent = []
        for ns, writer, cmd in zip(self.robots, self.writers, commands, strict=True):
            msg = command_message(cmd, self.cmd_type, ns)
            writer.write(msg)
            sent.append((cmd_topic(ns), msg))
        return sent


class FormationNode:
    """The formation node on the objects of one run (see the module docstring).

    Parameters
    ----------
    run
        The run's objects (:func:`~formation_opt.scenario.build.build_run`); its
        controller, filter and goal monitor are used up. Its sensing model is not used:
        the odometry is the measurement.
    participant
        The DDS participant.
    options
        Namespaces, rate, timeout, command type and recording.
    """

    def __init__(self, run: RunObjects, participant: Participant, options: NodeOptions) -> None:
        n = run.formation.n_robots
        if len(options.robots) != n:
            raise ValueError(f"robots: expected {n} namespaces, got {len(options.robots)}")
        self.run_objects = run
        self.options = options
        self.dt = run.settings.dt
        self.link = RobotLink(participant, options.robots, options.cmd_type)
        self.status_writer = participant.writer(STATUS_TOPIC, String)
        self.participant = participant
        self.unicycle = run.robots.model == "unicycle"
        self.recorder = Recorder(options.record) if options.record is not None else None
        self._plant: Plant | None = None
        self._last: Command | None = None
        """The controller's latest command."""
        self._next_step = 0.0
        """Control time of the next controller step (s)."""
        self._target_map = np.ascontiguousarray(run.formation.target_map)

    # -- the loop ----------------------------------------------------------------------
    def run(self, stop_after: float | None = None) -> NodeResult:
        """Wait for the robots, then control them to the end.

        Parameters
        ----------
        stop_after
            End with status 0 after this much control time (s), goal or not (None:
            run to the end).

        Returns
        -------
        NodeResult
            How it ended. An interrupt (``KeyboardInterrupt``) propagates, after the
            zero commands and the recording's close.
        """
        try:
            missing = self._wait_for_robots()
            if missing:
                who = ", ".join(missing)
                return NodeResult(2, f"no odometry from {who} within --timeout = "
                                  f"{self.options.timeout:g} s")  # fmt: skip
            return self._control(stop_after)
        finally:
            self._stop()

    def _wait_for_robots(self) -> list[str]:
        end = time.monotonic() + self.options.timeout
        while True:
            self._record(self.link.poll())
            missing = self.link.silent(np.inf)
            if not missing or time.monotonic() >= end:
                return missing
            time.sleep(DISCOVERY_POLL)

    def _control(self, stop_after: float | None) -> NodeResult:
        """Command steps every ``control.dt`` of wall-clock time until the end."""
        h = self.dt
        result = NodeResult(1, "")
        t0 = time.monotonic()
        k = 0
        while True:
            late = sleep_until_step(t0, k, h)
            if late > h:  # missed steps: skip to the current one
                k += int(late / h)
            t = k * h
            end = self._step(k, t, result)
            if end is not None:
                return self._end(result, *end, t)
            if stop_after is not None and t >= stop_after:
                return self._end(result, 0, f"stopped after {t:.2f} s", t)
            k += 1

    def _step(self, k: int, t: float, result: NodeResult) -> tuple[int, str] | None:
        """Command step ``k`` at control time ``t`` (s); the exit status and reason when
        the node must end (nothing sent then), else None."""
        run, link = self.run_objects, self.link
        taken = link.poll()
        t_taken = time.perf_counter()
        lost = link.silent(self.options.timeout)
        if lost:
            return 1, (f"lost {', '.join(lost)}: no odometry for more than --timeout = "
                       f"{self.options.timeout:g} s")  # fmt: skip
        poses, twists = poses_and_twists(link.latest)
        p, v = control_points(poses, twists, self.unicycle, run.robots.lookahead)
        bad = ~(np.isfinite(p).all(axis=1) & np.isfinite(v).all(axis=1))
        if bad.any():
            who = ", ".join(ns for ns, b in zip(link.robots, bad, strict=True) if b)
            return 1, f"odometry of {who} is not finite"
        stepped = self._last is None or t >= self._next_step - 1e-9
        if stepped:
            self._last = run.controller.step(t, p, v)
            period = 1.0 / self.options.rate
            self._next_step += period * (int((t - self._next_step) / period) + 1)
            result.control_steps += 1
        end = self._end_test(k, t, p, v)
        if end is not None:
            return end
        # between calls, the controller's plan at t (as if it were called every step)
        targets = run.controller.reference(t).targets
        sent = link.send(self._commands(t, p, v, poses, targets))
        result.latency_ms.append((time.perf_counter() - t_taken) * 1e3)
        oldest = min(stamp_ns(o.header.stamp) for o in link.latest)
        result.odom_age_ms.append((time.time_ns() - oldest) * 1e-6)
        if stepped:
            c = self._last
            sent.append(self._publish_status(t, c.done, c.blocked, c.reason, c.path_index))
        self._record(taken + sent)
        return None

    def _end_test(self, k: int, t: float, p: np.ndarray, v: np.ndarray) -> tuple[int, str] | None:
        """The simulator's end test at step ``k`` (time ``t``, s) on the measured ``p``,
        ``v`` (m, m/s): the exit status and reason, or None to go on."""
        run = self.run_objects
        controller, path = run.controller, run.controller.path
        if controller.status.blocked:
            return 1, f"blocked: {controller.status.reason}"
        err, _ = formation_errors(p, run.formation.n_leaders, self._target_map)
        end = run.goal.check(k, t, p, v, err, controller.path_done)
        if end is None:
            return None
        if end.reached and path.reached:
            return 0, f"goal reached at t = {t:.2f} s"
        return 1, end.reason if (end.diverged or path.reached) else path.reason  # as simulate

    def _commands(
        self, t: float, p: np.ndarray, v: np.ndarray, poses: np.ndarray, targets: np.ndarray
    ) -> list[Twist]:
        """Each robot's command for the step from ``t``: the plant's law, filter and
        limits advanced once from the measured ``p``, ``v`` (m, m/s) towards the leader
        ``targets``."""
        plant = self._plant_at(p, v)
        plant.filter_headings = poses[:, 2] if self.unicycle else None
        plant.step(t, targets)
        velocity = plant.v
        robots = self.run_objects.robots
        if self.unicycle:
            lin, omega = unicycle_command(
                poses, velocity, robots.lookahead, robots.v_max, robots.omega_max
            )
            return [twist((a, 0.0), w) for a, w in zip(lin, omega, strict=True)]
        body = rotate(velocity, -poses[:, 2])
        return [twist((x, y)) for x, y in body]

    def _plant_at(self, p: np.ndarray, v: np.ndarray) -> Plant:
        """The command plant with the measured state: the run's law, filter and limits on
        double integrators at the controlled points (for unicycles: their look-ahead
        points, whose velocity :func:`~formation_opt.safety.robots.unicycle_command` then
        turns into wheel commands, as the simulator's unicycle step does)."""
        if self._plant is None:
            run = self.run_objects
            model = replace(run.robots, model="double_integrator")
            self._plant = Plant(run.formation, run.law, run.settings.gains, self.dt, model,
                                run.safety, run.obstacles, p)  # fmt: skip
        self._plant.p = np.array(p, dtype=float)
        self._plant.v = np.array(v, dtype=float)
        return self._plant

    # -- messages ----------------------------------------------------------------------
    def _publish_status(
        self, t: float, done: bool, blocked: bool, reason: str, path_index: int
    ) -> tuple[str, String]:
        msg = String(data=json.dumps({
            "t": round(t, 6), "done": bool(done), "blocked": bool(blocked),
            "reason": reason, "path_index": int(path_index),
        }))  # fmt: skip
        self.status_writer.write(msg)
        return (STATUS_TOPIC, msg)

    def _end(self, result: NodeResult, status: int, reason: str, t: float) -> NodeResult:
        result.status, result.reason, result.t = status, reason, t
        path_index = self._last.path_index if self._last is not None else 0
        blocked = self.run_objects.controller.status.blocked
        self._record([self._publish_status(t, status == 0, blocked, reason, path_index)])
        return result

    def _stop(self) -> None:
        """Zero commands to every robot, wait for their acknowledgement, close the
        recording."""
        try:
            zero = [twist((0.0, 0.0)) for _ in self.link.robots]
            self._record(self.link.send(zero))
            self.participant.flush(STOP_FLUSH)
        finally:
            if self.recorder is not None:
                self.recorder.close()

    def _record(self, messages: list[tuple[str, object]]) -> None:
        if self.recorder is None:
            return
        for topic, msg in messages:
            header = getattr(msg, "header", None)
            self.recorder.write(topic, msg, stamp_ns(header.stamp) if header else None)
