"""Sigma points: the weights are a partition of unity, the transform is exact on linear maps, headings average on
the circle (negative W_0, yaw near +-pi)."""

import math

import numpy as np
import pytest

from biotrack.estimation import SigmaPoints, sigma_points, unscented_transform
from biotrack.geometry import POSE_ANGLES, residual

EPS = np.finfo(float).eps
ALPHAS = (1e-3, 0.1, 0.5, 1.0)
NO_ANGLES = np.zeros(3, dtype=bool)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("kappa", [0.0, 1.0, 2.0])
def test_scaled_weights_sum_to_one(alpha, kappa):
    Wm, Wc, scale = SigmaPoints("merwe", alpha=alpha, beta=2.0, kappa=kappa).weights(3)
    lam = alpha**2 * (3 + kappa) - 3
    assert abs(math.fsum(Wm) - 1.0) <= 1e-12 and abs(Wm.sum() - 1.0) <= 1e-12
    # the covariance weights add 1 - alpha^2 + beta at the centre (2.36)
    assert abs(math.fsum(Wc) - (2.0 - alpha**2 + 2.0)) <= 4 * EPS * abs(Wc[0])
    np.testing.assert_allclose(Wm[0], lam / (3 + lam), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(Wm[1:], 0.5 / (3 + lam), rtol=1e-14)
    assert scale == pytest.approx(3 + lam, rel=1e-15)


@pytest.mark.parametrize("kappa", [1.0, 0.5, -1.0, 2.0])
def test_julier_weights_sum_to_one(kappa):
    Wm, Wc, _ = SigmaPoints("julier", kappa=kappa).weights(3)
    assert abs(math.fsum(Wm) - 1.0) <= 1e-12 and np.array_equal(Wm, Wc)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_the_transform_of_a_linear_map_recovers_mean_and_covariance(alpha, rng):
    """Within 1e-12 (relative to the values' size) for alpha >= 0.1. At alpha = 1e-3 the centre weight is about
    -1e6 and the points sit 1e-3 sigma from the centre: evaluating f there rounds by one ulp of f, which the
    weights multiply by ~2e5, so double precision allows the mean no better than ~eps * max|W| (~1e-10 here);
    the covariance stays within 1e-12 at every alpha."""
    for _ in range(100):
        kappa = rng.choice([0.0, 1.0, 2.0])
        Wm, Wc, scale = SigmaPoints("merwe", alpha=alpha, beta=2.0, kappa=kappa).weights(3)
        A, b, x = rng.normal(size=(3, 3)), rng.normal(size=3), rng.normal(size=3)
        M = rng.normal(size=(3, 3))
        P = M @ M.T + 0.1 * np.eye(3)
        Y = np.ascontiguousarray(sigma_points(x, P, scale) @ A.T + b)
        Qn = np.diag([1e-3, 2e-3, 3e-3])
        mean, cov = unscented_transform(Y, Wm, Wc, Qn, NO_ANGLES)
        y_true, C_true = A @ x + b, A @ P @ A.T + Qn
        mean_tol = max(1e-12, 4 * EPS * np.abs(Wm).max()) * max(1.0, np.abs(y_true).max())
        assert np.abs(mean - y_true).max() <= mean_tol
        assert np.abs(cov - C_true).max() <= 1e-12 * max(1.0, np.abs(C_true).max())


POINTS = [
    SigmaPoints("merwe", alpha=1e-3, beta=2.0, kappa=0.0),  # W_0 ~ -1e6
    SigmaPoints("merwe", alpha=0.1, beta=2.0, kappa=0.0),
    SigmaPoints("merwe", alpha=0.5, beta=2.0, kappa=1.0),
    SigmaPoints("merwe", alpha=1.0, beta=2.0, kappa=0.0),  # points sqrt(3) sigma out
    SigmaPoints("julier", kappa=-1.0),  # W_0 = -1/2
    SigmaPoints("julier", kappa=1.0),  # points 2 sigma out
]


@pytest.mark.parametrize("points", POINTS, ids=lambda p: f"{p.kind}-a{p.alpha}-k{p.kappa}")
@pytest.mark.parametrize("yaw", [3.13, -3.13, math.pi, 0.2])
@pytest.mark.parametrize("sigma_theta", [0.1, 0.5, 1.0])
def test_the_heading_mean_is_right_near_pi_with_negative_centre_weight(points, yaw, sigma_theta):
    """The points straddle +-pi (they are wrapped); the transform of the identity must give the pose and P back."""
    Wm, Wc, scale = points.weights(3)
    x = np.array([1.0, -2.0, yaw])
    P = np.array([[0.04, 0.01, 0.02 * sigma_theta], [0.01, 0.09, -0.01 * sigma_theta], [0.0, 0.0, sigma_theta**2]])
    P[2, :2] = P[:2, 2]
    X = sigma_points(x, P, scale)
    X[:, 2] = (X[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.ptp(X[:, 2]) > math.pi or abs(yaw) < 1 or sigma_theta < 0.5 or points.alpha < 0.5  # they do wrap
    mean, cov = unscented_transform(X, Wm, Wc, np.zeros((3, 3)), POSE_ANGLES)
    tol = max(1e-12, 4 * EPS * np.abs(Wm).max())
    assert abs(residual(mean, x, POSE_ANGLES)).max() <= tol
    assert -math.pi < mean[2] <= math.pi
    np.testing.assert_allclose(cov, P, rtol=0, atol=1e-12)
