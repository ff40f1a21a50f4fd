"""``KEY=VALUE`` overrides of plain scenario data (``--set``, ``--sweep``, arms) and the
plain-data helpers they share with the scenario's TOML form."""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import tomli_w

from formation_opt.core.errors import ScenarioError


def drop_none(value: Any) -> Any:
    """``value`` with every ``None`` entry of its tables dropped (TOML has no null)."""
    if isinstance(value, dict):
        return {k: drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [drop_none(v) for v in value]
    return value


def tomlable(value: Any) -> Any:
    """``value`` with tuples as lists and numpy scalars as Python numbers (TOML-ready)."""
    if isinstance(value, dict):
        return {k: tomlable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [tomlable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def parse_override(item: str, source: str | None = None) -> tuple[list[str], Any]:
    """Split ``"a.b=VALUE"`` into the key path and the value (TOML syntax; a bare word
    that is not TOML is taken as a string, so ``follower_law=delayed`` works)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ScenarioError("--set", f"expected KEY=VALUE with a dotted key, got {item!r}", source)
    try:
        doc = tomllib.loads(f"v = {raw.strip()}")
    except tomllib.TOMLDecodeError:
        if "\n" in raw or "\r" in raw:
            raise ScenarioError(
                "--set", f"{item!r}: one value per --set (this one spans several lines)", source
            ) from None
        return key.split("."), raw.strip()
    if set(doc) != {"v"}:
        raise ScenarioError(
            "--set", f"{item!r}: one KEY=VALUE per --set (this one sets more than one value; "
            "give each key its own --set)", source,
        )  # fmt: skip
    return key.split("."), doc["v"]


def apply_overrides(
    data: Mapping[str, Any], overrides: Iterable[str], source: str | None = None
) -> dict[str, Any]:
    """Return a deep copy of ``data`` with each ``KEY=VALUE`` override set.

    Numeric parts index lists (``obstacles.0.radius=3``). Unknown keys are not created
    silently: the validation that follows rejects them.
    """
    out = tomllib.loads(tomli_w.dumps(tomlable(drop_none(dict(data)))))
    for item in overrides:
        path, value = parse_override(item, source)
        node: Any = out
        for depth, part in enumerate(path[:-1]):
            if isinstance(node, list):
                node = _list_item(node, part, path[: depth + 1], source)
            else:
                node = node.setdefault(part, {})
            if not isinstance(node, dict | list):
                raise ScenarioError(
                    ".".join(path[: depth + 1]),
                    f"is a value, not a table or list: {'.'.join(path)} does not exist",
                    source,
                )
        last = path[-1]
        if isinstance(node, list):
            index = _list_index(node, last, path, source)
            node[index] = value
        else:
            node[last] = value
    return out


def _list_index(node: list[Any], part: str, path: list[str], source: str | None) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ScenarioError(
            ".".join(path), f"index must be 0..{len(node) - 1} for a list of {len(node)}", source
        )
    return int(part)


def _list_item(node: list[Any], part: str, path: list[str], source: str | None) -> Any:
    return node[_list_index(node, part, path, source)]
