"""The online API: one robot, one measurement at a time (``Tracker``), on the compiled cycle."""

from .tracker import Tracker

__all__ = ["Tracker"]
