"""The ROS 2 link: message types and their CDR layout, frames, the simulated robots, the
recording and the command line (cheap); and, marked e2e, real processes exchanging DDS
messages over the loopback interface only (``CYCLONEDDS_URI`` = ``LOOPBACK_CONFIG``, a
domain id private to the test run)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from formation_opt.integrations.ros2 import messages as m
from formation_opt.integrations.ros2.dds import LOOPBACK_CONFIG, dds_topic
from formation_opt.integrations.ros2.frames import (
    control_points,
    odometry,
    poses_and_twists,
    rotate,
    yaw_of,
    yaw_quaternion,
)
from formation_opt.integrations.ros2.recorder import Recorder
from formation_opt.integrations.ros2.sim_robots import VelocityRobots
from formation_opt.safety.robots import lookahead_points, unicycle_step
from formation_opt.sim.plant import RobotModel
from tests.conftest import cli


@pytest.fixture(autouse=True)
def _loopback_only(monkeypatch):
    """Every participant any test here might open stays on the loopback interface."""
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CONFIG)


TYPES = list(m.ROS_NAMES)


def _sample(cls: type) -> object:
    """A message of ``cls`` with a distinct non-default value in every field."""
    values = iter(range(1, 1000))
    fields = {}
    for f in dataclasses.fields(cls):
        default = getattr(cls(), f.name)
        if isinstance(default, str):
            fields[f.name] = f"frame_{next(values)}"
        elif isinstance(default, list):
            fields[f.name] = [float(next(values)) + 0.25 for _ in default]
        elif isinstance(default, int | float):
            fields[f.name] = type(default)(next(values))
        else:
            fields[f.name] = _sample(type(default))
    return cls(**fields)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_every_type_is_named_as_ros2_maps_it_and_round_trips(cls):
    pkg, _, name = m.ROS_NAMES[cls].split("/")
    assert cls.__idl_typename__ == f"{pkg}::msg::dds_::{name}_"
    msg = _sample(cls)
    assert cls.deserialize(msg.serialize()) == msg


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_fields_are_in_the_msg_order_and_encode_as_ros2_cdr(cls):
    ros_name = m.ROS_NAMES[cls]
    msg_fields = [line.split()[1] for line in m.MSG_DEFINITIONS[ros_name].splitlines()]
    assert [f.name for f in dataclasses.fields(cls)] == msg_fields
    text = m.schema_text(ros_name)
    msg = _sample(cls)
    encoded = serialize_dynamic(ros_name, text)[ros_name](msg)
    assert msg.serialize() == encoded  # the bytes a ROS 2 node writes for this message
    decoded = generate_dynamic(ros_name, text)[ros_name](msg.serialize())
    assert cls.deserialize(encoded) == msg
    assert [f for f in decoded.__slots__] == msg_fields


def test_cdr_layout_little_endian_with_alignment():
    time_ = m.Time(sec=-3, nanosec=7).serialize()
    assert time_ == b"\x00\x01\x00\x00" + struct.pack("<iI", -3, 7)
    header = m.Header(stamp=m.Time(sec=1, nanosec=2), frame_id="ab").serialize()
    assert header[4:] == struct.pack("<iII", 1, 2, 3) + b"ab\x00"
    pwc = m.PoseWithCovariance().serialize()
    assert len(pwc) == 4 + 8 * (3 + 4 + 36)
    # Odometry: header (stamp 8, frame_id "world" 4 + 6), child_frame_id aligned to 4,
    # then the doubles aligned to 8 from the start of the payload.
    odom = m.Odometry(header=m.Header(frame_id="world"), child_frame_id="r/base_link")
    body = odom.serialize()[4:]
    assert body[18:20] == b"\x00\x00" and struct.unpack_from("<I", body, 20) == (12,)
    assert body[24:36] == b"r/base_link\x00" and len(body) == 40 + 8 * (7 + 36 + 6 + 36)


def test_a_schema_lists_every_type_it_uses_once():
    text = m.schema_text("nav_msgs/msg/Odometry")
    sections = [s.splitlines()[1] for s in text.split("=" * 80)[1:]]
    assert sorted(sections) == sorted(
        f"MSG: {n.replace('/msg/', '/')}"
        for n in (
            "std_msgs/msg/Header", "builtin_interfaces/msg/Time",
            "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Pose",
            "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion",
            "geometry_msgs/msg/TwistWithCovariance", "geometry_msgs/msg/Twist",
            "geometry_msgs/msg/Vector3",
        )
    )  # fmt: skip


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.9, math.pi - 1e-9])
def test_yaw_quaternion_round_trip(yaw):
    q = yaw_quaternion(yaw)
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)
    assert math.isclose(yaw_of(q), yaw, abs_tol=1e-9)


def test_odometry_twist_is_in_the_body_frame():
    pose = np.array([1.0, 2.0, 0.5])
    world_v = np.array([[0.3, -0.4]])
    body = rotate(world_v, np.array([-pose[2]]))[0]
    msg = odometry("r", pose, np.array([body[0], body[1], 0.0]))
    poses, twists = poses_and_twists([msg])
    p, v = control_points(poses, twists, unicycle=False, lookahead=0.2)
    np.testing.assert_allclose(p, pose[None, :2])
    np.testing.assert_allclose(v, world_v, atol=1e-12)
    assert msg.child_frame_id == "r/base_link" and msg.header.frame_id == "world"


def test_unicycle_control_point_velocity_matches_its_motion():
    poses = np.array([[0.0, 0.0, 0.3], [1.0, -1.0, -2.0]])
    lin, omega, h = np.array([0.8, -0.2]), np.array([0.5, 1.5]), 1e-6
    twists = np.column_stack([lin, np.zeros(2), omega])
    p, v = control_points(poses, twists, unicycle=True, lookahead=0.25)
    moved = lookahead_points(unicycle_step(poses, lin, omega, h), 0.25)
    np.testing.assert_allclose(p, lookahead_points(poses, 0.25))
    np.testing.assert_allclose(v, (moved - p) / h, atol=1e-5)


def test_simulated_robots_obey_velocity_commands_within_their_limits():
    ideal = VelocityRobots(RobotModel(), np.zeros((2, 2)), 0.1)
    ideal.step(np.array([[1.0, -2.0, 0.0], [0.0, 0.5, 0.0]]))
    np.testing.assert_allclose(ideal.poses[:, :2], [[0.1, -0.2], [0.0, 0.05]])
    limited = VelocityRobots(RobotModel(v_max=2.0, a_max=1.0), np.zeros((1, 2)), 0.1)
    limited.step(np.array([[5.0, 0.0, 0.0]]))
    assert math.isclose(limited.twists[0, 0], 0.1)  # a_max × dt
    uni = VelocityRobots(RobotModel("unicycle", v_max=1.0, omega_max=0.5), np.zeros((1, 2)), 0.1)
    uni.step(np.array([[3.0, 0.0, 2.0]]))
    np.testing.assert_allclose(uni.twists[0], [1.0, 0.0, 0.5])
    np.testing.assert_allclose(uni.poses, unicycle_step(np.zeros((1, 3)), [1.0], [0.5], 0.1))


def test_recording_appears_only_when_closed_and_decodes_as_ros2(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path)
    rec.write("/robot0/odom", odometry("robot0", np.array([1.0, 2.0, 0.0]), np.zeros(3)))
    rec.write("/formation/status", m.String(data='{"t": 0}'))
    assert not path.exists()
    rec.close()
    rec.close()
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
    got = _decoded(path)
    assert [(t, s) for t, s, _ in got] == [
        ("/robot0/odom", "nav_msgs/msg/Odometry"), ("/formation/status", "std_msgs/msg/String")
    ]  # fmt: skip
    assert got[0][2].pose.pose.position.y == 2.0 and got[1][2].data == '{"t": 0}'


def _decoded(path: Path) -> list[tuple[str, str, object]]:
    """``(topic, schema name, decoded message)`` of every message in the MCAP file."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(c.topic, s.name, d) for s, c, _, d in reader.iter_decoded_messages()]


def test_topic_names_map_as_ros2_does():
    assert dds_topic("/robot0/cmd_vel") == "rt/robot0/cmd_vel"


def test_missing_dds_exits_2_saying_how_to_install(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "cyclonedds" else real(name)
    )
    for command in ("ros2", "ros2-sim"):
        res = cli(command, "paper")
        assert res.returncode == 2
        assert res.stderr.strip().splitlines() == [
            "formation-opt: error: the ROS 2 link needs cyclonedds: pip install '.[ros2]'"
        ]


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--robots", "a,b"], "--robots"),
        (["--robots", "a,b,c,d,e,f,9g"], "--robots"),
        (["--robots", "a,a,b,c,d,e,f"], "--robots"),
        (["--domain", "233"], "--domain"),
        (["--rate", "0"], "--rate"),
        (["--rate", "51"], "--rate"),  # control.dt = 0.02 s
        (["--timeout", "0"], "--timeout"),
        (["--cmd-type", "twist_covariance"], "--cmd-type"),
        (["--controller", "pid"], "--controller"),
    ],
)
def test_node_refuses_bad_options_naming_them(args, field):
    res = cli("ros2", "paper", *args)
    assert res.returncode == 2
    assert res.stderr.startswith(f"formation-opt: error: {field}: ")
    assert len(res.stderr.strip().splitlines()) == 1


def test_simulated_robots_refuse_an_unknown_lost_robot():
    res = cli("ros2-sim", "paper", "--lose", "robot9@1")
    assert res.returncode == 2 and "--lose: 'robot9' is not one of the robots" in res.stderr


def test_the_command_line_starts_without_dds():
    """``cli/main`` imports ``ros2_commands``, whose module level imports neither DDS nor
    MCAP nor the link (they load when a command runs)."""
    import ast

    import formation_opt.cli.ros2_commands as commands

    tree = ast.parse(Path(commands.__file__).read_text())
    top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    names = [a.name for n in top if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in top if isinstance(n, ast.ImportFrom)]
    assert names and not [
        n for n in names if n.split(".")[0] in ("cyclonedds", "mcap", "mcap_ros2")
        or n.startswith("formation_opt.integrations")
    ]  # fmt: skip


# -- the node in this process, on a stand-in for DDS ------------------------------------


class FakeReader:
    def __init__(self) -> None:
        self.queue: list[object] = []

    def take(self, N: int = 1) -> list[object]:
        out, self.queue = self.queue[:N], self.queue[N:]
        return out


class FakeWriter:
    def __init__(self) -> None:
        self.sent: list[object] = []

    def write(self, msg: object) -> None:
        self.sent.append(msg)


class FakeParticipant:
    """The :class:`~formation_opt.integrations.ros2.dds.Participant` interface, in memory."""

    def __init__(self) -> None:
        self.readers: dict[str, FakeReader] = {}
        self.writers: dict[str, FakeWriter] = {}

    def reader(self, topic: str, msg_type: type) -> FakeReader:
        return self.readers.setdefault(topic, FakeReader())

    def writer(self, topic: str, msg_type: type) -> FakeWriter:
        return self.writers.setdefault(topic, FakeWriter())

    def flush(self, timeout: float) -> None:
        pass


def _node(
    timeout: float, record: Path | None = None, sets: tuple[str, ...] = (), cmd_type="twist",
    controller: str = "heuristic",
):  # fmt: skip
    from formation_opt.integrations.ros2.node import FormationNode, NodeOptions
    from formation_opt.scenario.build import build_run
    from formation_opt.scenario.schema import load_scenario

    run = build_run(load_scenario("paper", list(sets)), controller)
    fake = FakeParticipant()
    names = tuple(f"robot{i}" for i in range(7))
    options = NodeOptions(names, timeout=timeout, cmd_type=cmd_type, record=record)
    return FormationNode(run, fake, options), fake, run


def _publish_start(
    fake: FakeParticipant, run, robots: range, shift: np.ndarray | None = None
) -> None:
    """One odometry message per robot of ``robots``: at rest at its start, plus ``shift``."""
    for i in robots:
        pose = np.append(run.start_positions[i] + (0.0 if shift is None else shift[i]), 0.0)
        fake.readers[f"/robot{i}/odom"].queue.append(odometry(f"robot{i}", pose, np.zeros(3)))


def test_node_names_the_robots_it_never_heard_from_and_stops_all():
    node, fake, run = _node(timeout=0.1)
    _publish_start(fake, run, range(5))
    result = node.run()
    assert (result.status, result.reason) == (
        2, "no odometry from robot5, robot6 within --timeout = 0.1 s"
    )  # fmt: skip
    for i in range(7):
        assert fake.writers[f"/robot{i}/cmd_vel"].sent == [m.Twist()]


def test_node_commands_the_leader_law_then_stops_all_when_odometry_goes_quiet(tmp_path):
    node, fake, run = _node(timeout=0.5, record=tmp_path / "r.mcap")
    shift = np.random.default_rng(1).uniform(-0.5, 0.5, size=(7, 2))
    _publish_start(fake, run, range(7), shift)
    commands = []
    step = run.controller.step
    run.controller.step = lambda *a: commands.append(step(*a)) or commands[-1]
    result = node.run()
    assert result.status == 1
    assert result.reason == "lost robot0, robot1, robot2, robot3, robot4, robot5, robot6: " \
        "no odometry for more than --timeout = 0.5 s"  # fmt: skip
    first = commands[0]  # at t = 0, from the shifted start
    assert result.control_steps == len(commands) >= 1
    kj = run.settings.kj
    for i in range(3):  # ideal leaders: v = −k_j (p − p^tar)
        sent = fake.writers[f"/robot{i}/cmd_vel"].sent
        assert len(sent) >= 2 and sent[-1] == m.Twist()
        want = -kj * (run.start_positions[i] + shift[i] - first.targets[i])
        assert np.linalg.norm(want) > 0.1
        np.testing.assert_allclose([sent[0].linear.x, sent[0].linear.y], want, rtol=1e-9)
    status = [json.loads(s.data) for s in fake.writers["/formation/status"].sent]
    assert status[0] == {"t": 0.0, "done": False, "blocked": False, "reason": "",
                         "path_index": first.path_index}  # fmt: skip
    assert status[-1]["reason"] == result.reason
    recorded = {t for t, _, _ in _decoded(tmp_path / "r.mcap")}
    assert recorded == {f"/robot{i}/{k}" for i in range(7) for k in ("odom", "cmd_vel")} | {
        "/formation/status"
    }


def test_node_sends_the_plan_at_every_step_between_the_controller_calls():
    """Between two calls the leaders' targets are the controller's plan at the step's
    time (the MPC's moves), not the last command's targets held."""
    node, fake, run = _node(timeout=0.4, controller="mpc")
    _publish_start(fake, run, range(7))
    calls, plans = [], []
    step, reference = run.controller.step, run.controller.reference
    run.controller.step = lambda *a: calls.append(step(*a)) or calls[-1]
    run.controller.reference = lambda t: plans.append(reference(t)) or plans[-1]
    assert node.run().status == 1
    sent = fake.writers["/robot0/cmd_vel"].sent[:-1]  # the last is the stop
    assert len(sent) == len(plans) > len(calls) >= 2
    p0 = run.start_positions[0]
    for msg, plan in zip(sent, plans, strict=True):  # ideal leaders: v = −k_j (p − p^tar)
        want = -run.settings.kj * (p0 - plan.targets[0])
        np.testing.assert_allclose([msg.linear.x, msg.linear.y], want, rtol=1e-9, atol=1e-12)
    held = [c.targets[0] for c in calls]
    moved = [plan for plan in plans if not any(np.allclose(plan.targets[0], h) for h in held)]
    assert moved  # some steps between calls: the plan, not a held target


def test_node_drives_unicycle_look_ahead_points_by_the_leader_law_with_stamped_commands():
    node, fake, run = _node(
        0.3, sets=("robots.model=unicycle", "robots.omega_max=inf"), cmd_type="twist_stamped"
    )
    ell = run.robots.lookahead
    yaw = np.linspace(-2.0, 2.5, 7)
    for i in range(7):
        pose = np.append(run.start_positions[i], yaw[i])
        fake.readers[f"/robot{i}/odom"].queue.append(odometry(f"robot{i}", pose, np.zeros(3)))
    commands = []
    step = run.controller.step
    run.controller.step = lambda *a: commands.append(step(*a)) or commands[-1]
    assert node.run().status == 1
    for i in range(3):  # the look-ahead point moves at −k_j (p − p^tar)
        first = fake.writers[f"/robot{i}/cmd_vel"].sent[0]
        assert isinstance(first, m.TwistStamped)
        assert first.header.frame_id == f"robot{i}/base_link"
        lin, omega, th = first.twist.linear.x, first.twist.angular.z, yaw[i]
        assert first.twist.linear.y == 0.0
        moved = lin * np.array([np.cos(th), np.sin(th)]) + omega * ell * np.array(
            [-np.sin(th), np.cos(th)]
        )
        point = run.start_positions[i] + ell * np.array([np.cos(th), np.sin(th)])
        want = -run.settings.kj * (point - commands[0].targets[i])
        assert np.linalg.norm(want) > 0.1
        np.testing.assert_allclose(moved, want, rtol=1e-9, atol=1e-12)


# -- real processes over DDS (loopback only) ------------------------------------------

#: A domain id of this test run's own (the RTPS ports of 0 .. 232 are all valid).
DOMAIN = 120 + os.getpid() % 100


class Processes:
    """Child processes of one test, each killed at the end if still running."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp = tmp_path
        self.children: list[subprocess.Popen] = []
        self.env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(sys.path),
            "CYCLONEDDS_URI": LOOPBACK_CONFIG,
        }

    def start(self, name: str, *args: str) -> subprocess.Popen:
        """``formation-opt ARGS`` in a new process, its output into ``name.out/.err``."""
        out = open(self.tmp / f"{name}.out", "w")
        err = open(self.tmp / f"{name}.err", "w")
        child = subprocess.Popen(
            [sys.executable, "-m", "formation_opt", *args], stdout=out, stderr=err, env=self.env
        )
        child.logs = (out, err)  # type: ignore[attr-defined]
        self.children.append(child)
        return child

    def wait(self, child: subprocess.Popen, timeout: float) -> tuple[int, str, str]:
        """Exit status, stdout and stderr of ``child`` (killed after ``timeout`` s)."""
        try:
            code = child.wait(timeout)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(10)
            raise
        for f in child.logs:  # type: ignore[attr-defined]
            f.close()
        out, err = (Path(f.name).read_text() for f in child.logs)  # type: ignore[attr-defined]
        return code, out, err

    def stop(self, child: subprocess.Popen, sig: int = signal.SIGINT) -> int:
        """Send ``sig`` to ``child``; its exit status (killed after 20 s)."""
        if child.poll() is None:
            child.send_signal(sig)
        return self.wait(child, 20)[0]

    def close(self) -> None:
        for child in self.children:
            if child.poll() is None:
                child.kill()
                child.wait(10)


@pytest.fixture
def procs(tmp_path):
    p = Processes(tmp_path)
    yield p
    p.close()


def _wait_for(path: Path, text: str, timeout: float) -> None:
    """Wait until ``path`` holds ``text`` (at most ``timeout`` s)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f"{path.name} never said {text!r} within {timeout} s")


class CommandListener:
    """A third participant, in the test process, that keeps the last ``cmd_vel`` each
    robot received."""

    def __init__(self, monkeypatch, domain: int, robots: list[str]) -> None:
        monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CONFIG)  # before the domain exists
        from formation_opt.integrations.ros2.dds import Participant, cmd_topic, take_all

        self._take = take_all
        self.participant = Participant(domain)
        self.readers = {ns: self.participant.reader(cmd_topic(ns), m.Twist) for ns in robots}
        self.last: dict[str, m.Twist] = {}
        self.count = 0

    def poll(self) -> None:
        for ns, reader in self.readers.items():
            samples = self._take(reader)
            if samples:
                self.last[ns] = samples[-1]
                self.count += len(samples)


ROBOTS = [f"robot{i}" for i in range(7)]


@pytest.mark.e2e
def test_paper_reaches_its_goal_through_the_link_and_the_recording_decodes(procs, tmp_path):
    """The whole paper scenario in real time (about 2 min at the default 10 Hz)."""
    record = tmp_path / "paper.mcap"
    sim = procs.start("sim", "ros2-sim", "paper", "--domain", str(DOMAIN))
    _wait_for(tmp_path / "sim.err", "Ctrl-C to stop", 60)
    node = procs.start("node", "ros2", "paper", "--domain", str(DOMAIN), "--record", str(record))
    code, out, err = procs.wait(node, 400)
    assert code == 0, err
    assert out.startswith("goal reached at t = ")
    assert procs.stop(sim, signal.SIGTERM) == 143
    got = _decoded(record)
    topics = {t for t, _, _ in got}
    assert topics == {f"/{ns}/{k}" for ns in ROBOTS for k in ("odom", "cmd_vel")} | {
        "/formation/status"
    }
    assert {s for t, s, _ in got if t.endswith("/odom")} == {"nav_msgs/msg/Odometry"}
    status = [json.loads(d.data) for t, _, d in got if t == "/formation/status"]
    assert set(status[0]) >= {"t", "done", "blocked", "reason", "path_index"}
    assert status[-1]["done"] and not status[-1]["blocked"]
    times = [s["t"] for s in status[:-1]]
    assert 0.08 < np.median(np.diff(times)) < 0.12  # each control step at 10 Hz
    last_cmd = {t: d for t, _, d in got if t.endswith("/cmd_vel")}
    assert all(d.linear.x == d.linear.y == d.angular.z == 0.0 for d in last_cmd.values())
    goal = np.array([90.0, 95.0])
    last_odom = {t: d for t, _, d in got if t.endswith("/odom")}
    leaders = [last_odom[f"/robot{i}/odom"].pose.pose.position for i in range(3)]
    centroid = np.mean([[p.x, p.y] for p in leaders], axis=0)
    assert np.linalg.norm(centroid - goal) < 1.0


@pytest.mark.e2e
def test_a_robot_that_stops_publishing_stops_the_node_with_zero_commands(
    procs, tmp_path, monkeypatch
):
    listener = CommandListener(monkeypatch, DOMAIN + 1, ROBOTS)
    sim = procs.start(
        "sim", "ros2-sim", "paper", "--domain", str(DOMAIN + 1), "--lose", "robot4@20"
    )
    _wait_for(tmp_path / "sim.err", "Ctrl-C to stop", 60)
    node = procs.start("node", "ros2", "paper", "--domain", str(DOMAIN + 1), "--timeout", "1")
    end = time.monotonic() + 60
    while node.poll() is None and time.monotonic() < end:
        listener.poll()
        time.sleep(0.02)
    code, _, err = procs.wait(node, 30)
    time.sleep(0.5)
    listener.poll()
    assert code == 1, err
    assert err.strip().splitlines()[-1] == (
        "formation-opt: lost robot4: no odometry for more than --timeout = 1 s"
    )
    assert listener.count > 7 * 20  # it was driving them before
    assert set(listener.last) == set(ROBOTS)
    for cmd in listener.last.values():
        assert (cmd.linear.x, cmd.linear.y, cmd.angular.z) == (0.0, 0.0, 0.0)
    assert procs.stop(sim) == 130


@pytest.mark.e2e
def test_a_robot_never_heard_from_is_named_and_the_node_exits_2(procs, tmp_path):
    sim = procs.start("sim", "ros2-sim", "paper", "--domain", str(DOMAIN + 2), "--lose", "robot6@0")
    _wait_for(tmp_path / "sim.err", "Ctrl-C to stop", 60)
    node = procs.start("node", "ros2", "paper", "--domain", str(DOMAIN + 2), "--timeout", "3")
    code, _, err = procs.wait(node, 60)
    assert code == 2
    assert err.strip().splitlines()[-1] == (
        "formation-opt: no odometry from robot6 within --timeout = 3 s"
    )
    assert procs.stop(sim) == 130


@pytest.mark.e2e
def test_sigterm_stops_the_node_with_zero_commands_and_keeps_the_recording(procs, tmp_path):
    record = tmp_path / "stopped.mcap"
    sim = procs.start("sim", "ros2-sim", "paper", "--domain", str(DOMAIN + 3))
    _wait_for(tmp_path / "sim.err", "Ctrl-C to stop", 60)
    node = procs.start(
        "node", "ros2", "paper", "--domain", str(DOMAIN + 3), "--record", str(record),
        "--cmd-type", "twist",
    )  # fmt: skip
    _wait_for(tmp_path / "node.err", "waiting for odometry", 60)
    time.sleep(4)
    assert procs.stop(node, signal.SIGTERM) == 143
    got = _decoded(record)
    last_cmd = {t: d for t, _, d in got if t.endswith("/cmd_vel")}
    assert set(last_cmd) == {f"/{ns}/cmd_vel" for ns in ROBOTS}
    assert all(d.linear.x == d.linear.y == 0.0 for d in last_cmd.values())
    assert any(t == "/robot0/odom" for t, _, _ in got)
    assert procs.stop(sim) == 130


@pytest.mark.e2e
def test_a_blocked_controller_stops_the_node_with_zero_commands_and_the_reason(
    procs, tmp_path, monkeypatch
):
    listener = CommandListener(monkeypatch, DOMAIN + 4, ROBOTS)
    sim = procs.start("sim", "ros2-sim", "blocked", "--domain", str(DOMAIN + 4))
    _wait_for(tmp_path / "sim.err", "Ctrl-C to stop", 60)
    node = procs.start("node", "ros2", "blocked", "--controller", "mpc", "--domain",
                       str(DOMAIN + 4))  # fmt: skip
    code, _, err = procs.wait(node, 90)
    time.sleep(0.5)
    listener.poll()
    assert code == 1, err
    assert err.strip().splitlines()[-1].startswith("formation-opt: blocked: no passage")
    assert set(listener.last) == set(ROBOTS)
    assert all(c.linear.x == c.linear.y == 0.0 for c in listener.last.values())
    assert procs.stop(sim) == 130
