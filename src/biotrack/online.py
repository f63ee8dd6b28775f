"""The online control cycle compiled: one ``Tracker.step`` is one call of ``step`` (or ``step_components``).

For the components the compiled closed loop has (``loop``): backstepping, bioinspired, sliding-mode
or feedback-linearising control, no filter or the EKF or UKF on the thesis's pose model, command
limits, and a built-in reference path, a step runs the same kernels as ``loop._run``: the filter's
two halves (``pose.predict``, ``pose.update``), the reference at t (``references.reference_at``),
the soft start and the law (``loop._law``), and ``limit_command``. The tracker's state lives in one
small float64 array that the kernel updates in place, its constants in another, built once
(``constants``); nothing is allocated on the way for a whole measured pose. A pose with some components not finite is corrected
from the others by the general kernels of ``estimation.filters`` (as the filter objects do).

The kernels report what Python must do through an integer code: 0 when all is done, else the bits
``WARN_PREDICT`` / ``WARN_UPDATE`` (a covariance was repaired: warn) or one of the error codes,
in which case the state is left as it was.
"""

import math

import numpy as np
from numba import types

from . import loop
from ._jit import jit, kernel, vec
from .control import limit_command, soft_start
from .estimation import ExtendedKalmanFilter, NoFilter, UnscentedKalmanFilter, pose
from .estimation.filters import ekf_update, hold_unmeasured, ukf_update
from .estimation.health import MISSING, REPAIRED, USED
from .estimation.models import pose_measurement_jacobian
from .references import reference_at

# ---- the state array: what a tracker carries from one step to the next ----------------------------
X = 0  # the estimate (3)
COV = 3  # its covariance, upper triangle (6)
COMMAND = 9  # the last command sent (v, w): what the rate limits hold the next one to (2)
V_S = 11  # the shunting neuron's state (bioinspired control)
TIME = 12  # the time of the last step
TIMED = 13  # 1 once a step has set TIME
STARTED = 14  # 1 while the filter runs (from the first whole pose until a stop)
STATUS = 15  # StepStatus code of the last step (-1 before the first)
STOPPED = 16  # 1 when the last step stopped the robot
STATE_SIZE = 17

# ---- the constants array -----------------------------------------------------------------------------
FILTER, CONTROLLER, PATH_KIND, LIMITED, RAISE = 0, 1, 2, 3, 4  # codes (as floats)
DT, TAU, SCALE, GATE = 5, 6, 7, 8  # nominal period, soft start, sigma-point scale, gate for 3 components
GAINS = 9  # the law's six parameters (``loop.law``)
BOUNDS = 15  # v_max, w_max, dv_max, dw_max (4)
Q6, R6, P0_6 = 21, 27, 33  # upper triangles (6 each)
WM, WC = 39, 46  # sigma-point weights (7 each)
PATH = 53  # the reference's kernel parameters (6)
R_FULL = 59  # R as the filter holds it, row-major (9), for the general kernels
GATES = 68  # gate thresholds for 0..3 components (4)
CONSTANTS_SIZE = 72

# ---- what a step returns besides (v, w) ----------------------------------------------------------
WARN_PREDICT, WARN_UPDATE = 1, 2
TIME_NOT_FINITE, NOT_A_POSE, TIME_NOT_INCREASING, STEP_NOT_FINITE, PATH_AT_REST, RAISE_PREDICT, RAISE_UPDATE = (4 * k for k in range(1, 8))

STEP_SIGNATURE = types.Tuple((types.float64, types.float64, types.int64))


def supports(reference, controller, filt):
    """True when ``step`` has the tracker's components built in (else ``Tracker`` uses the objects)."""
    if reference.kernel_params is None or loop.law(controller) is None:
        return False
    if type(filt) is NoFilter:
        return True
    if type(filt) is ExtendedKalmanFilter:
        return filt._pose and filt.model.H is pose_measurement_jacobian
    return type(filt) is UnscentedKalmanFilter and filt._pose


def constants(reference, controller, filt, P0, dt, limits):
    """The constants array of a tracker with these components (``supports`` must hold)."""
    c = np.zeros(CONSTANTS_SIZE)
    kind = {NoFilter: loop.NO_FILTER, UnscentedKalmanFilter: loop.UKF, ExtendedKalmanFilter: loop.EKF}[type(filt)]
    path_kind, path = reference.kernel_params
    c[FILTER], c[PATH_KIND], c[PATH : PATH + 6] = kind, path_kind, path
    c[CONTROLLER], c[GAINS : GAINS + 6] = loop.law(controller)
    c[LIMITED], c[BOUNDS : BOUNDS + 4] = limits.active, limits.bounds
    c[DT], c[TAU] = dt, controller.soft_start_tau
    c[P0_6 : P0_6 + 6] = pose.sym6(P0)
    c[SCALE] = 1.0
    if kind != loop.NO_FILTER:
        c[RAISE] = filt.on_bad_covariance == "raise"
        c[Q6 : Q6 + 6], c[R6 : R6 + 6] = filt._pose_noise
        c[R_FULL : R_FULL + 9] = filt.R.ravel()
        c[GATES : GATES + 4] = filt._gate
        c[GATE] = filt._gate[3]
    if kind == loop.UKF:
        Wm, Wc, scale = filt._pose_weights
        c[WM : WM + 7], c[WC : WC + 7], c[SCALE] = Wm, Wc, scale
    return c


def initial_state():
    """The state array of a tracker that has not stepped yet (or was reset)."""
    s = np.zeros(STATE_SIZE)
    s[STATUS] = -1.0
    return s


@jit
def _six(a, i):
    return a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5]


@jit
def _seven(a, i):
    return a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6]


@jit
def _finite(x, P):
    ok = True
    for a in x:
        ok &= math.isfinite(a)
    for a in P:
        ok &= math.isfinite(a)
    return ok


@jit
def _elapsed(s, c, t):
    """(0, seconds since the last step, or the nominal period before the first), or (error code, dt)."""
    if not math.isfinite(t):
        return TIME_NOT_FINITE, 0.0
    if s[TIMED] == 0.0:
        return 0, c[DT]
    dt = t - s[TIME]
    if not dt > 0.0:
        return TIME_NOT_INCREASING, dt
    if not math.isfinite(dt):
        return STEP_NOT_FINITE, dt
    return 0, dt


@jit
def _predicted(s, c, dt):
    """The filter's prediction from the stored estimate with the last command; (x, P, status, code).

    The stored P of a filter is checked first (the kernels take a healthy P): it may be the user's P0.
    """
    kind = int(c[FILTER])
    P, repaired = _six(s, COV), 0
    if kind != loop.NO_FILTER:
        P, repaired = pose.health(P)
    x, P, status = pose.predict(
        kind, (s[X], s[X + 1], s[X + 2]), P, s[COMMAND], s[COMMAND + 1], dt, _six(c, Q6), _seven(c, WM), _seven(c, WC), c[SCALE]
    )
    status |= repaired
    code = 0
    if status & REPAIRED:
        code = RAISE_PREDICT if c[RAISE] else WARN_PREDICT
    return x, P, status, code


@jit
def _command(s, c, t, elapsed, x, P, status, code):
    """The command for the estimate (x, P) at time t, and the step's state written into s.

    As ``Tracker``: an estimate or command that is not finite stops the robot, (0, 0), and the
    filter starts afresh from the next whole pose.
    """
    v = w = 0.0
    v_s = s[V_S]
    stopped = not _finite(x, P)
    if not stopped:
        x_d, y_d, theta_d, v_d, w_d = reference_at(int(c[PATH_KIND]), _six(c, PATH), t)
        if v_d == 0.0:
            return 0.0, 0.0, PATH_AT_REST
        ramp = soft_start(t, c[TAU])
        v, w, v_s = loop._law(int(c[CONTROLLER]), _six(c, GAINS), (x_d, y_d, theta_d), x, v_d * ramp, w_d * ramp, v_s, c[DT])
        if c[LIMITED]:  # against the previous command, from rest
            v = limit_command(v, s[COMMAND], c[BOUNDS], c[BOUNDS + 2], elapsed)
            w = limit_command(w, s[COMMAND + 1], c[BOUNDS + 1], c[BOUNDS + 3], elapsed)
        stopped = not (math.isfinite(v) and math.isfinite(w) and math.isfinite(v_s))
    s[TIME], s[TIMED], s[STATUS] = t, 1.0, status
    if stopped:
        s[STARTED], s[STOPPED], s[COMMAND], s[COMMAND + 1] = 0.0, 1.0, 0.0, 0.0
        return 0.0, 0.0, code
    s[X], s[X + 1], s[X + 2] = x
    s[COV], s[COV + 1], s[COV + 2], s[COV + 3], s[COV + 4], s[COV + 5] = P
    s[V_S], s[COMMAND], s[COMMAND + 1], s[STARTED], s[STOPPED] = v_s, v, w, 1.0, 0.0
    return v, w, code


@jit
def _corrected_with_gaps(c, kind, x, P, z):
    """The correction from the finite components of z alone: the general kernels of the filters with
    the pose model's h and H (as the filter objects), or, without a filter, z where it is finite."""
    xa = np.array([x[0], x[1], x[2]])
    if kind == loop.NO_FILTER:
        xa, updated = hold_unmeasured(xa, z)
        return (xa[0], xa[1], xa[2]), P, updated
    p00, p01, p02, p11, p12, p22 = P
    Pa = np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
    R, gates, params = c[R_FULL : R_FULL + 9].copy().reshape((3, 3)), c[GATES : GATES + 4].copy(), np.zeros(0)
    angles = np.array([False, False, True])  # the pose model's (``geometry.POSE_ANGLES``)
    if kind == loop.UKF:
        Wm, Wc = c[WM : WM + 7].copy(), c[WC : WC + 7].copy()
        xa, Pa, updated = ukf_update(xa, Pa, z, None, params, R, Wm, Wc, c[SCALE], angles, angles, gates)
    else:
        xa, Pa, updated = ekf_update(xa, Pa, z, None, None, params, R, angles, angles, gates)
    return (xa[0], xa[1], xa[2]), (Pa[0, 0], Pa[0, 1], Pa[0, 2], Pa[1, 1], Pa[1, 2], Pa[2, 2]), updated


@jit
def _cycle(s, c, t, z0, z1, z2):
    """One control cycle: filter the pose (z0, z1, z2) measured at time t; returns (v, w, code), s updated.

    Until the first whole pose the command is (0, 0) (MISSING); that pose starts the filter. A pose
    with non-finite components is corrected from the finite ones.
    """
    error, elapsed = _elapsed(s, c, t)
    if error:
        return 0.0, 0.0, error
    whole = math.isfinite(z0) and math.isfinite(z1) and math.isfinite(z2)
    if s[STARTED] == 0.0:
        if not whole:  # nothing to start from: stay at rest until a whole pose arrives
            s[STATUS] = MISSING
            return 0.0, 0.0, 0
        return _command(s, c, t, elapsed, (z0, z1, z2), _six(c, P0_6), USED, 0)
    kind = int(c[FILTER])
    x, P, status, code = _predicted(s, c, elapsed)
    if code == RAISE_PREDICT:
        return 0.0, 0.0, code
    if _finite(x, P):  # else: stop, in _command
        if whole:
            x, P, updated = pose.update(kind, x, P, (z0, z1, z2), _six(c, R6), _seven(c, WM), _seven(c, WC), c[SCALE], c[GATE])
        else:
            x, P, updated = _corrected_with_gaps(c, kind, x, P, np.array([z0, z1, z2]))
        status |= updated
        if updated & REPAIRED:
            if c[RAISE]:
                return 0.0, 0.0, RAISE_UPDATE
            code |= WARN_UPDATE
    return _command(s, c, t, elapsed, x, P, status, code)


POSE_VECTOR = types.Array(types.float64, 1, "A", readonly=True)
"""z for ``step``: any float64 vector, contiguous or not, writeable or not (numba converts each to this)."""


@kernel(STEP_SIGNATURE(vec, vec, types.float64, POSE_VECTOR))
def step(s, c, t, z):
    """``_cycle`` for a pose z given as a float64 vector.

    The signatures of ``step`` and ``step_components`` are fixed: an argument numba cannot convert to
    them is a TypeError (the ``Tracker`` then converts it, or refuses it), never a new compilation.
    """
    if z.size != 3:
        return 0.0, 0.0, NOT_A_POSE if math.isfinite(t) else TIME_NOT_FINITE
    return _cycle(s, c, t, z[0], z[1], z[2])


@kernel(STEP_SIGNATURE(vec, vec, types.float64, types.float64, types.float64, types.float64))
def step_components(s, c, t, x, y, theta):
    """``_cycle`` for a pose given as its three components."""
    return _cycle(s, c, t, x, y, theta)
