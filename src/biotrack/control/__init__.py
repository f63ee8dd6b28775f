"""Tracking controllers: each law is a kernel in its own module, behind the ``Controller`` interface."""

from .backstepping import Backstepping, backstepping_law
from .base import Controller, soft_start
from .bioinspired import Bioinspired, bioinspired_law, shunting_step
from .feedback_linearization import FeedbackLinearization, feedback_linearization_law, point_error
from .limits import CommandLimits, limit_command
from .mpc import MPC, plan_cost
from .protocol import check_controller
from .sliding_mode import SlidingMode, sliding_mode_law, sliding_variables

__all__ = [
    "Controller",
    "Backstepping",
    "Bioinspired",
    "CommandLimits",
    "FeedbackLinearization",
    "MPC",
    "SlidingMode",
    "backstepping_law",
    "bioinspired_law",
    "check_controller",
    "feedback_linearization_law",
    "limit_command",
    "plan_cost",
    "point_error",
    "shunting_step",
    "sliding_mode_law",
    "sliding_variables",
    "soft_start",
]
