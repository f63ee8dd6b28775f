"""Simulation: the closed loop of Fig. 3.1 over a batch of runs (``simulate``, ``simulate_metrics``).

``cycle`` is one step of the loop for one robot, written once (compiled); ``batch`` runs it over the
runs on threads; ``streaming`` accumulates the metrics as a run goes.
"""

from .simulation import simulate, simulate_metrics

__all__ = ["simulate", "simulate_metrics"]
