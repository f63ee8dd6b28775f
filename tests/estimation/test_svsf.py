"""The SVSF and its SVSF-KF form: against the KF (and filterpy) on a linear system, and the published
properties: the a-posteriori error stays inside the boundary layer, robustness to an unmodelled input."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter as FPKalmanFilter

import biotrack
from biotrack.estimation import KalmanFilter, SmoothVariableStructureFilter, linear_model
from biotrack.geometry import wrap_angle

DT = 0.1
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.5 * DT**2], [DT]])
H = np.array([[1.0, 0.0], [0.5, 1.0]])  # square and invertible, not the identity
Q = np.diag([1e-4, 1e-4])
R = np.diag([0.01, 0.02])


def _linear_run(seed, steps=1000, input_bias=0.0):
    """Truth and measurements of the linear system; the plant adds ``input_bias`` the model does not know."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(steps, 1))
    x = np.zeros(2)
    xs, zs = [], []
    for k in range(steps):
        x = A @ x + B @ (u[k] + input_bias) + rng.multivariate_normal(np.zeros(2), Q)
        xs.append(x)
        zs.append(H @ x + rng.multivariate_normal(np.zeros(2), R))
    return u, np.array(xs), np.array(zs)


def _filtered(filt, u, zs, x0=None):
    """Estimates, covariances and the filter's last a-posteriori errors along a run."""
    state = filt.start(np.zeros((1, 2)) if x0 is None else np.asarray(x0, float)[None], 0.01 * np.eye(2)[None])
    xs, Ps, errors = [], [], []
    for k in range(len(u)):
        state = filt.update_state(filt.predict_state(state, u[k][None], DT), zs[k][None])
        xs.append(state.x[0])
        Ps.append(state.P[0])
        errors.append(state.extra[0][0] if state.extra else np.full(2, np.nan))
    return np.array(xs), np.array(Ps), np.array(errors)


def _rmse(est, truth):
    return float(np.sqrt(np.mean((est - truth) ** 2)))


def test_the_svsf_kf_with_a_wide_layer_is_the_kalman_filter_and_matches_filterpy():
    u, _, zs = _linear_run(1, steps=300)
    model = linear_model(A, B, H)
    svsf_kf = SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=1e9, layer="variable")
    x_s, P_s, _ = _filtered(svsf_kf, u, zs)
    x_k, P_k, _ = _filtered(KalmanFilter(model=model, Q=Q, R=R), u, zs)
    assert np.array_equal(x_s, x_k) and np.array_equal(P_s, P_k)  # the same kalman_correct, to the bit
    oracle = FPKalmanFilter(dim_x=2, dim_z=2, dim_u=1)
    oracle.F, oracle.B, oracle.H, oracle.Q, oracle.R = A, B, H, Q, R
    oracle.x, oracle.P = np.zeros(2), 0.01 * np.eye(2)
    for k in range(len(u)):
        oracle.predict(u=u[k])
        oracle.update(zs[k])
        np.testing.assert_allclose(x_s[k], oracle.x, atol=1e-10, rtol=0)
        np.testing.assert_allclose(P_s[k], oracle.P, atol=1e-12, rtol=0)


def test_the_a_posteriori_error_stays_inside_the_boundary_layer():
    """Habibi (2007): where the a-priori error is outside the layer, |e_k|k| = gamma |e_k-1|k-1| exactly;
    inside, the correction only shrinks it; so once |e| <= psi it stays there, whatever the noise. From a
    5 m initial error (and e = 0 at the start) the first correction gets there."""
    u, _, zs = _linear_run(2, steps=500)
    psi, gamma = np.array([0.15, 0.3]), 0.3
    filt = SmoothVariableStructureFilter(model=linear_model(A, B, H), Q=Q, R=R, psi=psi, gamma=gamma)
    est, _, errors = _filtered(filt, u, zs, x0=[5.0, -3.0])
    assert np.all(np.abs(errors) <= psi + 1e-12)
    prior = np.vstack([[5.0, -3.0], est[:-1]]) @ A.T + u @ B.T
    e_prior = zs - prior @ H.T
    e_prev = np.vstack([np.zeros(2), errors[:-1]])
    outside = np.abs(e_prior) > psi
    assert 0.05 < outside.mean() < 0.95  # both regimes are exercised
    np.testing.assert_allclose(np.abs(errors)[outside], gamma * np.abs(e_prev)[outside], rtol=1e-9, atol=1e-13)
    assert np.all(np.abs(errors)[~outside] <= np.abs(e_prior)[~outside] + 1e-13)


def test_the_svsf_error_stays_inside_its_layer_in_the_closed_loop():
    sc = biotrack.load_scenario("circle-noise", {"filter.type": "svsf", "T": 4.0})
    r = biotrack.simulate(sc, runs=3, seed=5)
    psi = 3.0 * np.sqrt(np.diag(sc.noise.R_matrix))  # the default layer
    e_post = r.measurement - r.estimate
    e_post[..., 2] = wrap_angle(e_post[..., 2])
    assert np.all(np.abs(e_post) <= psi + 1e-12)
    # the heading crossed +-pi on the way round and the error stayed small: the angle maths held
    assert np.any(np.abs(np.diff(r.estimate[0, :, 2])) > np.pi)
    assert r.metrics().mean()["estimation_rmse"] < r.metrics().mean()["measurement_rmse"]


def test_the_kf_wins_on_the_true_model_and_the_svsf_on_an_unmodelled_input():
    """On the model it was built for the KF is optimal; with an input bias the model does not know,
    the SVSF's switching gain keeps the error near the noise level while the KF's estimate lags."""
    model = linear_model(A, B, H)
    filters = {
        "kf": KalmanFilter(model=model, Q=Q, R=R),
        "svsf": SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=0.3, gamma=0.1),
        "svsf_kf": SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=0.3, layer="variable"),
    }
    u, truth, zs = _linear_run(3)
    clean = {name: _rmse(_filtered(f, u, zs)[0], truth) for name, f in filters.items()}
    assert clean["kf"] < 0.6 * min(clean["svsf"], clean["svsf_kf"])
    u, truth, zs = _linear_run(3, input_bias=2.0)
    biased = {name: _rmse(_filtered(f, u, zs)[0], truth) for name, f in filters.items()}
    assert max(biased["svsf"], biased["svsf_kf"]) < 0.2 * biased["kf"]
    assert max(biased["svsf"], biased["svsf_kf"]) < 2.0 * max(clean["svsf"], clean["svsf_kf"])


def test_the_svsf_covariance_is_the_joseph_form_of_its_gain():
    """P = (I - K H) P (I - K H)^T + K R K^T with K = H^-1 diag(A o sat(e / psi) / e), written here apart."""
    model = linear_model(A, B, H)
    psi, gamma = np.array([0.05, 0.08]), 0.2
    filt = SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=psi, gamma=gamma)
    x, P = np.array([[0.3, -0.1]]), np.array([[[0.02, 0.003], [0.003, 0.01]]])
    e_prev = np.array([[0.01, -0.04]])
    z = np.array([[0.35, 0.2]])
    state = filt.update_state(biotrack.estimation.FilterState(x, P, (e_prev,)), z)
    e = z[0] - H @ x[0]
    sat = np.clip(e / psi, -1, 1)
    K = np.linalg.inv(H) @ np.diag((np.abs(e) + gamma * np.abs(e_prev[0])) * sat / e)
    np.testing.assert_allclose(state.x[0], x[0] + K @ e, rtol=0, atol=1e-14)
    IKH = np.eye(2) - K @ H
    np.testing.assert_allclose(state.P[0], IKH @ P[0] @ IKH.T + K @ R @ K.T, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(state.extra[0][0], z[0] - H @ state.x[0], rtol=0, atol=1e-14)


def test_the_svsf_refuses_bad_parameters():
    model = linear_model(A, B, H)
    with pytest.raises(ValueError, match=r"filter\.gamma must be in \[0, 1\)"):
        SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=0.1, gamma=1.0)
    with pytest.raises(ValueError, match=r"filter\.psi must be one width > 0"):
        SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=[0.1, -0.1])
    with pytest.raises(ValueError, match=r"filter\.layer must be one of fixed, variable"):
        SmoothVariableStructureFilter(model=model, Q=Q, R=R, psi=0.1, layer="wide")
    with pytest.raises(ValueError, match="as many measurements as states"):
        SmoothVariableStructureFilter(model=linear_model(A, B, H[:1]), Q=Q, R=R[:1, :1], psi=0.1)
