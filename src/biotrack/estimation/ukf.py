"""The UKF (2.33-2.48): kernels for one robot, batch kernels, and the filter object."""

from dataclasses import dataclass, field

import numpy as np
from numba import types

from .._jit import MEASUREMENT_FN, PROCESS_FN, jit, kernel, mask, mat, mats, vec
from ..checks import check_time_step
from ..geometry import residual, weighted_mean
from ..specs import Spec
from . import _pose_kernels as pose
from .base import Filter, _measured, flags
from .health import MISSING, covariance_health, finite_components, take_block, take_rows
from .kalman import gated_correct
from .sigma_points import SigmaPoints, sigma_points


@jit
def unscented_transform(Y, Wm, Wc, noise, angles):
    """Mean and covariance of the points Y (2.40-2.41, 2.43-2.44), angles averaged on the circle."""
    mean = weighted_mean(Y, Wm, angles)
    cov = noise.copy()
    n = mean.size
    for i in range(Y.shape[0]):
        d = residual(Y[i], mean, angles)
        for a in range(n):  # cov += Wc_i d d^T, without a temporary per point (the particle filter has many)
            for b in range(n):
                cov[a, b] += Wc[i] * (d[a] * d[b])
    return mean, cov


@jit
def ukf_predict(x, P, u, dt, model_f, params, Q, Wm, Wc, scale, angles):
    """Propagate the sigma points of (x, P) through f (2.39) and take their transform (2.40-2.41)."""
    P, repaired_in = covariance_health(P)
    X = sigma_points(x, P, scale)
    Y = np.empty_like(X)
    for i in range(X.shape[0]):
        Y[i] = model_f(X[i], u, dt, params)
    x_new, P_new = unscented_transform(Y, Wm, Wc, Q, angles)
    P_new, repaired = covariance_health(P_new)
    return x_new, P_new, repaired_in | repaired


@jit
def ukf_update(x, P, z, model_h, params, R, Wm, Wc, scale, x_angles, z_angles, gate):
    """Correction (2.42-2.48) from sigma points drawn anew from the predicted (x, P), as filterpy does.

    Drawing them anew makes the UKF exact on linear models. Only the finite components of z are used
    (the matching outputs of h and block of R), and the gate may refuse the measurement.
    """
    P, repaired_in = covariance_health(P)
    ok = finite_components(z)
    if ok.size == 0:
        return x.copy(), P, MISSING | repaired_in
    y, S, Pxz = ukf_innovation(x, P, z, ok, model_h, params, R, Wm, Wc, scale, x_angles, z_angles)
    x_new, P_new, status = gated_correct(x, P, y, S, Pxz, x_angles, gate, z.size)
    return x_new, P_new, status | repaired_in


@jit
def ukf_innovation(x, P, z, ok, model_h, params, R, Wm, Wc, scale, x_angles, z_angles):
    """Innovation y = z - z_hat over the components ``ok``, its covariance S and the cross-covariance Pxz,
    from sigma points of (x, P) through h (2.42-2.45)."""
    X = sigma_points(x, P, scale)
    Z = np.empty((X.shape[0], ok.size))
    for i in range(X.shape[0]):
        Z[i] = take_rows(_measured(model_h, X[i], params), ok)
    angles = take_rows(z_angles, ok)
    z_hat, S = unscented_transform(Z, Wm, Wc, take_block(R, ok), angles)
    Pxz = np.zeros((x.size, ok.size))
    for i in range(X.shape[0]):
        Pxz += Wc[i] * np.outer(residual(X[i], x, x_angles), residual(Z[i], z_hat, angles))
    return residual(take_rows(z, ok), z_hat, angles), S, Pxz



@kernel(types.Tuple((mat, mats, flags))(mat, mats, mat, types.float64, PROCESS_FN, vec, mat, vec, vec, types.float64, mask))
def _ukf_predict_batch(x, P, u, dt, f, params, Q, Wm, Wc, scale, angles):
    x_new, P_new, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], P_new[i], status[i] = ukf_predict(x[i], P[i], u[i], dt, f, params, Q, Wm, Wc, scale, angles)
    return x_new, P_new, status


@kernel(types.Tuple((mat, mats, flags))(mat, mats, mat, MEASUREMENT_FN, vec, mat, vec, vec, types.float64, mask, mask, vec))
def _ukf_update_batch(x, P, z, h, params, R, Wm, Wc, scale, x_angles, z_angles, gate):
    x_new, P_new, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], P_new[i], status[i] = ukf_update(x[i], P[i], z[i], h, params, R, Wm, Wc, scale, x_angles, z_angles, gate)
    return x_new, P_new, status


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, vec, mat, vec, vec, types.float64, mask, mask))
def _ukf_innovation_batch(x, P, z, h, params, R, Wm, Wc, scale, x_angles, z_angles):
    all_components = np.arange(z.shape[1])
    y, S = np.empty_like(z), np.empty((z.shape[0], z.shape[1], z.shape[1]))
    for i in range(x.shape[0]):
        y[i], S[i], _ = ukf_innovation(x[i], P[i], z[i], all_components, h, params, R, Wm, Wc, scale, x_angles, z_angles)
    return y, S



@dataclass(frozen=True)
class UnscentedKalmanFilter(Filter):
    """The UKF (2.33-2.48) with Julier's kappa points or the scaled (alpha, beta, kappa) points."""

    points: SigmaPoints = field(default_factory=SigmaPoints)

    def __post_init__(self):
        Wm, Wc, scale = self.points.weights(self.model.n)
        object.__setattr__(self, "_weights", (Wm, Wc, float(scale)))
        super().__post_init__()

    def _pose_weights(self):
        Wm, Wc, scale = self._weights
        return pose.weights7(Wm), pose.weights7(Wc), scale

    @property
    def spec(self):
        """The compiled cycle's kind and parameters on the thesis's model (None for a subclass or another model)."""
        return Spec(pose.UKF, self._pose_params) if type(self) is UnscentedKalmanFilter and self._unicycle else None

    def predict_with_status(self, x, P, u, dt):
        x, P, u = self._inputs(x, P, u=u)
        m = self.model
        if self._unicycle:
            return self._checked(pose.predict_batch(pose.UKF, self._pose_params, x, P, u, check_time_step(dt)), "filter predict")
        step = _ukf_predict_batch(x, P, u, check_time_step(dt), m.f, m.params, self.Q, *self._weights, m.state_angles)
        return self._checked(step, "filter predict")

    def update_with_status(self, x, P, z):
        x, P, z = self._inputs(x, P, z=z)
        m = self.model
        if self._pose:
            step = pose.update_batch(pose.UKF, self._pose_params, x, P, z)
        else:
            step = _ukf_update_batch(x, P, z, m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles, self._gate)
        return self._checked(step, "filter update")

    def _innovation(self, x, P, z):
        m = self.model
        if self._pose:
            return pose.innovation_batch(pose.UKF, self._pose_params, x, P, z)
        return _ukf_innovation_batch(x, P, z, m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles)
