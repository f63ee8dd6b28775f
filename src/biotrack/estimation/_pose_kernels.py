"""The filters on the thesis's model, one robot at a time, in fixed-size tuple maths: a private specialisation.

The general kernels (``ekf``, ``ukf``) are the filters; this module specialises them to the thesis's
model, the Euler unicycle (2.50) driven by (v, w) with the full pose measured, z = p + mu (3.14), so
that the compiled cycle, the filter objects and the online tracker run a step with no array made,
passed or reference-counted. It is private, and the tests that hold it equal to the general kernels
(tests/estimation/test_pose_kernels.py) are its contract. A robot's estimate is a 3-tuple ``x``, its
covariance a 6-tuple ``P = (p00, p01, p02, p11, p12, p22)`` (the upper triangle; Q and R likewise),
the sigma-point weights 7-tuples. Each step returns a status as the general kernels do (``health``):
the chi-square gate, and the repair of a covariance that lost its Cholesky factor (the repair itself,
rare, is the general kernel's). The kernels take a healthy P (one with a Cholesky factor) and return
one, so a filter checks its covariance once a step; a P from outside goes through
``checked_covariance`` first (the batch functions below do that).

A filter's parameters reach the kernels as one float64 vector (its ``spec``, ``filter_params``) with
the slots below.

The measurement is linear (h = identity), so the UKF's correction with sigma points drawn anew from
the predicted (x, P) is exactly the Kalman correction: the points reproduce x and P, so z_hat = x,
S = P + R and Pxz = P (2.42-2.48 with Z_i = X_i). ``pose_ukf_update`` uses that form while the heading
spread of the points stays well inside (-pi, pi), and the sigma-point form with Z = X otherwise, where
wrapping the points' headings would make the two differ.

A measurement with some components not finite is corrected with the finite ones alone (``health``):
the innovation is kept at full size with the missing components' rows taken out of play (``_measured``),
which is the correction with the measured rows of H and R alone, to the rounding.
"""

import math

import numpy as np
from numba import literal_unroll

from .. import vmath
from .._jit import jit, jit_inline, jit_piece
from ..geometry import wrap_scalar
from ..robot import unicycle_step
from ..sensors.landmarks import range_bearing
from ..vmath import dot3, fma
from .health import MISSING, PARTIAL, REJECTED, REPAIRED, USED, repair_covariance

NO_FILTER, UKF, EKF = 0, 1, 2
"""The kinds of filter ``predict``, ``update`` and ``fast_step`` run. Their code is inlined into each
caller (``jit_piece``): a caller that passes the kind as a constant compiles that filter's kernels alone."""
KINDS = {"none": NO_FILTER, "ukf": UKF, "ekf": EKF}
"""The filter kinds by name. The kernels take the kind as it comes: a kind not here is refused once, where
a compiled loop is entered (``sim.kinds.check_kinds``), so each dispatch's last branch is its last kind."""
NO_WEIGHTS = ((0.0,) * 7, (0.0,) * 7, 1.0)
"""(Wm, Wc, scale) where no sigma points are drawn (the EKF, no filter)."""

# slots of a filter's parameter vector
Q6, R6, WM, WC, SCALE, GATES, RAISE = 0, 6, 12, 19, 26, 27, 31
"""Q and R (upper triangles), the sigma-point weights Wm and Wc (7 each) and their scale, the chi-square
gate for 0..3 finite components (4), and 1 when a repaired covariance must raise instead."""
PARAMS_SIZE = 32

_POINTS = (0, 1, 2, 3, 4, 5, 6)
"""The sigma points' indices, unrolled by ``literal_unroll`` where a loop runs over them."""

SHORTCUT_SPREAD = 1.0
"""Largest heading spread sqrt(scale P_thth) (rad) of the sigma points for the Kalman form of the update."""


@jit_inline
def _cholesky(P, scale):
    """Lower Cholesky factor of scale * P as (l00, l10, l11, l20, l21, l22)."""
    p00, p01, p02, p11, p12, p22 = P
    l00 = vmath.sqrt(scale * p00)
    l10 = scale * p01 / l00
    l20 = scale * p02 / l00
    l11 = vmath.sqrt(fma(-l10, l10, scale * p11))
    l21 = fma(-l20, l10, scale * p12) / l11
    l22 = vmath.sqrt(scale * p22 - fma(l21, l21, l20 * l20))
    return l00, l10, l11, l20, l21, l22


@jit
def pose_sigma_points(x, P, scale):
    """The 7 points x, x + L_k, x - L_k with L = chol(scale P) (2.33-2.37), a tuple of 3-tuples."""
    x0, x1, x2 = x
    l00, l10, l11, l20, l21, l22 = _cholesky(P, scale)
    return (
        (x0, x1, x2),
        (x0 + l00, x1 + l10, x2 + l20),
        (x0, x1 + l11, x2 + l21),
        (x0, x1, x2 + l22),
        (x0 - l00, x1 - l10, x2 - l20),
        (x0, x1 - l11, x2 - l21),
        (x0, x1, x2 - l22),
    )


@jit_inline
def _mean(Y, Wm):
    """Weighted mean of the 7 points about the first (2.40, as ``geometry.weighted_mean``), the heading on the circle."""
    r0, r1, r2 = Y[0]
    s0 = s1 = s2 = 0.0
    for i in literal_unroll(_POINTS[1:]):  # a constant index each: numba's tuple getitem by a variable is a switch, which stops LLVM's vectoriser
        s0 += Wm[i] * (Y[i][0] - r0)
        s1 += Wm[i] * (Y[i][1] - r1)
        s2 += Wm[i] * wrap_scalar(Y[i][2] - r2)
    return r0 + s0, r1 + s1, wrap_scalar(r2 + s2)


@jit_inline
def positive_definite(P):
    """True when P is finite with positive pivots (LDL^T), i.e. when its Cholesky factor exists.

    Branch-free (the pivots of a P that fails early are computed and ignored), so a loop over lanes
    vectorises with it."""
    p00, p01, p02, p11, p12, p22 = P
    finite = (abs(p00) < math.inf) & (abs(p01) < math.inf) & (abs(p02) < math.inf) & (abs(p11) < math.inf) & (abs(p12) < math.inf) & (abs(p22) < math.inf)
    l10, l20 = p01 / p00, p02 / p00
    d1 = p11 - l10 * p01
    e = p12 - l20 * p01
    return finite & (p00 > 0.0) & (d1 > 0.0) & (p22 - l20 * p02 - (e / d1) * e > 0.0)


@jit
def _repaired(P):
    """The general kernel's repair of P, a 6-tuple (the rare path of ``checked_covariance``, kept out of line)."""
    p00, p01, p02, p11, p12, p22 = P
    A = np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
    B = repair_covariance(A)
    return (B[0, 0], B[0, 1], B[0, 2], B[1, 1], B[1, 2], B[2, 2])


@jit_inline
def checked_covariance(P):
    """(P, 0) when P has a Cholesky factor, else the repaired P and REPAIRED (``health.covariance_health``)."""
    if positive_definite(P):
        return P, 0
    return _repaired(P), REPAIRED


@jit_inline
def small_spread(P, scale):
    """True when every heading offset of the sigma points of P, |L_2k| <= sqrt(scale P_thth), is at most
    ``vmath.SMALL_ANGLE`` (the squares of row 2 of L = chol(scale P) sum to scale P_thth)."""
    return scale * P[5] <= vmath.SMALL_ANGLE * vmath.SMALL_ANGLE


@jit_inline
def pose_ukf_predict(x, P, v, w, dt, Q, Wm, Wc, scale):
    """UKF prediction (2.33-2.41) through the Euler unicycle; returns the new (x, P, status) (``_ukf_moved``, P checked)."""
    m, P_new = _ukf_moved(x, P, v, w, dt, Q, Wm, Wc, scale)
    P_new, repaired = checked_covariance(P_new)
    return m, P_new, repaired


@jit_inline
def _ukf_moved(x, P, v, w, dt, Q, Wm, Wc, scale, small=False):
    """The UKF's predicted (x, P), P not yet checked.

    The sigma points x, x + L_k, x - L_k (L = chol(scale P), 2.33-2.37) each moved by f (2.39), taken
    as offsets from the first point moved (``_offsets``); the mean is their weighted mean (2.40), the
    covariance Q plus the weighted outer products of the residuals (2.41), the heading's offsets and
    residuals on the circle (wrapped). ``small``: the caller knows the points' heading offsets small
    (``small_spread``), so their sin and cos take no reduction and the wraps, which would leave every
    one of them as it is, are left out: the same numbers.
    """
    l00, l10, l11, l20, l21, l22 = _cholesky(P, scale)
    s, c = vmath.sincos(x[2])
    vdt = v * dt
    d1, d4 = _offsets(l00, l10, l20, c, s, vdt, small)
    d2, d5 = _offsets(0.0, l11, l21, c, s, vdt, small)
    d3, d6 = _offsets(0.0, 0.0, l22, c, s, vdt, small)
    D = ((0.0, 0.0, 0.0), d1, d2, d3, d4, d5, d6)
    a0 = a1 = a2 = 0.0
    for i in literal_unroll(_POINTS[1:]):  # a constant index each: numba's tuple getitem by a variable is a switch, which stops LLVM's vectoriser
        a0 = fma(Wm[i], D[i][0], a0)
        a1 = fma(Wm[i], D[i][1], a1)
        a2 = fma(Wm[i], D[i][2], a2)
    c00, c01, c02, c11, c12, c22 = Q
    for i in literal_unroll(_POINTS):
        e0 = D[i][0] - a0
        e1 = D[i][1] - a1
        e2 = D[i][2] - a2 if small else wrap_scalar(D[i][2] - a2)
        c00 = fma(Wc[i], e0 * e0, c00)
        c01 = fma(Wc[i], e0 * e1, c01)
        c02 = fma(Wc[i], e0 * e2, c02)
        c11 = fma(Wc[i], e1 * e1, c11)
        c12 = fma(Wc[i], e1 * e2, c12)
        c22 = fma(Wc[i], e2 * e2, c22)
    m = (fma(vdt, c, x[0]) + a0, fma(vdt, s, x[1]) + a1, wrap_scalar(fma(w, dt, x[2]) + a2))
    return m, (c00, c01, c02, c11, c12, c22)


@jit_inline
def _offsets(l0, l1, l2, c, s, vdt, small):
    """The points x + l and x - l (l a column of L) moved by f, as offsets from the first point moved
    (2.39 less f(x)): (+-l0 + vdt (cos(theta +- l2) - cos theta), +-l1 + vdt (sin(..) - sin theta), +-l2),
    from cos and sin of the heading c, s and those of l2 (by the angle-sum identities); the heading's
    offsets wrapped. ``small``: |l2| <= ``vmath.SMALL_ANGLE``, so sin and cos of l2 take no reduction
    and its wraps (which would leave +-l2 as they are) are left out."""
    sl, cl = vmath.sincos_small(l2) if small else vmath.sincos(l2)
    cm1 = cl - 1.0  # exact where cl >= 0.5, so wherever l2 is small
    # +-l0 + vdt (c cm1 -+ s sl), +-l1 + vdt (s cm1 +- c sl), the products fused into the sums
    plus = (fma(vdt, fma(c, cm1, -(s * sl)), l0), fma(vdt, fma(s, cm1, c * sl), l1), l2 if small else wrap_scalar(l2))
    minus = (fma(vdt, fma(c, cm1, s * sl), -l0), fma(vdt, fma(s, cm1, -(c * sl)), -l1), -l2 if small else wrap_scalar(-l2))
    return plus, minus


@jit_inline
def pose_ekf_predict(x, P, v, w, dt, Q):
    """EKF prediction (2.24-2.27) through the Euler unicycle: x = f(x), P = F P F^T + Q; and the status."""
    x_new, P_new = _ekf_moved(x, P, v, w, dt, Q)
    P_new, repaired = checked_covariance(P_new)
    return x_new, P_new, repaired


@jit_inline
def _ekf_moved(x, P, v, w, dt, Q):
    """The EKF's predicted (x, P), P not yet checked."""
    p00, p01, p02, p11, p12, p22 = P
    s, c = vmath.sincos(x[2])
    a = -v * dt * s  # F = [[1, 0, a], [0, 1, b], [0, 0, 1]] (unicycle_jacobian)
    b = v * dt * c
    f0, f1, f2 = p00 + a * p02, p01 + a * p12, p02 + a * p22  # first row of F P
    g1, g2 = p11 + b * p12, p12 + b * p22  # second row of F P (from column 1)
    P_new = (f0 + a * f2 + Q[0], f1 + b * f2 + Q[1], f2 + Q[2], g1 + b * g2 + Q[3], g2 + Q[4], p22 + Q[5])
    return unicycle_step(x[0], x[1], x[2], v, w, dt, False), P_new


@jit_inline
def _correct(x, P, y, S, C, gate):
    """``_corrected`` with the new P checked: (x, P, status), status USED (plus REPAIRED when P had to be
    mended) or REJECTED (x and P as they were)."""
    x_new, P_new, accepted = _corrected(x, P, y, S, C, gate)
    if not accepted:
        return x, P, REJECTED
    P_new, repaired = checked_covariance(P_new)
    return x_new, P_new, USED | repaired


@jit_inline
def _corrected(x, P, y, S, C, gate):
    """x + K y and P - K S K^T with the gain K = C S^-1 (2.21-2.23, 2.46-2.48); the heading wrapped.

    S is the innovation covariance (a symmetric positive definite 6-tuple), C the state-measurement
    cross-covariance as a row-major 9-tuple; K S K^T = K C^T, kept symmetric by averaging each
    off-diagonal entry with its mirror image. As ``kalman.gated_correct``: a normalised innovation
    squared y^T S^-1 y above ``gate`` (or NaN: an innovation that overflowed) is refused: then
    ``accepted`` is False (the new x and P are computed all the same, with no branch, and ignored).
    Returns (x, P not yet checked, accepted).
    """
    s00, s01, s02, s11, s12, s22 = S
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = C
    a00 = fma(s11, s22, -(s12 * s12))  # S^-1 by cofactors
    a01 = fma(s02, s12, -(s01 * s22))
    a02 = fma(s01, s12, -(s02 * s11))
    a11 = fma(s00, s22, -(s02 * s02))
    a12 = fma(s01, s02, -(s00 * s12))
    a22 = fma(s00, s11, -(s01 * s01))
    inv_det = 1.0 / dot3(s00, s01, s02, a00, a01, a02)
    i00, i01, i02 = a00 * inv_det, a01 * inv_det, a02 * inv_det
    i11, i12, i22 = a11 * inv_det, a12 * inv_det, a22 * inv_det
    y0, y1, y2 = y
    nis = dot3(y0, y1, y2, dot3(i00, i01, i02, y0, y1, y2), dot3(i01, i11, i12, y0, y1, y2), dot3(i02, i12, i22, y0, y1, y2))
    k00, k01, k02 = dot3(c00, c01, c02, i00, i01, i02), dot3(c00, c01, c02, i01, i11, i12), dot3(c00, c01, c02, i02, i12, i22)
    k10, k11, k12 = dot3(c10, c11, c12, i00, i01, i02), dot3(c10, c11, c12, i01, i11, i12), dot3(c10, c11, c12, i02, i12, i22)
    k20, k21, k22 = dot3(c20, c21, c22, i00, i01, i02), dot3(c20, c21, c22, i01, i11, i12), dot3(c20, c21, c22, i02, i12, i22)
    x_new = (
        x[0] + dot3(k00, k01, k02, y0, y1, y2),
        x[1] + dot3(k10, k11, k12, y0, y1, y2),
        wrap_scalar(x[2] + dot3(k20, k21, k22, y0, y1, y2)),
    )
    p00, p01, p02, p11, p12, p22 = P
    # entry (i, j) of K C^T is row i of K dotted with row j of C
    q00 = p00 - dot3(k00, k01, k02, c00, c01, c02)
    q11 = p11 - dot3(k10, k11, k12, c10, c11, c12)
    q22 = p22 - dot3(k20, k21, k22, c20, c21, c22)
    q01 = 0.5 * ((p01 - dot3(k00, k01, k02, c10, c11, c12)) + (p01 - dot3(k10, k11, k12, c00, c01, c02)))
    q02 = 0.5 * ((p02 - dot3(k00, k01, k02, c20, c21, c22)) + (p02 - dot3(k20, k21, k22, c00, c01, c02)))
    q12 = 0.5 * ((p12 - dot3(k10, k11, k12, c20, c21, c22)) + (p12 - dot3(k20, k21, k22, c10, c11, c12)))
    return x_new, (q00, q01, q02, q11, q12, q22), nis <= gate


@jit_inline
def _kalman_innovation(x, P, z, R):
    """The full-pose measurement's innovation (H = I, 2.28-2.30): y = z - x with the heading residual
    wrapped, S = P + R, and the cross-covariance P as a row-major 9-tuple; (y, S, C) as ``_correct`` takes them."""
    p00, p01, p02, p11, p12, p22 = P
    S = (p00 + R[0], p01 + R[1], p02 + R[2], p11 + R[3], p12 + R[4], p22 + R[5])
    y = (z[0] - x[0], z[1] - x[1], wrap_scalar(z[2] - x[2]))
    return y, S, (p00, p01, p02, p01, p11, p12, p02, p12, p22)


@jit
def _sigma_innovation(x, P, z, R, Wm, Wc, scale):
    """The UKF's innovation from sigma points of (x, P) with Z = X (2.42-2.45): z_hat their mean, S = R
    plus their weighted outer products about z_hat, Pxz their cross products about x and z_hat."""
    X = pose_sigma_points(x, P, scale)
    h = _mean(X, Wm)
    s00, s01, s02, s11, s12, s22 = R
    c00 = c01 = c02 = c10 = c11 = c12 = c20 = c21 = c22 = 0.0
    for i in range(7):
        d0, d1, d2 = X[i][0] - h[0], X[i][1] - h[1], wrap_scalar(X[i][2] - h[2])
        e0, e1, e2 = X[i][0] - x[0], X[i][1] - x[1], wrap_scalar(X[i][2] - x[2])
        s00 += Wc[i] * (d0 * d0)
        s01 += Wc[i] * (d0 * d1)
        s02 += Wc[i] * (d0 * d2)
        s11 += Wc[i] * (d1 * d1)
        s12 += Wc[i] * (d1 * d2)
        s22 += Wc[i] * (d2 * d2)
        c00 += Wc[i] * (e0 * d0)
        c01 += Wc[i] * (e0 * d1)
        c02 += Wc[i] * (e0 * d2)
        c10 += Wc[i] * (e1 * d0)
        c11 += Wc[i] * (e1 * d1)
        c12 += Wc[i] * (e1 * d2)
        c20 += Wc[i] * (e2 * d0)
        c21 += Wc[i] * (e2 * d1)
        c22 += Wc[i] * (e2 * d2)
    y = (z[0] - h[0], z[1] - h[1], wrap_scalar(z[2] - h[2]))
    return y, (s00, s01, s02, s11, s12, s22), (c00, c01, c02, c10, c11, c12, c20, c21, c22)


@jit_inline
def pose_ukf_innovation(x, P, z, R, Wm, Wc, scale):
    """The (y, S, Pxz) the UKF corrects with: the Kalman form while the points' heading spread
    sqrt(scale P_thth) is below ``SHORTCUT_SPREAD``, the sigma-point form beyond it."""
    if scale * P[5] < SHORTCUT_SPREAD * SHORTCUT_SPREAD:
        return _kalman_innovation(x, P, z, R)
    return _sigma_innovation(x, P, z, R, Wm, Wc, scale)


@jit_inline
def _finite(z):
    """Which components of z are finite (NaN and +-inf are not), a 3-tuple of bools, and how many."""
    m = (abs(z[0]) < math.inf, abs(z[1]) < math.inf, abs(z[2]) < math.inf)
    return m, int(m[0]) + int(m[1]) + int(m[2])


@jit_inline
def _measured(m, y, S, C):
    """(y, S, C) with the components that m (``_finite``) leaves out taken out of play: their innovation 0,
    their rows and columns of S those of the identity, their columns of C zero. S^-1 is then S^-1 of the
    measured block beside the identity, so the gain has zero columns there and the correction, its
    normalised innovation squared and its covariance are those of the measured components alone."""
    m0, m1, m2 = m
    y = (vmath.select(m0, y[0], 0.0), vmath.select(m1, y[1], 0.0), vmath.select(m2, y[2], 0.0))
    s00, s01, s02, s11, s12, s22 = S
    S = (vmath.select(m0, s00, 1.0), vmath.select(m0 & m1, s01, 0.0), vmath.select(m0 & m2, s02, 0.0),
         vmath.select(m1, s11, 1.0), vmath.select(m1 & m2, s12, 0.0), vmath.select(m2, s22, 1.0))
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = C
    C = (vmath.select(m0, c00, 0.0), vmath.select(m1, c01, 0.0), vmath.select(m2, c02, 0.0),
         vmath.select(m0, c10, 0.0), vmath.select(m1, c11, 0.0), vmath.select(m2, c12, 0.0),
         vmath.select(m0, c20, 0.0), vmath.select(m1, c21, 0.0), vmath.select(m2, c22, 0.0))
    return y, S, C


@jit_inline
def _gate(gates, count):
    """The chi-square gate for ``count`` measured components (1..3) from the 4 gates (``filter_params``)."""
    return vmath.select(count == 3, gates[3], vmath.select(count == 2, gates[2], gates[1]))


@jit_inline
def _correct_measured(x, P, m, count, y, S, C, gates):
    """``_correct`` with the ``count`` components m measured (at least one) against their gate; the
    status says PARTIAL instead of USED when some were left out."""
    y, S, C = _measured(m, y, S, C)
    x, P, status = _correct(x, P, y, S, C, _gate(gates, count))
    if count < 3 and status & USED:
        status = (status ^ USED) | PARTIAL
    return x, P, status


@jit_inline
def pose_kalman_update(x, P, z, R, gates):
    """Kalman correction with the pose measured (H = I) (2.19-2.23, 2.28-2.32); returns (x, P, status).

    S = P + R, K = P S^-1, x + K (z - x) with the heading residual and result wrapped, P - K S K^T;
    over the finite components of z (none: MISSING, x and P as they were).
    """
    m, count = _finite(z)
    if count == 0:
        return x, P, MISSING
    y, S, C = _kalman_innovation(x, P, z, R)
    return _correct_measured(x, P, m, count, y, S, C, gates)


@jit_inline
def pose_ukf_update(x, P, z, R, Wm, Wc, scale, gates):
    """UKF correction (2.42-2.48) with the pose measured, from ``pose_ukf_innovation``, over the finite
    components of z (none: MISSING); returns (x, P, status)."""
    m, count = _finite(z)
    if count == 0:
        return x, P, MISSING
    y, S, C = pose_ukf_innovation(x, P, z, R, Wm, Wc, scale)
    return _correct_measured(x, P, m, count, y, S, C, gates)


@jit_inline
def _six(a, i):
    return a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5]


@jit_inline
def _seven(a, i):
    return a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6]


@jit_inline
def _times(a, c):
    return a[0] * c, a[1] * c, a[2] * c, a[3] * c, a[4] * c, a[5] * c


@jit_piece
def predict(kind, p, x, P, v, w, dt, q_scale=1.0):
    """The prediction of a filter of this ``kind`` and parameters p with the command (v, w) over dt; (x, P, status).

    The process noise is Q times ``q_scale``: 1 over the nominal step (Q is per step), the elapsed time
    over the nominal step for the online tracker, whose steps come as the measurements do.
    """
    if kind == UKF:
        return pose_ukf_predict(x, P, v, w, dt, _times(_six(p, Q6), q_scale), _seven(p, WM), _seven(p, WC), p[SCALE])
    if kind == EKF:
        return pose_ekf_predict(x, P, v, w, dt, _times(_six(p, Q6), q_scale))
    # the last of KINDS, NO_FILTER (no other kind gets here: ``sim.kinds.check_kinds``): nothing to predict
    return x, P, 0


@jit_inline
def _gates(p):
    """The chi-square gates for 0..3 measured components (the GATES slots)."""
    return p[GATES], p[GATES + 1], p[GATES + 2], p[GATES + 3]


@jit_piece
def update(kind, p, x, P, z):
    """The correction of a filter of this ``kind`` and parameters p with the measured pose z; (x, P, status).

    Components of z that are not finite are left out (PARTIAL; none finite: MISSING, x and P as they
    were). With no filter the estimate is the measurement itself where it is finite."""
    return update_with(kind, p, x, P, z, _six(p, R6))


@jit_piece
def update_with(kind, p, x, P, z, R):
    """``update`` with the measured pose's own covariance R (its upper triangle) in place of the filter's
    (a localizer's pose with its covariance); no filter takes the measurement itself, as there."""
    if kind == UKF:
        return pose_ukf_update(x, P, z, R, _seven(p, WM), _seven(p, WC), p[SCALE], _gates(p))
    if kind == EKF:
        return pose_kalman_update(x, P, z, R, _gates(p))
    # the last of KINDS, NO_FILTER (no other kind gets here: ``sim.kinds.check_kinds``): the measurement where it is finite
    m, count = _finite(z)
    x = (vmath.select(m[0], z[0], x[0]), vmath.select(m[1], z[1], x[1]), vmath.select(m[2], z[2], x[2]))
    return x, P, USED if count == 3 else (PARTIAL if count > 0 else MISSING)


@jit_piece
def fast_step(kind, p, x, P, v, w, dt, z):
    """``predict`` then ``update`` with a whole measured pose z, in branch-free form, for a loop over lanes;
    returns (x, P, status, exact). Where ``exact`` is False the step needs what this form leaves out (a
    covariance to repair, the UKF's sigma-point form of the update, a pose not whole) and the caller
    takes the step again by ``predict`` and ``update``; elsewhere the numbers are theirs to the bit.
    (The UKF's sigma points of a P whose heading spread is not ``small_spread`` are also left out.)"""
    whole = _finite(z)[1] == 3
    if kind == NO_FILTER:
        return z, P, USED, whole
    if kind == UKF:
        x1, P1 = _ukf_moved(x, P, v, w, dt, _six(p, Q6), _seven(p, WM), _seven(p, WC), p[SCALE], True)
        shortcut = small_spread(P, p[SCALE]) & (p[SCALE] * P1[5] < SHORTCUT_SPREAD * SHORTCUT_SPREAD)
    else:  # the last of KINDS, EKF (no other kind gets here: ``sim.kinds.check_kinds``)
        x1, P1 = _ekf_moved(x, P, v, w, dt, _six(p, Q6))
        shortcut = True
    y, S, C = _kalman_innovation(x1, P1, z, _six(p, R6))
    x2, P2, accepted = _corrected(x1, P1, y, S, C, p[GATES + 3])
    exact = positive_definite(P1) & shortcut & whole & (positive_definite(P2) | (not accepted))
    a = accepted
    x = (vmath.select(a, x2[0], x1[0]), vmath.select(a, x2[1], x1[1]), vmath.select(a, x2[2], x1[2]))
    P = (vmath.select(a, P2[0], P1[0]), vmath.select(a, P2[1], P1[1]), vmath.select(a, P2[2], P1[2]),
         vmath.select(a, P2[3], P1[3]), vmath.select(a, P2[4], P1[4]), vmath.select(a, P2[5], P1[5]))
    return x, P, USED if accepted else REJECTED, exact


@jit_piece
def fast_predict(kind, p, x, P, v, w, dt):
    """``predict`` in branch-free form, for a loop over lanes (the prediction ``fast_step`` makes); returns
    (x, P, exact). Where ``exact`` is False (a covariance to repair, the UKF's points of a heading spread
    not ``small_spread``) the caller predicts again by ``predict``; elsewhere the numbers are its own to the
    bit, with the status 0 (nothing repaired)."""
    if kind == NO_FILTER:
        return x, P, True
    if kind == UKF:
        x1, P1 = _ukf_moved(x, P, v, w, dt, _six(p, Q6), _seven(p, WM), _seven(p, WC), p[SCALE], True)
        small = small_spread(P, p[SCALE])
    else:  # the last of KINDS, EKF (no other kind gets here: ``sim.kinds.check_kinds``)
        x1, P1 = _ekf_moved(x, P, v, w, dt, _six(p, Q6))
        small = True
    return x1, P1, small & positive_definite(P1)


# ---- a reading of two components: a position (x, y) or a landmark's (range, bearing) ------------------
# The thesis's sensor reads the pose; the others' readings have two components, each with its own h
# (``sensors.position``, ``sensors.landmarks``: ``sensor_kind``, the reading's parameters ``mark``). R is
# then the 2x2 upper-left block of the R slots, the gate that of two components.

SENSOR_POSITION, SENSOR_LANDMARKS = 1, 2
"""The sensor kinds of ``update_reading`` (``sensors.compiled``'s codes)."""


@jit_inline
def _h2(sensor_kind, X, mark):
    """h of the point X: (x, y), or (range, bearing) to the landmark ``mark``, as ``sensors`` writes it."""
    if sensor_kind == SENSOR_LANDMARKS:
        return range_bearing(X[0], X[1], X[2], mark[0], mark[1])
    return X[0], X[1]


@jit_inline
def _residual2(sensor_kind, a, b):
    """a - b of two readings, a bearing's difference wrapped."""
    d1 = a[1] - b[1]
    return a[0] - b[0], wrap_scalar(d1) if sensor_kind == SENSOR_LANDMARKS else d1


@jit
def _ukf_innovation2(sensor_kind, x, P, z, R, Wm, Wc, scale, mark):
    """The UKF's innovation (2.42-2.45) of a two-component reading: the points of (x, P) through h, z_hat
    their mean (about the first, a bearing on the circle), S = R + their weighted outer products, Pxz
    their cross products with the points' offsets from x (the heading's wrapped); (y, S, Pxz)."""
    X = pose_sigma_points(x, P, scale)
    Z = (_h2(sensor_kind, X[0], mark), _h2(sensor_kind, X[1], mark), _h2(sensor_kind, X[2], mark), _h2(sensor_kind, X[3], mark),
         _h2(sensor_kind, X[4], mark), _h2(sensor_kind, X[5], mark), _h2(sensor_kind, X[6], mark))
    s0 = s1 = 0.0
    for i in range(1, 7):
        d0, d1 = _residual2(sensor_kind, Z[i], Z[0])
        s0 += Wm[i] * d0
        s1 += Wm[i] * d1
    zh = (Z[0][0] + s0, Z[0][1] + s1)
    if sensor_kind == SENSOR_LANDMARKS:
        zh = (zh[0], wrap_scalar(zh[1]))
    s00, s01, s11 = R
    c00 = c01 = c10 = c11 = c20 = c21 = 0.0
    for i in range(7):
        d0, d1 = _residual2(sensor_kind, Z[i], zh)
        e0, e1, e2 = X[i][0] - x[0], X[i][1] - x[1], wrap_scalar(X[i][2] - x[2])
        s00 += Wc[i] * (d0 * d0)
        s01 += Wc[i] * (d0 * d1)
        s11 += Wc[i] * (d1 * d1)
        c00 += Wc[i] * (e0 * d0)
        c01 += Wc[i] * (e0 * d1)
        c10 += Wc[i] * (e1 * d0)
        c11 += Wc[i] * (e1 * d1)
        c20 += Wc[i] * (e2 * d0)
        c21 += Wc[i] * (e2 * d1)
    return _residual2(sensor_kind, z, zh), (s00, s01, s11), (c00, c01, c10, c11, c20, c21)


@jit_inline
def _ekf_innovation2(sensor_kind, x, P, z, R, mark):
    """The EKF's innovation (2.28-2.30) of a two-component reading: y = z - h(x), S = H P H^T + R, P H^T."""
    p00, p01, p02, p11, p12, p22 = P
    if sensor_kind == SENSOR_LANDMARKS:
        dx, dy = mark[0] - x[0], mark[1] - x[1]
        q = dx * dx + dy * dy
        r = math.sqrt(q)
        a0, a1, a2 = -dx / r, -dy / r, 0.0  # the rows of H (sensors.landmarks.H)
        b0, b1, b2 = dy / q, -dx / q, -1.0
    else:
        a0, a1, a2, b0, b1, b2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0
    c00, c10, c20 = dot3(p00, p01, p02, a0, a1, a2), dot3(p01, p11, p12, a0, a1, a2), dot3(p02, p12, p22, a0, a1, a2)  # P H^T
    c01, c11, c21 = dot3(p00, p01, p02, b0, b1, b2), dot3(p01, p11, p12, b0, b1, b2), dot3(p02, p12, p22, b0, b1, b2)
    S = (dot3(a0, a1, a2, c00, c10, c20) + R[0], dot3(a0, a1, a2, c01, c11, c21) + R[1], dot3(b0, b1, b2, c01, c11, c21) + R[2])
    return _residual2(sensor_kind, z, _h2(sensor_kind, x, mark)), S, (c00, c01, c10, c11, c20, c21)


@jit_inline
def _correct2(x, P, y, S, C, gate):
    """x + K y and P - K S K^T (= P - K C^T, kept symmetric) with K = C S^-1 for a two-component reading
    (S (s00, s01, s11), C = Pxz row-major 3x2), the heading wrapped; refused (REJECTED) when its NIS
    y^T S^-1 y is above ``gate`` or not a number; (x, P, status), P checked."""
    s00, s01, s11 = S
    det = fma(s00, s11, -(s01 * s01))
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    y0, y1 = y
    nis = y0 * fma(i00, y0, i01 * y1) + y1 * fma(i01, y0, i11 * y1)
    if not nis <= gate:
        return x, P, REJECTED
    c00, c01, c10, c11, c20, c21 = C
    k00, k01 = fma(c00, i00, c01 * i01), fma(c00, i01, c01 * i11)
    k10, k11 = fma(c10, i00, c11 * i01), fma(c10, i01, c11 * i11)
    k20, k21 = fma(c20, i00, c21 * i01), fma(c20, i01, c21 * i11)
    x_new = (x[0] + fma(k00, y0, k01 * y1), x[1] + fma(k10, y0, k11 * y1), wrap_scalar(x[2] + fma(k20, y0, k21 * y1)))
    p00, p01, p02, p11, p12, p22 = P
    q00 = p00 - fma(k00, c00, k01 * c01)
    q11 = p11 - fma(k10, c10, k11 * c11)
    q22 = p22 - fma(k20, c20, k21 * c21)
    q01 = 0.5 * ((p01 - fma(k00, c10, k01 * c11)) + (p01 - fma(k10, c00, k11 * c01)))
    q02 = 0.5 * ((p02 - fma(k00, c20, k01 * c21)) + (p02 - fma(k20, c00, k21 * c01)))
    q12 = 0.5 * ((p12 - fma(k10, c20, k11 * c21)) + (p12 - fma(k20, c10, k21 * c11)))
    P_new, repaired = checked_covariance((q00, q01, q02, q11, q12, q22))
    return x_new, P_new, USED | repaired


@jit_inline
def _correct1(x, P, y, s, C, gate):
    """``_correct2`` for one component of a two-component reading (the other not finite): its residual y,
    its variance s in S and its column C = (c0, c1, c2) of Pxz, K = C / s; refused (REJECTED) when
    y^2 / s is above ``gate``; (x, P, status), PARTIAL (the finite components alone: ``health``), P checked."""
    if not y * y / s <= gate:
        return x, P, REJECTED
    c0, c1, c2 = C
    k0, k1, k2 = c0 / s, c1 / s, c2 / s
    x_new = (x[0] + k0 * y, x[1] + k1 * y, wrap_scalar(x[2] + k2 * y))
    p00, p01, p02, p11, p12, p22 = P
    P_new, repaired = checked_covariance((p00 - k0 * c0, p01 - k0 * c1, p02 - k0 * c2, p11 - k1 * c1, p12 - k1 * c2, p22 - k2 * c2))
    return x_new, P_new, PARTIAL | repaired


@jit_piece
def update_reading(kind, sensor_kind, p, x, P, z, mark):
    """The correction of a filter of this ``kind`` (UKF or EKF) and parameters p with one reading z (a
    2-tuple) of a position or landmark sensor (``sensor_kind``; ``mark`` the landmark's position); a
    reading not whole is MISSING (x and P as they were). (x, P, status)."""
    return update_reading_with(kind, sensor_kind, p, x, P, z, mark, (p[R6], p[R6 + 1], p[R6 + 3]))


@jit_piece
def update_reading_with(kind, sensor_kind, p, x, P, z, mark, R):
    """``update_reading`` with the reading's own covariance R = (r00, r01, r11) in place of the filter's
    (a sensor whose spread depends on the reading, as a camera's grows with range). A reading with one
    component not finite (a range without its bearing) is corrected with the other alone (PARTIAL)."""
    finite0, finite1 = abs(z[0]) < math.inf, abs(z[1]) < math.inf
    if not (finite0 | finite1):
        return x, P, MISSING
    if kind == UKF:
        y, S, C = _ukf_innovation2(sensor_kind, x, P, z, R, _seven(p, WM), _seven(p, WC), p[SCALE], mark)
    else:  # EKF: a sensor of its own runs compiled with a filter with a model alone, UKF or EKF (``sim.cycle.compiled_path``)
        y, S, C = _ekf_innovation2(sensor_kind, x, P, z, R, mark)
    if finite0 & finite1:
        return _correct2(x, P, y, S, C, p[GATES + 2])
    if finite0:
        return _correct1(x, P, y[0], S[0], (C[0], C[2], C[4]), p[GATES + 1])
    return _correct1(x, P, y[1], S[2], (C[1], C[3], C[5]), p[GATES + 1])


def filter_params(Q=None, R=None, weights=NO_WEIGHTS, gates=(np.inf,) * 4, raise_on_repair=False):
    """A filter's parameter vector in the slots above (Q and R as 3x3 matrices, or R as the 2x2 of a
    two-component reading, kept in its upper-left block; zeros where not given)."""
    p = np.zeros(PARAMS_SIZE)
    if Q is not None:
        p[Q6 : Q6 + 6] = sym6(Q)
    if R is not None:
        R = np.asarray(R, dtype=float)
        block = np.zeros((3, 3))
        block[: R.shape[0], : R.shape[1]] = R
        p[R6 : R6 + 6] = sym6(block)
    Wm, Wc, scale = weights
    p[WM : WM + 7], p[WC : WC + 7], p[SCALE] = Wm, Wc, scale
    gates = np.asarray(gates, dtype=float)
    p[GATES : GATES + 4] = np.concatenate([gates, np.full(4 - gates.size, np.inf)])
    p[RAISE] = float(raise_on_repair)
    return p


# ---- between tuples and arrays -----------------------------------------------------------------


def sym6(A):
    """The upper triangle (a00, a01, a02, a11, a12, a22) of a 3x3 matrix, as the kernels take it."""
    A = np.asarray(A, dtype=float)
    return (float(A[0, 0]), float(A[0, 1]), float(A[0, 2]), float(A[1, 1]), float(A[1, 2]), float(A[2, 2]))


def matrix3(P):
    """The symmetric 3x3 matrix of an upper triangle (p00, p01, p02, p11, p12, p22): ``sym6`` undone."""
    p00, p01, p02, p11, p12, p22 = P
    return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]], dtype=float)


def weights7(W):
    """Sigma-point weights as the 7-tuple the kernels take."""
    return tuple(float(w) for w in W)


@jit
def _load(x, P, i):
    """Robot i of batches x (runs, 3) and P (runs, 3, 3) as kernel tuples (P's upper triangle), P made
    healthy for the kernels; and REPAIRED if it had to be."""
    Pi, repaired = checked_covariance((P[i, 0, 0], P[i, 0, 1], P[i, 0, 2], P[i, 1, 1], P[i, 1, 2], P[i, 2, 2]))
    return (x[i, 0], x[i, 1], x[i, 2]), Pi, repaired


@jit
def store(x_out, P_out, i, x, P):
    """Write kernel tuples into row i of batches x (runs, 3) and P (runs, 3, 3)."""
    x_out[i, 0], x_out[i, 1], x_out[i, 2] = x
    p00, p01, p02, p11, p12, p22 = P
    P_out[i, 0, 0], P_out[i, 0, 1], P_out[i, 0, 2] = p00, p01, p02
    P_out[i, 1, 0], P_out[i, 1, 1], P_out[i, 1, 2] = p01, p11, p12
    P_out[i, 2, 0], P_out[i, 2, 1], P_out[i, 2, 2] = p02, p12, p22


# ---- batches of robots, for the filter objects -------------------------------------------------


@jit
def predict_batch(kind, p, x, P, u, dt):
    """``predict`` over batches x (runs, 3), P (runs, 3, 3), u (runs, 2), P checked on the way in."""
    x_out, P_out, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        xi, Pi, repaired = _load(x, P, i)
        xi, Pi, status[i] = predict(kind, p, xi, Pi, u[i, 0], u[i, 1], dt)
        status[i] |= repaired
        store(x_out, P_out, i, xi, Pi)
    return x_out, P_out, status


@jit
def update_batch(kind, p, x, P, z):
    """``update`` over batches x (runs, 3), P (runs, 3, 3), z (runs, 3), P checked on the way in."""
    x_out, P_out, status = np.empty_like(x), np.empty_like(P), np.empty(x.shape[0], dtype=np.int8)
    for i in range(x.shape[0]):
        xi, Pi, repaired = _load(x, P, i)
        xi, Pi, status[i] = update(kind, p, xi, Pi, (z[i, 0], z[i, 1], z[i, 2]))
        status[i] |= repaired
        store(x_out, P_out, i, xi, Pi)
    return x_out, P_out, status


@jit
def innovation_batch(kind, p, x, P, z):
    """Innovations y (runs, 3) and their covariances S (runs, 3, 3) that the update corrects with, the UKF's
    (kind UKF) or the EKF's; P is checked first, as the update does. A NaN component of z gives NaN in y."""
    y_out, S_out = np.empty_like(z), np.empty_like(P)
    for i in range(x.shape[0]):
        xi, Pi, _ = _load(x, P, i)
        zi = (z[i, 0], z[i, 1], z[i, 2])
        R = _six(p, R6)
        if kind == UKF:
            y, S, _ = pose_ukf_innovation(xi, Pi, zi, R, _seven(p, WM), _seven(p, WC), p[SCALE])
        else:
            y, S, _ = _kalman_innovation(xi, Pi, zi, R)
        store(y_out, S_out, i, y, S)
    return y_out, S_out
