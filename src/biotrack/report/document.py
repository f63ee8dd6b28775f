"""The report as data: sections made of text, tables and figures, and a verdict per claim.

Section builders (``sections.py``) produce these records; ``render.py`` writes them as Markdown and HTML.
Text is plain prose with ``code`` and **bold** spans only, so both renderers treat it alike.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

VERDICTS = ("confirmed", "confirmed with a correction", "not confirmed")


@dataclass(frozen=True)
class Text:
    text: str


@dataclass(frozen=True)
class Table:
    columns: tuple
    rows: tuple
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    """A figure to draw: ``draw()`` returns a matplotlib Figure; ``name`` is its file stem under figures/."""

    name: str
    caption: str
    draw: Callable


@dataclass(frozen=True)
class Verdict:
    """One line per claim: the claim, the verdict, the numbers that decide it and the rule that maps them."""

    claim: str
    verdict: str
    because: str
    rule: str

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")


@dataclass(frozen=True)
class Section:
    """A part of the report. ``data`` holds its numbers for metrics.json; ``error`` is set when it could not
    be built (an experiment it needs failed)."""

    key: str
    title: str
    blocks: tuple = ()
    verdict: Verdict | None = None
    data: dict = field(default_factory=dict)
    error: str = ""

    @property
    def figures(self):
        return [b for b in self.blocks if isinstance(b, Figure)]
