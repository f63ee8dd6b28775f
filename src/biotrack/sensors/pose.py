"""The thesis's sensor: the full pose, z = p + mu (3.14), every step; its noise is ``noise.R``.

h(x) = x with H = I. On this sensor with its default timing and white noise the compiled cycle runs
(``sim.cycle``): the filters' private pose kernels specialise exactly this h. Here it is written out
for the other paths (a rate, a delay, correlated noise), which read it through ``sensors.base``.
"""

import numpy as np

from ..estimation.models import pose_measurement, pose_measurement_jacobian
from ..geometry import POSE_ANGLES

NAME = "pose"
SIZE = 3
"""Components of one reading: (x, y, theta)."""
ANGLES = POSE_ANGLES
KIND = 0
"""The kind's code in the compiled cycle (``sensors.compiled``)."""
h = pose_measurement
H = pose_measurement_jacobian


def parts(config):
    """The readings of one sample, each with the parameters of h: one, with none."""
    return [np.zeros(0)]


def expected(config, poses):
    """h from every pose (runs, 3): (runs, 1, 3)."""
    return np.array(poses, dtype=float)[:, None, :]


def readable(config, poses, clean=None):
    """Which readings of a sample a robot at each pose (runs, 3) gets: all of them."""
    return np.ones((poses.shape[0], 1), dtype=bool)


def as_pose(readings):
    """The pose a sample (runs, 1, 3) reads: the reading itself."""
    return readings[:, 0]
