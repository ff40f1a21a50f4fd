"""The compiled kernels of the MPC step equal the NumPy expressions they replace,
bit for bit (the controller's commands must not change with them)."""

from __future__ import annotations

import numpy as np

from formation_opt.control.mpc.lag import lag_measures, throttle
from formation_opt.control.mpc.model import interp_scalar, targets_clearance
from formation_opt.control.mpc.qp_bounds import box_and_rate_bounds
from formation_opt.control.mpc.verify import VerifiedCommand
from formation_opt.core.affine import affine_image, leader_centroid
from formation_opt.geometry.obstacles import clearance_kernel

RNG = np.random.default_rng(7)


def test_interp_scalar_is_numpy_interp():
    """Inside, outside, on every knot and at both ends."""
    xp = np.cumsum(RNG.random(200) + 1e-3)
    fp = RNG.normal(size=200)
    xs = np.r_[RNG.uniform(xp[0] - 3.0, xp[-1] + 3.0, 5000), xp, xp[0], xp[-1]]
    got = np.array([interp_scalar(x, xp, fp) for x in xs])
    np.testing.assert_array_equal(got, np.interp(xs, xp, fp))
    assert np.isnan(interp_scalar(np.nan, xp, fp))


def test_lag_measures_are_the_numpy_formulas():
    n, nl = 7, 3
    targets = RNG.normal(size=(n, 2))
    positions = targets + 0.1 * RNG.normal(size=(n, 2))
    static = RNG.uniform(0.5, 2.0, n)
    clear = np.minimum(static, RNG.uniform(0.5, 2.0, n))
    applied = VerifiedCommand(0.0, np.ones(1), np.zeros(2), np.zeros(2), targets, clear,
                              static, 0.0)  # fmt: skip
    radius, margin, allowance = 0.2, 0.3, 0.25
    lag = lag_measures(positions, applied, clear, radius, margin, nl)
    dev = np.linalg.norm(positions - targets, axis=1)
    assert lag.min_bound == (clear - dev - radius).min()
    assert lag.follower_deviation == dev[nl:].max()
    assert lag.robot_deviation == dev.max()
    slack = (static - (radius + margin) - dev).min()
    assert throttle(lag.slack, allowance) == min(max(slack / allowance, 0.0), 1.0)
    assert throttle(lag.slack, 0.0) == 1.0


def test_centroid_is_numpy_mean():
    points = RNG.normal(size=(9, 2)) * 100.0
    for n in (1, 2, 5, 9):
        assert leader_centroid(points, n) == tuple(points[:n].mean(axis=0))


def test_targets_clearance_is_affine_image_and_clearance():
    offsets = RNG.normal(size=(7, 2))
    centres, radii = RNG.normal(size=(4, 2)) * 5.0, RNG.uniform(0.2, 1.0, 4)
    square = np.array([[3.0, 3.0], [4.0, 3.0], [4.0, 4.0], [3.0, 4.0]])
    start = np.array([0, 4], dtype=np.int64)
    targets, clear, worst = targets_clearance(0.3, -0.2, offsets, 0.7, 0.9, 1.1, centres,
                                              radii, square, start)  # fmt: skip
    want = affine_image(np.array([0.3, -0.2]), offsets, 0.7, 0.9, 1.1)
    np.testing.assert_array_equal(targets, want)
    np.testing.assert_array_equal(clear, clearance_kernel(want, centres, radii, square,
                                                          start, 0.0))  # fmt: skip
    assert worst == clear.min()


def test_box_and_rate_bounds_are_the_numpy_bounds():
    """Boxes with step 0's rate windows, slack rows (free or pinned), rate rows."""
    h, ns, trust, s_min, s_max = 6, 2, 0.4, 0.6, 1.2
    nvk = 3 + ns
    zl = RNG.normal(size=(h, nvk))
    bound, window = np.array([0.5, 0.7]), RNG.uniform(0.01, 0.1, nvk)
    applied, rate = RNG.normal(size=nvk), RNG.uniform(0.05, 0.2, nvk)
    n_var = h * nvk + h - 1
    n_rows = n_var + nvk * (h - 1) + 4
    for first_rate in (True, False):
        for soft in (True, False):
            lv, uv = np.full(n_rows, 7.0), np.full(n_rows, 7.0)
            box_and_rate_bounds(lv, uv, zl, ns, trust, s_min, s_max, bound, window, applied,
                                first_rate, soft, rate, n_var)  # fmt: skip
            lo, hi = np.empty((h, nvk)), np.empty((h, nvk))
            lo[:, 0], hi[:, 0] = zl[:, 0] - trust, zl[:, 0] + trust
            lo[:, 1 : 1 + ns], hi[:, 1 : 1 + ns] = s_min, s_max
            lo[:, -2:], hi[:, -2:] = -bound, bound
            if first_rate:
                lo[0] = np.maximum(lo[0], applied - window)
                hi[0] = np.minimum(hi[0], applied + window)
            nz = h * nvk
            np.testing.assert_array_equal(lv[:nz], (lo - zl).ravel())
            np.testing.assert_array_equal(uv[:nz], (hi - zl).ravel())
            np.testing.assert_array_equal(lv[nz:n_var], 0.0)
            np.testing.assert_array_equal(uv[nz:n_var], np.inf if soft else 0.0)
            d = np.diff(zl, axis=0)
            rc = n_var + nvk * (h - 1)
            np.testing.assert_array_equal(lv[n_var:rc], (-rate - d).T.ravel())
            np.testing.assert_array_equal(uv[n_var:rc], (rate - d).T.ravel())
            np.testing.assert_array_equal(uv[rc:], np.inf)
            np.testing.assert_array_equal(lv[rc:], 7.0)  # left for the clearance rows


def test_the_installed_osqp_has_the_compiled_solver_interface_the_backend_calls():
    """The OSQP backend updates, warm-starts and solves through ``OSQP._solver``: an
    OSQP release without it must fail here, not deep inside a run."""
    import osqp
    import scipy.sparse as sp

    wrapper = osqp.OSQP()
    wrapper.setup(
        sp.csc_matrix(np.eye(1)), np.zeros(1), sp.csc_matrix(np.eye(1)), -np.ones(1),
        np.ones(1), verbose=False,
    )  # fmt: skip
    solver = wrapper._solver
    for name in ("update_data_vec", "update_data_mat", "warm_start", "solve", "info", "solution"):
        assert hasattr(solver, name), name
