""":class:`MpcController`: the affine parameters from a receding-horizon QP.

Every simulator step (the QP runs at the simulator's rate, ``control.dt``):

1. the path index advances when the measured leader centroid is within
   ``control.ptar_min`` of the commanded centroid target (P(if) plus the shift);
2. the horizon previews the path at the nominal progress rate (one path point per
   ``ln((Δ + p_tar,min)/p_tar,min)/k_j`` seconds), obstacles that can matter within
   the horizon are selected, and the QP (:mod:`~formation_opt.controllers.mpc.qp`) is
   linearised about the previous solution (real-time iteration) and solved;
3. the returned point is accepted only if the solver says optimal, every QP row holds
   within tolerance, and the exact (non-linearised) targets of all N robots keep
   ``robot_radius + margin`` from every obstacle (and the envelope rule, if on);
4. otherwise the same QP with only step 0's obstacle rows is tried; if that fails too
   the last safe targets are held and the path index does not advance
   (``qp_failures`` counts failed solves, ``held_steps`` the steps held).

The run ends blocked when the path index has not advanced for ``affine.block_time``,
or at once when no path exists for the formation at ``s_min`` (the planner reports the
goal unreachable against the inflated obstacles).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from formation_opt.apf import ApfPath, plan_path
from formation_opt.controllers.base import (
    ControlContext,
    Controller,
    ControllerStatus,
    LeaderCommand,
)
from formation_opt.controllers.mpc.backends import QpResult, make_backend
from formation_opt.controllers.mpc.geometry import (
    affine_image,
    candidate_obstacles,
    exact_clearance,
    formation_offsets,
    plan_inflation,
    reach,
)
from formation_opt.controllers.mpc.model import clearance_rows
from formation_opt.controllers.mpc.qp import QpConfig, QpData, QpLayout, StepState
from formation_opt.scenario import Scenario

log = logging.getLogger(__name__)

#: A returned point whose QP rows are violated by more than this is rejected (m, rad).
ROW_TOLERANCE = 1e-5
#: Exact clearance tolerance of the accepted targets (m).
CLEARANCE_TOLERANCE = 1e-9


def _wrap_near(angle: float, ref: float) -> float:
    """``angle`` shifted by a multiple of 2π to lie within π of ``ref``."""
    return ref + math.remainder(angle - ref, 2.0 * math.pi)


class MpcController(Controller):
    """Receding-horizon QP choice of θ, s (or s_par, s_perp) and a centroid shift."""

    name = "mpc"

    # -- planning -------------------------------------------------------------------
    def plan(self, scenario: Scenario) -> ApfPath:
        """APF path against obstacles inflated by :func:`plan_inflation` (unless
        ``affine.plan_inflate`` is false)."""
        centres, radii = scenario.obstacle_arrays()
        settings = scenario.apf
        if scenario.affine.plan_inflate:
            offsets = formation_offsets(np.asarray(scenario.formation.nominal), scenario.n_leaders)
            inflate = plan_inflation(
                offsets, scenario.affine.s_min, scenario.formation.robot_radius,
                scenario.affine.margin,
            )  # fmt: skip
            settings = settings.model_copy(update={"inflate": settings.inflate + inflate})
        return plan_path(scenario.mission.start, scenario.mission.goal, centres, radii, settings)

    # -- set-up ---------------------------------------------------------------------
    def reset(self, context: ControlContext) -> None:
        """Build the QP layout and the persistent solver for this run."""
        sc = context.scenario
        self.scenario = sc
        self.cfg = QpConfig.from_scenario(sc)
        self.n_leaders = sc.n_leaders
        self.offsets = formation_offsets(context.graph.nominal, sc.n_leaders)
        self.layout = QpLayout(self.cfg, self.offsets)
        self.backend = make_backend(
            sc.affine.qp_solver, self.layout, sc.affine.qp_eps, sc.affine.qp_max_iter
        )
        clearance_rows(np.zeros((1, 5)), np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)),
                       np.ones((1, 2)), np.ones(1), 1)  # fmt: skip  (compile outside the timing)
        self.path = np.ascontiguousarray(context.path.points, dtype=float)
        self.path_reached = context.path.reached
        self.path_reason = context.path.reason
        self.centres = np.ascontiguousarray(context.centres, dtype=float)
        self.radii = np.ascontiguousarray(context.radii, dtype=float)
        self.ptar_min = sc.control.ptar_min
        step = sc.apf.step
        self.kj = sc.control.kj
        self.points_per_s = sc.control.kj / math.log((step + self.ptar_min) / self.ptar_min)
        self.reach = reach(self.offsets, self.cfg.s_max, self.cfg.tube, self.cfg.need) + (
            self.cfg.s_rate * self.cfg.h * self.cfg.horizon
        )
        self.settle = sc.metrics.settle_time
        h = self.cfg.horizon
        nvk = self.layout.nvk
        # applied command: θ, scale(s), world shift
        self.theta = 0.0
        self.scales = np.ones(self.layout.n_scale)
        self.shift = np.zeros(2)
        self.index = 0
        self.centre = self.path[0].copy()
        self.targets_all = affine_image(self.centre, self.offsets, 0.0, 1.0, 1.0)
        self.prev: np.ndarray | None = None  # (H, nvk) previous solution
        self._nvk, self._h = nvk, h
        self.t_progress = 0.0
        self._status = ControllerStatus()
        self.step_ms: list[float] = []
        self.iters: list[int] = []
        self.qp_failures = 0
        self.held_steps = 0
        self.advance_refused = 0
        self.fallback_steps = 0
        self.max_deviation = 0.0
        self.last_status = ""

    # -- one step -------------------------------------------------------------------
    def command(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> LeaderCommand:
        """Leader targets for the measured ``positions`` (see module docstring)."""
        t0 = time.perf_counter()
        if t >= self.settle:
            dev = np.linalg.norm(positions - self.targets_all, axis=1)[self.n_leaders :]
            self.max_deviation = max(self.max_deviation, float(dev.max(initial=0.0)))
        if not self._status.blocked:
            if not self.path_reached:
                self._block(f"no passage for the formation at s_min: {self.path_reason}")
            else:
                self._step(t, positions)
        self.step_ms.append((time.perf_counter() - t0) * 1e3)
        return self._command()

    def _step(self, t: float, positions: np.ndarray) -> None:
        p_cm = positions[: self.n_leaders].mean(axis=0)
        last = len(self.path) - 1
        index = self.index
        if t > 0.0 and index < last and np.hypot(*(self.centre - p_cm)) < self.ptar_min:
            index += 1
        # attempts: advance; else stay (rate budget to step 1 = h, shape pulled toward
        # the plan's step 1: "catch up"); else stay with step 0's rows only
        plan1 = None if self.prev is None else self.prev[1].copy()
        attempts = [(index, False, None)]
        if index != self.index:
            attempts.append((self.index, False, plan1))
        attempts.append((self.index, True, None))
        accepted = None
        for n_try, (idx, short, catch_up) in enumerate(attempts):
            st = self._state(idx, p_cm)
            st.short = short
            if catch_up is not None or n_try > 0:
                st.catch_up = catch_up
                st.tau1 = self.cfg.h
            data = self.layout.build(st)
            res = self.backend.solve(data)
            self.iters.append(res.iterations)
            accepted = self._accept(res, data, st)
            if accepted is not None:
                break
            self.qp_failures += 1
            if idx != self.index:
                self.advance_refused += 1
        if accepted is None:
            self.held_steps += 1
            self.prev = None
        else:
            if short:
                self.fallback_steps += 1
                self.prev = None
            else:
                self.prev = accepted
            if idx != self.index:
                self.t_progress = t
            self.index = idx
        if self.index < last and t - self.t_progress > self.scenario.affine.block_time:
            self._block(
                f"no progress for {self.scenario.affine.block_time:g} s at path index "
                f"{self.index} of {last} (t = {t:.2f} s; {self.qp_failures} failed QP solves, "
                f"last failure: {self.last_status or 'none'}): no safe formation within the "
                "bounds reaches the next path point"
            )

    def _state(self, index: int, p_cm: np.ndarray) -> StepState:
        """Preview, references and linearisation point of the step at path ``index``."""
        h, last = self._h, len(self.path) - 1
        # step 0 = now at P(index); step 1 = the next path point, reached when the
        # centroid (ṗ_cm = −k_j (p_cm − c)) is within p_tar,min of the commanded centre;
        # then one step every horizon_dt
        k = np.arange(h)
        ahead = np.where(k > 0, 1 + np.rint((k - 1) * self.cfg.h * self.points_per_s), 0)
        idx = np.minimum(index + ahead.astype(int), last)
        gap = float(np.hypot(*(self.path[index] + self.shift - p_cm))) if index == self.index else (
            float(np.hypot(*(self.path[index] - self.path[max(index - 1, 0)])))
        )
        tau1 = math.log(max(gap, self.ptar_min) / self.ptar_min) / self.kj
        preview = self.path[idx]
        tang = self.path[np.minimum(idx + 1, last)] - self.path[np.maximum(idx - 1, 0)]
        norm = np.linalg.norm(tang, axis=1)
        fallback = np.array([math.cos(self.theta), math.sin(self.theta)])
        tang = np.where(norm[:, None] > 1e-9, tang / np.maximum(norm, 1e-12)[:, None], fallback)
        tang = np.ascontiguousarray(tang)
        # heading references: the heuristic's at k = 0, the path's tangent after
        ref = np.empty(h)
        d0 = preview[0] - p_cm
        prev = self.theta
        ref[0] = (
            _wrap_near(math.atan2(d0[1], d0[0]), prev)
            if math.hypot(*d0) >= self.ptar_min
            else prev
        )
        for j in range(1, h):
            ref[j] = _wrap_near(math.atan2(tang[j, 1], tang[j, 0]), ref[j - 1])
        # applied command in the frame of step 0
        t0v = tang[0]
        n0v = np.array([-t0v[1], t0v[0]])
        applied = np.r_[self.theta, self.scales, self.shift @ t0v, self.shift @ n0v]
        lin = np.tile(applied, (h, 1))
        if self.prev is not None:
            lin[1:] = self.prev[1:]
            for j in range(1, h):
                lin[j, 0] = _wrap_near(lin[j, 0], lin[j - 1, 0])
        ns = self.layout.n_scale
        lin[:, 1 : 1 + ns] = np.clip(lin[:, 1 : 1 + ns], self.cfg.s_min, self.cfg.s_max)
        lin[:, -2:] = np.clip(lin[:, -2:], -self.cfg.tube, self.cfg.tube)
        cand = candidate_obstacles(preview, self.centres, self.radii, self.reach)
        return StepState(
            lin=lin, preview=np.ascontiguousarray(preview), tangents=tang, theta_ref=ref,
            applied=applied, centres=np.ascontiguousarray(self.centres[cand]),
            tau1=max(tau1, self.cfg.dt),
            radii=np.ascontiguousarray(self.radii[cand]),
        )  # fmt: skip

    def _accept(self, res: QpResult, data: QpData, st: StepState) -> np.ndarray | None:
        """The solution ``(H, nvk)`` if it passes every check, applied; else None."""
        if not res.ok or res.dz is None or not np.all(np.isfinite(res.dz)):
            self.last_status = res.status
            return None
        if self.layout.violation(data, res.dz) > ROW_TOLERANCE:
            self.last_status = f"{res.status}, rows violated"
            return None
        z = self.layout.unflatten(data.z_lin + res.dz)
        cfg, ns = self.cfg, self.layout.n_scale
        # project step 0 exactly into its windows (moves it by at most the tolerance)
        w_th, w_s = cfg.theta_rate * cfg.dt, cfg.s_rate * cfg.dt
        theta = float(np.clip(z[0, 0], self.theta - w_th, self.theta + w_th))
        scales = np.clip(z[0, 1 : 1 + ns], self.scales - w_s, self.scales + w_s)
        scales = np.clip(scales, cfg.s_min, cfg.s_max)
        ab = np.clip(z[0, -2:], -cfg.tube, cfg.tube)
        t0v = st.tangents[0]
        shift = ab[0] * t0v + ab[1] * np.array([-t0v[1], t0v[0]])
        centre = st.preview[0] + shift
        s_par, s_perp = (scales[0], scales[-1])
        targets = affine_image(centre, self.offsets, theta, s_par, s_perp)
        if exact_clearance(targets, self.centres, self.radii) < cfg.need - CLEARANCE_TOLERANCE:
            self.last_status = "exact clearance violated"
            return None
        if cfg.envelope:
            d = exact_clearance(centre[None], self.centres, self.radii)
            if d < cfg.k_dmax * max(s_par, s_perp) - 1e-6:
                self.last_status = "envelope violated"
                return None
        self.theta, self.scales, self.shift = theta, scales, shift
        self.centre, self.targets_all = centre, targets
        return z

    def _command(self) -> LeaderCommand:
        nl = self.n_leaders
        s_par, s_perp = float(self.scales[0]), float(self.scales[-1])
        return LeaderCommand(
            self.targets_all[:nl].copy(), self.centre.copy(), float(self.theta), s_par,
            s_perp, int(self.index),
        )  # fmt: skip

    def _block(self, reason: str) -> None:
        log.warning("mpc blocked: %s", reason)
        self._status = ControllerStatus(True, reason)

    # -- reporting ------------------------------------------------------------------
    @property
    def path_done(self) -> bool:
        """True once the index is at the last path point."""
        return self.index == len(self.path) - 1

    @property
    def status(self) -> ControllerStatus:
        """Blocked (with the reason) or not."""
        return self._status

    def stats(self) -> dict:
        """``solve_time_ms`` (median, p99, max of one controller step: data build and
        solve), ``qp_failures`` and diagnostics."""
        ms = np.asarray(self.step_ms) if self.step_ms else np.zeros(1)
        it = np.asarray(self.iters) if self.iters else np.zeros(1)
        return {
            "solve_time_ms": {
                "median": float(np.median(ms)),
                "p99": float(np.percentile(ms, 99)),
                "max": float(ms.max()),
            },
            "qp_failures": int(self.qp_failures),
            "qp_advance_refused": int(self.advance_refused),
            "qp_held_steps": int(self.held_steps),
            "qp_fallback_steps": int(self.fallback_steps),
            "qp_iterations": {"median": float(np.median(it)), "max": int(it.max())},
            "qp_solver": self.backend.name,
            "qp_variables": int(self.layout.n_var),
            "qp_rows": int(self.layout.n_rows),
            "max_follower_deviation_m": float(self.max_deviation),
            "blocked_reason": self._status.reason,
        }
