"""Filters behind one interface, batched over runs: KF (2.17-2.23), EKF (2.24-2.32), UKF (2.33-2.48).

Every filter is a frozen record of its model and noise covariances with two pure methods,
``predict(x, P, u, dt)`` and ``update(x, P, z)``, over x of shape (runs, n) and P of shape
(runs, n, n); each returns new arrays. Q and R are covariances, i.e. *variances* on the diagonal,
as in the thesis. The formulas are the kernels at the top of this module, one robot at a time.
A loop steps them through ``start`` / ``predict_state`` / ``update_state`` (``state.py``), which
filters that carry more than (x, P) (SVSF, adaptive UKF, particle filter) override.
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
from ..validation import check_time_step
from .health import (
    MISSING,
    check_bad_covariance,
    covariance_health,
    finite_components,
    measurement_status,
    take_block,
    take_rows,
)
from .kalman import gated_correct, linear_predict
from .models import StateSpaceModel, linear_f, pose_measurement, pose_measurement_jacobian, unicycle_pose_model
from .sigma_points import SigmaPoints, sigma_points
from .state import Stepwise

# ---- one robot -------------------------------------------------------------------------------
# Each step returns (x, P, status) with the codes of ``health``: a predict's status is 0 or REPAIRED;
# an update's says what was done with z (USED, PARTIAL, MISSING, REJECTED), plus REPAIRED. P is
# checked (``covariance_health``: symmetrised, repaired if it has no Cholesky factor) on the way in
# and on the way out.


@jit
def _measured(model_h, x, params):
    """h(x); a model function given as None is the thesis's pose model's (for compiled callers that name
    no function: a function passed inside compiled code could not be cached)."""
    if model_h is None:
        return pose_measurement(x, params)
    return model_h(x, params)


@jit
def _jacobian(model_H, x, params):
    """H(x), as ``_measured``."""
    if model_H is None:
        return pose_measurement_jacobian(x, params)
    return model_H(x, params)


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


@jit
def hold_unmeasured(x, z):
    """No filter's update: z where its components are finite, the previous x elsewhere; and the status
    (USED, PARTIAL, or MISSING when no component is finite)."""
    out = x.copy()
    used = 0
    for i in range(z.size):
        if np.isfinite(z[i]):
            out[i] = z[i]
            used += 1
    return out, (MISSING if used == 0 else measurement_status(used, z.size))


# ---- batches of robots -----------------------------------------------------------------------


@jit
def _hold_unmeasured_batch(x, z):
    x_new, status = np.empty_like(z), np.empty(z.shape[0], dtype=np.int8)
    for i in range(z.shape[0]):
        x_new[i], status[i] = hold_unmeasured(x[i], z[i])
    return x_new, status

flags = types.int8[::1]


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


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, MEASUREMENT_JACOBIAN_FN, vec, mat, mask))
def _ekf_innovation_batch(x, P, z, h, H, params, R, z_angles):
    all_components = np.arange(z.shape[1])
    y, S = np.empty_like(z), np.empty((z.shape[0], z.shape[1], z.shape[1]))
    for i in range(x.shape[0]):
        y[i], S[i], _ = ekf_innovation(x[i], P[i], z[i], all_components, h, H, params, R, z_angles)
    return y, S


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, vec, mat, vec, vec, types.float64, mask, mask))
def _ukf_innovation_batch(x, P, z, h, params, R, Wm, Wc, scale, x_angles, z_angles):
    all_components = np.arange(z.shape[1])
    y, S = np.empty_like(z), np.empty((z.shape[0], z.shape[1], z.shape[1]))
    for i in range(x.shape[0]):
        y[i], S[i], _ = ukf_innovation(x[i], P[i], z[i], all_components, h, params, R, Wm, Wc, scale, x_angles, z_angles)
    return y, S


# ---- the interface ---------------------------------------------------------------------------


MAX_VARIANCE = 1e100
"""The largest covariance entry accepted: beyond it the filters' sums and products could overflow."""


def check_covariance(name, value, size, allow_singular=True):
    """A square symmetric positive semi-definite (or definite) matrix of shape (size, size).

    A number means that variance on each axis, a vector of ``size`` the diagonal.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):  # ragged lists, strings
        raise ValueError(f"{name} must be a number, {size} variances or a {size}x{size} matrix, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if arr.ndim == 0:
        arr = np.eye(size) * arr
    elif arr.ndim == 1 and arr.shape == (size,):
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(f"{name} must be a number, {size} variances or a {size}x{size} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if np.abs(arr).max(initial=0.0) > MAX_VARIANCE:
        raise ValueError(f"{name} must have entries of at most {MAX_VARIANCE:.0e} (a standard deviation of 1e50), got {np.abs(arr).max():.3g}")
    if np.any(np.diag(arr) < 0):
        raise ValueError(f"{name} is a covariance (variances on the diagonal) and must not be negative")
    largest = np.abs(arr).max()
    if np.abs(arr - arr.T).max() > 1e-12 * largest:
        raise ValueError(f"{name} must be symmetric")
    smallest = np.linalg.eigvalsh(arr / largest).min() * largest if largest > 0 else 0.0  # scaled: no overflow near 1e308
    tol = 1e-12 * largest  # relative: a verdict that does not depend on the units (R = 1e-12 I is definite)
    if smallest < -tol or (not allow_singular and smallest <= tol):
        rule = "positive semi-definite" if allow_singular else "positive definite"
        raise ValueError(f"{name} must be {rule} (smallest eigenvalue {smallest:.3g})")
    return arr


def _batch(name, value, shape):
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape[1:] != shape:
        raise ValueError(f"{name} must have shape (runs, {', '.join(map(str, shape))}), got {arr.shape}")
    return arr


ON_BAD_COVARIANCE = ("repair", "raise")


def gate_thresholds(probability, m):
    """chi-square quantiles for 0..m measured components (index k: k components); inf without a gate."""
    gate = np.full(m + 1, np.inf)
    if probability is not None:
        from ..consistency import chi2_quantile

        gate[1:] = chi2_quantile(probability, np.arange(1, m + 1))
    return gate


@dataclass(frozen=True)
class Filter(Stepwise):
    """Common part of the model-based filters: the model, its covariances and what to do with bad data.

    ``gate_probability`` (None: no gate) turns on the chi-square outlier gate: a measurement whose NIS
    exceeds the chi-square quantile of that probability for the number of finite components is refused.
    ``on_bad_covariance`` says what happens when P loses its Cholesky factor: "repair" (and warn) or
    "raise" (``BadCovarianceError``).

    ``predict`` and ``update`` return (x, P); ``predict_with_status`` and ``update_with_status`` also
    return each run's status code (``StepStatus``, int8 of shape (runs,)).
    """

    model: StateSpaceModel = field(default_factory=unicycle_pose_model)
    Q: np.ndarray = None
    R: np.ndarray = None
    gate_probability: float = None
    on_bad_covariance: str = "repair"

    def __post_init__(self):
        m = self.model
        object.__setattr__(self, "Q", check_covariance("filter.Q", 0.0 if self.Q is None else self.Q, m.n))
        if self.R is None:
            raise ValueError("filter.R is required: the measurement covariance")
        object.__setattr__(self, "R", check_covariance("filter.R", self.R, m.m, allow_singular=False))
        p = self.gate_probability
        if p is not None and not (isinstance(p, (int, float)) and not isinstance(p, bool) and 0 < p < 1):
            raise ValueError(f"filter.gate_probability must be a probability in (0, 1), got {p!r}")
        if self.on_bad_covariance not in ON_BAD_COVARIANCE:
            raise ValueError(f"filter.on_bad_covariance must be 'repair' or 'raise', got {self.on_bad_covariance!r}")
        object.__setattr__(self, "_gate", gate_thresholds(p, m.m))
        object.__setattr__(self, "_pose", m.is_unicycle_pose)  # the thesis's model: the kernels of ``pose``
        if self._pose:
            object.__setattr__(self, "_pose_noise", (pose.sym6(self.Q), pose.sym6(self.R)))

    def _inputs(self, x, P, u=None, z=None):
        m = self.model
        out = [_batch("x", x, (m.n,)), _batch("P", P, (m.n, m.n))]
        if not (np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))):
            raise ValueError("x and P must be finite")
        if u is not None:
            out.append(_batch("u", u, (m.nu,)))
        if z is not None:
            out.append(_batch("z", z, (m.m,)))
        return out

    def _by_rows(self, z, pose_update, general_update):
        """An update over the runs: the thesis's model's own kernels for the runs whose z is finite
        (``pose``), the general kernels for the others (and for every other model); each run's numbers
        are those it gets alone."""
        fast = np.isfinite(z).all(axis=1) if self._pose else np.zeros(z.shape[0], dtype=bool)
        if fast.all() or not fast.any():
            return (pose_update if fast.all() else general_update)(slice(None))
        parts = [pose_update(fast), general_update(~fast)]
        out = [np.empty((z.shape[0],) + a.shape[1:], dtype=a.dtype) for a in parts[0]]
        for o, a, b in zip(out, *parts):
            o[fast], o[~fast] = a, b
        return tuple(out)

    def _checked(self, step, where):
        check_bad_covariance(step[2], self.on_bad_covariance, where)
        return step

    def predict(self, x, P, u, dt):
        return self.predict_with_status(x, P, u, dt)[:2]

    def update(self, x, P, z):
        """Correct with z (runs, m); non-finite components are left out, an all-NaN row is predict only."""
        return self.update_with_status(x, P, z)[:2]

    def innovation(self, x, P, z):
        """The innovation y = z - z_hat (runs, m) and its covariance S (runs, m, m) that ``update(x, P, z)``
        corrects with; a non-finite component of z gives NaN in y (an update leaves it out, and uses the
        matching block of S). The NIS is y^T S^-1 y."""
        x, P, z = self._inputs(x, P, z=z)
        return self._innovation(x, P, z)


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
        if self._pose:
            return self._checked(pose.predict_batch(pose.EKF, x, P, u, check_time_step(dt), self._pose_noise[0], *pose.NO_WEIGHTS), "filter predict")
        return self._checked(_ekf_predict_batch(x, P, u, check_time_step(dt), m.f, m.F, m.params, self.Q), "filter predict")

    def update_with_status(self, x, P, z):
        x, P, z = self._inputs(x, P, z=z)
        m = self.model
        step = self._by_rows(
            z,
            lambda rows: pose.update_batch(pose.EKF, x[rows], P[rows], z[rows], self._pose_noise[1], *pose.NO_WEIGHTS, self._gate[m.m]),
            lambda rows: _ekf_update_batch(x[rows], P[rows], z[rows], m.h, m.H, m.params, self.R, m.state_angles, m.meas_angles, self._gate),
        )
        return self._checked(step, "filter update")

    def _innovation(self, x, P, z):
        m = self.model
        if self._pose:
            return pose.innovation_batch(x, P, z, self._pose_noise[1], *pose.NO_WEIGHTS, False)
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


@dataclass(frozen=True)
class UnscentedKalmanFilter(Filter):
    """The UKF (2.33-2.48) with Julier's kappa points or the scaled (alpha, beta, kappa) points."""

    points: SigmaPoints = field(default_factory=SigmaPoints)

    def __post_init__(self):
        super().__post_init__()
        Wm, Wc, scale = self.points.weights(self.model.n)
        object.__setattr__(self, "_weights", (Wm, Wc, float(scale)))
        object.__setattr__(self, "_pose_weights", (pose.weights7(Wm), pose.weights7(Wc), float(scale)))

    def predict_with_status(self, x, P, u, dt):
        x, P, u = self._inputs(x, P, u=u)
        m = self.model
        if self._pose:
            return self._checked(pose.predict_batch(pose.UKF, x, P, u, check_time_step(dt), self._pose_noise[0], *self._pose_weights), "filter predict")
        step = _ukf_predict_batch(x, P, u, check_time_step(dt), m.f, m.params, self.Q, *self._weights, m.state_angles)
        return self._checked(step, "filter predict")

    def update_with_status(self, x, P, z):
        x, P, z = self._inputs(x, P, z=z)
        m = self.model
        step = self._by_rows(
            z,
            lambda rows: pose.update_batch(pose.UKF, x[rows], P[rows], z[rows], self._pose_noise[1], *self._pose_weights, self._gate[m.m]),
            lambda rows: _ukf_update_batch(x[rows], P[rows], z[rows], m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles, self._gate),
        )
        return self._checked(step, "filter update")

    def _innovation(self, x, P, z):
        m = self.model
        if self._pose:
            return pose.innovation_batch(x, P, z, self._pose_noise[1], *self._pose_weights, True)
        return _ukf_innovation_batch(x, P, z, m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles)


@dataclass(frozen=True)
class NoFilter(Stepwise):
    """No estimation: the controller sees the raw measurement (which must be the full state).

    A non-finite component of z keeps the previous value of that component (PARTIAL, or MISSING).
    """

    def predict(self, x, P, u, dt):
        return self.predict_with_status(x, P, u, dt)[:2]

    def predict_with_status(self, x, P, u, dt):
        check_time_step(dt)
        return x, P, np.zeros(np.shape(x)[0], dtype=np.int8)

    def update(self, x, P, z):
        return self.update_with_status(x, P, z)[:2]

    def update_with_status(self, x, P, z):
        z = np.ascontiguousarray(z, dtype=float)
        x_new, status = _hold_unmeasured_batch(np.ascontiguousarray(np.broadcast_to(x, z.shape), dtype=float), z)
        return x_new, P, status


# The thesis's model has allocation-free kernels of its own (they repair a covariance with ``health``'s).
from . import pose  # noqa: E402
