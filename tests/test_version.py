"""One version, single-sourced: the package, its metadata and ``--version`` agree."""

from __future__ import annotations

import importlib.metadata
import tomllib
from pathlib import Path

import pytest

import formation_opt
from formation_opt.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


def test_version_option_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"formation-opt {formation_opt.__version__}"


def test_pyproject_reads_the_version_from_the_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project
    assert "version" in project["dynamic"]
    assert importlib.metadata.version("formation-opt") == formation_opt.__version__
