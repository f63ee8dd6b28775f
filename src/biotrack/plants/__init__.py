"""The true robot the loop drives: the plant protocol, the kinematic plant with its disturbances."""

from .kinematic import Disturbance, KinematicPlant

__all__ = ["Disturbance", "KinematicPlant"]
