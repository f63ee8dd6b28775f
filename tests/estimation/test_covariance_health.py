"""Covariance health: P symmetric after every step, a P without Cholesky factor repaired (flagged, warned)
or refused, never a silent NaN."""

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
    CovarianceRepairWarning,
    ExtendedKalmanFilter,
    UnscentedKalmanFilter,
)
from biotrack.estimation.health import covariance_health, has_cholesky, repair_covariance

R = 1e-4 * np.eye(3)
X = np.array([[0.0, 4.0, 0.1]])
U = np.array([[1.0, 0.2]])
INDEFINITE = np.array([[1e-4, 0.0, 0.0], [0.0, 1e-4, 2e-4], [0.0, 2e-4, 1e-4]])  # eigenvalue -1e-4

ILL_CONDITIONED = {"T": 1.0, "filter.P0": 1e12, "filter.R": 1e-10}
"""P0 = 1e12 and R = 1e-10: the first correction P - K S K^T cancels 1e12 down to 1e-10 in double
precision, and the standard UKF's next Cholesky fails."""


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_p_is_exactly_symmetric_and_positive_definite_after_every_step(kind):
    noise = [[1e-6, 4e-7, 1e-7], [4e-7, 2e-6, -3e-7], [1e-7, -3e-7, 3e-6]]
    # dropouts: predict-only steps record the predicted P too
    sc = biotrack.load_scenario("circle-noise", {"filter.type": kind, "noise.Q": noise, "T": 3.0, "faults.dropout_probability": 0.3})
    r = biotrack.simulate(sc, runs=3)
    P = r.covariance
    assert np.array_equal(P, np.swapaxes(P, -1, -2))
    assert np.linalg.eigvalsh(P).min() > 0
    assert r.metrics().per_run["covariance_repaired"].tolist() == [0, 0, 0]


@pytest.mark.parametrize("make", [UnscentedKalmanFilter, ExtendedKalmanFilter])
@pytest.mark.parametrize("step", ["predict", "update"])
def test_a_covariance_without_cholesky_factor_is_repaired_with_a_warning_and_a_flag(make, step):
    f = make(Q=1e-6, R=R)
    with pytest.warns(CovarianceRepairWarning, match="repaired"):
        if step == "predict":
            x, P, status = f.predict_with_status(X, INDEFINITE[None], U, 0.01)
        else:
            x, P, status = f.update_with_status(X, INDEFINITE[None], X + 0.01)
    assert status[0] & StepStatus.REPAIRED
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(P))
    assert np.array_equal(P[0], P[0].T) and np.linalg.eigvalsh(P[0]).min() > 0
    assert has_cholesky(P[0])


@pytest.mark.parametrize("make", [UnscentedKalmanFilter, ExtendedKalmanFilter])
def test_on_bad_covariance_raise_refuses_instead_of_repairing(make):
    f = make(Q=1e-6, R=R, on_bad_covariance="raise")
    with pytest.raises(BadCovarianceError, match=r"run\(s\) \[0\].*on_bad_covariance = 'raise'"):
        f.predict(X, INDEFINITE[None], U, 0.01)
    x, P = f.predict(X, 1e-4 * np.eye(3)[None], U, 0.01)  # a healthy P passes
    assert np.all(np.isfinite(P))


def test_non_finite_state_or_covariance_is_refused_where_it_enters():
    f = UnscentedKalmanFilter(Q=1e-6, R=R)
    with pytest.raises(ValueError, match="x and P must be finite"):
        f.predict(np.array([[0.0, np.nan, 0.0]]), R[None], U, 0.01)
    with pytest.raises(ValueError, match="x and P must be finite"):
        f.update(X, np.full((1, 3, 3), np.inf), X)


def test_the_standard_ukf_breaks_on_an_ill_conditioned_run_and_is_repaired_or_refused():
    sc = biotrack.load_scenario("line-noise", ILL_CONDITIONED)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = biotrack.simulate(sc, runs=3)
    assert any(issubclass(w.category, CovarianceRepairWarning) for w in caught)
    repaired = r.metrics().per_run["covariance_repaired"]
    assert np.all(repaired >= 1)
    assert np.all(np.isfinite(r.estimate)) and np.all(np.isfinite(r.covariance))
    assert np.array_equal(repaired, ((r.measurement_status & StepStatus.REPAIRED) != 0).sum(axis=1))
    with pytest.raises(BadCovarianceError):
        biotrack.simulate(sc.with_overrides({"filter.on_bad_covariance": "raise"}))


def test_a_healthy_covariance_passes_the_check_unchanged():
    P = np.array([[2e-4, 1e-5, 0.0], [1e-5, 3e-4, 2e-6], [0.0, 2e-6, 1e-4]])
    out, flag = covariance_health(P)
    assert flag == 0 and np.array_equal(out, P)


def _symmetric(n):
    return arrays(np.float64, (n, n), elements=st.floats(-1e3, 1e3)).map(lambda a: 0.5 * (a + a.T))


@given(_symmetric(3), st.integers(-12, 12))
def test_repair_gives_a_symmetric_matrix_with_a_cholesky_factor(A, exponent):
    A = A * 10.0**exponent
    P = repair_covariance(A)
    assert np.all(np.isfinite(P)) and np.array_equal(P, P.T) and has_cholesky(P)


@given(arrays(np.float64, (3, 2), elements=st.floats(-1e3, 1e3)), st.integers(-12, 12))
def test_repair_barely_moves_a_covariance_that_is_only_semi_definite(L, exponent):
    """A rank-deficient P (L L^T, rank <= 2) gets its zero eigenvalue lifted by about 1e-12 of the largest."""
    P = (L * 10.0**exponent) @ (L * 10.0**exponent).T
    top = np.abs(np.linalg.eigvalsh(P)).max()
    fixed = repair_covariance(P)
    assert has_cholesky(fixed)
    assert np.abs(fixed - P).max() <= 1e-9 * top + 1e-290  # a zero P becomes about 1e-300 I


def test_a_non_finite_covariance_is_replaced_by_a_broad_finite_one():
    P = np.diag([1e-4, np.nan, 4e-4])
    fixed = repair_covariance(P)
    assert has_cholesky(fixed) and fixed[1, 1] >= 4e-4 and fixed[0, 0] == pytest.approx(1e-4)
