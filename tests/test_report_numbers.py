"""Numbers in pages come from result files: `formation-opt report` writes them, and
`--check` fails when a page shows a number its files do not give."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formation_opt.runs import report_numbers as rn
from tests.conftest import cli

ROOT = Path(__file__).resolve().parents[1]


def _tree(tmp_path: Path) -> tuple[Path, Path]:
    reports = tmp_path / "reports"
    (reports / "paper-mpc").mkdir(parents=True)
    (reports / "paper-mpc" / "metrics.json").write_text(
        json.dumps({"time_to_goal": 114.123456789, "success": True, "wall_time_s": 3.2,
                    "solve_time_ms_median": 0.2, "loop_steps_per_s": 9000.0})
    )  # fmt: skip
    (reports / "study").mkdir()
    (reports / "study" / "summary.json").write_text(
        json.dumps({"arms": [{"arm": "mpc", "success_rate": 0.925},
                             {"arm": "heuristic", "success_rate": 0.125}]})
    )  # fmt: skip
    page = (
        "mpc arrives at <!--n paper-mpc:time_to_goal .1f-->0<!--/n--> s "
        "(<!--n paper-mpc:success s-->?<!--/n-->), success "
        "<!--n study:arms[arm=heuristic].success_rate pct.1-->?<!--/n--> %\n"
    )
    (tmp_path / "README.md").write_text(page)
    return tmp_path, reports


def test_collect_fill_and_check(tmp_path):
    root, reports = _tree(tmp_path)
    numbers = rn.collect(reports)
    assert numbers["paper-mpc"] == {"time_to_goal": 114.123, "success": True}  # no timings
    assert rn.check(root, reports) != []
    assert rn.fill(root, reports) == [root / "README.md"]
    text = (root / "README.md").read_text()
    assert ">114.1<" in text and ">true<" in text and ">12.5<" in text
    assert rn.check(root, reports) == []
    (root / "README.md").write_text(text.replace(">114.1<", ">114.2<"))
    (problem,) = rn.check(root, reports)
    assert "paper-mpc:time_to_goal shows '114.2'" in problem and "'114.1'" in problem


def test_absent_result_folders_keep_their_numbers(tmp_path):
    _, reports = _tree(tmp_path)
    rn.collect(reports)
    (reports / "study" / "summary.json").unlink()
    assert "study" in rn.collect(reports)


def test_a_mark_naming_no_number_is_refused_and_nothing_is_written(tmp_path):
    root, reports = _tree(tmp_path)
    rn.collect(reports)
    before = (root / "README.md").read_text()
    (root / "README.md").write_text(
        before + "<!--n study:arms[arm=x].success_rate .1f-->1<!--/n-->"
    )
    with pytest.raises(KeyError, match="0 rows with arm=x"):
        rn.fill(root, reports)
    assert (root / "README.md").read_text().startswith(before)
    assert ">0<" in (root / "README.md").read_text()


def test_the_command_line(tmp_path):
    root, reports = _tree(tmp_path)
    args = ("--reports", str(reports), "--root", str(root))
    assert cli("report", "--check", *args).returncode == 2  # no numbers.json yet
    res = cli("report", *args)
    assert res.returncode == 0, res.stderr
    assert cli("report", "--check", *args).returncode == 0
    (root / "README.md").write_text((root / "README.md").read_text().replace(">12.5<", ">13<"))
    res = cli("report", "--check", *args)
    assert res.returncode == 1 and "study:arms[arm=heuristic].success_rate" in res.stderr


def test_the_committed_pages_show_what_their_result_files_give():
    """Every marked number of README.md, docs/ and reports/ equals reports/numbers.json."""
    reports = ROOT / "reports"
    assert sum(1 for p in rn.pages(ROOT, reports) for _ in rn.marks(p)) > 0
    assert rn.check(ROOT, reports) == []


def test_a_row_is_selected_by_several_fields():
    numbers = {"study": {"comparisons": [
        {"other": "mpc", "metric": "time_to_goal", "mean_diff": 13.4},
        {"other": "mpc", "metric": "path_length", "mean_diff": 2.7},
        {"other": "heuristic-fair", "metric": "time_to_goal", "mean_diff": 1.0},
    ]}}  # fmt: skip
    key = "comparisons[other=mpc,metric=path_length].mean_diff"
    assert rn.lookup(numbers, "study", key) == 2.7
    with pytest.raises(KeyError, match="2 rows with other=mpc"):
        rn.lookup(numbers, "study", "comparisons[other=mpc].mean_diff")
    sweep = {"s": {"sweep": [{"sensing.delay": 0.1, "arm": "mpc", "success_rate": 1.0},
                             {"sensing.delay": 0.2, "arm": "mpc", "success_rate": 0.5}]}}  # fmt: skip
    assert rn.lookup(sweep, "s", "sweep[arm=mpc,sensing.delay=0.2].success_rate") == 0.5
    with pytest.raises(KeyError, match="'metric' is not FIELD=VALUE"):
        rn.lookup(numbers, "study", "comparisons[other=mpc,metric].mean_diff")


def test_a_list_item_is_selected_by_its_position():
    numbers = {"stability": {"loops": [{"name": "leader", "poles": [[-5.0, 0.0], [-4.0, 1.0]]}]}}
    assert rn.lookup(numbers, "stability", "loops[name=leader].poles.1.0") == -4.0
    with pytest.raises(KeyError, match="no item 2"):
        rn.lookup(numbers, "stability", "loops[name=leader].poles.2.0")


def test_percentages_and_percentage_points():
    assert rn.render(0.34, "pct.1") == "34.0"
    assert rn.render(0.34, "pp.1") == "+34.0" and rn.render(-0.01, "pp.1") == "-1.0"
