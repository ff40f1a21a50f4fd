"""Seeded random obstacle fields (for tests, studies and benchmarks).

One scenario per seed: obstacles are drawn uniformly in a square arena, kept apart from
each other and away from the start and goal, so every random choice derives from the
seed (:class:`numpy.random.Generator` on :class:`numpy.random.SeedSequence`).

Kinds of field (:data:`FIELDS`): ``"static"`` circles; ``"moving"``: every other circle
moves at 0.3–1 m/s across the start–goal line; ``"polygons"``: every obstacle is a convex
polygon of 4–7 corners inscribed in its circle (so the gaps between obstacles only grow);
``"mixed"``: a third of each. The extra draws of the non-static kinds come from a
separate stream, so a static field is the same whatever kind is asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_opt.core.catalogue import FormationSpec, paper_formation
from formation_opt.scenario.schema import Scenario, scenario_from_dict

#: Kinds of random field.
FIELDS = ("static", "moving", "polygons", "mixed")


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
    field: str = "static"
    """One of :data:`FIELDS` (module docstring)."""

    def __post_init__(self) -> None:
        if self.field not in FIELDS:
            raise ValueError(f"--field: must be one of {', '.join(FIELDS)}, got {self.field!r}")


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
    obstacles = _vary(obstacles, params.field, start, goal, seed)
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


def _vary(
    circles: list[dict], field: str, start: np.ndarray, goal: np.ndarray, seed: int
) -> list[dict]:
    """The field's kind applied to the drawn circles (module docstring)."""
    if field == "static":
        return circles
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    across = goal - start
    across = np.array([-across[1], across[0]]) / max(float(np.linalg.norm(across)), 1e-9)
    out = []
    for k, ob in enumerate(circles):
        role = k % 3 if field == "mixed" else (k % 2 if field == "moving" else 2)
        if role == 1 and field in ("moving", "mixed"):
            speed = float(rng.uniform(0.3, 1.0))
            side = 1.0 if rng.random() < 0.5 else -1.0
            ang = float(rng.uniform(-0.5, 0.5))
            c, s = math.cos(ang), math.sin(ang)
            d = side * np.array([c * across[0] - s * across[1], s * across[0] + c * across[1]])
            out.append({**ob, "velocity": [round(float(x), 3) for x in speed * d]})
        elif role == 2 and field in ("polygons", "mixed"):
            n = int(rng.integers(4, 8))
            ang = np.sort(2 * np.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n)
            ang += rng.uniform(0, 2 * np.pi)
            c = np.asarray(ob["center"])
            pts = c + ob["radius"] * np.column_stack([np.cos(ang), np.sin(ang)])
            out.append({"polygon": pts.round(3).tolist()})
        else:
            out.append(ob)
    return out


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
