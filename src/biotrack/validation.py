"""Checks shared by the entry points that take a time step (filters, controllers, the online API)."""

import math
import numbers


def check_time_step(dt, name="dt"):
    """dt as a float; a ValueError unless it is a finite number of seconds > 0."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"{name} must be a finite number of seconds > 0, got {dt!r}")
    return float(dt)
