"""The metrics of ``biotrack.metrics`` accumulated step by step inside the compiled loop, with no history kept.

``metrics.METRICS`` defines each metric over a result's histories; these kernels compute the same
numbers as a run goes (sums, counts, running maxima, Welford's variance, the last sign seen), so that
a million runs need a few hundred bytes each. A test holds the two equal on every metric.
"""

import math

import numpy as np

from .. import vmath
from .._jit import jit, jit_inline
from ..estimation.health import MISSING, PARTIAL, REJECTED, REPAIRED, USED
from ..geometry import wrap_scalar
from ..plants import signals as sig

NAMES = (
    "peak_speed",
    "initial_speed_jump",
    "peak_accel",
    "peak_angular_accel",
    "tracking_rmse",
    "steady_tracking_rmse",
    "final_error",
    "estimation_rmse",
    "estimation_heading_rmse",
    "measurement_rmse",
    "measurement_heading_rmse",
    "command_roughness",
    "measurements_used",
    "measurements_partial",
    "measurements_missing",
    "measurements_rejected",
    "covariance_repaired",
    "chattering",
    "peak_torque",
    "time_saturated",
    "peak_wheel_speed",
    "peak_slip",
)
"""The metrics in the order of the kernels' output (``metrics.METRICS``'s order, then ``PLANT_METRICS``'s:
NaN for a plant without the physical signals, and left out of its metrics)."""
PLANT_NAMES = NAMES[-4:]

# slots of a run's accumulator: sums of squared errors and their counts (NaN terms left out, as nanmean)
_TRACK, _EST, _EST_H, _MEAS, _MEAS_H = 0, 2, 4, 6, 8
_PEAK_V, _V0, _PEAK_A, _PEAK_ALPHA, _V_PREV, _W_PREV, _COMMANDS = 10, 11, 12, 13, 14, 15, 16
_N_DV, _MEAN_DV, _M2_DV = 17, 18, 19  # Welford's running mean and sum of squares of dv/dt after step 0
_USED, _PARTIAL, _MISSING, _REJECTED, _REPAIRED = 20, 21, 22, 23, 24
_LAST_SIGN, _SIGN_CHANGES = 25, 26
_STEADY = 27  # the tracking error's squares over the second half of the run, and their count
_PHYSICAL, _PEAK_TORQUE, _SATURATED, _PEAK_WHEEL, _PEAK_SLIP = 29, 30, 31, 32, 33  # a physical plant's (``plants.signals``)
SLOTS = 34


@jit_inline
def _max(acc, value):
    """max that keeps a NaN, as numpy's max does."""
    return vmath.select((acc != acc) | (acc >= value), acc, value)


@jit_inline
def _add_square(acc, slot, j, value):
    """A term of a sum of squares and its count, a NaN or infinite term left out (as nanmean)."""
    finite = abs(value) < math.inf
    acc[slot, j] += vmath.select(finite, value, 0.0)
    acc[slot + 1, j] += vmath.select(finite, 1.0, 0.0)


@jit_inline
def _squares(a, b):
    """a^2 + b^2, the second square fused into the addition."""
    return vmath.fma(b, b, a * a)


@jit_inline
def begin(acc, j):
    """Lane j's accumulator (``acc`` is (SLOTS, lanes)) at the start of a run."""
    for slot in range(SLOTS):
        acc[slot, j] = 0.0
    acc[_PEAK_V, j] = acc[_PEAK_A, j] = acc[_PEAK_ALPHA, j] = -math.inf
    acc[_PEAK_TORQUE, j] = acc[_PEAK_WHEEL, j] = acc[_PEAK_SLIP, j] = -math.inf


@jit_inline
def add_pose(acc, j, true, meas, est, ref, status, steady):
    """One time's poses (3-tuples: true, measured, estimated; the reference position) and filter status.

    ``steady`` is true in the second half of the run (from step steps // 2 on). Branch-free, as the
    other kernels here, so that a loop over lanes vectorises.
    """
    track = _squares(true[0] - ref[0], true[1] - ref[1])
    _add_square(acc, _TRACK, j, track)
    _add_square(acc, _STEADY, j, vmath.select(steady, track, math.nan))
    _add_square(acc, _EST, j, _squares(est[0] - true[0], est[1] - true[1]))
    _add_square(acc, _EST_H, j, wrap_scalar(est[2] - true[2]) ** 2)
    _add_square(acc, _MEAS, j, _squares(meas[0] - true[0], meas[1] - true[1]))
    _add_square(acc, _MEAS_H, j, wrap_scalar(meas[2] - true[2]) ** 2)
    for slot, flag in ((_USED, USED), (_PARTIAL, PARTIAL), (_MISSING, MISSING), (_REJECTED, REJECTED), (_REPAIRED, REPAIRED)):
        acc[slot, j] += vmath.select((status & flag) != 0, 1.0, 0.0)


@jit_inline
def add_command(acc, j, v, w, w_d, dt):
    """One step's command (v, w) and the reference's turn rate w_d; the robot is at rest before the first."""
    dv = (v - acc[_V_PREV, j]) / dt
    acc[_PEAK_V, j] = _max(acc[_PEAK_V, j], v)
    acc[_PEAK_A, j] = _max(acc[_PEAK_A, j], abs(dv))
    acc[_PEAK_ALPHA, j] = _max(acc[_PEAK_ALPHA, j], abs((w - acc[_W_PREV, j]) / dt))
    first = acc[_COMMANDS, j] == 0.0
    acc[_V0, j] = vmath.select(first, v, acc[_V0, j])
    # command roughness leaves the step from rest out (Welford's update, taken from the second command on)
    n = acc[_N_DV, j] + vmath.select(first, 0.0, 1.0)
    delta = dv - acc[_MEAN_DV, j]
    mean = acc[_MEAN_DV, j] + delta / n
    acc[_M2_DV, j] = vmath.select(first, acc[_M2_DV, j], vmath.fma(delta, dv - mean, acc[_M2_DV, j]))
    acc[_MEAN_DV, j] = vmath.select(first, acc[_MEAN_DV, j], mean)
    acc[_N_DV, j] = n
    off = w - w_d  # chattering: sign changes of w - w_d, zeros skipped
    sign = vmath.select(off > 0, 1.0, vmath.select(off < 0, -1.0, 0.0))
    last = acc[_LAST_SIGN, j]
    acc[_SIGN_CHANGES, j] += vmath.select((sign != 0.0) & (last != 0.0) & (sign != last), 1.0, 0.0)
    acc[_LAST_SIGN, j] = vmath.select(sign == 0.0, last, sign)
    acc[_V_PREV, j], acc[_W_PREV, j] = v, w
    acc[_COMMANDS, j] += 1.0


@jit_inline
def add_plant(acc, j, states):
    """One step's physical signals from the plant's state, column j of ``states`` (``plants.signals``)."""
    acc[_PHYSICAL, j] = 1.0
    acc[_PEAK_TORQUE, j] = _max(acc[_PEAK_TORQUE, j], states[sig.PEAK_TORQUE, j])
    acc[_SATURATED, j] += states[sig.TIME_SATURATED, j]
    acc[_PEAK_WHEEL, j] = _max(acc[_PEAK_WHEEL, j], states[sig.PEAK_WHEEL_SPEED, j])
    acc[_PEAK_SLIP, j] = _max(acc[_PEAK_SLIP, j], states[sig.PEAK_SLIP, j])


@jit
def _rms(acc, slot, j):
    return math.sqrt(acc[slot, j] / acc[slot + 1, j]) if acc[slot + 1, j] > 0 else math.nan


@jit
def end(acc, j, final_pose, final_ref, dt, table, i):
    """Column i of ``table`` (len(NAMES), runs): the metrics (in ``NAMES`` order) of the run in lane j."""
    table[0, i] = acc[_PEAK_V, j]
    table[1, i] = acc[_V0, j]
    table[2, i] = acc[_PEAK_A, j]
    table[3, i] = acc[_PEAK_ALPHA, j]
    table[4, i] = _rms(acc, _TRACK, j)
    table[5, i] = _rms(acc, _STEADY, j)
    table[6, i] = math.hypot(final_pose[0] - final_ref[0], final_pose[1] - final_ref[1])
    table[7, i] = _rms(acc, _EST, j)
    table[8, i] = _rms(acc, _EST_H, j)
    table[9, i] = _rms(acc, _MEAS, j)
    table[10, i] = _rms(acc, _MEAS_H, j)
    table[11, i] = math.sqrt(acc[_M2_DV, j] / acc[_N_DV, j]) if acc[_N_DV, j] > 0 else math.nan
    for k, slot in enumerate((_USED, _PARTIAL, _MISSING, _REJECTED, _REPAIRED)):
        table[12 + k, i] = acc[slot, j]
    table[17, i] = acc[_SIGN_CHANGES, j] / (acc[_COMMANDS, j] * dt)
    physical = acc[_PHYSICAL, j] != 0.0
    for k, slot in enumerate((_PEAK_TORQUE, _SATURATED, _PEAK_WHEEL, _PEAK_SLIP)):
        table[18 + k, i] = acc[slot, j] if physical else math.nan


def new_table(runs):
    """The kernels' output: one row per metric, one column per run (each metric's row a contiguous array)."""
    return np.empty((len(NAMES), runs))
