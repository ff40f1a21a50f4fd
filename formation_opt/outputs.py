"""Run outputs (contract: "Run outputs"), each written under a temporary name in the
target folder and renamed when complete, so an interrupted run never leaves a
half-written file that looks complete."""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from datetime import datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from formation_opt.errors import ScenarioError
from formation_opt.simulator import SimResult


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; rename it to ``path`` on success only."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(
            fd,
            mode,
            encoding=None if "b" in mode else "utf-8",
            newline="" if "b" not in mode else None,
        ) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path) as fh:
        fh.write(text)


def atomic_save(path: Path, save: Callable[[str], None]) -> None:
    """Call ``save(tmp_path)`` (e.g. a figure's savefig) and rename onto ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        save(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def json_clean(value: Any) -> Any:
    """Recursively replace NaN/inf by ``None`` and numpy scalars and arrays by Python
    values (dict keys become strings), so that strict JSON can be written."""
    if isinstance(value, dict):
        return {str(k): json_clean(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [json_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: Any) -> None:
    """Strict JSON (no NaN), indented, atomically."""
    atomic_write_text(path, json.dumps(json_clean(data), indent=2, allow_nan=False) + "\n")


def prepare_out_dir(out: Path | None, stem: str, force: bool = False) -> Path:
    """The output folder: ``out``, or a new ``runs/<stem>-<timestamp>``.

    Raises
    ------
    ScenarioError
        (field ``--out``) when ``out`` exists, is not empty and ``force`` is False, or is
        a file.
    """
    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"{stem}-{stamp}"
        k = 1
        while out.exists():
            out = Path("runs") / f"{stem}-{stamp}-{k}"
            k += 1
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ScenarioError("--out", f"{out} exists and is not empty; use --force to write into it")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_trajectory_csv(path: Path, result: SimResult) -> None:
    """``t,robot,role,x,y,vx,vy``, one row per robot per logged sample."""
    nl = result.scenario.n_leaders
    k, n = result.positions.shape[:2]
    roles = ["leader" if i < nl else "follower" for i in range(n)]
    t = np.repeat(result.t, n)
    robot = np.tile(np.arange(n), k)
    pos = result.positions.reshape(-1, 2)
    vel = result.velocities.reshape(-1, 2)
    with atomic_open(path) as fh:
        fh.write("t,robot,role,x,y,vx,vy\n")
        fh.writelines(
            f"{t[r]:.6g},{robot[r]},{roles[robot[r]]},{pos[r, 0]:.10g},{pos[r, 1]:.10g},"
            f"{vel[r, 0]:.8g},{vel[r, 1]:.8g}\n"
            for r in range(k * n)
        )


def write_params_csv(path: Path, result: SimResult) -> None:
    """``t,cx,cy,theta,s_par,s_perp,path_index,min_clearance,formation_error`` per sample;
    (cx, cy) is the measured leader centroid, θ and s the commanded parameters."""
    centroid = result.positions[:, : result.scenario.n_leaders].mean(axis=1)
    cols = np.column_stack([result.t, centroid, result.theta, result.s_par, result.s_perp])
    with atomic_open(path) as fh:
        fh.write("t,cx,cy,theta,s_par,s_perp,path_index,min_clearance,formation_error\n")
        for row, idx, clear, err in zip(
            cols, result.path_index, result.min_clearance, result.formation_error, strict=True
        ):
            fh.write(
                f"{row[0]:.6g},{row[1]:.10g},{row[2]:.10g},{row[3]:.12g},{row[4]:.12g},"
                f"{row[5]:.12g},{idx},{clear:.10g},{err:.10g}\n"
            )


def write_path_csv(path: Path, result: SimResult) -> None:
    """The APF path, ``x,y``."""
    with atomic_open(path) as fh:
        fh.write("x,y\n")
        fh.writelines(f"{x:.10g},{y:.10g}\n" for x, y in result.path.points)


def write_run(out_dir: Path, result: SimResult, metrics: dict[str, Any]) -> list[Path]:
    """Write ``scenario.toml``, the three CSVs and ``metrics.json`` (last, so a folder
    with a ``metrics.json`` is a complete run). Returns the paths written."""
    out_dir = Path(out_dir)
    files = {
        "scenario.toml": lambda p: atomic_write_text(p, result.scenario.to_toml()),
        "trajectory.csv": lambda p: write_trajectory_csv(p, result),
        "params.csv": lambda p: write_params_csv(p, result),
        "path.csv": lambda p: write_path_csv(p, result),
        "metrics.json": lambda p: write_json(p, metrics),
    }
    written = []
    for name, write in files.items():
        write(out_dir / name)
        written.append(out_dir / name)
    return written
