"""The one home of angle maths: wrapping, residuals and weighted means over states with angle components.

Angles are wrapped into (-pi, pi]. A state's angle components are named by a boolean mask
(``angles[i]`` is true when component ``i`` is an angle); for a pose ``(x, y, theta)`` the mask is
``POSE_ANGLES``.
"""

import math

import numpy as np

from . import vmath
from ._jit import jit, jit_inline

TWO_PI = 2.0 * math.pi

POSE_ANGLES = np.array([False, False, True])
"""Angle mask of a pose (x, y, theta)."""


@jit_inline
def wrap_scalar(a):
    """One angle wrapped into (-pi, pi]; an angle already there is returned as it is, bit for bit.

    The nearest whole number of turns comes off (a multiplication, no division), then a turn more either
    way for what rounding left outside; every case is computed and one chosen (selects, no branch), so
    that a loop over lanes vectorises with it. An angle in (-pi, pi] loses 0 turns (+0: -0.0 stays -0.0),
    or at |a| ~ pi, where a / 2 pi rounds to a half, one turn that the exact a -+ 2 pi gives back."""
    r = a - TWO_PI * (np.rint(a * (1.0 / TWO_PI)) + 0.0)  # within a turn of the range: the last turn is exact
    return vmath.select(r <= -math.pi, r + TWO_PI, vmath.select(r > math.pi, r - TWO_PI, r))


@jit
def _wrap_array(a):
    flat = a.ravel()
    out = np.empty(flat.size)
    for i in range(flat.size):
        out[i] = wrap_scalar(flat[i])
    return out.reshape(a.shape)


def wrap_angle(a):
    """Angles of any shape wrapped into (-pi, pi]; a float for a scalar."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        return wrap_scalar(float(arr))
    return _wrap_array(np.ascontiguousarray(arr))


@jit
def residual(a, b, angles):
    """a - b for two states, angle components wrapped; shape (n,)."""
    d = a - b
    for i in range(d.size):
        if angles[i]:
            d[i] = wrap_scalar(d[i])
    return d


@jit
def weighted_mean(X, W, angles):
    """Weighted mean of the rows of X (shape (k, n)) with weights W (k,) that sum to 1 and may be negative.

    Taken about the first row, mean = X_0 + sum_i W_i (X_i - X_0), with the differences of angle
    components wrapped: on the circle this stays right with negative weights and near +-pi (a mean of
    sines and cosines does not), and on a line it keeps the accuracy that W_0 ~ -1e6 (scaled sigma
    points with small alpha) would otherwise destroy.
    """
    k, n = X.shape
    mean = np.zeros(n)
    for j in range(n):
        ref = X[0, j]
        s = 0.0
        for i in range(1, k):
            d = X[i, j] - ref
            s += W[i] * (wrap_scalar(d) if angles[j] else d)
        mean[j] = wrap_scalar(ref + s) if angles[j] else ref + s
    return mean


@jit
def add_wrapped(x, dx, angles):
    """x + dx with angle components wrapped."""
    out = x + dx
    for i in range(out.size):
        if angles[i]:
            out[i] = wrap_scalar(out[i])
    return out


def pose_residual(a, b):
    """Pose difference a - b of shape (..., 3) with the heading wrapped into (-pi, pi]."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[..., 2] = wrap_angle(d[..., 2])
    return d
