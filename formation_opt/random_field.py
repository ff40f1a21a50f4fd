"""Seeded random obstacle fields (for tests, studies and benchmarks).

One scenario per seed: obstacles are drawn uniformly in a square arena, kept apart from
each other and away from the start and goal, so every random choice derives from the
seed (:class:`numpy.random.Generator` on :class:`numpy.random.SeedSequence`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_opt.formations import FormationSpec, paper_formation
from formation_opt.scenario import Scenario, scenario_from_dict


@dataclass(frozen=True)
class FieldParams:
    """Parameters of the random field generator.

    Attributes
    ----------
    arena
        Side of the square arena [0, arena]² (m).
    n_obstacles
        (min, max) number of obstacles, drawn uniformly.
    radius
        (min, max) obstacle radius (m).
    min_gap
        Minimum edge-to-edge gap between obstacles (m).
    endpoint_clearance
        Minimum distance from start and goal to any obstacle edge (m).
    start, goal
        Fixed start / goal (m), or None to draw them near opposite corners.
    """

    arena: float = 100.0
    n_obstacles: tuple[int, int] = (6, 14)
    radius: tuple[float, float] = (1.5, 5.0)
    min_gap: float = 4.0
    endpoint_clearance: float = 15.0
    start: tuple[float, float] | None = None
    goal: tuple[float, float] | None = None


def random_scenario(
    seed: int,
    params: FieldParams | None = None,
    formation: FormationSpec | None = None,
    name: str | None = None,
    base: dict | None = None,
) -> Scenario:
    """One random scenario.

    Parameters
    ----------
    seed
        Seed of every random choice (obstacles, start/goal, follower starts).
    params
        Field parameters (default :class:`FieldParams`).
    formation
        Formation (default: the paper's).
    name
        Scenario name (default ``random-<seed>``).
    base
        Extra scenario tables merged in (e.g. ``{"control": {"t_max": 300}}``).
    """
    params = params or FieldParams()
    formation = formation or paper_formation()
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    a = params.arena
    start = np.array(params.start) if params.start else rng.uniform(0.05 * a, 0.2 * a, 2)
    goal = np.array(params.goal) if params.goal else rng.uniform(0.8 * a, 0.95 * a, 2)
    count = int(rng.integers(params.n_obstacles[0], params.n_obstacles[1] + 1))
    obstacles: list[dict] = []
    for _ in range(200 * max(count, 1)):
        if len(obstacles) == count:
            break
        r = float(rng.uniform(*params.radius))
        c = rng.uniform(0.0, a, 2)
        if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) - r < params.endpoint_clearance:
            continue
        if any(
            np.linalg.norm(c - np.array(o["center"])) - r - o["radius"] < params.min_gap
            for o in obstacles
        ):
            continue
        obstacles.append(
            {"center": [round(float(c[0]), 3), round(float(c[1]), 3)], "radius": round(r, 3)}
        )
    data = {
        "name": name or f"random-{seed}",
        "description": f"random field, seed {seed}, {len(obstacles)} obstacles",
        "seed": int(seed),
        "formation": formation.as_table(),
        "mission": {"start": start.round(3).tolist(), "goal": goal.round(3).tolist()},
        "obstacles": obstacles,
        # the paper's ideal robots, as in its simulation; limits and the safety filter
        # are study arms (``mpc-cbf``) or overrides (``--set robots.a_max=3``)
        "robots": {"v_max": math.inf, "a_max": math.inf},
    }
    for table, values in (base or {}).items():
        if isinstance(values, dict):
            data.setdefault(table, {}).update(values)
        else:
            data[table] = values
    return scenario_from_dict(data, source=data["name"])


def random_scenarios(
    n: int, seed: int, params: FieldParams | None = None, **kwargs
) -> list[Scenario]:
    """``n`` scenarios, scenario k seeded by child k of ``SeedSequence(seed)``."""
    children = np.random.SeedSequence(seed).spawn(n)
    return [
        random_scenario(
            int(child.generate_state(1)[0]), params, name=f"random-{seed}-{k:04d}", **kwargs
        )
        for k, child in enumerate(children)
    ]
