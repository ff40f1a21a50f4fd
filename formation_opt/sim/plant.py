"""The simulated robots: the leaders' and followers' laws, the optional safety filter,
the limits, and the robot model, one step at a time (``docs/method.md``, "Robots").

Every step at time t with leader targets p_l^tar:

1. every robot's commanded acceleration: the leaders' limited law towards their held
   targets (:class:`~formation_opt.sim.leader_law.LeaderLaw`: ``(v_l − v)/h`` towards
   ``v_l = −k_j (p − p^tar)`` — with a finite ``a_max`` capped at
   ``sqrt(2 a_max ‖p − p^tar‖)``, the speed from which the leader can still stop at its
   target, so it never overshoots — limited as in step 3), then the followers'
   distributed law (:func:`~formation_opt.control.dynamics.follower_accelerations`) with those
   leader accelerations as the measured ones;
2. the safety filter, if any, changes it as little as possible to keep every pair and
   every robot–obstacle pair ``separation`` apart (:class:`~formation_opt.safety.filter.
   SafetyFilter`);
3. the limits: the applied acceleration is the command norm-saturated to ``a_max`` and
   such that the next speed stays within ``v_max``
   (:func:`~formation_opt.safety.robots.limit_acceleration`) — a commanded value beyond a limit
   is never applied;
4. the robot model moves: a double integrator ``v ← v + h a``, ``p ← p + h v``
   (semi-implicit Euler); a unicycle turns the look-ahead point's new velocity into
   (v, ω) (:func:`~formation_opt.safety.robots.unicycle_command`, limited to v_max and
   omega_max and, from the last step's (v, ω), to a_max along its heading and at its
   look-ahead point: ``formation_opt.safety.robots``, "Unicycle limits") and moves along
   the arc (:func:`~formation_opt.safety.robots.unicycle_step`); the controllers and the
   follower law see the look-ahead points. A unicycle whose (v, ω) the acceleration
   limits changed counts as saturated.

With no limit (``inf``), no filter and double integrators this is exactly
:func:`~formation_opt.control.dynamics.plant_step`, the paper's ideal model, which is used then.

Sensing (:mod:`formation_opt.sim.sensing`): with a :class:`~formation_opt.sim.sensing.
SensingModel` the followers' law of step 1 runs on what they measure and receive — its
own measured position and velocity now, every other robot's message ``delay`` steps
old, held over lost messages — through :func:`~formation_opt.control.dynamics.
follower_feedforward` and :func:`~formation_opt.control.dynamics.follower_feedback`, the two
halves of :func:`~formation_opt.control.dynamics.follower_accelerations`. :meth:`Plant.measure`
is what the formation controller is given. The leaders' tracking law, the safety filter,
the limits and the robot model act on the true state: they are the robot itself, and
the noise reaches the leaders through the targets their controller computes from its
measurements. The state (``p``, ``v``, ``a``, what the run records) is always the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from formation_opt.control.dynamics import (
    LawMatrices,
    follower_accelerations,
    follower_feedback,
    follower_feedforward,
    leader_velocities,
    plant_step,
)
from formation_opt.control.reference import Reference
from formation_opt.core.formation import Formation
from formation_opt.geometry.obstacles import Obstacles
from formation_opt.safety.filter import SafetyFilter
from formation_opt.safety.robots import (
    limit_unicycle_into,
    limited_velocity,
    lookahead_points,
    unicycle_command,
    unicycle_step,
)
from formation_opt.sim.leader_law import LeaderLaw
from formation_opt.sim.sensing import SensingModel, Sensors

#: An applied acceleration further than this from the command counts as saturated (m/s²).
SATURATION_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RobotModel:
    """The robots' model and limits (the scenario's ``[robots]``)."""

    model: str = "double_integrator"
    v_max: float = math.inf
    a_max: float = math.inf
    omega_max: float = math.inf
    lookahead: float = 0.2

    @property
    def ideal(self) -> bool:
        """Double integrators without limits: the paper's model."""
        return (
            self.model == "double_integrator" and math.isinf(self.v_max) and math.isinf(self.a_max)
        )


@dataclass
class PlantStats:
    """What the plant measured over a run."""

    max_speed: float = 0.0
    """Largest robot speed (m/s; a unicycle's axle speed)."""
    max_acceleration: float = 0.0
    """Largest applied acceleration (m/s²; a unicycle's look-ahead point)."""
    max_omega: float = 0.0
    """Largest unicycle turn rate (rad/s)."""
    saturated: int = 0
    """Robot-steps whose applied acceleration differs from the command."""
    robot_steps: int = 0
    """Robot-steps simulated."""
    effort: float = 0.0
    """∑ ‖a‖² h over robots and steps (m²/s³)."""


class Plant:
    """The robots of one run, their state and their laws (see the module docstring).

    Parameters
    ----------
    formation
        The formation.
    law
        The follower law's matrices.
    gains
        ``(k_p, k_v, k_j)``.
    dt
        Step h (s).
    robots
        Model and limits.
    safety
        The safety filter, or None.
    obstacles
        The obstacles (at t = 0; moving circles are moved to each step's time).
    positions
        ``(N, 2)`` start positions of the robots' centres (m); unicycles start heading
        along +x, their look-ahead point ``lookahead`` ahead.
    sensing
        Imperfect sensing, or None: the robots measure and hear the exact state (a
        model with no effect takes the sensing path all the same, with the same result).
    """

    def __init__(
        self,
        formation: Formation,
        law: LawMatrices,
        gains: tuple[float, float, float],
        dt: float,
        robots: RobotModel,
        safety: SafetyFilter | None,
        obstacles: Obstacles,
        positions: np.ndarray,
        sensing: SensingModel | None = None,
    ) -> None:
        self.formation, self.law, self.dt = formation, law, dt
        self.kp, self.kv, self.kj = gains
        self.robots, self.safety, self.obstacles = robots, safety, obstacles
        self.leader_law = LeaderLaw(self.kj, robots.v_max, robots.a_max, dt, tau=dt)
        """The leaders' law (the ideal model's compiled step is the same law)."""
        n = formation.n_robots
        self.unicycle = robots.model == "unicycle"
        self.ideal = robots.ideal and safety is None
        self.inputs = (np.zeros(n), np.zeros(n))
        """A unicycle's ``(v, ω)`` of the last step, ``(N,)`` each (m/s, rad/s)."""
        self.filter_headings: np.ndarray | None = None
        """``(N,)`` headings (rad) given to a unicycle safety filter when this plant has
        no poses of its own (a double-integrator plant of unicycles' look-ahead points,
        as the ROS 2 node's command plant); the caller sets them every step."""
        if self.unicycle:
            self.poses = np.column_stack([positions, np.zeros(n)])
            self.p = lookahead_points(self.poses, robots.lookahead)
        else:
            self.poses = None
            self.p = np.array(positions, dtype=float)
        self.v = np.zeros((n, 2))
        self.a = np.zeros((n, 2))
        self._a_nom = np.zeros((n, 2))
        self._lff = np.ascontiguousarray(formation.l_ff)
        self._lfl = np.ascontiguousarray(formation.l_fl)
        self.stats = PlantStats()
        self.last_leaders_limited = 0
        """Leaders whose acceleration a limit changed in the last :meth:`step`."""
        self.last_filter_active = 0
        """Robots whose command the safety filter changed in the last :meth:`step`."""
        self.sensors = None if sensing is None else Sensors(sensing, n, formation.n_leaders, self.p)

    @property
    def centres(self) -> np.ndarray:
        """``(N, 2)`` the robots' disc centres (m): the axle centre of a unicycle."""
        return self.p if self.poses is None else self.poses[:, :2]

    @property
    def headings(self) -> np.ndarray | None:
        """``(N,)`` unicycle headings (rad), or None."""
        return None if self.poses is None else self.poses[:, 2]

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """This step's measured positions (m) and velocities (m/s), ``(N, 2)`` each (the
        look-ahead points of unicycles): what the formation controller is given. The
        true state without sensing."""
        if self.sensors is None:
            return self.p, self.v
        return self.sensors.measure(self.p, self.v)

    def step(self, t: float, targets: np.ndarray) -> None:
        """Advance all robots by one step from time ``t`` towards leader ``targets``."""
        m, h = self.law, self.dt
        st = self.stats
        n = len(self.p)
        st.robot_steps += n
        if self.ideal and self.sensors is not None:
            self._ideal_sensed_step(targets)
            return
        if self.ideal:
            plant_step(self.p, self.v, self.a, targets, self.formation.n_leaders, self._lff,
                       self._lfl, m.gain, m.ff_leaders, m.ff_followers, m.impulse, self.kp,
                       self.kv, self.kj, h)  # fmt: skip
            self._record(self.v, self.a)
            return
        r = self.robots
        nl = self.formation.n_leaders
        zero = np.zeros((nl, 2))
        held = Reference(t, targets, zero, zero)  # the targets held over the step
        al, wanted = self.leader_law.accelerations(self.p, self.v, held, wanted=True)
        leader_limited = np.abs(al - wanted).max(axis=1) > SATURATION_TOLERANCE
        st.saturated += int(leader_limited.sum())
        self._a_nom[:nl] = al
        if self.sensors is None:
            follower_accelerations(self.p, self.v, self.a, al, self.v[:nl] + h * al, nl,
                                   self._lff, self._lfl, m.gain, m.ff_leaders, m.ff_followers,
                                   m.impulse, self.kp, self.kv, h, self._a_nom[nl:])  # fmt: skip
        else:
            self._sensed_followers(al, self.v[:nl] + h * al, self._a_nom[nl:])
        command = self._a_nom
        if self.safety is not None:
            headings = self.headings if self.poses is not None else self.filter_headings
            command = self.safety.filter(self.p, self.v, command, self.obstacles, t=t,
                                         headings=headings)  # fmt: skip
            self.last_filter_active = int(np.count_nonzero(self.safety.last_active))
        v_next, applied = limited_velocity(self.v, command, r.a_max, r.v_max, h)
        limited = np.abs(applied - command).max(axis=1) > SATURATION_TOLERANCE
        st.saturated += int(limited.sum())
        self.last_leaders_limited = int(np.count_nonzero(leader_limited | limited[:nl]))
        if not self.unicycle:
            self.v = v_next
            self.p = self.p + h * self.v
            self.a = applied
            self._record(self.v, applied)
            return
        wanted = self.v + h * applied
        lin, omega = unicycle_command(self.poses, wanted, r.lookahead, r.v_max, r.omega_max)
        if math.isfinite(r.a_max):
            free = (lin.copy(), omega.copy())
            limit_unicycle_into(*self.inputs, lin, omega, r.v_max, r.a_max, r.lookahead, h)
            changed = (lin != free[0]) | (omega != free[1])
            changed[:nl] &= ~leader_limited
            st.saturated += int(np.count_nonzero(changed & ~limited))
        self.poses = unicycle_step(self.poses, lin, omega, h)
        self.inputs = (lin, omega)
        p_new = lookahead_points(self.poses, r.lookahead)
        v_new = (p_new - self.p) / h
        self.a = (v_new - self.v) / h
        self.p, self.v = p_new, v_new
        st.max_omega = max(st.max_omega, float(np.abs(omega).max(initial=0.0)))
        self._record(np.column_stack([lin, np.zeros_like(lin)]), self.a)

    def _ideal_sensed_step(self, targets: np.ndarray) -> None:
        """:func:`~formation_opt.control.dynamics.plant_step` with the followers' law on the
        sensed messages (same integration, in the same order)."""
        h, nl = self.dt, self.formation.n_leaders
        vl = leader_velocities(self.p, targets, self.kj)
        al = (vl - self.v[:nl]) / h
        af = np.empty((len(self.p) - nl, 2))
        self._sensed_followers(al, vl, af)
        self.a[nl:] = af
        self.v[nl:] += h * af
        self.p[nl:] += h * self.v[nl:]
        self.a[:nl] = al
        self.v[:nl] = vl
        self.p[:nl] += h * vl
        self._record(self.v, self.a)

    def _sensed_followers(self, al: np.ndarray, vl: np.ndarray, out: np.ndarray) -> None:
        """The followers' law on what they measure and receive (module docstring) into
        ``out`` ``(N_f, 2)``, given the leaders' accelerations ``al`` and velocities ``vl``
        of this step (true: the leaders' own commands); ends the sensing step."""
        s, m, h = self.sensors, self.law, self.dt
        nl = self.formation.n_leaders
        pm, wm = s.measure(self.p, self.v)
        acc = np.empty_like(self.a)
        acc[:nl] = al
        acc[nl:] = self.a[nl:]
        msg_p, msg_a = s.send_positions(pm, acc)
        nf = len(out)
        ff, v_plus = np.empty((nf, 2)), np.empty((nf, 2))
        follower_feedforward(msg_a, wm[nl:], nl, m.ff_leaders, m.ff_followers, m.impulse, h,
                             ff, v_plus)  # fmt: skip
        vel = np.empty_like(self.v)
        vel[:nl] = vl + s.velocity_error[:nl]
        vel[nl:] = v_plus
        msg_v = s.send_velocities(vel)
        follower_feedback(pm[nl:], v_plus, msg_p, msg_v, nl, self._lff, self._lfl, m.gain,
                          self.kp, self.kv, ff, out)  # fmt: skip
        s.advance()

    def _record(self, speed_vectors: np.ndarray, accelerations: np.ndarray) -> None:
        st = self.stats
        speed, acc, a2 = motion_extremes(speed_vectors, accelerations)
        st.max_speed = max(st.max_speed, speed)
        st.max_acceleration = max(st.max_acceleration, acc)
        st.effort += a2 * self.dt


@numba.njit(cache=True)
def motion_extremes(
    velocities: np.ndarray, accelerations: np.ndarray
) -> tuple[float, float, float]:
    """Largest speed (m/s) and acceleration norm (m/s²) over robots, and ∑‖a‖² (m²/s⁴)."""
    vmax = 0.0
    amax2 = 0.0
    total = 0.0
    for i in range(velocities.shape[0]):
        v2 = velocities[i, 0] ** 2 + velocities[i, 1] ** 2
        a2 = accelerations[i, 0] ** 2 + accelerations[i, 1] ** 2
        vmax = max(vmax, v2)
        amax2 = max(amax2, a2)
        total += a2
    return math.sqrt(vmax), math.sqrt(amax2), total
