"""The UKF against filterpy 2.0 on a noisy circle, and KF = EKF = UKF on a linear-Gaussian model."""

import numpy as np
import pytest
from filterpy.kalman import JulierSigmaPoints
from filterpy.kalman import KalmanFilter as FPKalmanFilter
from filterpy.kalman import UnscentedKalmanFilter as FPUKF

import biotrack
from biotrack.estimation import (
    ExtendedKalmanFilter,
    KalmanFilter,
    SigmaPoints,
    UnscentedKalmanFilter,
    linear_model,
)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _mean(sigmas, W):
    """Circular mean about the first point, written here independently of biotrack."""
    m = W @ sigmas
    m[2] = _wrap(sigmas[0, 2] + W @ _wrap(sigmas[:, 2] - sigmas[0, 2]))
    return m


def _residual(a, b):
    d = a - b
    d[2] = _wrap(d[2])
    return d


def _fx(x, dt, u):
    v, w = u
    return np.array([x[0] + v * dt * np.cos(x[2]), x[1] + v * dt * np.sin(x[2]), _wrap(x[2] + w * dt)])


def test_ukf_matches_filterpy_on_a_noisy_circle():
    sc = biotrack.load_scenario("circle-noise", {"T": 10.0})
    assert sc.steps == 1000 and sc.filter.type == "ukf"
    r = biotrack.simulate(sc)
    dt = sc.dt
    Q, R = sc.noise.Q_matrix, sc.noise.R_matrix
    ukf = FPUKF(
        dim_x=3, dim_z=3, dt=dt, hx=lambda x: x.copy(), fx=_fx,
        points=JulierSigmaPoints(3, kappa=sc.filter.kappa),
        x_mean_fn=_mean, z_mean_fn=_mean, residual_x=_residual, residual_z=_residual,
        state_add=lambda x, dx: _residual(x + dx, np.zeros(3)),
    )
    ukf.Q, ukf.R = Q, R
    ukf.x, ukf.P = r.measurement[0, 0].copy(), R.copy()
    worst = 0.0
    for k in range(sc.steps):
        ukf.predict(u=(r.v[0, k], r.w[0, k]))
        ukf.update(r.measurement[0, k + 1])
        worst = max(worst, np.abs(_residual(ukf.x, r.estimate[0, k + 1])).max(), np.abs(ukf.P - r.covariance[0, k + 1]).max())
    assert worst < 1e-9
    # the heading crossed +-pi on the way round, so the angle hooks were exercised
    assert np.any(np.abs(np.diff(r.estimate[0, :, 2])) > np.pi)


def _linear_system(rng):
    dt = 0.1
    A = np.array([[1.0, dt, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, dt], [0.0, 0.0, 0.0, 1.0]])
    B = np.array([[0.5 * dt**2, 0.0], [dt, 0.0], [0.0, 0.5 * dt**2], [0.0, dt]])
    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    Q = np.diag([1e-4, 1e-3, 2e-4, 1e-3])
    R = np.array([[0.05, 0.01], [0.01, 0.08]])
    steps = 200
    u = rng.normal(size=(steps, 2))
    x = np.zeros(4)
    zs = []
    for k in range(steps):
        x = A @ x + B @ u[k] + rng.multivariate_normal(np.zeros(4), Q)
        zs.append(H @ x + rng.multivariate_normal(np.zeros(2), R))
    return A, B, H, Q, R, u, np.array(zs)


def test_kf_ekf_ukf_agree_on_a_linear_gaussian_model_and_match_filterpy(rng):
    A, B, H, Q, R, u, zs = _linear_system(rng)
    model = linear_model(A, B, H)
    filters = [
        KalmanFilter(model=model, Q=Q, R=R),
        ExtendedKalmanFilter(model=model, Q=Q, R=R),
        UnscentedKalmanFilter(model=model, Q=Q, R=R, points=SigmaPoints("julier", kappa=0.5)),
        UnscentedKalmanFilter(model=model, Q=Q, R=R, points=SigmaPoints("merwe", alpha=0.3, beta=2.0, kappa=0.0)),
    ]
    oracle = FPKalmanFilter(dim_x=4, dim_z=2, dim_u=2)
    oracle.F, oracle.B, oracle.H, oracle.Q, oracle.R = A, B, H, Q, R
    oracle.x, oracle.P = np.zeros(4), np.eye(4)
    states = [(np.zeros((1, 4)), np.eye(4)[None]) for _ in filters]
    for k in range(len(u)):
        oracle.predict(u=u[k])
        oracle.update(zs[k])
        for i, f in enumerate(filters):
            x, P = f.predict(*states[i], u[k][None], 0.1)
            states[i] = f.update(x, P, zs[k][None])
            np.testing.assert_allclose(states[i][0][0], oracle.x, atol=1e-9, rtol=0)
            np.testing.assert_allclose(states[i][1][0], oracle.P, atol=1e-9, rtol=0)


def test_the_kf_refuses_a_nonlinear_model():
    with pytest.raises(ValueError, match="linear"):
        KalmanFilter(Q=1e-6, R=1e-4)


def test_a_users_own_model_in_plain_python_runs_through_the_same_kernels():
    """f and h written by a user as plain Python functions are compiled and give the built-in's numbers."""
    from biotrack.estimation import StateSpaceModel, unicycle_pose_model

    def f(x, u, dt, params):
        out = x.copy()
        out[0] += u[0] * dt * np.cos(x[2])
        out[1] += u[0] * dt * np.sin(x[2])
        out[2] = (x[2] + u[1] * dt + np.pi) % (2 * np.pi) - np.pi
        return out

    def h(x, params):
        return x.copy()

    mine = StateSpaceModel(f=f, h=h, n=3, m=3, nu=2, state_angles=[False, False, True], meas_angles=[False, False, True])
    ours = UnscentedKalmanFilter(model=unicycle_pose_model(), Q=1e-6, R=1e-4)
    theirs = UnscentedKalmanFilter(model=mine, Q=1e-6, R=1e-4)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(4, 3))
    P = np.broadcast_to(1e-3 * np.eye(3), (4, 3, 3)).copy()
    u = rng.normal(size=(4, 2))
    a = ours.update(*ours.predict(x, P, u, 0.01), x + 0.01)
    b = theirs.update(*theirs.predict(x, P, u, 0.01), x + 0.01)
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-15)
