import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from biotrack.robot import DifferentialDrive, step, tracking_error, unicycle_step


@given(st.floats(-3, 3), st.floats(-5, 5))
def test_wheel_speeds_round_trip(v, w):
    drive = DifferentialDrive(wheel_radius=0.04, track_width=0.25)
    back = drive.body_speeds(*drive.wheel_speeds(v, w))
    assert np.allclose(back, (v, w), atol=1e-12)


def test_wheel_speeds_of_a_pure_turn_and_a_straight_run():
    drive = DifferentialDrive(wheel_radius=0.05, track_width=0.3)
    assert np.allclose(drive.wheel_speeds(1.0, 0.0), (20.0, 20.0))
    assert np.allclose(drive.wheel_speeds(0.0, 2.0), (-6.0, 6.0))


def test_exact_arc_stays_on_the_circle_and_euler_converges_to_it():
    x, y, th = 1.0, 0.0, math.pi / 2
    for _ in range(100):
        x, y, th = unicycle_step(x, y, th, 1.0, 1.0, 0.05, True)
    assert abs(math.hypot(x, y) - 1.0) < 1e-12
    pose = np.array([1.0, 0.0, math.pi / 2])
    coarse = fine = pose
    for _ in range(50):
        coarse = step(coarse, 1.0, 1.0, 0.1)
    for _ in range(500):
        fine = step(fine, 1.0, 1.0, 0.01)
    exact = np.array([math.cos(5.0), math.sin(5.0)])
    assert np.linalg.norm(fine[:2] - exact) < 0.15 * np.linalg.norm(coarse[:2] - exact)


def test_step_is_batched_and_pure(rng):
    poses = rng.normal(size=(4, 5, 3))
    before = poses.copy()
    out = step(poses, 1.0, rng.normal(size=(4, 5)), 0.01)
    assert out.shape == poses.shape and np.array_equal(poses, before)


def test_body_frame_error_2_55():
    e = tracking_error([1.0, 1.0, 0.5], [0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(e, [1.0, -1.0, 0.5 - math.pi / 2], atol=1e-12)
