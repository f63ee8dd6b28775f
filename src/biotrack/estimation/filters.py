"""Filters behind one interface, batched over runs: KF (2.17-2.23), EKF (2.24-2.32), UKF (2.33-2.48).

Every filter is a frozen record of its model and noise covariances with two pure methods,
``predict(x, P, u, dt)`` and ``update(x, P, z)``, over x of shape (runs, n) and P of shape
(runs, n, n); each returns new arrays. Q and R are covariances, i.e. *variances* on the diagonal,
as in the thesis. The formulas are the kernels at the top of this module, one robot at a time.
"""

from dataclasses import dataclass, field

import numpy as np
from numba import types

from .._jit import (
    MEASUREMENT_FN,
    MEASUREMENT_JACOBIAN_FN,
    PROCESS_FN,
    PROCESS_JACOBIAN_FN,
    jit,
    kernel,
    mask,
    mat,
    mats,
    vec,
)
from ..geometry import residual, weighted_mean
from .kalman import kalman_correct, linear_predict
from .models import StateSpaceModel, linear_f, unicycle_pose_model
from .sigma_points import SigmaPoints, sigma_points

# ---- one robot -------------------------------------------------------------------------------


@jit
def ekf_predict(x, P, u, dt, model_f, model_F, params, Q):
    """x = f(x, u) (2.24), P = F P F^T + Q with F = df/dx at the prior (2.25-2.27)."""
    F = model_F(x, u, dt, params)
    _, P_new = linear_predict(x, P, F, np.zeros(x.size), Q)
    return model_f(x, u, dt, params), P_new


@jit
def ekf_update(x, P, z, model_h, model_H, params, R, x_angles, z_angles):
    """Correction with H = dh/dx at the prior (2.28-2.32)."""
    H = model_H(x, params)
    y = residual(z, model_h(x, params), z_angles)
    return kalman_correct(x, P, y, H @ P @ H.T + R, P @ H.T, x_angles)


@jit
def unscented_transform(Y, Wm, Wc, noise, angles):
    """Mean and covariance of the points Y (2.40-2.41, 2.43-2.44), angles averaged on the circle."""
    mean = weighted_mean(Y, Wm, angles)
    cov = noise.copy()
    for i in range(Y.shape[0]):
        d = residual(Y[i], mean, angles)
        cov += Wc[i] * np.outer(d, d)
    return mean, cov


@jit
def ukf_predict(x, P, u, dt, model_f, params, Q, Wm, Wc, scale, angles):
    """Propagate the sigma points of (x, P) through f (2.39) and take their transform (2.40-2.41)."""
    X = sigma_points(x, P, scale)
    Y = np.empty_like(X)
    for i in range(X.shape[0]):
        Y[i] = model_f(X[i], u, dt, params)
    return unscented_transform(Y, Wm, Wc, Q, angles)


@jit
def ukf_update(x, P, z, model_h, params, R, Wm, Wc, scale, x_angles, z_angles):
    """Correction (2.42-2.48) from sigma points drawn anew from the predicted (x, P), as filterpy does.

    Drawing them anew makes the UKF exact on linear models.
    """
    X = sigma_points(x, P, scale)
    Z = np.empty((X.shape[0], z.size))
    for i in range(X.shape[0]):
        Z[i] = model_h(X[i], params)
    z_hat, S = unscented_transform(Z, Wm, Wc, R, z_angles)
    Pxz = np.zeros((x.size, z.size))
    for i in range(X.shape[0]):
        Pxz += Wc[i] * np.outer(residual(X[i], x, x_angles), residual(Z[i], z_hat, z_angles))
    return kalman_correct(x, P, residual(z, z_hat, z_angles), S, Pxz, x_angles)


# ---- batches of robots -----------------------------------------------------------------------


@kernel(types.Tuple((mat, mats))(mat, mats, mat, types.float64, PROCESS_FN, PROCESS_JACOBIAN_FN, vec, mat))
def _ekf_predict_batch(x, P, u, dt, f, F, params, Q):
    x_new, P_new = np.empty_like(x), np.empty_like(P)
    for i in range(x.shape[0]):
        x_new[i], P_new[i] = ekf_predict(x[i], P[i], u[i], dt, f, F, params, Q)
    return x_new, P_new


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, MEASUREMENT_JACOBIAN_FN, vec, mat, mask, mask))
def _ekf_update_batch(x, P, z, h, H, params, R, x_angles, z_angles):
    x_new, P_new = np.empty_like(x), np.empty_like(P)
    for i in range(x.shape[0]):
        x_new[i], P_new[i] = ekf_update(x[i], P[i], z[i], h, H, params, R, x_angles, z_angles)
    return x_new, P_new


@kernel(types.Tuple((mat, mats))(mat, mats, mat, types.float64, PROCESS_FN, vec, mat, vec, vec, types.float64, mask))
def _ukf_predict_batch(x, P, u, dt, f, params, Q, Wm, Wc, scale, angles):
    x_new, P_new = np.empty_like(x), np.empty_like(P)
    for i in range(x.shape[0]):
        x_new[i], P_new[i] = ukf_predict(x[i], P[i], u[i], dt, f, params, Q, Wm, Wc, scale, angles)
    return x_new, P_new


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, vec, mat, vec, vec, types.float64, mask, mask))
def _ukf_update_batch(x, P, z, h, params, R, Wm, Wc, scale, x_angles, z_angles):
    x_new, P_new = np.empty_like(x), np.empty_like(P)
    for i in range(x.shape[0]):
        x_new[i], P_new[i] = ukf_update(x[i], P[i], z[i], h, params, R, Wm, Wc, scale, x_angles, z_angles)
    return x_new, P_new


# ---- the interface ---------------------------------------------------------------------------


def check_covariance(name, value, size, allow_singular=True):
    """A square symmetric positive semi-definite (or definite) matrix of shape (size, size).

    A number means that variance on each axis, a vector of ``size`` the diagonal.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.eye(size) * arr
    elif arr.ndim == 1 and arr.shape == (size,):
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(f"{name} must be a number, {size} variances or a {size}x{size} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if np.any(np.diag(arr) < 0):
        raise ValueError(f"{name} is a covariance (variances on the diagonal) and must not be negative")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-15):
        raise ValueError(f"{name} must be symmetric")
    smallest = np.linalg.eigvalsh(arr).min()
    tol = 1e-12 * max(1.0, np.abs(arr).max())
    if smallest < -tol or (not allow_singular and smallest <= tol):
        rule = "positive semi-definite" if allow_singular else "positive definite"
        raise ValueError(f"{name} must be {rule} (smallest eigenvalue {smallest:.3g})")
    return arr


def _batch(name, value, shape):
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape[1:] != shape:
        raise ValueError(f"{name} must have shape (runs, {', '.join(map(str, shape))}), got {arr.shape}")
    return arr


@dataclass(frozen=True)
class Filter:
    """Common part of the model-based filters: the model and its process and measurement covariances."""

    model: StateSpaceModel = field(default_factory=unicycle_pose_model)
    Q: np.ndarray = None
    R: np.ndarray = None

    def __post_init__(self):
        m = self.model
        object.__setattr__(self, "Q", check_covariance("filter.Q", 0.0 if self.Q is None else self.Q, m.n))
        if self.R is None:
            raise ValueError("filter.R is required: the measurement covariance")
        object.__setattr__(self, "R", check_covariance("filter.R", self.R, m.m, allow_singular=False))

    def _inputs(self, x, P, u=None, z=None):
        m = self.model
        out = [_batch("x", x, (m.n,)), _batch("P", P, (m.n, m.n))]
        if u is not None:
            out.append(_batch("u", u, (m.nu,)))
        if z is not None:
            out.append(_batch("z", z, (m.m,)))
        return out


@dataclass(frozen=True)
class KalmanFilter(Filter):
    """The linear Kalman filter (2.17-2.23); its model must be linear (``linear_model``)."""

    def __post_init__(self):
        super().__post_init__()
        if type(self) is KalmanFilter and self.model.f is not linear_f:
            raise ValueError("filter: the KF is for linear models (biotrack.estimation.linear_model); use the EKF or UKF")

    def predict(self, x, P, u, dt):
        x, P, u = self._inputs(x, P, u=u)
        return _ekf_predict_batch(x, P, u, float(dt), self.model.f, self.model.F, self.model.params, self.Q)

    def update(self, x, P, z):
        x, P, z = self._inputs(x, P, z=z)
        m = self.model
        return _ekf_update_batch(x, P, z, m.h, m.H, m.params, self.R, m.state_angles, m.meas_angles)


@dataclass(frozen=True)
class ExtendedKalmanFilter(KalmanFilter):
    """The EKF (2.24-2.32): the KF's equations with the model's analytic Jacobians F and H.

    On a linear model the Jacobians are the model's matrices and the two are the same filter.
    """

    def __post_init__(self):
        super().__post_init__()
        if self.model.F is None or self.model.H is None:
            raise ValueError("filter: the EKF needs the model's Jacobians F and H")


@dataclass(frozen=True)
class UnscentedKalmanFilter(Filter):
    """The UKF (2.33-2.48) with Julier's kappa points or the scaled (alpha, beta, kappa) points."""

    points: SigmaPoints = field(default_factory=SigmaPoints)

    def __post_init__(self):
        super().__post_init__()
        Wm, Wc, scale = self.points.weights(self.model.n)
        object.__setattr__(self, "_weights", (Wm, Wc, float(scale)))

    def predict(self, x, P, u, dt):
        x, P, u = self._inputs(x, P, u=u)
        m = self.model
        return _ukf_predict_batch(x, P, u, float(dt), m.f, m.params, self.Q, *self._weights, m.state_angles)

    def update(self, x, P, z):
        x, P, z = self._inputs(x, P, z=z)
        m = self.model
        return _ukf_update_batch(x, P, z, m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles)


@dataclass(frozen=True)
class NoFilter:
    """No estimation: the controller sees the raw measurement (which must be the full state)."""

    def predict(self, x, P, u, dt):
        return x, P

    def update(self, x, P, z):
        z = np.ascontiguousarray(z, dtype=float)
        return z.copy(), P
