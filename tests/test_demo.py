"""`formation-opt demo` end to end (small study), through the console script."""

from __future__ import annotations

import json
import re

import pytest

from tests.conftest import console_script

pytestmark = pytest.mark.e2e


def test_demo_writes_every_part_and_the_index_links_resolve(tmp_path):
    out = tmp_path / "reports"
    proc = console_script(
        "demo", "--out", str(out), "--study-size", "2", "--workers", "1", timeout=900
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for run in ("paper-heuristic", "paper-mpc", "corridor-heuristic", "corridor-mpc"):
        m = json.loads((out / run / "metrics.json").read_text())
        assert m["scenario"] == run.split("-")[0] and m["controller"] == run.split("-")[1]
        assert (out / run / "fig8a_trajectories.png").stat().st_size > 0
    assert json.loads((out / "stability" / "stability.json").read_text())["stable"] is True
    assert "Update rules compared" in (out / "stability" / "stability.md").read_text()
    from formation_opt.cli.demo import STUDY_ARMS, VOLATILE_FILES

    assert (out / "study" / "runs.csv").read_text().count("\n") == 1 + 2 * len(STUDY_ARMS)
    assert "## Ablation" in (out / "study" / "summary.md").read_text()
    ignored = (out / ".gitignore").read_text().split()
    assert set(VOLATILE_FILES) <= set(ignored)
    # wall-clock numbers only in the ignored files
    for path in out.rglob("*"):
        if path.is_file() and path.suffix in (".md", ".csv", ".json", ".toml"):
            if path.name not in ignored:
                text = path.read_text()
                assert "wall_time" not in text and "solve time median" not in text, path
    index = (out / "README.md").read_text()
    for link in re.findall(r"\]\(([^)]+)\)", index):
        assert (out / link).exists(), link
    claims = (out / "paper_claims.md").read_text()
    assert "mean formation error < 0.05" in claims
