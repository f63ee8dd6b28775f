"""The KF (2.17-2.23) and the EKF (2.24-2.32): kernels for one robot, batch kernels, and the filter objects."""

from dataclasses import dataclass

import numpy as np
from numba import types

from .._jit import MEASUREMENT_FN, MEASUREMENT_JACOBIAN_FN, PROCESS_FN, PROCESS_JACOBIAN_FN, jit, kernel, mask, mat, mats, vec
from ..checks import check_time_step
from ..geometry import residual
from ..specs import Spec
from . import _pose_kernels as pose
from .base import Filter, _jacobian, _measured, flags
from .health import MISSING, covariance_health, finite_components, take_block, take_rows
from .kalman import gated_correct, linear_predict
from .models import linear_f, pose_measurement_jacobian

# Each step returns (x, P, status) with the codes of ``health``: a predict's status is 0 or REPAIRED;
# an update's says what was done with z (USED, PARTIAL, MISSING, REJECTED), plus REPAIRED. P is
# checked (``covariance_health``: symmetrised, repaired if it has no Cholesky factor) on the way in
# and on the way out.


@jit
def ekf_predict(x, P, u, dt, model_f, model_F, params, Q):
    """x = f(x, u) (2.24), P = F P F^T + Q with F = df/dx at the prior (2.25-2.27)."""
    P, repaired_in = covariance_health(P)
    F = model_F(x, u, dt, params)
    _, P_new = linear_predict(x, P, F, np.zeros(x.size), Q)
    P_new, repaired = covariance_health(P_new)
    return model_f(x, u, dt, params), P_new, repaired_in | repaired


@jit
def ekf_innovation(x, P, z, ok, model_h, model_H, params, R, z_angles):
    """Innovation y = z - h(x) over the components ``ok``, its covariance S = H P H^T + R and P H^T (2.28-2.30)."""
    H = take_rows(_jacobian(model_H, x, params), ok)
    y = take_rows(residual(z, _measured(model_h, x, params), z_angles), ok)
    PHt = P @ H.T
    return y, H @ PHt + take_block(R, ok), PHt


@jit
def ekf_update(x, P, z, model_h, model_H, params, R, x_angles, z_angles, gate):
    """Correction with H = dh/dx at the prior (2.28-2.32), from the finite components of z, gated."""
    P, repaired_in = covariance_health(P)
    ok = finite_components(z)
    if ok.size == 0:
        return x.copy(), P, MISSING | repaired_in
    y, S, PHt = ekf_innovation(x, P, z, ok, model_h, model_H, params, R, z_angles)
    x_new, P_new, status = gated_correct(x, P, y, S, PHt, x_angles, gate, z.size)
    return x_new, P_new, status | repaired_in



@kernel(types.Tuple((mat, mats, flags))(mat, mats, mat, types.float64, PROCESS_FN, PROCESS_JACOBIAN_FN, vec, mat))
def _ekf_predict_batch(x, P, u, dt, f, F, params, Q):
    x_new, P_new, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], P_new[i], status[i] = ekf_predict(x[i], P[i], u[i], dt, f, F, params, Q)
    return x_new, P_new, status


@kernel(types.Tuple((mat, mats, flags))(mat, mats, mat, MEASUREMENT_FN, MEASUREMENT_JACOBIAN_FN, vec, mat, mask, mask, vec))
def _ekf_update_batch(x, P, z, h, H, params, R, x_angles, z_angles, gate):
    x_new, P_new, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], P_new[i], status[i] = ekf_update(x[i], P[i], z[i], h, H, params, R, x_angles, z_angles, gate)
    return x_new, P_new, status


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, MEASUREMENT_JACOBIAN_FN, vec, mat, mask))
def _ekf_innovation_batch(x, P, z, h, H, params, R, z_angles):
    all_components = np.arange(z.shape[1])
    y, S = np.empty_like(z), np.empty((z.shape[0], z.shape[1], z.shape[1]))
    for i in range(x.shape[0]):
        y[i], S[i], _ = ekf_innovation(x[i], P[i], z[i], all_components, h, H, params, R, z_angles)
    return y, S



@dataclass(frozen=True)
class KalmanFilter(Filter):
    """The linear Kalman filter (2.17-2.23); its model must be linear (``linear_model``)."""

    def __post_init__(self):
        super().__post_init__()
        if type(self) is KalmanFilter and self.model.f is not linear_f:
            raise ValueError("filter: the KF is for linear models (biotrack.estimation.linear_model); use the EKF or UKF")

    def predict_with_status(self, x, P, u, dt):
        x, P, u = self._inputs(x, P, u=u)
        m = self.model
        if self._unicycle:
            return self._checked(pose.predict_batch(pose.EKF, self._pose_params, x, P, u, check_time_step(dt)), "filter predict")
        return self._checked(_ekf_predict_batch(x, P, u, check_time_step(dt), m.f, m.F, m.params, self.Q), "filter predict")

    def update_with_status(self, x, P, z):
        x, P, z = self._inputs(x, P, z=z)
        m = self.model
        if self._pose:
            step = pose.update_batch(pose.EKF, self._pose_params, x, P, z)
        else:
            step = _ekf_update_batch(x, P, z, m.h, m.H, m.params, self.R, m.state_angles, m.meas_angles, self._gate)
        return self._checked(step, "filter update")

    def _innovation(self, x, P, z):
        m = self.model
        if self._pose:
            return pose.innovation_batch(pose.EKF, self._pose_params, x, P, z)
        return _ekf_innovation_batch(x, P, z, m.h, m.H, m.params, self.R, m.meas_angles)


@dataclass(frozen=True)
class ExtendedKalmanFilter(KalmanFilter):
    """The EKF (2.24-2.32): the KF's equations with the model's analytic Jacobians F and H.

    On a linear model the Jacobians are the model's matrices and the two are the same filter.
    """

    def __post_init__(self):
        super().__post_init__()
        if self.model.F is None or self.model.H is None:
            raise ValueError("filter: the EKF needs the model's Jacobians F and H")

    @property
    def spec(self):
        """The compiled cycle's kind and parameters on the thesis's model (None for a subclass or another model)."""
        if type(self) is not ExtendedKalmanFilter or not self._unicycle or (self._pose and self.model.H is not pose_measurement_jacobian):
            return None
        return Spec(pose.EKF, self._pose_params)
