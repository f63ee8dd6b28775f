"""The online control cycle compiled: one ``Tracker.step`` is one call of ``step`` (or ``step_components``).

For components that have a ``Spec`` (the built-in laws, no filter or the EKF or UKF on the thesis's
pose model) and a built-in reference path, a step runs ``sim.cycle``'s halves in the tracker's order:
``estimate`` (predict over the time that passed, then correct with the measured pose; a pose with
some components not finite is corrected from the others) and ``command`` (the reference at t, the
soft start, the law and the limits). The tracker's state lives in one small float64 array that the
kernel updates in place; its constants in another, built once (``constants``) from the components'
specs, whose layout the header of that array records, so nothing here knows a law's or a filter's
parameters. Nothing is allocated on the way, for a whole measured pose or one with gaps.

The kernels report what Python must do through an integer code: 0 when all is done, else the bits
``WARN_PREDICT`` / ``WARN_UPDATE`` (a covariance was repaired: warn) and ``WARN_REACQUIRED`` (the filter
started afresh from the measured pose after the gate had refused ``REACQUIRE_AFTER`` poses in a row),
or one of the error codes, in which case the state is left as it was.
"""

import math

import numpy as np
from numba import types

from .._jit import jit, kernel, vec
from ..control.base import soft_start
from ..estimation import _pose_kernels as pose
from ..estimation.health import MISSING, PARTIAL, REJECTED, REPAIRED, USED
from ..references import reference_at
from ..sim import cycle, kinds

# ---- the state array: what a tracker carries from one step to the next ----------------------------
X = 0  # the estimate (3)
COV = 3  # its covariance, upper triangle (6)
COMMAND = 9  # the last command sent (v, w): what the rate limits hold the next one to (2)
LAW_STATE = 11  # the law's state (the shunting neuron's v_s for bioinspired control)
TIME = 12  # the time of the last step
TIMED = 13  # 1 once a step has set TIME
STARTED = 14  # 1 while the filter runs (from the first whole pose until a stop)
STATUS = 15  # StepStatus code of the last step (-1 before the first)
STOPPED = 16  # 1 when the last step stopped the robot
REFUSED = 17  # the poses the gate refused in a row since the filter last took one (or started)
REACQUIRED = 18  # when the last step started the filter afresh from its pose after such a run: the run's length; else 0
REACQUISITIONS = 19  # how often that happened since the tracker was built or reset
STATE_SIZE = 20

# ---- the constants array: a header of kinds, scalars and where each part starts, then the parts -------
LAW_KIND, FILTER_KIND, PATH_KIND, DT, TAU = 0, 1, 2, 3, 4
LAW_AT, FILTER_AT, PATH_AT, BOUNDS_AT, P0_AT = 5, 6, 7, 8, 9  # offsets of the law's, filter's and path's parameters, the limits, P0
REACQUIRE_AFTER = 10  # the refused poses in a row after which a whole pose restarts the filter (inf: never)
HEADER_SIZE = 11

# ---- what a step returns besides (v, w) ----------------------------------------------------------
WARN_PREDICT, WARN_UPDATE, WARN_REACQUIRED = 1, 2, 4
TIME_NOT_FINITE, NOT_A_POSE, TIME_NOT_INCREASING, STEP_NOT_FINITE, PATH_AT_REST, RAISE_PREDICT, RAISE_UPDATE = (8 * k for k in range(1, 8))

STEP_SIGNATURE = types.Tuple((types.float64, types.float64, types.int64))


def constants(reference, controller, filt, P0, dt, limits, reacquire_after=None):
    """The constants array of a tracker with these components (``cycle.compiled_path`` must hold);
    ``reacquire_after`` refused poses in a row restart the filter from the next whole one (None: never)."""
    law, est = controller.spec, filt.spec
    kinds.check_kinds(law=law.kind, filter=est.kind)
    path_kind, path = reference.kernel_params
    parts = [law.params, est.params, np.asarray(path, dtype=float), np.asarray(limits.bounds, dtype=float), np.asarray(pose.sym6(P0))]
    offsets = np.cumsum([HEADER_SIZE] + [part.size for part in parts[:-1]])
    header = np.zeros(HEADER_SIZE)
    header[[LAW_KIND, FILTER_KIND, PATH_KIND, DT, TAU]] = law.kind, est.kind, path_kind, dt, controller.soft_start_tau
    header[[LAW_AT, FILTER_AT, PATH_AT, BOUNDS_AT, P0_AT]] = offsets
    header[REACQUIRE_AFTER] = math.inf if reacquire_after is None else reacquire_after
    return np.concatenate([header, *parts])


def initial_state():
    """The state array of a tracker that has not stepped yet (or was reset)."""
    s = np.zeros(STATE_SIZE)
    s[STATUS] = -1.0
    return s


@jit
def _part(c, at, size):
    start = int(c[at])
    return c[start : start + size]


@jit
def _six(a, i):
    return a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5]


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
def _command(s, c, t, elapsed, x, P, status, code, refused, reacquired):
    """The command for the estimate (x, P) at time t, and the step's state written into s (with the
    count of poses refused in a row, and the length of the run of refusals this step ended by
    starting the filter afresh, 0 if it did not).

    As ``Tracker``: an estimate that is not finite, or a command that is not (or beyond
    ``control.limits.MAX_SPEED``, ``MAX_TURN_RATE``), stops the robot, (0, 0), and the filter starts
    afresh from the next whole pose.
    """
    v = w = 0.0
    law_state = s[LAW_STATE]
    stopped = not _finite(x, P)
    if not stopped:
        x_d, y_d, theta_d, v_d, w_d = reference_at(int(c[PATH_KIND]), _six(c, int(c[PATH_AT])), t)
        if v_d == 0.0:
            return 0.0, 0.0, PATH_AT_REST
        v, w, law_state = cycle.command(int(c[LAW_KIND]), _part(c, LAW_AT, int(c[FILTER_AT] - c[LAW_AT])), (x_d, y_d, theta_d), x,
                                        v_d, w_d, soft_start(t, c[TAU]), law_state, (s[COMMAND], s[COMMAND + 1]),
                                        _part(c, BOUNDS_AT, 4), c[DT], elapsed)
        stopped = not cycle.executable(v, w, law_state)  # never sent: a stop instead
    s[TIME], s[TIMED], s[STATUS] = t, 1.0, status
    s[REACQUIRED], s[REACQUISITIONS] = reacquired, s[REACQUISITIONS] + (1.0 if reacquired > 0.0 else 0.0)
    if stopped:
        s[STARTED], s[STOPPED], s[COMMAND], s[COMMAND + 1], s[REFUSED] = 0.0, 1.0, 0.0, 0.0, 0.0
        return 0.0, 0.0, code
    s[X], s[X + 1], s[X + 2] = x
    s[COV], s[COV + 1], s[COV + 2], s[COV + 3], s[COV + 4], s[COV + 5] = P
    s[LAW_STATE], s[COMMAND], s[COMMAND + 1], s[STARTED], s[STOPPED], s[REFUSED] = law_state, v, w, 1.0, 0.0, refused
    return v, w, code


@jit
def _cycle(s, c, t, z0, z1, z2):
    """One control cycle: filter the pose (z0, z1, z2) measured at time t; returns (v, w, code), s updated.

    Until the first whole pose the command is (0, 0) (MISSING); that pose starts the filter. A pose
    with non-finite components is corrected from the finite ones. The stored P of a filter is checked
    before the predict (the kernels take a healthy P): it may be the user's P0. A whole pose that is
    the gate's ``REACQUIRE_AFTER``-th refusal in a row or later (a pose taken ends the run, one missing
    does not) starts the filter afresh instead, as the first pose did (that pose, P0): USED, and the
    code has ``WARN_REACQUIRED``.
    """
    error, elapsed = _elapsed(s, c, t)
    if error:
        return 0.0, 0.0, error
    whole = math.isfinite(z0) and math.isfinite(z1) and math.isfinite(z2)
    if s[STARTED] == 0.0:
        if not whole:  # nothing to start from: stay at rest until a whole pose arrives
            s[STATUS], s[REACQUIRED] = MISSING, 0.0
            return 0.0, 0.0, 0
        return _command(s, c, t, elapsed, (z0, z1, z2), _six(c, int(c[P0_AT])), USED, 0, 0.0, 0.0)
    kind = int(c[FILTER_KIND])
    p = _part(c, FILTER_AT, int(c[PATH_AT] - c[FILTER_AT]))
    P, repaired = _six(s, COV), 0
    if kind != pose.NO_FILTER:
        P, repaired = pose.checked_covariance(P)
    # Q is per nominal step: over the time that passed, the process noise of elapsed / dt steps
    x, P, status = pose.predict(kind, p, (s[X], s[X + 1], s[X + 2]), P, s[COMMAND], s[COMMAND + 1], elapsed, elapsed / c[DT])
    status |= repaired
    raising = p[pose.RAISE] != 0.0
    code = 0
    if status & REPAIRED:
        if raising:
            return 0.0, 0.0, RAISE_PREDICT
        code = WARN_PREDICT
    refused, reacquired = s[REFUSED], 0.0
    if _finite(x, P):  # else: stop, in _command
        x, P, updated = pose.update(kind, p, x, P, (z0, z1, z2))
        status |= updated
        if updated & REPAIRED:
            if raising:
                return 0.0, 0.0, RAISE_UPDATE
            code |= WARN_UPDATE
        if updated & REJECTED:
            refused += 1.0
            if whole and refused >= c[REACQUIRE_AFTER]:  # a lasting departure from the model: start afresh from this pose
                x, P, status = (z0, z1, z2), _six(c, int(c[P0_AT])), (status & ~REJECTED) | USED
                refused, reacquired, code = 0.0, refused, code | WARN_REACQUIRED
        elif updated & (USED | PARTIAL):
            refused = 0.0
    return _command(s, c, t, elapsed, x, P, status, code, refused, reacquired)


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
