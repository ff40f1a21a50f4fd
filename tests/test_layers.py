"""The package's layering: a module imports only from its own layer or lower ones, in
every ``import`` statement (function bodies and ``TYPE_CHECKING`` blocks included), and
nothing below the scenario layer imports the scenario package or pydantic."""

from __future__ import annotations

import ast
from pathlib import Path

import formation_opt

#: The layers, lowest first.
LAYERS = ("core", "geometry", "planning", "control", "safety", "sim", "scenario",
          "analysis", "runs", "study", "integrations", "cli")  # fmt: skip
ROOT = Path(formation_opt.__file__).parent


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "analysis":
        return "analysis"
    if parts[0] == "formation_opt" and len(parts) > 1 and parts[1] in LAYERS:
        return parts[1]
    return None


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every absolute import in ``path`` (``from a import b`` gives
    ``a`` and ``a.b``: ``b`` may be a module)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.append((node.lineno, node.module))
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return out


def _violations() -> list[str]:
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        own = _layer("formation_opt." + ".".join(path.relative_to(ROOT).with_suffix("").parts))
        if own is None:
            continue
        rank = LAYERS.index(own)
        for line, module in _imports(path):
            other = _layer(module)
            if other is not None and LAYERS.index(other) > rank:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {own} imports {module}")
            if module.split(".")[0] == "pydantic" and rank < LAYERS.index("scenario"):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {own} imports pydantic")
    return bad


def test_no_module_imports_from_a_higher_layer():
    assert _violations() == []


def test_the_check_sees_imports_inside_functions(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from formation_opt.scenario.build import build_run\n")
    assert (2, "formation_opt.scenario.build") in _imports(probe)
