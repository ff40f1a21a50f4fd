"""Numbers in Markdown pages that come from result files, never typed by hand.

A page marks each generated number as

.. code-block:: markdown

    time to goal <!--n paper-heuristic:time_to_goal .1f-->105.0<!--/n--> s

``SOURCE:KEY FORMAT``: ``SOURCE`` is a result folder's path relative to the reports
folder (``paper-heuristic``, ``acceptance/study200``), ``KEY`` a dotted path into that
folder's numbers (``time_to_goal``; in lists of tables ``arms[arm=mpc].success_rate``,
the one row whose fields have those values,
``comparisons[other=mpc,metric=time_to_goal]``; a list's item by its position,
``poles.0.0``),
``FORMAT`` a Python format specification (``.1f``, ``.3g``, ``d``), ``pct.N`` (the
value × 100 with N decimals) or ``pp.N`` (the same with its sign: a difference in
percentage points). Markdown shows only the number between the two comments.

:func:`collect` gathers, from every ``metrics.json`` (a run), ``summary.json`` (a
study) and ``stability.json`` (a stability report) under the reports folder, the
numbers that do not depend on the machine (wall-clock and per-call timings are left
out) into one file, ``numbers.json``, at
:data:`SIGNIFICANT_DIGITS` significant digits; folders absent (large outputs are not
committed) keep their entries. :func:`fill` writes every marked number from that file;
:func:`check` lists the marks whose text differs from it.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_opt.core.atomic_files import atomic_write_text

NUMBERS_FILE = "numbers.json"
"""The collected numbers, in the reports folder."""

SIGNIFICANT_DIGITS = 6
"""Precision of the numbers in :data:`NUMBERS_FILE`."""

RESULT_FILES = ("metrics.json", "summary.json", "stability.json")
"""The result files :func:`collect` reads, in each folder under the reports folder."""

MACHINE_DEPENDENT = re.compile(r"wall_time|_per_s$|(^|_)ms($|_)|solve_time|timing")
"""Keys whose values measure this machine's speed: never collected."""

MARK = re.compile(
    r"<!--n (?P<source>[^\s:`]+):(?P<key>\S+) (?P<fmt>\S+?)-->(?P<text>[^\n<]*?)<!--/n-->"
)
"""One marked number in a page (on one line)."""

_PART = re.compile(r"(?:[^.\[]|\[[^\]]*\])+")
"""One step of a dotted key (a dot inside a row selection does not split it)."""
_SELECT = re.compile(r"^(?P<name>[^\[\]]+)(\[(?P<conditions>[^\]]+)\])?$")


@dataclass(frozen=True)
class Mark:
    """One marked number: where it is, what it names, and the text it shows."""

    page: Path
    line: int
    source: str
    key: str
    fmt: str
    text: str


def collect(reports: Path) -> dict[str, Any]:
    """Update ``reports/numbers.json`` from the result files under ``reports``.

    Parameters
    ----------
    reports
        The reports folder.

    Returns
    -------
    dict
        Result folder (relative path, ``/``-separated) → its numbers, for every folder
        with a result file now, and the entries of folders absent from disk kept.

    Raises
    ------
    ValueError
        For a result file that is not valid JSON, naming it.
    """
    path = reports / NUMBERS_FILE
    numbers: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}
    for name in RESULT_FILES:
        for result in sorted(reports.rglob(name)):
            folder = result.parent.relative_to(reports).as_posix()
            try:
                data = json.loads(result.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(f"{result}: not valid JSON ({err.msg})") from None
            numbers[folder] = _portable(data)
    text = json.dumps(dict(sorted(numbers.items())), indent=1, sort_keys=True) + "\n"
    atomic_write_text(path, text)
    return numbers


def _portable(value: Any) -> Any:
    """``value`` without machine-dependent keys, floats at SIGNIFICANT_DIGITS."""
    if isinstance(value, dict):
        return {k: _portable(v) for k, v in value.items() if not MACHINE_DEPENDENT.search(str(k))}
    if isinstance(value, list):
        return [_portable(v) for v in value]
    if isinstance(value, float) and math.isfinite(value):
        return float(f"{value:.{SIGNIFICANT_DIGITS}g}")
    return value


def mark(source: str, key: str, fmt: str, value: Any) -> str:
    """A marked number as a page writes it: ``value`` as :func:`collect` stores it (at
    :data:`SIGNIFICANT_DIGITS`), written with ``fmt`` between the two comments."""
    return f"<!--n {source}:{key} {fmt}-->{render(_portable(value), fmt)}<!--/n-->"


def marks(page: Path) -> Iterator[Mark]:
    """The marked numbers of one page, in order."""
    text = page.read_text()
    for m in MARK.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        yield Mark(page, line, m["source"], m["key"], m["fmt"], m["text"])


def lookup(numbers: dict[str, Any], source: str, key: str) -> Any:
    """The value of ``key`` in ``source``'s numbers.

    Raises
    ------
    KeyError
        Naming the source and the part of the key not found.
    """
    if source not in numbers:
        raise KeyError(f"no result folder {source!r} in {NUMBERS_FILE}")
    value: Any = numbers[source]
    for part in _PART.findall(key):
        if isinstance(value, list) and part.isdigit():  # a list's item by position
            if int(part) >= len(value):
                raise KeyError(f"{source}:{key}: no item {part} (of {len(value)})")
            value = value[int(part)]
            continue
        m = _SELECT.match(part)
        if m is None or not isinstance(value, dict) or m["name"] not in value:
            raise KeyError(f"{source}:{key}: no {part!r}")
        value = value[m["name"]]
        if m["conditions"] is not None:
            wanted = _conditions(source, key, m["conditions"])
            hits = [
                row
                for row in value
                if isinstance(row, dict)
                and all(str(row.get(field)) == text for field, text in wanted)
            ]
            if len(hits) != 1:
                raise KeyError(f"{source}:{key}: {len(hits)} rows with {m['conditions']}")
            value = hits[0]
    return value


def _conditions(source: str, key: str, text: str) -> list[tuple[str, str]]:
    """``field=value,field=value`` of a row selection, as pairs."""
    pairs = []
    for condition in text.split(","):
        field, eq, value = condition.partition("=")
        if not eq or not field:
            raise KeyError(f"{source}:{key}: {condition!r} is not FIELD=VALUE")
        pairs.append((field, value))
    return pairs


def render(value: Any, fmt: str) -> str:
    """``value`` written with ``fmt`` (a format specification, ``pct.N`` or ``pp.N``)."""
    if isinstance(value, bool):
        return str(value).lower()
    if fmt.startswith("pct."):
        return f"{100.0 * value:.{int(fmt[4:])}f}"
    if fmt.startswith("pp."):
        return f"{100.0 * value:+.{int(fmt[3:])}f}"
    return format(value, fmt)


def pages(root: Path, reports: Path) -> list[Path]:
    """The pages that may hold marks: ``root/README.md``, every Markdown file under
    ``root/docs`` and ``reports``."""
    found = [root / "README.md"] if (root / "README.md").is_file() else []
    for folder in (root / "docs", reports):
        if folder.is_dir():
            found += sorted(folder.rglob("*.md"))
    return found


def _expected(numbers: dict[str, Any], mark: Mark) -> str:
    try:
        return render(lookup(numbers, mark.source, mark.key), mark.fmt)
    except KeyError as err:
        raise KeyError(f"{mark.page}:{mark.line}: {err.args[0]}") from None
    except (TypeError, ValueError) as err:
        raise KeyError(f"{mark.page}:{mark.line}: format {mark.fmt!r}: {err}") from None


def check(root: Path, reports: Path) -> list[str]:
    """One line per mark whose text differs from its number (or names no number)."""
    numbers = json.loads((reports / NUMBERS_FILE).read_text())
    problems = []
    for page in pages(root, reports):
        for mark in marks(page):
            try:
                want = _expected(numbers, mark)
            except KeyError as err:
                problems.append(err.args[0])
                continue
            if mark.text != want:
                problems.append(
                    f"{mark.page}:{mark.line}: {mark.source}:{mark.key} shows {mark.text!r}, "
                    f"its result file gives {want!r}"
                )
    return problems


def fill(root: Path, reports: Path) -> list[Path]:
    """Write every mark's number from ``numbers.json``; returns the pages changed.

    Raises
    ------
    KeyError
        For a mark that names no number (no page is written then).
    """
    numbers = json.loads((reports / NUMBERS_FILE).read_text())
    new_pages = {}
    for page in pages(root, reports):
        text = page.read_text()
        parts, end = [], 0
        for m, mark in zip(MARK.finditer(text), marks(page), strict=True):
            want = _expected(numbers, mark)
            parts += [text[end : m.start("text")], want]
            end = m.end("text")
        new = "".join(parts) + text[end:]
        if new != text:
            new_pages[page] = new
    for page, text in new_pages.items():
        atomic_write_text(page, text)
    return list(new_pages)
