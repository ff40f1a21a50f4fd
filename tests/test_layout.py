"""The tree is the architecture: layers that import only downwards, no import cycle, a
package root of a few modules, and a core that loads no application code at run time."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The layers, lowest first: a module may import its own layer and the ones before it.
LAYERS = (
    "core", "geometry", "planning", "control", "spectra", "safety", "sim",  # the core
    "scenario", "analysis", "runs", "study", "integrations", "cli",  # the application
)  # fmt: skip
CORE = LAYERS[: LAYERS.index("sim") + 1]
#: The analysis modules of the loop spectra, which the core's goal test uses too.
SPECTRA = ("analysis.models", "analysis.modes")
#: Third-party packages only the application may load (``control`` is python-control).
APPLICATION_LIBRARIES = ("pydantic", "typer", "tomli_w", "matplotlib", "dask", "control")


def _modules() -> dict[str, Path]:
    out = {}
    for package in ("formation_opt", "analysis"):
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


MODULES = _modules()


def layer_of(module: str) -> str | None:
    """The layer of a project module (the version is core's), ``"api"`` for the package
    root, None for other packages."""
    parts = module.split(".")
    if ".".join(parts[:2]) in SPECTRA:
        return "spectra"
    if parts[0] == "analysis":
        return "analysis"
    if parts[0] != "formation_opt":
        return None
    if len(parts) == 1 or parts[1] == "__main__":
        return "api"
    return "core" if parts[1] == "_version" else parts[1]


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, at the top, inside functions or for type checking."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found


def test_every_module_belongs_to_a_layer():
    for module in MODULES:
        assert layer_of(module) in (*LAYERS, "api"), module
    assert set(SPECTRA) <= set(MODULES)


def test_layers_import_only_downwards():
    upward = []
    for module, path in MODULES.items():
        source = layer_of(module)
        if source == "api":
            continue
        for target in imports_of(path):
            dest = layer_of(target)
            if dest is None:
                continue
            if dest == "api" or LAYERS.index(dest) > LAYERS.index(source):
                upward.append(f"{module} ({source}) imports {target} ({dest})")
    assert not upward, "\n".join(upward)


def test_no_import_cycle():
    graph = {m: {t for t in imports_of(p) if t in MODULES and t != m} for m, p in MODULES.items()}
    done: set[str] = set()

    def visit(module: str, trail: list[str]) -> None:
        if module in trail:
            pytest.fail("import cycle: " + " -> ".join([*trail[trail.index(module) :], module]))
        if module in done:
            return
        for target in sorted(graph[module]):
            visit(target, [*trail, module])
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


def test_the_package_root_holds_few_modules():
    modules = sorted(p.name for p in (ROOT / "formation_opt").glob("*.py"))
    assert len(modules) <= 12, modules
    packages = {p.name for p in (ROOT / "formation_opt").iterdir() if (p / "__init__.py").exists()}
    assert packages == {*LAYERS} - {"analysis", "spectra"}


def test_the_core_loads_no_application_code_at_run_time():
    """Importing every core module loads no application layer nor its libraries."""
    core = [m for m in MODULES if layer_of(m) in CORE]
    code = (
        "import importlib, json, sys\n"
        f"for m in {core!r}: importlib.import_module(m)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    loaded = json.loads(out.stdout)
    application = {f"formation_opt.{name}" for name in LAYERS if name not in CORE}
    bad = [
        m
        for m in loaded
        if m.split(".")[0] in APPLICATION_LIBRARIES
        or (m.split(".")[0] == "analysis" and m not in ("analysis", *SPECTRA))
        or ".".join(m.split(".")[:2]) in application
    ]
    assert not bad, bad


def test_the_check_sees_imports_inside_functions_and_for_type_checking(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from formation_opt.runs import runner\n"
        "def f():\n    from formation_opt.scenario.build import build_run\n"
    )
    found = imports_of(probe)
    assert {"formation_opt.runs.runner", "formation_opt.scenario.build"} <= found


def test_imports_are_absolute():
    """The layering and cycle checks read absolute imports: a relative one would escape."""
    relative = [
        f"{module}:{node.lineno}"
        for module, path in MODULES.items()
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ImportFrom) and node.level
    ]
    assert not relative, relative
