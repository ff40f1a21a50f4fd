"""What the robots measure and the messages the followers receive (``[sensing]``).

Every step k, before anything moves:

- **Measurement.** Every robot measures its position ``P[k] = p[k] + σ_p n[k]`` and its
  velocity ``W[k] = v[k] + σ_v m[k]``: ``n``, ``m`` are standard Gaussian, one 2-D sample
  per robot and step each. The formation controller is given ``P`` and ``W`` (the
  leaders' own localisation: no delay); a follower's law uses its own ``P`` and ``W``.
- **Messages.** Every robot sends a message ``(P[k], V[k], A[k])``: a follower its
  measured position, its velocity after the law's feedforward jump ``v⁺[k]`` and its
  last acceleration ``a[k−1]``; a leader its measured position, the velocity it moves
  with in this step (plus its velocity noise) and its acceleration of this step. A
  follower uses the message each robot sent ``delay`` steps ago (``sensing.delay =
  delay · control.dt``); before the start every message holds the robot's start
  position, zero velocity and zero acceleration.
- **Dropout.** Each message from robot j to follower i is lost with probability
  ``dropout`` in each step, independently for every pair; follower i then holds the
  last message it received from j.

The messages sit in a ring buffer of ``delay + 1`` steps (memory O(delay · N)); with
dropout every follower also keeps the last message it got from every robot
(O(N_f · N)). The random streams come from children of
``numpy.random.SeedSequence(seed)`` (:data:`SENSING_STREAM`): the follower starts use the
root of that sequence, so turning sensing on does not move them, and each effect has
its own stream (adding dropout leaves the noise samples unchanged).

:class:`~formation_opt.sim.plant.Plant` runs the law on these messages through
:func:`~formation_opt.control.dynamics.follower_feedforward` and
:func:`~formation_opt.control.dynamics.follower_feedback`. When every value is 0 the simulator
gives the plant no model and it runs its plain path
(:func:`~formation_opt.control.dynamics.plant_step` for ideal robots); the sensing path with
no effect gives the same numbers bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Spawn key of the sensing streams under ``SeedSequence(seed)``; their
#: children 0, 1, 2 drive the position noise, the velocity noise and the dropout.
SENSING_STREAM = 1


@dataclass(frozen=True)
class SensingModel:
    """Imperfect sensing of one run (delay in steps).

    Attributes
    ----------
    position_noise
        σ_p: standard deviation of each coordinate of a measured position (m).
    velocity_noise
        σ_v: standard deviation of each coordinate of a measured velocity (m/s).
    delay_steps
        Age of the messages a follower uses (steps of ``control.dt``).
    dropout
        Probability that a message from one robot to one follower is lost in a step.
    seed
        Root seed of the random streams (:data:`SENSING_STREAM`).
    """

    position_noise: float = 0.0
    velocity_noise: float = 0.0
    delay_steps: int = 0
    dropout: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("position_noise", "velocity_noise"):
            x = getattr(self, name)
            if not (np.isfinite(x) and x >= 0):
                raise ValueError(f"{name}: must be a finite standard deviation >= 0, got {x!r}")
        if not isinstance(self.delay_steps, int | np.integer) or self.delay_steps < 0:
            raise ValueError(f"delay_steps: must be an integer >= 0, got {self.delay_steps!r}")
        if not (0 <= self.dropout < 1):
            raise ValueError(f"dropout: must be a probability in [0, 1), got {self.dropout!r}")

    @property
    def active(self) -> bool:
        """Whether any effect is on (else the robots measure and hear the truth)."""
        return bool(
            self.position_noise > 0
            or self.velocity_noise > 0
            or self.delay_steps > 0
            or self.dropout > 0
        )


class Sensors:
    """The measurements and message buffers of one run (module docstring).

    Parameters
    ----------
    model
        The sensing model.
    n_robots, n_leaders
        N and N_l.
    positions
        ``(N, 2)`` start positions (m): the content of every message before the start.

    Notes
    -----
    Per step: :meth:`measure` (any number of times: the samples are drawn once), then
    :meth:`send_positions`, :meth:`send_velocities` and :meth:`advance`.
    """

    def __init__(
        self, model: SensingModel, n_robots: int, n_leaders: int, positions: np.ndarray
    ) -> None:
        self.model = model
        self.n, self.nl = n_robots, n_leaders
        nf = n_robots - n_leaders
        streams = np.random.SeedSequence(model.seed, spawn_key=(SENSING_STREAM,)).spawn(3)
        self._rng_p, self._rng_v, self._rng_drop = (np.random.default_rng(s) for s in streams)
        slots = model.delay_steps + 1
        p0 = np.asarray(positions, dtype=float)
        self._p = np.repeat(p0[None], slots, axis=0)
        self._v = np.zeros((slots, n_robots, 2))
        self._a = np.zeros((slots, n_robots, 2))
        if model.dropout > 0:
            self._held_p = np.repeat(p0[None], nf, axis=0)
            self._held_v = np.zeros((nf, n_robots, 2))
            self._held_a = np.zeros((nf, n_robots, 2))
        self._got: tuple[np.ndarray, np.ndarray] | None = None
        self.k = 0
        self.position_error = np.zeros((n_robots, 2))
        """This step's ``σ_p n`` (m)."""
        self.velocity_error = np.zeros((n_robots, 2))
        """This step's ``σ_v m`` (m/s)."""
        self._measured: tuple[np.ndarray, np.ndarray] | None = None

    def measure(self, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This step's measured positions ``P`` (m) and velocities ``W`` (m/s), ``(N, 2)``
        each, of the true ``p`` and ``v``; drawn at the first call of a step."""
        if self._measured is None:
            m = self.model
            shape = (self.n, 2)
            if m.position_noise > 0:
                self.position_error = m.position_noise * self._rng_p.standard_normal(shape)
                p = p + self.position_error
            if m.velocity_noise > 0:
                self.velocity_error = m.velocity_noise * self._rng_v.standard_normal(shape)
                v = v + self.velocity_error
            self._measured = (p, v)
        return self._measured

    def send_positions(
        self, positions: np.ndarray, accelerations: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Post this step's message positions and accelerations ``(N, 2)``; return the
        positions and accelerations every follower holds, ``(R, N, 2)`` with ``R = 1``
        (all hold the same) or ``N_f`` (with dropout)."""
        m = self.model.delay_steps
        slot, read = self.k % (m + 1), (self.k - m) % (m + 1)
        self._p[slot] = positions
        self._a[slot] = accelerations
        if self.model.dropout <= 0:
            return self._p[read : read + 1], self._a[read : read + 1]
        lost = self._rng_drop.random((self.n - self.nl, self.n)) < self.model.dropout
        self._got = np.nonzero(~lost)
        rows, cols = self._got
        self._held_p[rows, cols] = self._p[read][cols]
        self._held_a[rows, cols] = self._a[read][cols]
        return self._held_p, self._held_a

    def send_velocities(self, velocities: np.ndarray) -> np.ndarray:
        """Post this step's message velocities ``(N, 2)`` (after :meth:`send_positions`:
        a follower's depends on the accelerations it received); return the velocities
        every follower holds, ``(R, N, 2)`` (same messages, same losses)."""
        m = self.model.delay_steps
        slot, read = self.k % (m + 1), (self.k - m) % (m + 1)
        self._v[slot] = velocities
        if self.model.dropout <= 0:
            return self._v[read : read + 1]
        rows, cols = self._got
        self._held_v[rows, cols] = self._v[read][cols]
        return self._held_v

    def advance(self) -> None:
        """End the step: the next :meth:`measure` draws new samples."""
        self.k += 1
        self._measured = None
