"""Sensors: the fourth component beside the law, the filter and the plant.

A kind is a module here, with its measurement h(x, params), its Jacobian and the angles of its
reading written once (``pose``: the thesis's full pose; ``position``: (x, y); ``landmarks``: range and
bearing to a known map). ``SensorConfig`` is a scenario's ``sensor`` section; ``Readings`` makes a
batch's readings with the rate, delay and noise it names (``base``), and the faults (``faults``:
outliers, dropouts, a stuck sensor, a bias step) of any kind.
"""

from .base import KINDS, Readings, SensorConfig, kind_module
from .faults import FaultsConfig

__all__ = ["KINDS", "FaultsConfig", "Readings", "SensorConfig", "kind_module"]
