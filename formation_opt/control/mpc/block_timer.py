"""When the optimised controller gives up: ``affine.block_time`` without progress.

Progress is the centre advancing along the path; waiting for lagging robots (the lag
governor throttling) also counts, but only for up to ``WAIT_BLOCK_FACTOR ×
block_time`` in a row. Waiting for a moving circle is no blockage: when the time runs
out and the last solve wanted to advance and could not while a moving circle was
about (a *stall*), that step is solved once more without the moving circles; if it
would have advanced, the timer starts again.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

#: Waiting for lagging robots counts as progress for at most this many block_time in a row.
WAIT_BLOCK_FACTOR = 3.0


class BlockTimer:
    """The time of the last progress.

    Parameters
    ----------
    block_time
        Time without progress after which the controller is blocked (s).

    Attributes
    ----------
    t_progress
        Time of the last progress (s).
    stall
        The arguments of the last solve's step if it stalled with a moving circle
        about (None otherwise).
    """

    def __init__(self, block_time: float) -> None:
        self.block_time = block_time
        self.t_progress = 0.0
        self._t_wait: float | None = None  # since when the lag governor has been waiting
        self.stall: tuple[Any, ...] | None = None

    def record(self, t: float, advanced: bool, waiting: bool) -> None:
        """Book a call at time ``t`` (s) that ``advanced`` along the path, or was
        ``waiting`` for lagging robots."""
        if advanced:
            self.t_progress, self._t_wait = t, None
        elif waiting:
            if self._t_wait is None:
                self._t_wait = t
            if t - self._t_wait <= WAIT_BLOCK_FACTOR * self.block_time:
                self.t_progress = t
        else:
            self._t_wait = None

    def expired(self, t: float) -> bool:
        """Whether ``block_time`` has passed since the last progress at time ``t`` (s)."""
        return t - self.t_progress > self.block_time

    def blocked(self, t: float, done: bool, would_advance: Callable[..., bool]) -> bool:
        """Whether the controller is blocked at time ``t`` (s): the path is not ``done``
        and ``block_time`` has passed since the last progress. A stall is first retried
        with ``would_advance(*stall)`` (the step without the moving circles): if it
        would advance, the timer starts again."""
        if done or not self.expired(t):
            return False
        if self.stall is not None:
            if would_advance(*self.stall):
                self.t_progress = t
            self.stall = None
        return self.expired(t)

    def reason(self, t: float, sigma: float, length: float, index: int, failures: int,
               last_failure: str) -> str:  # fmt: skip
        """Why the controller is blocked at time ``t`` (s), at arc length ``sigma`` of
        ``length`` (m; path point ``index``), after ``failures`` failed solves, the last
        for ``last_failure``."""
        return (
            f"no progress for {self.block_time:g} s at arc length {sigma:.2f} of "
            f"{length:.2f} m (path index {index}, t = {t:.2f} s; {failures} failed QP "
            f"solves, last failure: {last_failure or 'none'}): no safe formation within "
            "the bounds moves on along the path"
        )
