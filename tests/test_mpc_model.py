"""The two models of the QP's clearance rows (``affine.model``): the CasADi model
equals the compiled kernel, row by row and at every step of a run."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import formation_opt as fo
from formation_opt.control.mpc.casadi_model import CasadiRows
from formation_opt.control.mpc.model import clearance_rows
from formation_opt.control.mpc.row_models import row_model
from formation_opt.core.settings import MpcSettings
from formation_opt.geometry.obstacles import Obstacles
from formation_opt.scenario.build import formation_of, make_controller
from formation_opt.scenario.schema import load_scenario, scenario_from_dict

TOL = 1e-9
DOORWAY_SECONDS = 6.0


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to TOL, infinities equal."""
    fin = np.isfinite(a)
    return bool(np.array_equal(fin, np.isfinite(b)) and np.array_equal(a[~fin], b[~fin])
                and np.allclose(a[fin], b[fin], rtol=0.0, atol=TOL))  # fmt: skip


def test_importing_the_package_does_not_import_casadi():
    """CasADi is loaded only by the CasADi model: not by the package, nor by a compiled
    controller's whole run set-up, and it is by a CasADi one."""
    code = (
        "import sys, formation_opt\n"
        "from formation_opt.scenario.build import make_controller\n"
        "from formation_opt.scenario.schema import load_scenario\n"
        "make_controller(load_scenario('paper'), 'mpc')\n"
        "print('casadi' in sys.modules)\n"
        "from formation_opt.control.mpc.row_models import row_model\n"
        "row_model('casadi')\n"
        "print('casadi' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()  # fmt: skip
    assert out == ["False", "True"]


def test_unknown_model_is_refused_naming_the_field():
    with pytest.raises(ValueError, match="model: must be one of compiled, casadi"):
        MpcSettings(model="sympy")
    with pytest.raises(ValueError, match="model: must be one of compiled, casadi"):
        row_model("sympy")


@pytest.mark.parametrize("slots", [1, 3, 6])
def test_casadi_rows_equal_compiled_rows(slots):
    """Static and moving circles and convex polygons, more and fewer candidates than
    slots: same gradients, values, valid and moving slots."""
    rng = np.random.default_rng(slots)
    h, n = 6, 5
    lin = np.column_stack(
        [rng.normal(size=h), rng.uniform(0.6, 1.0, (h, 2)), rng.normal(size=(h, 2)) * 0.5]
    )
    preview = np.cumsum(rng.uniform(0.5, 1.0, (h, 2)), axis=0)
    tang = rng.normal(size=(h, 2))
    tang /= np.linalg.norm(tang, axis=1)[:, None]
    offsets = rng.normal(size=(n, 2)) * 3
    centres = rng.normal(size=(4, 2)) * 8
    radii = rng.uniform(0.5, 2.0, 4)
    vel = np.zeros((4, 2))
    vel[2:] = rng.normal(size=(2, 2))
    ahead = np.arange(h) * 0.5
    obs = Obstacles(polygons=[rng.normal(size=(3, 2)) * 2 + c for c in ([6, 2], [-4, 5])])
    ids = np.array([0, 1], dtype=np.int64)
    casadi_rows = CasadiRows()
    cases = [
        (centres, radii, vel, ids),  # 6 candidates
        (centres[:1], radii[:1], vel[:1], ids[:0]),  # 1 circle
        (centres[:0], radii[:0], vel[:0], ids),  # polygons only
        (centres[:0], radii[:0], vel[:0], ids[:0]),  # nothing near
    ]
    for c, r, v, pid in cases:
        args = (lin, preview, tang, offsets, c, r, v, ahead, obs.poly_vertices,
                obs.poly_start, pid, slots)  # fmt: skip
        want = clearance_rows(*args)
        got = casadi_rows(*args)
        assert want[2].sum() == min(slots, len(r) + len(pid)) * h * n
        for a, b in zip(got, want, strict=True):
            assert a.shape == b.shape
            assert _same(a.astype(float), b.astype(float))


def _lockstep(base: dict, seconds: float) -> tuple[int, int]:
    """Run the scenario of ``base`` (a scenario dict) with both models side by side on one plant (the compiled
    controller's commands drive it) and assert, at every step, the same QPs (every
    build: q, A, l, u) and the same commands. Returns the number of controller calls
    and of QP builds with a polygon among the candidates."""
    pair = []
    for model in ("compiled", "casadi"):
        sc = scenario_from_dict({**base, "affine": {**base["affine"], "model": model}})
        ctl = make_controller(sc, "mpc")
        built = []
        build = ctl.layout.build

        def recording_build(st, build=build, built=built):
            data = build(st)
            built.append((data, st.poly_ids is not None and len(st.poly_ids) > 0))
            return data

        ctl.layout.build = recording_build
        pair.append((ctl, built))
    assert isinstance(pair[1][0].layout.rows, CasadiRows)
    assert pair[0][0].layout.rows is clearance_rows
    f = formation_of(sc)
    law = fo.FollowerLaw(f, kind="delayed")
    nl, n = f.n_leaders, f.n_robots
    p = np.asarray(sc.mission.start) + f.nominal - f.nominal[:nl].mean(axis=0)
    v, a = np.zeros((n, 2)), np.zeros((n, 2))
    dt = sc.control.dt
    steps = round(seconds / dt)
    with_polygons = 0
    for k in range(steps):
        t = k * dt
        cmd, other = (ctl.step(t, p, v) for ctl, _ in pair)
        (_, b0), (_, b1) = pair
        assert len(b0) == len(b1), f"t = {t:g} s: different attempts"
        with_polygons += sum(poly for _, poly in b0)
        for (d0, _), (d1, _) in zip(b0, b1, strict=True):
            for field in ("q", "a_csc", "l", "u", "z_lin"):
                assert _same(getattr(d0, field), getattr(d1, field)), f"t = {t:g} s: {field}"
        b0.clear()
        b1.clear()
        assert _same(cmd.targets, other.targets), f"t = {t:g} s: targets"
        assert abs(cmd.theta - other.theta) < TOL and abs(cmd.s_par - other.s_par) < TOL
        acc = np.empty((n, 2))
        acc[:nl] = (5.0 * (cmd.targets - p[:nl]) - v[:nl]) / 0.1
        acc[nl:] = law.accelerations(p, v, a)
        v, a = v + dt * acc, acc
        p = p + dt * v
    return steps, with_polygons


def test_paper_run_same_qp_rows_and_commands_at_every_step():
    """The paper scenario's first 12 s (600 controller calls, 120 QP steps)."""
    assert _lockstep(load_scenario("paper").to_dict(), 12.0)[0] == 600


def test_polygon_run_same_qp_rows_and_commands_at_every_step():
    """The doorway scenario started 12 m before its walls: the first seconds, with
    polygon rows in the QP."""
    base = load_scenario("doorway").to_dict()
    base["mission"] = {**base["mission"], "start": [28.0, 0.0]}
    _, with_polygons = _lockstep(base, DOORWAY_SECONDS)
    assert with_polygons > 0


def test_osqp_row_equilibration():
    """Every row of A divided by its largest |coefficient| (a zero row kept), the
    bounds with it, infinite bounds staying infinite."""
    import scipy.sparse as sp

    from formation_opt.control.mpc.backends import row_scales, scaled_rows

    dense = np.array([[2.0, -8.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.5, -0.25]])
    a = sp.csc_matrix(dense)
    a.eliminate_zeros()
    e = row_scales(a.data, a.indices, 3)
    np.testing.assert_array_equal(e, [1 / 8, 1.0, 2.0])
    lo, up = np.array([-np.inf, -1.0, 1.0]), np.array([4.0, np.inf, 3.0])
    vals, lo_s, up_s = scaled_rows(a.data, a.indices, lo, up, e)
    scaled = sp.csc_matrix((vals, a.indices, a.indptr), shape=(3, 3)).toarray()
    np.testing.assert_array_equal(np.abs(scaled).max(axis=1), [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(scaled, dense * e[:, None])
    np.testing.assert_array_equal(lo_s, [-np.inf, -1.0, 2.0])
    np.testing.assert_array_equal(up_s, [0.5, np.inf, 6.0])
