"""A position sensor: (x, y) only, as a GPS fix or a motion-capture marker gives it; ``sensor.R`` its
variance (a number or [var_x, var_y], m^2).

h(x) = (x, y), H = [[1, 0, 0], [0, 1, 0]]. The heading is not read: the filter learns it through the
motion (a prediction moves the position along the heading, which correlates the two, and the next fix
corrects both).
"""

import numpy as np

from .._jit import jit

NAME = "position"
SIZE = 2
ANGLES = np.array([False, False])
KIND = 1
"""The kind's code in the compiled cycle (``sensors.compiled``)."""


@jit
def h(x, params):
    """The position of the pose x."""
    return x[:2].copy()


@jit
def H(x, params):
    """dh/dx: the first two rows of the identity."""
    J = np.zeros((2, x.size))
    J[0, 0] = 1.0
    J[1, 1] = 1.0
    return J


def parts(config):
    return [np.zeros(0)]


def expected(config, poses):
    """h from every pose (runs, 3): (runs, 1, 2)."""
    return np.array(poses[:, :2], dtype=float)[:, None, :]


def readable(config, poses, clean=None):
    return np.ones((poses.shape[0], 1), dtype=bool)


def as_pose(readings):
    """The pose a sample (runs, 1, 2) reads: its position, the heading unknown (NaN)."""
    return np.concatenate([readings[:, 0], np.full((readings.shape[0], 1), np.nan)], axis=1)
