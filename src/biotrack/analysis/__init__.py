"""What a simulation gives: the result record, its metrics and the filter's consistency (NEES/NIS)."""

from .metrics import Metrics
from .results import SimResult

__all__ = ["Metrics", "SimResult"]
