"""The square-root UKF (Van der Merwe & Wan, ICASSP 2001): the UKF carrying S, a Cholesky factor of P.

P = S S^T is never formed: the sigma points are x +- sqrt(n + lambda) S_k; the predicted S comes from
a QR decomposition of the weighted sigma-point deviations and sqrt(Q), then a rank-one Cholesky
update (or downdate, when W0 < 0) for the zeroth point; the innovation's factor S_zz likewise with
sqrt(R); the gain is K = P_xz (S_zz S_zz^T)^-1 by two solves. The corrected S is where this departs
from the paper: in place of its downdates of S by each column of K S_zz, which cancel and fail when
a measurement is far more precise than the prior, S comes from a QR of the corrected deviations (the
Joseph form, see ``srukf_update``): the same P in exact arithmetic, and only sums of squares in
floating point. A P spanning 1e-12 to 1e12 that the standard UKF cannot factor stays finite here,
because its square root spans only 1e-6 to 1e6.

Where a rank-one downdate for a negative W0 would leave a factor that is not positive definite, S is
rebuilt from P by the covariance repair of ``health`` and the step is flagged REPAIRED, as the
standard filters do.
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import types

from .._jit import MEASUREMENT_FN, PROCESS_FN, jit, kernel, mask, mat, mats, vec
from ..checks import check_time_step
from ..geometry import add_wrapped, residual, weighted_mean
from ..noise.streams import covariance_sqrt
from .health import (
    MISSING,
    REJECTED,
    REPAIRED,
    finite_components,
    has_cholesky,
    innovation_nis,
    measurement_status,
    repair_covariance,
    take_block,
    take_rows,
)
from .sigma_points import sigma_points_from_factor
from .state import FilterState
from .ukf import UnscentedKalmanFilter


@jit
def cholupdate(S, v, sign):
    """The lower Cholesky factor of S S^T + sign v v^T (sign +1: update, -1: downdate), and whether it exists.

    The rank-one algorithm (Golub & Van Loan §6.5.4) in rotation form, O(n^2): with
    r = sqrt(L_kk^2 + sign x_k^2), column k becomes (L_kk L + sign x_k x) / r and x becomes
    (L_kk x - x_k L) / r, dividing only by r (a zero on the diagonal of S is fine). S is not written to.
    """
    L = S.copy()
    x = v.copy()
    n = x.size
    for k in range(n):
        Lkk, xk = L[k, k], x[k]
        r2 = Lkk * Lkk + sign * xk * xk
        if Lkk == 0.0 and xk == 0.0:  # a direction with no variance, before and after
            continue
        if not (r2 > 0.0 and math.isfinite(r2)):
            return L, False
        r = math.sqrt(r2)
        for i in range(k, n):
            Lik = L[i, k]
            L[i, k] = (Lkk * Lik + sign * xk * x[i]) / r
            x[i] = (Lkk * x[i] - xk * Lik) / r
    return L, True


@jit
def lower_factor(M):
    """A lower-triangular S with S S^T = M M^T, from the QR decomposition of M^T (diagonal made >= 0)."""
    R = np.linalg.qr(np.ascontiguousarray(M.T))[1]
    S = np.ascontiguousarray(R.T)
    for k in range(S.shape[0]):
        if S[k, k] < 0:
            S[:, k] = -S[:, k]
    return S


@jit
def sqrt_unscented_transform(Y, Wm, Wc, noise_sqrt, angles):
    """Mean and lower Cholesky factor of the covariance of the points Y plus noise_sqrt noise_sqrt^T.

    QR of [sqrt(W_i) (Y_i - mean), i >= 1 | noise_sqrt], then cholupdate with sqrt(|W0|) (Y_0 - mean)
    and the sign of W0. Returns (mean, S, ok); ok is False when the downdate for W0 < 0 fails, and S is
    then the factor before it.
    """
    mean = weighted_mean(Y, Wm, angles)
    n, k = mean.size, Y.shape[0]
    M = np.empty((n, k - 1 + noise_sqrt.shape[1]))
    for i in range(1, k):
        M[:, i - 1] = math.sqrt(Wc[i]) * residual(Y[i], mean, angles)
    M[:, k - 1 :] = noise_sqrt
    S = lower_factor(M)
    S_up, ok = cholupdate(S, math.sqrt(abs(Wc[0])) * residual(Y[0], mean, angles), 1.0 if Wc[0] >= 0 else -1.0)
    return mean, (S_up if ok else S), ok


@jit
def _rebuilt(S_prior, M, sign):
    """The factor of S S^T + sign M M^T when the rank-one route failed: repaired P, then Cholesky."""
    P = repair_covariance(S_prior @ S_prior.T + sign * (M @ M.T))
    return np.linalg.cholesky(P)


@jit
def srukf_predict(x, S, u, dt, model_f, params, Q_sqrt, Wm, Wc, scale, angles):
    """Time update: sigma points of (x, S) through f, then the square-root transform with sqrt(Q)."""
    X = sigma_points_from_factor(x, math.sqrt(scale) * S)
    Y = np.empty_like(X)
    for i in range(X.shape[0]):
        Y[i] = model_f(X[i], u, dt, params)
    x_new, S_new, ok = sqrt_unscented_transform(Y, Wm, Wc, Q_sqrt, angles)
    if ok and np.all(np.isfinite(S_new)):
        return x_new, S_new, 0
    d0 = residual(Y[0], x_new, angles)
    return x_new, _rebuilt(S_new, math.sqrt(abs(Wc[0])) * d0.reshape((-1, 1)), 1.0 if Wc[0] >= 0 else -1.0), REPAIRED


@jit
def srukf_innovation(x, S, z, ok, model_h, params, R_sqrt, Wm, Wc, scale, x_angles, z_angles):
    """Innovation y over the components ``ok``, the factor S_zz of its covariance, and the sigma-point
    deviations dX (state) and dZ (measurement) whose weighted products give P_xz; ``fine`` is False
    when S_zz had to be rebuilt."""
    X = sigma_points_from_factor(x, math.sqrt(scale) * S)
    Z = np.empty((X.shape[0], ok.size))
    for i in range(X.shape[0]):
        Z[i] = take_rows(model_h(X[i], params), ok)
    angles = take_rows(z_angles, ok)
    z_hat, S_zz, fine = sqrt_unscented_transform(Z, Wm, Wc, R_sqrt, angles)
    dX = np.empty_like(X)
    dZ = np.empty_like(Z)
    for i in range(X.shape[0]):
        dX[i] = residual(X[i], x, x_angles)
        dZ[i] = residual(Z[i], z_hat, angles)
    if not fine:  # the W0 downdate failed: the factor of the innovation covariance, rebuilt
        S_zz = _rebuilt(S_zz, math.sqrt(abs(Wc[0])) * dZ[0].reshape((-1, 1)), -1.0)
    return residual(take_rows(z, ok), z_hat, angles), S_zz, dX, dZ, fine


@jit
def srukf_update(x, S, z, model_h, params, R, Wm, Wc, scale, x_angles, z_angles, gate):
    """Measurement update from the finite components of z, gated like the UKF's.

    The corrected factor is the QR of [sqrt(W_i) (dX_i - K dZ_i), i >= 1 | K sqrt(R)] with a rank-one
    update for W0: P+ = sum_i W_i (dX_i - K dZ_i)(dX_i - K dZ_i)^T + K R K^T, which is P - K S K^T
    in exact arithmetic (the Joseph form) and a sum of squares in floating point. (The paper's
    downdates of S by the columns of K S_zz cancel catastrophically, and fail, when the measurement
    is far more precise than the prior, e.g. P = 1e12 against R = 1e-10.)
    """
    ok = finite_components(z)
    if ok.size == 0:
        return x.copy(), S.copy(), MISSING
    R_sqrt = np.linalg.cholesky(take_block(R, ok))
    y, S_zz, dX, dZ, fine = srukf_innovation(x, S, z, ok, model_h, params, R_sqrt, Wm, Wc, scale, x_angles, z_angles)
    repaired = 0 if fine else REPAIRED
    if innovation_nis(y, S_zz @ S_zz.T) > gate[y.size]:
        return x.copy(), S.copy(), REJECTED | repaired
    Pxz = np.zeros((x.size, ok.size))
    for i in range(dX.shape[0]):
        Pxz += Wc[i] * np.outer(dX[i], dZ[i])
    K = np.linalg.solve(S_zz.T, np.linalg.solve(S_zz, Pxz.T)).T  # P_xz S_zz^-T S_zz^-1
    x_new = add_wrapped(x, K @ y, x_angles)
    n, k = x.size, dX.shape[0]
    M = np.empty((n, k - 1 + ok.size))
    for i in range(1, k):
        M[:, i - 1] = math.sqrt(Wc[i]) * (dX[i] - K @ dZ[i])
    M[:, k - 1 :] = K @ R_sqrt
    S_new = lower_factor(M)
    d0 = math.sqrt(abs(Wc[0])) * (dX[0] - K @ dZ[0])
    sign = 1.0 if Wc[0] >= 0 else -1.0
    S_up, fine = cholupdate(S_new, d0, sign)
    if not (fine and np.all(np.isfinite(S_up))):
        S_up = _rebuilt(S_new, d0.reshape((-1, 1)), sign)
        repaired = REPAIRED
    return x_new, S_up, measurement_status(y.size, z.size) | repaired


# ---- batches of robots and the filter object -------------------------------------------------

_flags = types.int8[::1]


@kernel(types.Tuple((mat, mats, _flags))(mat, mats, mat, types.float64, PROCESS_FN, vec, mat, vec, vec, types.float64, mask))
def _srukf_predict_batch(x, S, u, dt, f, params, Q_sqrt, Wm, Wc, scale, angles):
    x_new, S_new, status = np.empty_like(x), np.empty_like(S), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], S_new[i], status[i] = srukf_predict(x[i], S[i], u[i], dt, f, params, Q_sqrt, Wm, Wc, scale, angles)
    return x_new, S_new, status


@kernel(types.Tuple((mat, mats, _flags))(mat, mats, mat, MEASUREMENT_FN, vec, mat, vec, vec, types.float64, mask, mask, vec))
def _srukf_update_batch(x, S, z, h, params, R, Wm, Wc, scale, x_angles, z_angles, gate):
    x_new, S_new, status = np.empty_like(x), np.empty_like(S), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], S_new[i], status[i] = srukf_update(x[i], S[i], z[i], h, params, R, Wm, Wc, scale, x_angles, z_angles, gate)
    return x_new, S_new, status


@kernel(types.Tuple((mat, mats))(mat, mats, mat, MEASUREMENT_FN, vec, mat, vec, vec, types.float64, mask, mask))
def _srukf_innovation_batch(x, S, z, h, params, R, Wm, Wc, scale, x_angles, z_angles):
    m = z.shape[1]
    y, Szz = np.empty((x.shape[0], m)), np.empty((x.shape[0], m, m))
    every = np.arange(m)
    for i in range(x.shape[0]):
        R_sqrt = np.linalg.cholesky(R)
        yi, S_zz, _, _, _ = srukf_innovation(x[i], S[i], z[i], every, h, params, R_sqrt, Wm, Wc, scale, x_angles, z_angles)
        y[i], Szz[i] = yi, S_zz @ S_zz.T
    return y, Szz


@jit
def _lower_factors(P):
    """Lower Cholesky factors of a batch of covariances; a singular one through its eigen square root."""
    S = np.empty_like(P)
    for i in range(P.shape[0]):
        if has_cholesky(P[i]):
            S[i] = np.linalg.cholesky(P[i])
        else:
            vals, vecs = np.linalg.eigh(0.5 * (P[i] + P[i].T))
            S[i] = lower_factor(vecs * np.sqrt(np.maximum(vals, 0.0)))
    return S


@dataclass(frozen=True)
class SquareRootUKF(UnscentedKalmanFilter):
    """The square-root UKF (Van der Merwe & Wan 2001): the UKF's estimates from the Cholesky factor S of P.

    In a loop (``start`` / ``predict_state`` / ``update_state``) it carries S, lower triangular with
    P = S S^T, in the ``FilterState``'s extra and forms P only to report it. ``predict_factor(x, S, u,
    dt)`` and ``update_factor(x, S, z)`` step (x, S) directly; ``predict`` / ``update`` take and return
    P like every filter, factoring it on the way in (``factor``).
    """

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "_Q_sqrt", np.ascontiguousarray(covariance_sqrt(self.Q)))

    def factor(self, P):
        """Lower-triangular S (runs, n, n) with S S^T = P (a singular P through its eigen square root)."""
        return _lower_factors(np.ascontiguousarray(P, dtype=float))

    @staticmethod
    def covariance_of(S):
        S = np.asarray(S, dtype=float)
        return S @ np.swapaxes(S, -1, -2)

    def start(self, x0, P0, seed=0, runs=None):
        S = self.factor(P0)
        return FilterState(np.array(x0, dtype=float), self.covariance_of(S), (S,))

    def predict_state(self, state, u, dt):
        x, S, status = self.predict_factor(state.x, state.extra[0], u, dt)
        return FilterState(x, self.covariance_of(S), (S,), status)

    def update_state(self, state, z):
        x, S, status = self.update_factor(state.x, state.extra[0], z)
        return FilterState(x, self.covariance_of(S), (S,), status)

    def predict_factor(self, x, S, u, dt):
        x, S, u = self._inputs(x, S, u=u)
        m = self.model
        step = _srukf_predict_batch(x, S, u, check_time_step(dt), m.f, m.params, self._Q_sqrt, *self._weights, m.state_angles)
        return self._checked(step, "filter predict")

    def update_factor(self, x, S, z):
        x, S, z = self._inputs(x, S, z=z)
        m = self.model
        step = _srukf_update_batch(x, S, z, m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles, self._gate)
        return self._checked(step, "filter update")

    def predict_with_status(self, x, P, u, dt):
        x, S, status = self.predict_factor(x, self.factor(P), u, dt)
        return x, self.covariance_of(S), status

    def update_with_status(self, x, P, z):
        x, S, status = self.update_factor(x, self.factor(P), z)
        return x, self.covariance_of(S), status

    def _innovation(self, x, P, z):
        m = self.model
        return _srukf_innovation_batch(x, self.factor(P), z, m.h, m.params, self.R, *self._weights, m.state_angles, m.meas_angles)
