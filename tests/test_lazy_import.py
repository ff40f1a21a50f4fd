"""``import formation_opt`` is light: the heavy dependencies load only with the names that
need them, and every exported name resolves."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import formation_opt
import formation_opt.control
import formation_opt.control.mpc

#: Top-level modules that neither ``import formation_opt`` nor the array API may load.
FORBIDDEN = ("pydantic", "matplotlib", "dask", "scipy.stats", "casadi", "typer", "tomli_w")


def _loaded_after(statement: str, modules: tuple[str, ...] = FORBIDDEN) -> list[str]:
    """Which of ``modules`` are loaded after running ``statement`` in a fresh
    interpreter."""
    code = (
        f"{statement}\nimport json, sys\n"
        f"print(json.dumps(sorted(m for m in {list(modules)!r} if m in sys.modules)))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run(
        [sys.executable, "-P", "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(done.stdout.splitlines()[-1])


def test_import_loads_no_heavy_dependency():
    assert _loaded_after("import formation_opt") == []


def test_array_api_of_the_core_loads_no_heavy_dependency():
    names = "Formation, Obstacles, HeuristicController, FollowerLaw, SafetyFilter, Command"
    more = "unicycle_command, HeuristicSettings, MpcSettings, PlannerSettings"
    assert _loaded_after(f"from formation_opt import {names}, {more}") == []


def test_subpackages_import_nothing_heavy():
    assert _loaded_after("import formation_opt.control, formation_opt.control.mpc") == []


def test_settings_load_no_compiled_code():
    """Settings are plain dataclasses: building them loads neither numba nor scipy."""
    statement = (
        "from formation_opt import HeuristicSettings, MpcSettings, PlannerSettings\n"
        "MpcSettings(s_min=0.5); HeuristicSettings(); PlannerSettings()"
    )
    assert _loaded_after(statement, ("numba", "scipy")) == []


def test_a_study_worker_loads_no_statistics_plotting_or_command_line():
    """A pool worker imports its task function's module: that brings neither the
    summary statistics (scipy.stats) nor figures nor the command line."""
    loaded = _loaded_after("import formation_opt.study.tasks, formation_opt.runs.runner")
    assert {"scipy.stats", "matplotlib", "typer", "dask"}.isdisjoint(loaded)


def test_the_scenario_names_load_their_dependencies_on_use():
    assert "pydantic" in _loaded_after("from formation_opt import load_scenario")


PACKAGES = [formation_opt, formation_opt.control, formation_opt.control.mpc]


@pytest.mark.parametrize("package", PACKAGES, ids=lambda p: p.__name__)
def test_every_exported_name_resolves_and_is_listed(package):
    assert set(package._EXPORTS) <= set(package.__all__)
    for name in package.__all__:
        value = getattr(package, name)
        assert value is not None
        assert name in dir(package)
    module = package.__name__
    namespace: dict = {}
    exec(f"from {module} import {', '.join(package.__all__)}", namespace)
    assert all(namespace[n] is getattr(package, n) for n in package.__all__)


def test_exported_names_are_the_defining_objects():
    from formation_opt.control.heuristic import HeuristicController
    from formation_opt.safety.filter import SafetyFilter

    assert formation_opt.SafetyFilter is SafetyFilter
    assert formation_opt.HeuristicController is HeuristicController
    assert formation_opt.control.HeuristicController is HeuristicController


def test_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        _ = formation_opt.Nope
    with pytest.raises(ImportError):
        exec("from formation_opt import Nope", {})
