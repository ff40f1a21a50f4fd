"""Package-owned exceptions.

Each subclasses a built-in so that ordinary ``except ValueError`` / ``except RuntimeError``
still works, and each message names what is wrong and how to fix it.
"""

from __future__ import annotations


class FormationOptError(Exception):
    """Base class of every error raised by formation-opt."""


class ScenarioError(FormationOptError, ValueError):
    """A scenario is unreadable or invalid.

    Parameters
    ----------
    field
        Dotted path of the offending field (``"affine.s_min"``), or ``""`` for the file.
    rule
        The rule that was broken, in words.
    source
        Where the scenario came from (file path or built-in name), if known.
    """

    def __init__(self, field: str, rule: str, source: str | None = None) -> None:
        self.field = field
        self.rule = rule
        self.source = source
        where = f"{source}: " if source else ""
        what = f"{field}: " if field else ""
        super().__init__(f"{where}{what}{rule}")


class FormationGraphError(ScenarioError):
    """The formation's nominal shape or graph cannot realise affine formations."""


class StudyIncompleteError(FormationOptError, RuntimeError):
    """Some tasks of a study were lost to the execution engine (not to the runs
    themselves): their rows are missing, and ``--resume`` runs them."""
