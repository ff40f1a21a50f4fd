"""Lazy exports of a package (PEP 562): each name is imported from its module on first
use, so that importing the package loads none of the modules behind it."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level ``__getattr__`` and ``__dir__`` of ``package``.

    Parameters
    ----------
    package
        The package's ``__name__``.
    exports
        Public name → the module that defines it under the same name.

    Returns
    -------
    (__getattr__, __dir__)
        ``__getattr__(name)`` imports the name's module, stores the value in the package
        (later look-ups are plain attribute reads) and returns it; an unknown name raises
        :class:`AttributeError`. ``__dir__()`` lists the package's attributes and the
        exports.
    """

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
