"""The true robot the loop drives: the plant protocol, the kinematic plant with its disturbances, sensor faults."""

from .faults import FaultsConfig
from .kinematic import Disturbance, KinematicPlant

__all__ = ["Disturbance", "FaultsConfig", "KinematicPlant"]
