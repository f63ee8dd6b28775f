"""Feedback linearisation: the point ahead of the axle follows the reference point's linear dynamics."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack.control import feedback_linearization_law, point_error
from biotrack.robot import tracking_error


def _point_ahead(pose, b):
    return pose[..., :2] + b * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)


@pytest.mark.parametrize(("name", "K"), [("circle-1", 1.0), ("circle-1", 3.0), ("ellipse", 2.0), ("line-4", 1.0)])
def test_the_point_error_decays_as_exp_minus_K_t(name, K):
    """d(p_bd - p_b)/dt = -K (p_bd - p_b): each component is e(0) exp(-K t), to O(dt) from the Euler steps."""
    sc = biotrack.load_scenario(name, {"controller.type": "feedback_linearization", "controller.point_gain": K, "controller.soft_start_tau": 0.0})
    r = biotrack.simulate(sc)
    b = sc.controller.lookahead
    e = _point_ahead(r.reference, b) - _point_ahead(r.true_pose[0], b)
    expected = e[0] * np.exp(-K * r.time)[:, None]
    assert np.linalg.norm(e[0]) > 1.0
    np.testing.assert_allclose(e, expected, rtol=0, atol=0.01 * np.linalg.norm(e[0]))


def test_the_body_frame_point_error_is_the_world_one_rotated(rng):
    b = 0.3
    for _ in range(20):
        ref, pose = rng.normal(size=3), rng.normal(size=3)
        e = tracking_error(ref, pose)
        world = _point_ahead(ref, b) - _point_ahead(pose, b)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        np.testing.assert_allclose(point_error(*e, b), [c * world[0] + s * world[1], -s * world[0] + c * world[1]], atol=1e-12)


@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3), st.floats(0, 10), st.floats(-10, 10), st.floats(0.01, 2.0))
def test_commands_are_finite_for_any_finite_input(e, v_d, w_d, b):
    v, w = feedback_linearization_law(e[0], e[1], math.remainder(e[2], 2 * math.pi), v_d, w_d, b, 1.0)
    assert math.isfinite(v) and math.isfinite(w)
