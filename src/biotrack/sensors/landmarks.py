"""A landmark sensor: the range and bearing of each landmark of a known map, as a camera or a lidar
that recognises them gives them (the MRCLAM robots' camera, for one).

For a landmark at (l_x, l_y) and a pose (x, y, theta), with d = (l_x - x, l_y - y):
h = (|d|, atan2(d_y, d_x) - theta) (the bearing wrapped into (-pi, pi], measured from the heading,
counter-clockwise), H = [[-d_x / r, -d_y / r, 0], [d_y / r^2, -d_x / r^2, -1]] with r = |d|.
A landmark is seen when it lies within ``max_range`` and inside the field of view (|bearing| <=
field_of_view / 2) and no closer than ``MIN_RANGE`` (where the bearing is undefined). Each landmark
seen gives one reading, corrected on its own (sequential updates, in the map's order).
"""

import math

import numpy as np

from .._jit import jit, jit_inline
from ..geometry import wrap_scalar

NAME = "landmarks"
SIZE = 2
ANGLES = np.array([False, True])
MIN_RANGE = 1e-3
"""m: a landmark closer than this is not seen (its bearing is undefined)."""


KIND = 2
"""The kind's code in the compiled cycle (``sensors.compiled``)."""


@jit_inline
def range_bearing(x, y, theta, lx, ly):
    """(range, bearing) of the landmark (lx, ly) from the pose (x, y, theta): h, written once."""
    dx, dy = lx - x, ly - y
    return math.sqrt(dx * dx + dy * dy), wrap_scalar(math.atan2(dy, dx) - theta)


@jit_inline
def visible(r, bearing, max_range, half_fov):
    """A landmark at that range and bearing is seen: no closer than ``MIN_RANGE``, within ``max_range``
    and within half the field of view either side of the heading."""
    return (r >= MIN_RANGE) & (r <= max_range) & (abs(bearing) <= half_fov)


@jit
def h(x, params):
    """(range, bearing) of the landmark params = (l_x, l_y) from the pose x."""
    r, b = range_bearing(x[0], x[1], x[2], params[0], params[1])
    return np.array([r, b])


@jit
def H(x, params):
    """dh/dx at the pose x."""
    dx, dy = params[0] - x[0], params[1] - x[1]
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    J = np.zeros((2, x.size))
    J[0, 0], J[0, 1] = -dx / r, -dy / r
    J[1, 0], J[1, 1], J[1, 2] = dy / q, -dx / q, -1.0
    return J


@jit
def _all(poses, marks):
    """h of every landmark from every pose: (runs, landmarks, 2)."""
    out = np.empty((poses.shape[0], marks.shape[0], 2))
    for i in range(poses.shape[0]):
        for j in range(marks.shape[0]):
            out[i, j, 0], out[i, j, 1] = range_bearing(poses[i, 0], poses[i, 1], poses[i, 2], marks[j, 0], marks[j, 1])
    return out


def parts(config):
    """One reading per landmark, h's parameters its position."""
    return [np.array(mark, dtype=float) for mark in config.landmarks]


def expected(config, poses):
    """h of every landmark from every pose (runs, 3): (runs, landmarks, 2)."""
    return _all(np.ascontiguousarray(poses, dtype=float), np.asarray(config.landmarks, dtype=float).reshape(-1, 2))


def readable(config, poses, clean=None):
    """Which landmarks a robot at each pose sees (runs, landmarks): in range and in the field of view."""
    clean = expected(config, poses) if clean is None else clean
    return _visible_all(clean, max_range(config), 0.5 * config.field_of_view)


def max_range(config):
    return math.inf if config.max_range is None else config.max_range


@jit
def _visible_all(clean, limit, half_fov):
    seen = np.empty(clean.shape[:2], dtype=np.bool_)
    for i in range(clean.shape[0]):
        for j in range(clean.shape[1]):
            seen[i, j] = visible(clean[i, j, 0], clean[i, j, 1], limit, half_fov)
    return seen


def as_pose(readings):
    """A sample of landmark readings (runs, landmarks, 2) reads no pose: NaN."""
    return np.full((readings.shape[0], 3), np.nan)
