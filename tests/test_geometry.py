import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from biotrack.geometry import POSE_ANGLES, pose_residual, residual, weighted_mean, wrap_angle


@given(st.floats(-1e6, 1e6))
def test_wrap_lands_in_the_half_open_interval_and_keeps_the_angle(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert abs(math.remainder(w - a, 2 * math.pi)) < 1e-9


def test_wrap_edges_and_shapes():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    out = wrap_angle(np.array([[7.0, -7.0], [0.5, 4.0]]))
    assert out.shape == (2, 2) and np.all(np.abs(out) <= math.pi)


def test_residuals_many_turns_apart_wrap():
    a = np.array([1.0, 2.0, 0.1 + 40 * math.pi])
    b = np.array([0.5, 1.0, -0.1 - 6 * math.pi])
    np.testing.assert_allclose(residual(a, b, POSE_ANGLES), [0.5, 1.0, 0.2], atol=1e-9)
    np.testing.assert_allclose(pose_residual(a[None], b[None])[0], [0.5, 1.0, 0.2], atol=1e-9)


@given(st.floats(-math.pi, math.pi), st.floats(0.0, 0.5), st.floats(-2.0, 0.9))
def test_circular_mean_is_right_near_pi_and_with_negative_weights(centre, spread, w0):
    # symmetric points about centre, weights summing to one (w0 may be negative)
    thetas = wrap_angle(centre + np.array([0.0, spread, -spread, 2 * spread, -2 * spread]))
    W = np.array([w0] + [(1 - w0) / 4] * 4)
    X = np.column_stack([np.ones(5), thetas])
    m = weighted_mean(X, W, np.array([False, True]))
    assert abs(math.remainder(m[1] - centre, 2 * math.pi)) < 1e-9
    assert abs(m[0] - 1.0) < 1e-12
