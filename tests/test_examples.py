"""Every script under ``examples/`` and every Python code block of the README runs.

Both are end-to-end (marker ``e2e``): examples run as subprocesses, the way a user runs
them, and the README's blocks run whole missions. An example whose imports need an
optional extra that is not installed is skipped, with the reason. Examples listed in
``EXPECTED`` also have their printed result checked. Any other example must exit 0 and
print something.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import formation_opt as fo

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))

_ARRIVAL = r"goal reached at t = (?P<t>[0-9.]+) s"
#: example → (arguments, pattern of its result line, check of the matched numbers).
EXPECTED = {
    "robot_loop.py": [
        ([], _ARRIVAL, lambda m: float(m["t"]) < 300.0),
        (["--filter"], _ARRIVAL, lambda m: float(m["t"]) < 300.0),
    ],
    "own_formation.py": [
        (
            [],
            _ARRIVAL + r", min clearance (?P<c>-?[0-9.]+) m, smallest scale (?P<s>[0-9.]+)",
            # the 10 m gap is narrower than the full-size formation needs: it must shrink,
            # and no robot may touch an obstacle
            lambda m: float(m["t"]) < 200.0 and float(m["c"]) > 0.0 and float(m["s"]) < 1.0,
        ),
    ],
}


def _missing_modules(script: Path) -> list[str]:
    """Top-level modules the script imports that are not installed."""
    tree = ast.parse(script.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return sorted(n for n in names if importlib.util.find_spec(n) is None)


def _safety_filter_available() -> bool:
    try:
        fo.SafetyFilter(robot_radius=0.5, a_max=3.0, v_max=2.0, separation=0.1)
    except (AttributeError, NotImplementedError):
        return False
    return True


def _cases():
    for script in EXAMPLES:
        for args, pattern, check in EXPECTED.get(script.name, [([], None, None)]):
            label = " ".join([script.name, *args])
            yield pytest.param(script, args, pattern, check, id=label)


@pytest.mark.e2e
@pytest.mark.parametrize(("script", "args", "pattern", "check"), list(_cases()))
def test_example_runs(script, args, pattern, check):
    missing = _missing_modules(script)
    if missing:
        pytest.skip(f"{script.name} needs {', '.join(missing)} (an optional extra)")
    if "--filter" in args and not _safety_filter_available():
        pytest.skip("formation_opt.SafetyFilter is not available yet")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    if pattern is None:
        assert proc.stdout.strip(), f"{script.name} printed nothing"
        return
    match = re.search(pattern, proc.stdout)
    assert match, f"unexpected output: {proc.stdout!r}"
    assert check(match), match.group(0)


def test_every_example_is_found():
    """The examples the README points to exist (so the test above runs them)."""
    assert {"robot_loop.py", "own_formation.py"} <= {p.name for p in EXAMPLES}


def _readme_blocks() -> list[tuple[str, str]]:
    """Each ```python block of the README and the line the README says it prints
    ("It prints `…`" right after the block; "" when it says none)."""
    text = (ROOT / "README.md").read_text()
    pattern = r"^```python\n(.*?)^```\n(?:\nIt prints `([^`]*)`)?"
    return re.findall(pattern, text, flags=re.S | re.M)


def test_readme_has_python_blocks():
    assert _readme_blocks(), "README.md has no ```python block"


@pytest.mark.e2e
@pytest.mark.parametrize("index", range(len(_readme_blocks())))
def test_readme_python_block_runs(index, tmp_path, monkeypatch, capsys):
    """Each ```python block of the README runs without error, in a fresh namespace (in a
    scratch folder, in case it writes files), and prints what the README says it prints."""
    code, printed = _readme_blocks()[index]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"README.md python block {index}", "exec"), {"__name__": "__main__"})
    out = capsys.readouterr().out
    if printed:
        assert out.strip().splitlines()[-1] == printed


def _readme_example_outputs() -> list[tuple[list[str], list[str]]]:
    """Each ``python examples/…`` command of the README's shell blocks that is followed
    by what it prints (lines ``#   …``): the command's words and those lines."""
    found, lines = [], (ROOT / "README.md").read_text().splitlines()
    for k, line in enumerate(lines):
        if not line.startswith("python examples/"):
            continue
        printed = []
        for nxt in lines[k + 1 :]:
            if not nxt.startswith("#   "):
                break
            printed.append(nxt[4:])
        if printed:
            found.append((line.split("#")[0].split()[1:], printed))
    return found


def test_the_readme_shows_example_outputs():
    assert _readme_example_outputs(), "README.md shows no example's output"


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("words", "printed"),
    _readme_example_outputs(),
    ids=[" ".join(words) for words, _ in _readme_example_outputs()],
)
def test_the_readme_shows_what_an_example_prints(words, printed):
    script = ROOT / words[0]
    missing = _missing_modules(script)
    if missing:
        pytest.skip(f"{script.name} needs {', '.join(missing)} (an optional extra)")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, str(script), *words[1:]],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.rstrip().splitlines() == printed
