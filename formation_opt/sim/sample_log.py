"""The simulator's sample buffers: they grow as samples arrive (capacity doubling), so a
run's memory follows the samples it actually logs, not ``control.t_max``."""

from __future__ import annotations

from typing import Any

import numpy as np

#: Samples the buffers hold before they first grow.
INITIAL_CAPACITY = 256


class SampleLog:
    """Logged samples of a run: time, states, commanded parameters, error, clearance.

    Parameters
    ----------
    n, nl
        Number of robots N and leaders N_l.
    capacity
        Initial number of samples.
    """

    def __init__(self, n: int, nl: int, capacity: int = INITIAL_CAPACITY) -> None:
        self.k = 0
        self._shapes = {
            "t": (),
            "positions": (n, 2),
            "velocities": (n, 2),
            "leader_accel": (nl, 2),
            "params": (4,),  # theta, s_par, s_perp, path_index
            "centroid_target": (2,),
            "err": (),
            "err_ms": (),
            "clear": (),
            "flags": (2,),  # leaders limited, robots the filter changed
        }
        self._buf = {name: np.empty((capacity, *shape)) for name, shape in self._shapes.items()}
        self._has_headings = False

    @property
    def capacity(self) -> int:
        """Samples the buffers hold now."""
        return len(self._buf["t"])

    def _grow(self) -> None:
        size = 2 * self.capacity
        for name, old in self._buf.items():
            new = np.empty((size, *old.shape[1:]))
            new[: self.k] = old[: self.k]
            self._buf[name] = new

    def record(self, t: float, p: np.ndarray, v: np.ndarray, al: np.ndarray, cmd: Any,
               err: float, err_ms: float, clear: float,
               headings: np.ndarray | None = None, leaders_limited: int = 0,
               filter_active: int = 0) -> None:  # fmt: skip
        """Append one sample (``cmd`` has ``theta``, ``s_par``, ``s_perp``,
        ``path_index`` and ``centroid``; ``err`` the formation error (m), ``err_ms`` its
        mean square over followers (m²); ``headings`` ``(N,)``, rad, for unicycles;
        ``leaders_limited`` and ``filter_active`` the number of leaders whose acceleration
        a limit changed and of robots whose command the safety filter changed in the step
        that led to this state)."""
        if headings is not None and not self._has_headings:
            self._buf["headings"] = np.empty((self.capacity, len(headings)))
            self._has_headings = True
        if self.k == self.capacity:
            self._grow()
        k, b = self.k, self._buf
        b["t"][k] = t
        b["positions"][k] = p
        b["velocities"][k] = v
        b["leader_accel"][k] = al
        b["params"][k] = (cmd.theta, cmd.s_par, cmd.s_perp, cmd.path_index)
        b["centroid_target"][k] = cmd.centroid
        b["err"][k] = err
        b["err_ms"][k] = err_ms
        b["clear"][k] = clear
        b["flags"][k] = (leaders_limited, filter_active)
        if self._has_headings:
            b["headings"][k] = headings
        self.k += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples as :class:`~formation_opt.sim.simulator.SimResult` fields (copies)."""
        k, b = self.k, self._buf
        return {
            "t": b["t"][:k].copy(),
            "positions": b["positions"][:k].copy(),
            "velocities": b["velocities"][:k].copy(),
            "leader_accel": b["leader_accel"][:k].copy(),
            "theta": b["params"][:k, 0].copy(),
            "s_par": b["params"][:k, 1].copy(),
            "s_perp": b["params"][:k, 2].copy(),
            "path_index": b["params"][:k, 3].astype(int),
            "centroid_target": b["centroid_target"][:k].copy(),
            "formation_error": b["err"][:k].copy(),
            "formation_error_ms": b["err_ms"][:k].copy(),
            "min_clearance": b["clear"][:k].copy(),
            "leaders_limited": b["flags"][:k, 0].astype(int),
            "filter_active": b["flags"][:k, 1].astype(int),
            "headings": b["headings"][:k].copy() if self._has_headings else None,
        }
