"""What a filter step did with its measurement and its covariance, and the kernels that keep both sane.

Every filter step reports a ``StepStatus``: exactly one of USED, PARTIAL, MISSING or REJECTED says
what happened to the measurement, and REPAIRED is added when the covariance had to be mended. The
kernels return the plain integer codes below; ``StepStatus`` names them at the edge.

- A non-finite (NaN or Inf) component of a measurement is dropped for that update, and the update uses
  the finite components alone (the matching rows of h, H and R): PARTIAL. No finite component: the
  step is predict only, MISSING.
- An optional chi-square gate refuses a measurement whose normalised innovation squared exceeds the
  quantile for the number of components measured: REJECTED, with x and P left unchanged.
- After each step P is symmetrised and must have a Cholesky factor; when it has none (or is not
  finite), it is repaired by clipping its eigenvalues and adding jitter: REPAIRED.
"""

import enum

import numpy as np

from .._jit import jit

USED = 1
PARTIAL = 2
MISSING = 4
REJECTED = 8
REPAIRED = 16
STOPPED = 32


class StepStatus(enum.IntFlag):
    """What one filter step did (stored as int8 in ``SimResult.measurement_status``)."""

    USED = USED
    """All components of the measurement were used."""
    PARTIAL = PARTIAL
    """Some components were non-finite and dropped; the finite ones were used."""
    MISSING = MISSING
    """No finite component (or no measurement): predict only."""
    REJECTED = REJECTED
    """The outlier gate refused the measurement: x and P unchanged."""
    REPAIRED = REPAIRED
    """The covariance had no Cholesky factor and was repaired (with any of the above)."""
    STOPPED = STOPPED
    """The robot is stopped: the controller commanded a non-finite or absurd (v, w) at or before this
    step (``control.limits.MAX_SPEED``, ``MAX_TURN_RATE``), and the run holds it at rest from there."""


STATUS_NAMES = {"used": StepStatus.USED, "partial": StepStatus.PARTIAL, "missing": StepStatus.MISSING,
                "rejected": StepStatus.REJECTED, "repaired": StepStatus.REPAIRED}
"""The name of each status as the metrics count it (``measurements_used``, ..., ``covariance_repaired``)."""


class RobotStoppedWarning(RuntimeWarning):
    """A run stopped its robot: the controller commanded a non-finite or absurd (v, w)."""


class CovarianceRepairWarning(RuntimeWarning):
    """A filter's covariance lost positive definiteness and was repaired."""


class BadCovarianceError(FloatingPointError):
    """A filter's covariance lost positive definiteness and the filter was asked to raise."""


# ---- measurements ----------------------------------------------------------------------------


@jit
def finite_components(z):
    """Indices of the finite components of z."""
    count = 0
    for i in range(z.size):
        if np.isfinite(z[i]):
            count += 1
    idx = np.empty(count, dtype=np.int64)
    count = 0
    for i in range(z.size):
        if np.isfinite(z[i]):
            idx[count] = i
            count += 1
    return idx


@jit
def take_rows(A, rows):
    """A[rows] for a 1-D or 2-D array (rows: an index array)."""
    return A[rows]


@jit
def take_columns(A, cols):
    """A[:, cols] of a 2-D array."""
    out = np.empty((A.shape[0], cols.size))
    for j in range(cols.size):
        out[:, j] = A[:, cols[j]]
    return out


@jit
def take_block(A, idx):
    """A[idx][:, idx]: the covariance of the components idx."""
    return take_columns(take_rows(A, idx), idx)


@jit
def innovation_nis(y, S):
    """Normalised innovation squared y^T S^-1 y."""
    return float(y @ np.linalg.solve(S, y))


@jit
def measurement_status(used, size):
    """USED when every component was used, PARTIAL when only some were."""
    return USED if used == size else PARTIAL


# ---- covariances -----------------------------------------------------------------------------


@jit
def has_cholesky(P):
    """True when P is finite and numpy's Cholesky factorisation of it succeeds."""
    if not np.all(np.isfinite(P)):
        return False
    try:
        np.linalg.cholesky(P)
    except Exception:  # numba raises LinAlgError for a matrix that is not positive definite
        return False
    return True


@jit
def repair_covariance(P):
    """The nearest well-formed covariance to P: symmetrised, eigenvalues clipped, jitter until Cholesky works.

    Eigenvalues are clipped to 1e-12 of the largest; if that is not enough, a jitter of the same size
    times 10^k (k = 0, 1, ...) is added to the diagonal. A non-finite entry is replaced by 0 and the
    diagonal by at least the largest finite variance, so a broken P becomes a broad, honest one.
    """
    n = P.shape[0]
    A = 0.5 * (P + P.T)
    finite = np.isfinite(A)
    if not np.all(finite):
        big = 0.0
        for i in range(n):
            if finite[i, i] and A[i, i] > big:
                big = A[i, i]
        big = big if big > 0 else 1.0
        for i in range(n):
            for j in range(n):
                if not finite[i, j]:
                    A[i, j] = big if i == j else 0.0
    vals, vecs = np.linalg.eigh(A)
    top = np.abs(vals).max()
    floor = max(1e-12 * top, 1e-300)  # not below 1e-300: a subnormal floor would not lift anything
    vals = np.maximum(vals, floor)
    A = (vecs * vals) @ vecs.T
    A = 0.5 * (A + A.T)
    jitter = floor
    for _ in range(30):
        if has_cholesky(A):
            break
        A = A + jitter * np.eye(n)
        jitter *= 10.0
    return A


@jit
def covariance_health(P):
    """P symmetrised, and 0 when it has a Cholesky factor; else the repaired P and REPAIRED."""
    S = 0.5 * (P + P.T)
    if has_cholesky(S):
        return S, 0
    return repair_covariance(S), REPAIRED


def check_bad_covariance(status, mode, where):
    """At the edge: warn (mode "repair") or raise (mode "raise") when any status has REPAIRED."""
    repaired = (np.asarray(status) & REPAIRED) != 0
    if not repaired.any():
        return
    runs = np.flatnonzero(repaired.reshape(repaired.shape[0], -1).any(axis=1)) if repaired.ndim else np.array([0])
    message = f"{where}: the covariance of run(s) {runs.tolist()[:10]} had no Cholesky factor"
    if mode == "raise":
        raise BadCovarianceError(message + " (filter.on_bad_covariance = 'raise')")
    import warnings

    warnings.warn(message + "; it was repaired (symmetrised, eigenvalues clipped, jitter added)", CovarianceRepairWarning, stacklevel=3)
