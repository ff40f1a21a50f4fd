"""Atomic outputs and the animation."""

from __future__ import annotations

import pytest
from PIL import Image

from formation_opt.core.atomic_files import atomic_open
from formation_opt.core.errors import ScenarioError
from formation_opt.runs.outputs import prepare_out_dir
from tests.conftest import console_script


def test_interrupted_write_leaves_no_file_and_keeps_the_old_one(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text("old, complete")
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old, complete"
    assert list(tmp_path.iterdir()) == [target]


def test_prepare_out_dir_refuses_a_file_and_a_non_empty_dir(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ScenarioError, match="not a folder"):
        prepare_out_dir(tmp_path / "f", "s")
    with pytest.raises(ScenarioError, match="--force"):
        prepare_out_dir(tmp_path, "s")
    assert prepare_out_dir(tmp_path, "s", force=True) == tmp_path


@pytest.mark.e2e
def test_animate_writes_a_gif(tmp_path):
    out = tmp_path / "run"
    proc = console_script("run", "paper", "--set", "control.t_max=6", "--set", "control.log_every=5",
               "--animate", "--no-plots", "--out", str(out))  # fmt: skip
    assert proc.returncode == 1  # the goal is not reached in 6 s: a failed mission, honestly
    gif = Image.open(out / "animation.gif")
    assert gif.format == "GIF" and gif.n_frames > 10
