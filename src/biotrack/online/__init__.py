"""The online API: one robot, one measurement at a time (``Tracker``), on the compiled cycle."""

from .history import LateReadingError
from .tracker import ReacquiredWarning, Tracker

__all__ = ["LateReadingError", "ReacquiredWarning", "Tracker"]
