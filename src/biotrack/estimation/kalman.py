"""The Kalman correction that the KF, the EKF and the UKF share, and the linear KF (2.17-2.23)."""

import numpy as np

from .._jit import jit
from ..geometry import add_wrapped
from .health import REJECTED, covariance_health, innovation_nis, measurement_status


@jit
def kalman_correct(x, P, y, S, Pxz, angles):
    """x + K y and P - K S K^T with the gain K = Pxz S^-1 (2.21-2.23, 2.46-2.48).

    y is the innovation z - z_hat, S its covariance, Pxz the state-measurement cross-covariance
    (P H^T for the KF and EKF); angle components of x are wrapped.
    """
    K = np.linalg.solve(S.T, Pxz.T).T
    x_new = add_wrapped(x, K @ y, angles)
    P_new = P - K @ S @ K.T
    return x_new, 0.5 * (P_new + P_new.T)


@jit
def linear_predict(x, P, F, Bu, Q):
    """x = F x + B u, P = F P F^T + Q (2.17-2.18); also the EKF's covariance step with F its Jacobian."""
    return F @ x + Bu, F @ P @ F.T + Q


@jit
def gated_correct(x, P, y, S, Pxz, angles, gate, size):
    """The correction, unless the gate refuses it; y holds the measured components, ``size`` of them in all.

    ``gate[k]`` is the chi-square quantile for k measured components (inf: no gate). A refused
    measurement (NIS above it) leaves x and P as they were (REJECTED); otherwise the corrected P is
    checked (``covariance_health``) and the status says USED or PARTIAL, plus REPAIRED.
    """
    if not innovation_nis(y, S) <= gate[y.size]:  # a NaN NIS (an innovation that overflowed) is refused too
        return x.copy(), P.copy(), REJECTED
    x_new, P_new = kalman_correct(x, P, y, S, Pxz, angles)
    P_new, repaired = covariance_health(P_new)
    return x_new, P_new, measurement_status(y.size, size) | repaired
