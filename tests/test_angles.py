"""Headings near +-pi with large heading noise, and 2 pi k added to a yaw changes nothing (UKF and EKF)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import biotrack
from biotrack.estimation import ExtendedKalmanFilter, SigmaPoints, UnscentedKalmanFilter
from biotrack.geometry import POSE_ANGLES, residual, wrap_angle
from biotrack.robot import step as unicycle_step

TWO_PI = 2 * math.pi
FILTERS = {
    "ukf-julier": lambda Q, R: UnscentedKalmanFilter(Q=Q, R=R, points=SigmaPoints("julier", kappa=1.0)),
    "ukf-merwe": lambda Q, R: UnscentedKalmanFilter(Q=Q, R=R, points=SigmaPoints("merwe", alpha=0.5, beta=2.0, kappa=0.0)),
    "ekf": lambda Q, R: ExtendedKalmanFilter(Q=Q, R=R),
}


def _run_near_pi(yaw0, sigma_theta, seed):
    """A robot driving with its heading wandering across +-pi, and noisy measurements of it."""
    rng = np.random.default_rng(seed)
    dt, steps = 0.01, 600
    t = np.arange(steps) * dt
    u = np.column_stack([np.full(steps, 1.0), 0.2 * np.cos(2 * t)])  # heading yaw0 + 0.1 sin(2t)
    Q = np.diag([1e-6, 1e-6, 1e-6])
    R = np.diag([2.5e-3, 2.5e-3, sigma_theta**2])
    pose = np.empty((steps + 1, 3))
    pose[0] = [0.5, -1.0, yaw0]
    for k in range(steps):
        pose[k + 1] = unicycle_step(pose[k], u[k, 0], u[k, 1], dt) + rng.multivariate_normal(np.zeros(3), Q)
    z = pose + rng.multivariate_normal(np.zeros(3), R, size=steps + 1)
    pose[:, 2], z[:, 2] = wrap_angle(pose[:, 2]), wrap_angle(z[:, 2])
    return pose, z, u, dt, Q, R


def _filter(filt, z, u, dt, R):
    x, P = z[:1].copy(), R[None].copy()
    est = [x[0]]
    for k in range(len(u)):
        x, P = filt.predict(x, P, u[k : k + 1], dt)
        x, P = filt.update(x, P, z[k + 1 : k + 2])
        est.append(x[0])
    return np.array(est)


def _turned_half_way(poses):
    """The same poses seen from a frame turned by pi: (x, y) -> (-x, -y), theta -> theta + pi (wrapped).

    The unicycle is symmetric under this turn and it maps sigma points onto sigma points, so every
    filter must give the turned estimates; the turned run has its headings near 0, far from +-pi."""
    out = np.asarray(poses, dtype=float) * np.array([-1.0, -1.0, 1.0])
    out[..., 2] = wrap_angle(out[..., 2] + math.pi)
    return out


@pytest.mark.parametrize("name", FILTERS)
@pytest.mark.parametrize("yaw0", [3.13, -3.13])
@pytest.mark.parametrize("sigma_theta", [0.1, 0.5, 1.0])
def test_headings_near_pi_with_large_heading_noise_match_the_run_away_from_pi(name, yaw0, sigma_theta):
    pose, z, u, dt, Q, R = _run_near_pi(yaw0, sigma_theta, seed=int(10 * sigma_theta) + (yaw0 > 0))
    assert np.any(np.abs(np.diff(z[:, 2])) > math.pi) and np.any(np.abs(np.diff(pose[:, 2])) > math.pi)  # crossed
    filt = FILTERS[name](Q, R)
    near_pi = _filter(filt, z, u, dt, R)
    away = _filter(filt, _turned_half_way(z), u, dt, R)
    assert np.all(np.abs(away[:, 2]) < 1.5) or sigma_theta == 1.0  # the turned run lives near 0
    d = _turned_half_way(near_pi) - away
    d[:, 2] = wrap_angle(d[:, 2])
    assert np.abs(d).max() < 1e-9
    # and the estimate is right: its heading error is a fraction of the measurement's
    heading_error = np.sqrt(np.mean(wrap_angle(near_pi[100:, 2] - pose[100:, 2]) ** 2))
    measured_error = np.sqrt(np.mean(wrap_angle(z[100:, 2] - pose[100:, 2]) ** 2))
    assert heading_error < 0.3 * measured_error
    assert np.all(np.abs(near_pi[:, 2]) <= math.pi)


def _spd(entries, sigma_theta):
    M = np.array(entries).reshape(3, 3) * 0.1
    P = M @ M.T + np.diag([1e-3, 1e-3, 1e-3])
    D = np.diag([1.0, 1.0, sigma_theta / math.sqrt(P[2, 2])])
    return D @ P @ D  # heading standard deviation sigma_theta


turns = st.integers(-1000, 1000)
reals = st.floats(-1.0, 1.0)


@pytest.mark.parametrize("name", FILTERS)
@given(
    yaw=st.floats(-math.pi, math.pi),
    z_yaw=st.floats(-math.pi, math.pi),
    k=turns,
    j=turns,
    sigma_theta=st.floats(0.01, 1.0),
    entries=st.lists(reals, min_size=9, max_size=9),
    u=st.tuples(st.floats(-2.0, 2.0), st.floats(-3.0, 3.0)),
)
def test_adding_whole_turns_to_a_yaw_changes_nothing(name, yaw, z_yaw, k, j, sigma_theta, entries, u):
    # a measured heading opposite the estimate (innovation +-pi) is a tie between turning either way,
    # which rounding of the added turns may break differently: leave that out
    assume(abs(wrap_angle(z_yaw - yaw)) < math.pi - 0.1)
    filt = FILTERS[name](np.diag([1e-4, 1e-4, 1e-3]), np.diag([1e-2, 1e-2, 0.25]))
    P = _spd(entries, sigma_theta)[None]
    x = np.array([[0.3, -0.2, yaw]])
    z = np.array([[0.35, -0.1, z_yaw]])
    u = np.array([u])
    turn = np.array([[0.0, 0.0, TWO_PI]])

    def step(x, z):
        return filt.update(*filt.predict(x, P, u, 0.01), z)

    x_ref, P_ref = step(x, z)
    for x_k, z_j in ((x + k * turn, z), (x, z + j * turn), (x + k * turn, z + j * turn)):
        x_new, P_new = step(x_k, z_j)
        assert -math.pi < x_new[0, 2] <= math.pi
        assert np.abs(residual(x_new[0], x_ref[0], POSE_ANGLES)).max() < 1e-9
        assert np.abs(P_new - P_ref).max() < 1e-9 * max(1.0, np.abs(P_ref).max())
    # the update alone, from a state given many turns away
    x_up, _ = filt.update(x + k * turn, P, z + j * turn)
    x_up_ref, _ = filt.update(x, P, z)
    assert np.abs(residual(x_up[0], x_up_ref[0], POSE_ANGLES)).max() < 1e-9


def test_the_tracker_ignores_whole_turns_in_the_measured_yaw(rng):
    sc = biotrack.load_scenario("circle-noise", {"T": 2.0})
    r = biotrack.simulate(sc, seed=3)
    tracker = biotrack.Tracker.from_scenario(sc)
    for k in range(sc.steps):
        z = r.measurement[0, k] + [0.0, 0.0, TWO_PI * rng.integers(-50, 50)]
        v, w = tracker.step(r.time[k], z)
        np.testing.assert_allclose([v, w], [r.v[0, k], r.w[0, k]], rtol=0, atol=1e-9)


@given(
    a=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-math.pi, math.pi)),
    b=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-math.pi, math.pi)),
    k=st.integers(-10**4, 10**4),
    j=st.integers(-10**4, 10**4),
)
def test_residuals_many_turns_apart_wrap(a, b, k, j):
    a, b = np.array(a), np.array(b)
    far_a, far_b = a + [0, 0, TWO_PI * k], b + [0, 0, TWO_PI * j]
    d = residual(far_a, far_b, POSE_ANGLES)
    expected = residual(a, b, POSE_ANGLES)
    assert -math.pi < d[2] <= math.pi
    assert np.array_equal(d[:2], a[:2] - b[:2])
    assert abs(math.remainder(d[2] - expected[2], TWO_PI)) < 1e-9
    assert abs(math.remainder(d[2] - (a[2] - b[2]), TWO_PI)) < 1e-9
