import math

import numba
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from biotrack.geometry import POSE_ANGLES, pose_residual, residual, weighted_mean, wrap_angle, wrap_scalar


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


@numba.njit(error_model="numpy")
def _wraps(a):
    out = np.empty(a.size)
    for i in range(a.size):
        out[i] = wrap_scalar(a[i])
    return out


def _edges():
    e = np.array([math.pi, -math.pi, 0.0, -0.0, 2 * math.pi, -2 * math.pi, math.pi / 2, 3 * math.pi, 5e-324])
    return np.concatenate([e, np.nextafter(e, np.inf), np.nextafter(e, -np.inf)])


def test_wrap_scalar_keeps_an_angle_in_range_bit_for_bit_and_moves_any_other_by_whole_turns():
    rng = np.random.default_rng(11)
    inside = np.concatenate([rng.uniform(-math.pi, math.pi, 200_000), np.nextafter(math.pi, 0) - rng.integers(0, 64, 1000) * 4e-16,
                             np.nextafter(-math.pi, 0) + rng.integers(0, 64, 1000) * 4e-16, [math.pi, 0.0, -0.0, 1e-300, -5e-324]])
    inside = inside[(inside > -math.pi) & (inside <= math.pi)]
    got = _wraps(inside)
    assert np.array_equal(got.view(np.int64), inside.view(np.int64))  # the bits, the sign of -0.0 too
    out = np.concatenate([rng.uniform(-1e6, 1e6, 200_000), _edges(), [np.inf, -np.inf, np.nan]])
    got = _wraps(out)
    finite = np.isfinite(out)
    assert np.all((got[finite] > -math.pi) & (got[finite] <= math.pi)) and np.isnan(got[~finite]).all()
    turns = (out[finite] - got[finite]) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-9)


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
