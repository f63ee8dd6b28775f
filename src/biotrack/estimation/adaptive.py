"""The adaptive UKF: the UKF with Q and R estimated from its innovations (Sage-Husa, forgetting factor b).

At each step, with the innovation y = z - z_hat, its spread Pzz (the sigma points' part of S, without
R), the gain K and the prediction P^- = P_spread + Q_(k-1), the Sage-Husa estimates (Sage & Husa 1969;
in the UKF e.g. Jiang et al. 2015) are fading-memory averages of the covariance-matching terms,

    R_k = b R_(k-1) + (1 - b) (y y^T - Pzz)
    Q_k = b Q_(k-1) + (1 - b) (K y y^T K^T + P_k - P_spread)

starting from the given Q and R (the original's weight (1 - b) / (1 - b^(k+1)) would discard them at
the first step), with a memory of about 1 / (1 - b) steps. R_k enters the step's own S = Pzz + R_k,
Q_k the next prediction. The averages can leave the PSD cone (they hold differences of matrices): each
estimate is projected back (``nearest_psd``). The given Q is the least process noise: Q_k is the given Q
plus the PSD part of the estimate's excess over it, so the adaptation adds the noise the innovations
show beyond the model (a slip, a push, a model too confident) and never takes away what the model has.
Sage-Husa reads every innovation smaller than its S as less process noise, which a conservative R or
errors correlated in time (a real camera's) give without any: left free, Q_k went to zero, the filter
overconfident and its gate refused every reading (a robot of MRCLAM Dataset 6 lost by metres). R_k is
held above a thousandth of the given R's smallest eigenvalue (so S stays invertible). With
``adapt="none"`` the estimates stay at the given Q and R and the filter is the UKF.

Adapting Q and R together ("QR") is offered but is not identifiable from these zero-lag moments: any
pair (Q, R) whose S matches the innovations' covariance is a fixed point (for a random walk with
gain g both updates reduce to the one condition S_filter = S_true), so the joint estimates drift along
that family; with R known from the sensor, adapting Q alone (the default) converges (the tests show it).
"""

from dataclasses import dataclass

import numpy as np
from numba import types

from .._jit import MEASUREMENT_FN, PROCESS_FN, jit, kernel, mask, mat, mats, vec
from .base import flags
from .health import (
    MISSING,
    REJECTED,
    check_bad_covariance,
    covariance_health,
    finite_components,
    innovation_nis,
    measurement_status,
    take_block,
)
from .kalman import kalman_correct
from .state import FilterState
from .ukf import UnscentedKalmanFilter, ukf_innovation, ukf_predict

ADAPT = ("QR", "Q", "R", "none")


@jit
def nearest_psd(M, floor):
    """The symmetric matrix nearest to M (Frobenius norm) whose eigenvalues are at least floor >= 0."""
    vals, vecs = np.linalg.eigh(0.5 * (M + M.T))
    out = (vecs * np.maximum(vals, floor)) @ vecs.T
    return 0.5 * (out + out.T)


@jit
def put_block(A, idx, block):
    """A copy of A with A[idx][:, idx] = block."""
    out = A.copy()
    for a in range(idx.size):
        for b in range(idx.size):
            out[idx[a], idx[b]] = block[a, b]
    return out


@jit
def adaptive_ukf_update(x, P, z, Q, R, model_h, params, Wm, Wc, scale, b, adapt_Q, adapt_R, Q_least, R_floor, gate, x_angles, z_angles):
    """One correction and the step's Q and R estimates; returns (x, P, Q_k, R_k, status). Q_k is at least
    ``Q_least`` (the given Q), R_k's eigenvalues at least ``R_floor``.

    As the UKF's update: the finite components of z alone (their block of R is the one adapted), and a
    measurement the gate refuses (NIS with the previous R) changes nothing, the estimates included.
    """
    P, repaired_in = covariance_health(P)
    ok = finite_components(z)
    if ok.size == 0:
        return x.copy(), P, Q.copy(), R.copy(), MISSING | repaired_in
    y, S, Pxz = ukf_innovation(x, P, z, ok, model_h, params, R, Wm, Wc, scale, x_angles, z_angles)
    if innovation_nis(y, S) > gate[ok.size]:
        return x.copy(), P, Q.copy(), R.copy(), REJECTED | repaired_in
    if adapt_R:
        R_ok = take_block(R, ok)
        Pzz = S - R_ok  # the sigma points' spread
        R_ok = nearest_psd(b * R_ok + (1.0 - b) * (np.outer(y, y) - Pzz), R_floor)
        R = put_block(R, ok, R_ok)
        S = Pzz + R_ok
    x_new, P_new = kalman_correct(x, P, y, S, Pxz, x_angles)
    P_new, repaired = covariance_health(P_new)
    if adapt_Q:
        Ky = np.linalg.solve(S.T, Pxz.T).T @ y
        Q = Q_least + nearest_psd(b * Q + (1.0 - b) * (np.outer(Ky, Ky) + P_new - (P - Q)) - Q_least, 0.0)
    return x_new, P_new, Q.copy(), R.copy(), measurement_status(ok.size, z.size) | repaired | repaired_in


@kernel(types.Tuple((mat, mats, flags))(mat, mats, mat, types.float64, PROCESS_FN, vec, mats, vec, vec, types.float64, mask))
def _adaptive_predict_batch(x, P, u, dt, f, params, Q, Wm, Wc, scale, angles):
    x_new, P_new, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], P_new[i], status[i] = ukf_predict(x[i], P[i], u[i], dt, f, params, Q[i], Wm, Wc, scale, angles)
    return x_new, P_new, status


@kernel(
    types.Tuple((mat, mats, mats, mats, flags))(
        mat, mats, mat, mats, mats, MEASUREMENT_FN, vec, vec, vec, types.float64, types.float64,
        types.boolean, types.boolean, mat, types.float64, vec, mask, mask,
    )
)
def _adaptive_update_batch(x, P, z, Q, R, h, params, Wm, Wc, scale, b, adapt_Q, adapt_R, Q_least, R_floor, gate, x_angles, z_angles):
    x_new, P_new, Q_new, R_new = np.empty_like(x), np.empty_like(P), np.empty_like(Q), np.empty_like(R)
    status = np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        x_new[i], P_new[i], Q_new[i], R_new[i], status[i] = adaptive_ukf_update(
            x[i], P[i], z[i], Q[i], R[i], h, params, Wm, Wc, scale, b, adapt_Q, adapt_R, Q_least, R_floor, gate, x_angles, z_angles
        )
    return x_new, P_new, Q_new, R_new, status


def check_settings(adapt, forgetting):
    """The rules of the adaptive UKF's own keys (the scenario's loader checks them whichever filter runs)."""
    if adapt not in ADAPT:
        raise ValueError(f"filter.adapt must be one of {', '.join(ADAPT)}, got {adapt!r}")
    if not (np.isfinite(forgetting) and 0 < forgetting < 1):
        raise ValueError(f"filter.forgetting must be in (0, 1), got {forgetting!r}")


@dataclass(frozen=True)
class AdaptiveUKF(UnscentedKalmanFilter):
    """The UKF estimating ``adapt`` ("QR", "Q", "R" or "none") from its innovations, forgetting factor
    ``forgetting`` b in (0, 1) (memory of about 1 / (1 - b) steps).

    Q and R are the starting estimates of what it adapts, Q also the least the Q estimate may be; what it
    does not adapt is its own Q or R at each step (a copy with another R fuses a reading with that R). The state carries each run's estimates Q_k and R_k
    (``extra``, shapes (runs, n, n) and (runs, m, m)).
    """

    replayable = False
    adapt: str = "Q"
    forgetting: float = 0.99

    def __post_init__(self):
        super().__post_init__()
        check_settings(self.adapt, self.forgetting)
        object.__setattr__(self, "_R_floor", 1e-3 * float(np.linalg.eigvalsh(self.R).min()))

    def start(self, x0, P0, seed=0, runs=None):
        x0 = np.array(x0, dtype=float)
        runs = x0.shape[0]
        Q, R = np.tile(self.Q, (runs, 1, 1)), np.tile(self.R, (runs, 1, 1))
        return FilterState(x0, np.array(P0, dtype=float), (Q, R))

    def predict_state(self, state, u, dt):
        x, P, u = self._inputs(state.x, state.P, u=u)
        m = self.model
        Q = np.ascontiguousarray(state.extra[0]) if "Q" in self.adapt else np.tile(self.Q, (x.shape[0], 1, 1))
        x, P, status = self._checked(
            _adaptive_predict_batch(x, P, u, float(dt), m.f, m.params, Q, *self._weights, m.state_angles), "filter predict"
        )
        return FilterState(x, P, state.extra, status)

    def update_state(self, state, z):
        x, P, z = self._inputs(state.x, state.P, z=z)
        m = self.model
        adapt_Q, adapt_R = "Q" in self.adapt, "R" in self.adapt
        # what is not adapted is this filter's own (a reading's R given to a copy of the filter, as a
        # replay gives each landmark reading the R of its range, is the R it is fused with)
        Q, R = (np.ascontiguousarray(a) if adapted else np.tile(own, (x.shape[0], 1, 1))
                for a, own, adapted in zip(state.extra, (self.Q, self.R), (adapt_Q, adapt_R)))
        x, P, Q, R, status = _adaptive_update_batch(
            x, P, z, Q, R, m.h, m.params, *self._weights, float(self.forgetting), adapt_Q, adapt_R, np.ascontiguousarray(self.Q, dtype=float), self._R_floor,
            self._gate, m.state_angles, m.meas_angles,
        )
        check_bad_covariance(status, self.on_bad_covariance, "filter update")
        return FilterState(x, P, (Q, R), status)

    def predict_with_status(self, x, P, u, dt):
        raise TypeError(_STATEFUL)

    def update_with_status(self, x, P, z):
        raise TypeError(_STATEFUL)


_STATEFUL = "the adaptive UKF carries its Q and R estimates beyond (x, P): use start / predict_state / update_state"
