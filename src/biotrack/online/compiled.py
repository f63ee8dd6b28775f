"""The online control cycle compiled: one ``Tracker.step`` is one call of ``step`` (or ``step_components``).

For components that have a ``Spec`` (the built-in laws, no filter or the EKF or UKF on the thesis's
pose model) and a built-in reference path, a step runs ``sim.cycle``'s halves in the tracker's order:
``estimate`` (predict over the time that passed, then correct with the measured pose; a pose with
some components not finite is corrected from the others) and ``command`` (the reference at t, the
soft start, the law and the limits). The tracker's state lives in one small float64 array that the
kernel updates in place; its constants in another, built once (``constants``) from the components'
specs, whose layout the header of that array records, so nothing here knows a law's or a filter's
parameters. Nothing is allocated on the way, for a whole measured pose or one with gaps.

Readings at their own times (``Tracker.predict``, ``update``, ``command``) are kernels on the same arrays:
``predict`` advances the estimate over the time since the last call (with the input given, or the last
one given, or the last command), ``update`` predicts so and corrects with a sample of the pose, position
or landmark sensor (``sensors.compiled``'s kinds; a reading's h and R as the batch loop takes them), and
``command`` predicts so and commands from the estimate.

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
from ..sensors import compiled as sensors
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
INPUT = 20  # the last input given to ``predict`` (v, w): what the asynchronous calls predict with (2)
INPUT_GIVEN = 22  # 1 once ``predict`` has given one (until then they predict with COMMAND)
T_COMMAND = 23  # the time of the last command
COMMANDED = 24  # 1 once a command has set T_COMMAND
STATE_SIZE = 25

# ---- the constants array: a header of kinds, scalars and where each part starts, then the parts -------
LAW_KIND, FILTER_KIND, PATH_KIND, DT, TAU = 0, 1, 2, 3, 4
LAW_AT, FILTER_AT, PATH_AT, BOUNDS_AT, P0_AT = 5, 6, 7, 8, 9  # offsets of the law's, filter's and path's parameters, the limits, P0
REACQUIRE_AFTER = 10  # the refused poses in a row after which a whole pose restarts the filter (inf: never)
START_AT, HAS_START = 11, 12  # the offset of the start pose the asynchronous calls start the filter at, and 1 if there is one
HEADER_SIZE = 13

# ---- what a step returns besides (v, w) ----------------------------------------------------------
WARN_PREDICT, WARN_UPDATE, WARN_REACQUIRED = 1, 2, 4
(TIME_NOT_FINITE, NOT_A_POSE, TIME_NOT_INCREASING, STEP_NOT_FINITE, PATH_AT_REST, RAISE_PREDICT, RAISE_UPDATE,
 TIME_GONE_BACK) = (8 * k for k in range(1, 9))

STEP_SIGNATURE = types.Tuple((types.float64, types.float64, types.int64))


def constants(reference, controller, filt, P0, dt, limits, reacquire_after=None, start=None):
    """The constants array of a tracker with these components (``cycle.compiled_path`` must hold);
    ``reacquire_after`` refused poses in a row restart the filter from the next whole one (None: never);
    ``start`` the pose the first asynchronous call starts the filter at (None: the first whole pose read)."""
    law, est = controller.spec, filt.spec
    kinds.check_kinds(law=law.kind, filter=est.kind)
    path_kind, path = reference.kernel_params
    parts = [law.params, est.params, np.asarray(path, dtype=float), np.asarray(limits.bounds, dtype=float), np.asarray(pose.sym6(P0)),
             np.zeros(3) if start is None else np.asarray(start, dtype=float)]
    offsets = np.cumsum([HEADER_SIZE] + [part.size for part in parts[:-1]])
    header = np.zeros(HEADER_SIZE)
    header[[LAW_KIND, FILTER_KIND, PATH_KIND, DT, TAU]] = law.kind, est.kind, path_kind, dt, controller.soft_start_tau
    header[[LAW_AT, FILTER_AT, PATH_AT, BOUNDS_AT, P0_AT, START_AT]] = offsets
    header[REACQUIRE_AFTER] = math.inf if reacquire_after is None else reacquire_after
    header[HAS_START] = start is not None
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
def _law(s, c, t, elapsed, x, P):
    """The command for the estimate (x, P) at time t, the last command held to the limits over ``elapsed``;
    (v, w, the law's new state, stopped, at_rest): stopped when the estimate or the command is not
    executable (``cycle.executable``: never sent, a stop instead), at_rest when the path's speed is 0 at t."""
    v = w = 0.0
    law_state = s[LAW_STATE]
    if not _finite(x, P):
        return v, w, law_state, True, False
    x_d, y_d, theta_d, v_d, w_d = reference_at(int(c[PATH_KIND]), _six(c, int(c[PATH_AT])), t)
    if v_d == 0.0:
        return v, w, law_state, True, True
    v, w, law_state = cycle.command(int(c[LAW_KIND]), _part(c, LAW_AT, int(c[FILTER_AT] - c[LAW_AT])), (x_d, y_d, theta_d), x,
                                    v_d, w_d, soft_start(t, c[TAU]), law_state, (s[COMMAND], s[COMMAND + 1]),
                                    _part(c, BOUNDS_AT, 4), c[DT], elapsed)
    return v, w, law_state, not cycle.executable(v, w, law_state), False


@jit
def _put(s, t, x, P, started):
    """The estimate (x, P) at time t written into s (``started``: the filter runs)."""
    s[X], s[X + 1], s[X + 2] = x
    s[COV], s[COV + 1], s[COV + 2], s[COV + 3], s[COV + 4], s[COV + 5] = P
    s[TIME], s[TIMED], s[STARTED] = t, 1.0, 1.0 if started else 0.0


@jit
def _sent(s, t, v, w, law_state, stopped):
    """The command of time t written into s; the command returned: (0, 0) when ``stopped`` (the filter then
    starts afresh, from the next whole pose or, for a sensor that reads none, after a reset)."""
    s[T_COMMAND], s[COMMANDED], s[STOPPED] = t, 1.0, 1.0 if stopped else 0.0
    if stopped:
        s[STARTED], s[COMMAND], s[COMMAND + 1] = 0.0, 0.0, 0.0
        return 0.0, 0.0
    s[LAW_STATE], s[COMMAND], s[COMMAND + 1] = law_state, v, w
    return v, w


@jit
def _command(s, c, t, elapsed, x, P, status, code, refused, reacquired):
    """The step's command for the estimate (x, P) at time t, and the step's state written into s (with the
    count of poses refused in a row, and the length of the run of refusals this step ended by
    starting the filter afresh, 0 if it did not).

    As ``Tracker``: an estimate that is not finite, or a command that is not (or beyond
    ``control.limits.MAX_SPEED``, ``MAX_TURN_RATE``), stops the robot, (0, 0), and the filter starts
    afresh from the next whole pose.
    """
    v, w, law_state, stopped, at_rest = _law(s, c, t, elapsed, x, P)
    if at_rest:
        return 0.0, 0.0, PATH_AT_REST
    _put(s, t, x, P, True)
    s[STATUS], s[REFUSED] = status, 0.0 if stopped else refused
    s[REACQUIRED], s[REACQUISITIONS] = reacquired, s[REACQUISITIONS] + (1.0 if reacquired > 0.0 else 0.0)
    v, w = _sent(s, t, v, w, law_state, stopped)
    return v, w, code


@jit
def _advanced(c, x, P, v, w, elapsed):
    """The filter's predict of (x, P) with the input (v, w) over elapsed s, the stored P checked first (the
    kernels take a healthy P: it may be the user's P0); Q is per nominal step, so over the time that passed
    it is the process noise of elapsed / dt steps. (x, P, status, code): the code 0, or ``WARN_PREDICT`` on
    a repair (``RAISE_PREDICT`` with a filter that raises)."""
    kind = int(c[FILTER_KIND])
    p = _part(c, FILTER_AT, int(c[PATH_AT] - c[FILTER_AT]))
    repaired = 0
    if kind != pose.NO_FILTER:
        P, repaired = pose.checked_covariance(P)
    x, P, status = pose.predict(kind, p, x, P, v, w, elapsed, elapsed / c[DT])
    status |= repaired
    code = 0
    if status & REPAIRED:
        code = RAISE_PREDICT if p[pose.RAISE] != 0.0 else WARN_PREDICT
    return x, P, status, code


@jit
def _cycle(s, c, t, z0, z1, z2):
    """One control cycle: filter the pose (z0, z1, z2) measured at time t; returns (v, w, code), s updated.

    Until the first whole pose the command is (0, 0) (MISSING); that pose starts the filter. A pose
    with non-finite components is corrected from the finite ones (the predict: ``_advanced``). A whole pose that is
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
    x, P, status, code = _advanced(c, (s[X], s[X + 1], s[X + 2]), _six(s, COV), s[COMMAND], s[COMMAND + 1], elapsed)
    if code == RAISE_PREDICT:
        return 0.0, 0.0, code
    kind = int(c[FILTER_KIND])
    p = _part(c, FILTER_AT, int(c[PATH_AT] - c[FILTER_AT]))
    raising = p[pose.RAISE] != 0.0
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


# ---- readings at their own times: ``Tracker.predict``, ``update`` and ``command`` ------------------


@jit
def _input(s):
    """What the asynchronous calls predict with: the last input given to ``predict``, or, before one is, the last command."""
    if s[INPUT_GIVEN] != 0.0:
        return s[INPUT], s[INPUT + 1]
    return s[COMMAND], s[COMMAND + 1]


@jit
def _predicted(s, c, t, v, w):
    """(code, x, P, started): the estimate predicted with (v, w) from the time of the last call to t, as
    ``Tracker._advance`` (at the first call, the filter started at the start pose, if there is one);
    s is not written. The code is 0, ``WARN_PREDICT``, or an error (t not finite, before the last call's,
    a step not finite, a repair that raises)."""
    x, P, started = (s[X], s[X + 1], s[X + 2]), _six(s, COV), s[STARTED] != 0.0
    if not math.isfinite(t):
        return TIME_NOT_FINITE, x, P, started
    code = 0
    if s[TIMED] != 0.0:
        elapsed = t - s[TIME]
        if elapsed < 0.0:
            return TIME_GONE_BACK, x, P, started
        if elapsed > 0.0 and started:
            if not math.isfinite(elapsed):
                return STEP_NOT_FINITE, x, P, started
            x, P, _, code = _advanced(c, x, P, v, w, elapsed)
    elif not started and c[HAS_START] != 0.0:
        start = _part(c, START_AT, 3)
        x, P, started = (start[0], start[1], start[2]), _six(c, int(c[P0_AT])), True
    return code, x, P, started


@kernel(types.int64(vec, vec, types.float64, types.float64, types.float64, types.boolean))
def predict(s, c, t, v, w, given):
    """``Tracker.predict``: the estimate advanced to t with the input (v, w) if ``given`` (then the input the
    calls that follow predict with), else with ``_input``; returns the code (s as it was on an error)."""
    if not given:
        v, w = _input(s)
    code, x, P, started = _predicted(s, c, t, v, w)
    if code >= TIME_NOT_FINITE:
        return code
    _put(s, t, x, P, started)
    if given:
        s[INPUT], s[INPUT + 1], s[INPUT_GIVEN] = v, w, 1.0
    return code


READING = types.Array(types.float64, 1, "C", readonly=True)
"""A sample for ``update``, its parts one after the other (parts x m, C order)."""
MARKS = types.Array(types.float64, 2, "C", readonly=True)


@kernel(types.int64(vec, vec, types.float64, types.int64, READING, MARKS, READING))
def update(s, c, t, sensor_kind, z, marks, R):
    """``Tracker.update``: the estimate predicted to t (``_predicted``, with ``_input``), then corrected with
    the sample z of a sensor of this kind (``sensors.compiled``: POSE, POSITION, LANDMARKS), part by part
    (the landmarks ``marks`` (parts, 2), in order) with the covariance R of one reading (the pose's upper
    triangle, or a two-component reading's (r00, r01, r11)). Before the filter runs, a whole pose starts
    it (x = z, P = P0: USED), anything else is MISSING. Returns the code (s as it was on an error)."""
    v, w = _input(s)
    code, x, P, started = _predicted(s, c, t, v, w)
    if code >= TIME_NOT_FINITE:
        return code
    if not started:
        status = MISSING
        if sensor_kind == sensors.POSE and math.isfinite(z[0]) and math.isfinite(z[1]) and math.isfinite(z[2]):
            x, P, status, started = (z[0], z[1], z[2]), _six(c, int(c[P0_AT])), USED, True
    else:
        kind = int(c[FILTER_KIND])
        p = _part(c, FILTER_AT, int(c[PATH_AT] - c[FILTER_AT]))
        if sensor_kind == sensors.POSE:
            x, P, status = pose.update_with(kind, p, x, P, (z[0], z[1], z[2]), _six(R, 0))
        else:  # POSITION or LANDMARKS, with a filter (UKF or EKF: the Tracker sends no other here)
            done, missing = 0, True
            for i in range(marks.shape[0]):
                x, P, part = pose.update_reading_with(kind, sensor_kind, p, x, P, (z[2 * i], z[2 * i + 1]), (marks[i, 0], marks[i, 1]),
                                                      (R[0], R[1], R[2]))
                done |= part & ~MISSING
                missing &= (part & MISSING) != 0
            status = done | (MISSING if missing else 0)
        if status & REPAIRED:
            if p[pose.RAISE] != 0.0:
                return RAISE_UPDATE
            code |= WARN_UPDATE
    _put(s, t, x, P, started)
    s[STATUS] = status
    return code


@kernel(STEP_SIGNATURE(vec, vec, types.float64))
def command(s, c, t):
    """``Tracker.command``: the command at t from the estimate predicted to t (``_predicted``), held to the
    limits against the last command over the time since it (the nominal period at the first, or when no
    time has passed); (0, 0) until the filter runs; a stop as in ``step``. Returns (v, w, code)."""
    v, w = _input(s)
    code, x, P, started = _predicted(s, c, t, v, w)
    if code >= TIME_NOT_FINITE:
        return 0.0, 0.0, code
    if not started:
        s[TIME], s[TIMED] = t, 1.0
        return 0.0, 0.0, code
    elapsed = t - s[T_COMMAND] if s[COMMANDED] != 0.0 else c[DT]
    if not elapsed > 0.0:
        elapsed = c[DT]
    v, w, law_state, stopped, at_rest = _law(s, c, t, elapsed, x, P)
    if at_rest:
        return 0.0, 0.0, PATH_AT_REST
    _put(s, t, x, P, True)
    v, w = _sent(s, t, v, w, law_state, stopped)
    return v, w, code
