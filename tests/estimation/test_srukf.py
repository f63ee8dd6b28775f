"""The square-root UKF: the standard UKF's numbers on well-conditioned runs, finite where it breaks."""

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import biotrack
from biotrack import StepStatus
from biotrack.estimation import (
    BadCovarianceError,
    SigmaPoints,
    SquareRootUKF,
    StateSpaceModel,
    UnscentedKalmanFilter,
    unicycle_pose_model,
)
from biotrack.estimation.srukf import cholupdate, lower_factor

NAN = float("nan")
U = np.array([[1.0, 0.3]])


def _rotation(a, b):
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return Rz @ Rx


@pytest.mark.parametrize("name", ["line-noise", "circle-noise", "high-noise"])
@pytest.mark.parametrize("points", [{}, {"filter.points": "merwe", "filter.alpha": 0.5, "filter.kappa": 0.0}])
def test_the_srukf_equals_the_ukf_on_the_shipped_noisy_scenarios(name, points):
    """Within 1e-9 on x and relative 1e-9 on P over the whole closed loop; the merwe points here have
    W0 = -0.25 < 0, so the rank-one downdate is exercised."""
    standard = biotrack.simulate(biotrack.load_scenario(name, points), runs=3, seed=5)
    square_root = biotrack.simulate(biotrack.load_scenario(name, {**points, "filter.type": "srukf"}), runs=3, seed=5)
    assert np.abs(standard.estimate - square_root.estimate).max() < 1e-9
    assert np.abs(standard.covariance - square_root.covariance).max() < 1e-9 * np.abs(standard.covariance).max()
    assert np.abs(standard.v - square_root.v).max() < 1e-9
    assert np.all(square_root.measurement_status == StepStatus.USED)


def _range_bearing(x, params):
    """A beacon at the origin: range and bearing (nonlinear, so the zeroth sigma point matters)."""
    return np.array([np.hypot(x[0], x[1]), np.arctan2(x[1], x[0])])


@pytest.mark.parametrize("points", [SigmaPoints("julier", kappa=1.0), SigmaPoints("merwe", alpha=0.5, kappa=0.0),
                                    SigmaPoints("merwe", alpha=1.0, kappa=1.0)])
def test_the_srukf_equals_the_ukf_where_the_model_is_strongly_nonlinear(points):
    """Heading sigma 0.7 rad, 0.5 s steps and a range-bearing sensor: the W0 terms are large here."""
    base = unicycle_pose_model()
    model = StateSpaceModel(f=base.f, h=_range_bearing, n=3, m=2, nu=2, state_angles=base.state_angles,
                            meas_angles=np.array([False, True]))
    R = np.diag([1e-2, 1e-3])
    ukf = UnscentedKalmanFilter(model=model, Q=1e-4, R=R, points=points)
    sr = SquareRootUKF(model=model, Q=1e-4, R=R, points=points)
    x = np.array([[2.0, 1.0, 0.4]])
    P = np.diag([0.05, 0.05, 0.5])[None]
    xs, S = x.copy(), sr.factor(P)
    rng = np.random.default_rng(1)
    for _ in range(10):
        u = np.array([[1.0, rng.normal()]])
        x, P = ukf.predict(x, P, u, 0.5)
        xs, S, _ = sr.predict_factor(xs, S, u, 0.5)
        np.testing.assert_allclose(xs, x, atol=1e-9)
        np.testing.assert_allclose(sr.covariance_of(S), P, atol=1e-9 * np.abs(P).max())
        z = _range_bearing(x[0], None) + rng.normal(scale=[0.1, 0.03])
        x, P = ukf.update(x, P, z[None])
        xs, S, _ = sr.update_factor(xs, S, z[None])
        np.testing.assert_allclose(xs, x, atol=1e-9)
        np.testing.assert_allclose(sr.covariance_of(S), P, atol=1e-9 * np.abs(P).max())


def test_the_srukf_handles_partial_missing_and_gated_measurements_like_the_ukf():
    P = np.array([[4e-4, 1e-4, 2e-5], [1e-4, 3e-4, -3e-5], [2e-5, -3e-5, 5e-4]])
    x = np.array([[0.3, -0.2, 3.1]])
    ukf = UnscentedKalmanFilter(Q=1e-6, R=1e-4, gate_probability=0.999)
    sr = SquareRootUKF(Q=1e-6, R=1e-4, gate_probability=0.999)
    S = sr.factor(P[None])
    for z, expected in (([0.31, NAN, 3.12], StepStatus.PARTIAL), ([NAN] * 3, StepStatus.MISSING),
                        ([0.8, -0.2, 3.1], StepStatus.REJECTED), ([0.31, -0.19, -3.13], StepStatus.USED)):
        xa, Pa, sa = ukf.update_with_status(x, P[None], np.array([z]))
        xb, Sb, sb = sr.update_factor(x, S, np.array([z]))
        assert sa[0] == sb[0] == expected
        np.testing.assert_allclose(xb, xa, atol=1e-12)
        np.testing.assert_allclose(sr.covariance_of(Sb), Pa, atol=1e-15, rtol=1e-9)
        if expected in (StepStatus.MISSING, StepStatus.REJECTED):
            assert np.array_equal(xb, x) and np.array_equal(Sb, S)


def test_the_srukf_stays_finite_where_the_standard_ukf_cannot_factor_p():
    """P = S0 S0^T with eigenvalues 1e12, 1 and 1e-12 along rotated axes: formed in double precision
    it is not positive definite, so the standard UKF's Cholesky fails; the SR-UKF, carrying S0, runs on."""
    S0 = _rotation(0.7, 0.4) * np.array([1e6, 1.0, 1e-6])
    P0 = S0 @ S0.T
    assert np.abs(P0).max() > 1e11 and np.linalg.eigvalsh(P0).min() < 0  # the entries span 1e-12..1e12
    x = np.array([[0.0, 4.0, 0.1]])
    with pytest.raises(BadCovarianceError):
        UnscentedKalmanFilter(Q=1e-6, R=1e-4, on_bad_covariance="raise").predict(x, P0[None], U, 0.01)
    sr = SquareRootUKF(Q=1e-6, R=1e-4, on_bad_covariance="raise")
    S = lower_factor(S0)[None]
    truth = x[0].copy()
    rng = np.random.default_rng(0)
    for _ in range(100):
        truth = truth + np.array([0.01 * np.cos(truth[2]), 0.01 * np.sin(truth[2]), 0.003])
        x, S, _ = sr.predict_factor(x, S, U, 0.01)
        x, S, status = sr.update_factor(x, S, (truth + rng.normal(scale=1e-2, size=3))[None])
        assert status[0] == StepStatus.USED
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(S))
        assert np.linalg.eigvalsh(sr.covariance_of(S)[0]).min() > 0
    assert np.linalg.norm(x[0, :2] - truth[:2]) < 0.05


def test_on_an_ill_conditioned_run_the_standard_ukf_needs_repair_and_the_srukf_does_not():
    """P0 = 1e12 against R = 1e-10: the standard correction P - K S K^T cancels 1e12 to 1e-10."""
    overrides = {"T": 2.0, "filter.P0": [1e12, 1e12, 1e-12], "filter.R": 1e-10}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        standard = biotrack.simulate(biotrack.load_scenario("line-noise", overrides), runs=3)
    assert np.all(standard.metrics().per_run["covariance_repaired"] >= 1)
    with pytest.raises(BadCovarianceError):
        biotrack.simulate(biotrack.load_scenario("line-noise", {**overrides, "filter.on_bad_covariance": "raise"}))
    sr = biotrack.simulate(biotrack.load_scenario("line-noise", {**overrides, "filter.type": "srukf",
                                                                 "filter.on_bad_covariance": "raise"}), runs=3)
    assert np.all(sr.metrics().per_run["covariance_repaired"] == 0)
    assert np.all(np.isfinite(sr.estimate)) and np.all(np.isfinite(sr.covariance))
    assert np.linalg.eigvalsh(sr.covariance[:, 1:]).min() > 0
    assert sr.metrics().per_run["estimation_rmse"].max() < 0.05


def test_a_batch_of_srukf_runs_equals_its_runs_and_the_tracker_reproduces_them():
    sc = biotrack.load_scenario("circle-noise", {"T": 2.0, "filter.type": "srukf", "faults.dropout_probability": 0.1})
    batch = biotrack.simulate(sc, runs=3, seed=2)
    for i in range(3):
        single = biotrack.simulate(sc, runs=[i], seed=2)
        assert np.array_equal(batch.estimate[i], single.estimate[0]) and np.array_equal(batch.covariance[i], single.covariance[0])
    tracker = biotrack.Tracker.from_scenario(sc)
    for k in range(sc.steps):
        v, w = tracker.step(batch.time[k], batch.measurement[0, k])
        np.testing.assert_allclose([v, w], [batch.v[0, k], batch.w[0, k]], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tracker.covariance, batch.covariance[0, sc.steps - 1], rtol=1e-7, atol=1e-15)


def _lower(entries):
    L = np.tril(np.array(entries).reshape(3, 3))
    return L + np.diag(1.0 + np.abs(np.diag(L)))


@given(st.lists(st.floats(-2, 2), min_size=9, max_size=9), arrays(np.float64, 3, elements=st.floats(-2, 2)))
def test_cholupdate_matches_the_cholesky_of_the_updated_matrix(entries, v):
    L = _lower(entries)
    up, ok = cholupdate(L, v, 1.0)
    assert ok
    np.testing.assert_allclose(up, np.linalg.cholesky(L @ L.T + np.outer(v, v)), atol=1e-10)
    target = L @ L.T - np.outer(v, v)
    down, ok = cholupdate(L, v, -1.0)
    if np.linalg.eigvalsh(target).min() > 1e-6:
        assert ok
        np.testing.assert_allclose(down, np.linalg.cholesky(target), atol=1e-8)
    elif np.linalg.eigvalsh(target).min() < -1e-6:
        assert not ok


@given(arrays(np.float64, (3, 8), elements=st.floats(-1e3, 1e3)))
def test_lower_factor_is_a_lower_triangular_square_root(M):
    S = lower_factor(M)
    assert np.array_equal(S, np.tril(S)) and np.all(np.diag(S) >= 0)
    np.testing.assert_allclose(S @ S.T, M @ M.T, atol=1e-9 * max(1.0, np.abs(M).max() ** 2))


def test_factor_and_covariance_of_are_inverse_and_handle_a_singular_p():
    sr = SquareRootUKF(Q=0.0, R=1e-4, on_bad_covariance="raise")
    P = np.array([[[2e-4, 1e-5, 0.0], [1e-5, 3e-4, 0.0], [0.0, 0.0, 0.0]]])
    S = sr.factor(P)
    assert np.array_equal(S[0], np.tril(S[0]))
    np.testing.assert_allclose(sr.covariance_of(S), P, atol=1e-18)
    x, S2, _ = sr.predict_factor(np.zeros((1, 3)), S, U, 0.01)  # Q = 0 and a singular P: no repair needed
    assert np.all(np.isfinite(S2))
    np.testing.assert_allclose(sr.covariance_of(S2)[0, :2, :2], P[0, :2, :2], atol=1e-9)


def test_srukf_is_a_scenario_filter_type():
    sc = biotrack.load_scenario("line-noise", {"filter.type": "srukf"})
    assert isinstance(sc.filter.build(sc.noise), SquareRootUKF)
    with pytest.raises(ValueError, match=r"filter\.type must be one of .*srukf"):
        biotrack.load_scenario("line-noise", {"filter.type": "sr"})
