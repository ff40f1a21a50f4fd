"""The give-way grid of the optimised controller: its compiled kernels against brute
force, and its plan against the grid's own rules."""

from __future__ import annotations

import numpy as np

from formation_opt.control.mpc.give_way import (
    BLOCKED,
    cost_to_go,
    free_cells,
    give_way,
    near_points,
    viable_cells,
)

RNG = np.random.default_rng(7)
SHAPE = RNG.normal(0.0, 3.0, (7, 2))
CIRCLES = (RNG.uniform(-10, 10, (3, 2)), RNG.uniform(1.0, 4.0, 3), RNG.normal(0.0, 0.7, (3, 2)))


def _cells(origin, cell, half):
    axis = cell * (np.arange(2 * half + 1) - half)
    return np.meshgrid(origin[0] + axis, origin[1] + axis, indexing="ij")


def test_free_cells_match_brute_force_distances():
    origin, cell, half, need = np.array([0.3, -0.7]), 0.4, 20, 1.3
    taus = 0.5 * np.arange(12)
    pad = np.full(12, 0.3)
    pad[0] = 0.0
    centres, radii, vel = CIRCLES
    free = free_cells(origin, cell, half, SHAPE, taus, centres, radii, vel, need, pad)
    gx, gy = _cells(origin, cell, half)
    for k, tau in enumerate(taus):
        c = centres + vel * tau
        dx = gx[..., None, None] + SHAPE[:, 0, None] - c[:, 0]
        dy = gy[..., None, None] + SHAPE[:, 1, None] - c[:, 1]
        clear = (np.hypot(dx, dy) - radii).min(axis=(-1, -2))
        np.testing.assert_array_equal(free[k], clear >= need + pad[k])
    assert 0 < free.sum() < free.size  # the circles block some cells, not all


def test_near_points_and_viability_match_brute_force():
    origin, cell, half = np.array([1.0, 2.0]), 0.5, 15
    pts = RNG.uniform(-6, 6, (9, 2)) + origin
    gx, gy = _cells(origin, cell, half)
    near = near_points(origin, cell, half, pts, 1.2)
    d = np.hypot(gx[..., None] - pts[:, 0], gy[..., None] - pts[:, 1]).min(axis=-1)
    np.testing.assert_array_equal(near, d <= 1.2)
    free = RNG.random((15, 31, 31)) > 0.25
    home2 = RNG.random((31, 31))
    cost = cost_to_go(free, home2)
    ok = np.zeros_like(free)  # brute force: reachable backwards, one cell per axis
    ok[-1] = free[-1]
    for k in range(len(free) - 2, -1, -1):
        grown = np.zeros_like(ok[k + 1])
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                grown |= np.roll(np.roll(np.pad(ok[k + 1], 1), da, 0), db, 1)[1:-1, 1:-1]
        ok[k] = free[k] & grown
    np.testing.assert_array_equal(viable_cells(free), ok)
    np.testing.assert_array_equal(cost < BLOCKED, ok)


def test_plan_stays_free_moves_a_cell_per_step_and_steps_aside_for_a_circle():
    """A circle coming straight at the formation standing on a straight path: standing
    still is not viable, the plan is, starts at the centre, moves at most one cell along
    each axis per step, stays on free cells of the plan grid, and ends up off the path
    (the circle runs along it)."""
    shape = np.array([[0.0, 0.0], [-3.0, 2.0], [-3.0, -2.0]])
    moving = (np.array([[14.0, 0.0]]), np.array([2.0]), np.array([[-0.8, 0.0]]))
    no_static = (np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(1, dtype=np.int64))
    path = np.column_stack([np.arange(-20.0, 20.0, 0.4), np.zeros(100)])
    cell, dt, steps = 0.4, 0.5, 51
    g = give_way(np.zeros(2), 3.0, np.zeros(2), shape, 0.6 * shape, moving, no_static,
                 path, 1.0, 1.3, cell, 30, dt, steps)  # fmt: skip
    assert g.viable(np.zeros(2), 3.0)
    stay = np.zeros((steps, 2))
    assert not g.viable_at(stay, 3.0 + dt * np.arange(steps))
    times = 3.0 + dt * np.arange(steps)
    plan = g.plan(times)
    np.testing.assert_allclose(plan[0], 0.0)
    assert np.abs(np.diff(plan, axis=0)).max() <= cell + 1e-9
    assert g.viable_at(plan, times)
    cells = np.rint(plan / cell).astype(int) + g.half
    assert all(g.free_plan[k, a, b] for k, (a, b) in enumerate(cells))
    assert np.abs(plan[:, 1]).max() > 2.0 + 1.3  # aside: farther than the circle's radius + need


def test_a_centre_off_the_grid_is_not_viable():
    """Free space: every cell is viable, a centre half a cell beyond the grid's edge is
    not (it used to count as the edge cell)."""
    shape = np.array([[0.0, 0.0], [-3.0, 2.0], [-3.0, -2.0]])
    far = (np.array([[500.0, 0.0]]), np.array([1.0]), np.array([[0.0, 0.0]]))
    no_static = (np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(1, dtype=np.int64))
    path = np.column_stack([np.arange(-5.0, 5.0, 0.4), np.zeros(25)])
    cell, half = 0.4, 10
    g = give_way(np.zeros(2), 0.0, np.zeros(2), shape, 0.6 * shape, far, no_static,
                 path, 1.0, 1.3, cell, half, 0.5, 5)  # fmt: skip
    assert g.viable_cells.all()
    edge = half * cell
    assert g.viable(np.array([edge, 0.0]), 0.0)
    assert not g.viable(np.array([edge + 0.6 * cell, 0.0]), 0.0)
    assert not g.viable_at(np.array([[0.0, 0.0], [0.0, -edge - 0.6 * cell]]), np.array([0.0, 0.5]))
