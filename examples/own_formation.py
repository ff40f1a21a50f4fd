"""Your own formation: six robots (3 leaders, 3 followers) with a graph of your choice,
checked, then driven through a gap between two obstacles on a plant of your own.

The formation is a hexagon pointing along +x: leaders 0–2 in front, followers 3–5
behind. Each follower listens to three robots that are not on one line (affinely
independent), so its nominal position is an affine combination of theirs. The script
checks the signed Laplacian the package built: ``L @ nominal == 0``, rows that sum to 0,
and follower targets that are the affine image of the leaders. The robots are double
integrators integrated at 100 Hz; the leader controller is called at ``--rate`` Hz.
The gap between the first two obstacles is 10 m, narrower than the formation needs at
full size, so the formation has to shrink.

Run: ``python examples/own_formation.py [--controller mpc|heuristic] [--rate HZ]``
"""

from __future__ import annotations

import argparse

import numpy as np

import formation_opt as fo

#: Nominal positions (m), leaders first.
NOMINAL = [[6.0, 0.0], [2.0, 4.0], [2.0, -4.0], [-2.0, 4.0], [-2.0, -4.0], [-4.0, 0.0]]
#: (i, j): follower i listens to robot j.
EDGES = [(3, 1), (3, 2), (3, 5), (4, 1), (4, 2), (4, 5), (5, 0), (5, 3), (5, 4)]
ROBOT_RADIUS = 0.5  # m


def check_laplacian(formation: fo.Formation) -> None:
    """Raise ``RuntimeError`` unless the formation's signed Laplacian has the properties
    the follower law relies on."""
    lap, r = formation.laplacian, formation.nominal
    nl = formation.n_leaders
    if not np.allclose(lap @ r, 0.0, atol=1e-9):
        raise RuntimeError("L @ nominal != 0: the nominal shape is not an equilibrium")
    if not np.allclose(lap.sum(axis=1), 0.0, atol=1e-9):
        raise RuntimeError("a row of L does not sum to 0")
    if not np.allclose(lap[:nl], 0.0):
        raise RuntimeError("leader rows of L are not zero")
    if abs(np.linalg.det(formation.l_ff)) < 1e-9:
        raise RuntimeError("L_ff is singular")
    a = np.array([[0.8, -0.3], [0.4, 1.2]])  # any affine map of the nominal shape
    b = np.array([10.0, -5.0])
    image = r @ a.T + b
    if not np.allclose(formation.follower_targets(image[:nl]), image[nl:], atol=1e-9):
        raise RuntimeError("follower targets are not the affine image of the leaders")


def main(controller: str = "mpc", rate_hz: float = 10.0) -> tuple[float, float, float]:
    """Drive the formation to the goal.

    Returns
    -------
    (arrival_s, min_clearance_m, min_scale)
        Arrival time (s), smallest robot-to-obstacle clearance over every plant step
        (m, edge to edge) and smallest commanded scale.
    """
    formation = fo.Formation(NOMINAL, n_leaders=3, edges=EDGES, robot_radius=ROBOT_RADIUS)
    check_laplacian(formation)
    obstacles = fo.Obstacles(circles=[((30.0, 7.0), 2.0), ((30.0, -7.0), 2.0), ((48.0, 5.0), 1.5)])
    start, goal = (0.0, 0.0), (65.0, 0.0)
    cls = fo.MpcController if controller == "mpc" else fo.HeuristicController
    ctl = cls(formation, obstacles, start=start, goal=goal, s_min=0.6)
    law = fo.FollowerLaw(formation, kp=0.5, kv=3.0, kind="delayed")

    n, nl = formation.n_robots, formation.n_leaders
    p = np.asarray(start) + formation.nominal - formation.nominal[:nl].mean(axis=0)
    v = np.zeros((n, 2))
    a = np.zeros((n, 2))
    kj, tau = 5.0, 0.1  # leaders: velocity k_j (target − p), reached with lag tau (1/s, s)
    dt, t, t_next = 0.01, 0.0, 0.0
    min_clear, min_scale = np.inf, 1.0
    cmd = None
    while t < 200.0:
        if t >= t_next - 1e-9:
            cmd = ctl.step(t, p, v)
            if cmd.blocked:
                raise RuntimeError(f"controller blocked: {cmd.reason}")
            min_scale = min(min_scale, cmd.s_par, cmd.s_perp)
            if cmd.done and formation.formation_error(p) < 0.05:
                return t, float(min_clear), float(min_scale)
            t_next += 1.0 / rate_hz
        acc = np.empty((n, 2))
        acc[:nl] = (kj * (cmd.targets - p[:nl]) - v[:nl]) / tau
        for i in range(nl, n):
            acc[i] = law.acceleration_of(i, p, v, a)
        v = v + dt * acc
        p = p + dt * v
        a = acc
        t += dt
        min_clear = min(min_clear, float(obstacles.clearance(p, ROBOT_RADIUS).min()))
    raise RuntimeError("goal not reached within 200 s")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=["mpc", "heuristic"], default="mpc")
    ap.add_argument("--rate", type=float, default=10.0, help="control rate (Hz)")
    args = ap.parse_args()
    arrival, clearance, scale = main(args.controller, args.rate)
    print(
        f"goal reached at t = {arrival:.1f} s, min clearance {clearance:.2f} m, "
        f"smallest scale {scale:.2f}"
    )
