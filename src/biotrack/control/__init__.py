"""Tracking controllers: each law is a kernel in its own module, behind the ``Controller`` interface."""

from .backstepping import Backstepping, backstepping_law
from .base import Controller, soft_start
from .bioinspired import Bioinspired, bioinspired_law, shunting_step

__all__ = [
    "Controller",
    "Backstepping",
    "Bioinspired",
    "backstepping_law",
    "bioinspired_law",
    "shunting_step",
    "soft_start",
]
