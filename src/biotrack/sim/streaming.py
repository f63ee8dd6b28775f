"""The metrics of ``biotrack.metrics`` accumulated step by step inside the compiled loop, with no history kept.

``metrics.METRICS`` defines each metric over a result's histories; these kernels compute the same
numbers as a run goes (sums, counts, running maxima, Welford's variance, the last sign seen), so that
a million runs need a few hundred bytes each. A test holds the two equal on every metric.
"""

import math

import numpy as np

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


@jit
def _max(acc, value):
    """max that keeps a NaN, as numpy's max does."""
    return acc if acc != acc or acc >= value else value


@jit
def _add_square(acc, slot, value):
    if math.isfinite(value):
        acc[slot] += value
        acc[slot + 1] += 1.0


@jit
def begin(acc):
    acc[:] = 0.0
    acc[_PEAK_V] = acc[_PEAK_A] = acc[_PEAK_ALPHA] = -math.inf
    acc[_PEAK_TORQUE] = acc[_PEAK_WHEEL] = acc[_PEAK_SLIP] = -math.inf


@jit_inline
def add_pose(acc, true, meas, est, ref, status, steady):
    """One time's poses (3-tuples: true, measured, estimated; the reference position) and filter status.

    ``steady`` is true in the second half of the run (from step steps // 2 on).
    """
    track = (true[0] - ref[0]) ** 2 + (true[1] - ref[1]) ** 2
    _add_square(acc, _TRACK, track)
    if steady:
        _add_square(acc, _STEADY, track)
    _add_square(acc, _EST, (est[0] - true[0]) ** 2 + (est[1] - true[1]) ** 2)
    _add_square(acc, _EST_H, wrap_scalar(est[2] - true[2]) ** 2)
    _add_square(acc, _MEAS, (meas[0] - true[0]) ** 2 + (meas[1] - true[1]) ** 2)
    _add_square(acc, _MEAS_H, wrap_scalar(meas[2] - true[2]) ** 2)
    for slot, flag in ((_USED, USED), (_PARTIAL, PARTIAL), (_MISSING, MISSING), (_REJECTED, REJECTED), (_REPAIRED, REPAIRED)):
        if status & flag:
            acc[slot] += 1.0


@jit_inline
def add_command(acc, v, w, w_d, dt):
    """One step's command (v, w) and the reference's turn rate w_d; the robot is at rest before the first."""
    dv = (v - acc[_V_PREV]) / dt
    acc[_PEAK_V] = _max(acc[_PEAK_V], v)
    acc[_PEAK_A] = _max(acc[_PEAK_A], abs(dv))
    acc[_PEAK_ALPHA] = _max(acc[_PEAK_ALPHA], abs((w - acc[_W_PREV]) / dt))
    if acc[_COMMANDS] == 0.0:
        acc[_V0] = v
    else:  # command roughness leaves the step from rest out
        acc[_N_DV] += 1.0
        delta = dv - acc[_MEAN_DV]
        acc[_MEAN_DV] += delta / acc[_N_DV]
        acc[_M2_DV] += delta * (dv - acc[_MEAN_DV])
    off = w - w_d  # chattering: sign changes of w - w_d, zeros skipped
    sign = 1.0 if off > 0 else (-1.0 if off < 0 else 0.0)
    if sign != 0.0:
        if acc[_LAST_SIGN] != 0.0 and sign != acc[_LAST_SIGN]:
            acc[_SIGN_CHANGES] += 1.0
        acc[_LAST_SIGN] = sign
    acc[_V_PREV], acc[_W_PREV] = v, w
    acc[_COMMANDS] += 1.0


@jit_inline
def add_plant(acc, state):
    """One step's physical signals from the plant's state (``plants.signals``)."""
    acc[_PHYSICAL] = 1.0
    acc[_PEAK_TORQUE] = _max(acc[_PEAK_TORQUE], state[sig.PEAK_TORQUE])
    acc[_SATURATED] += state[sig.TIME_SATURATED]
    acc[_PEAK_WHEEL] = _max(acc[_PEAK_WHEEL], state[sig.PEAK_WHEEL_SPEED])
    acc[_PEAK_SLIP] = _max(acc[_PEAK_SLIP], state[sig.PEAK_SLIP])


@jit
def _rms(acc, slot):
    return math.sqrt(acc[slot] / acc[slot + 1]) if acc[slot + 1] > 0 else math.nan


@jit
def end(acc, final_pose, final_ref, dt, table, i):
    """Column i of ``table`` (len(NAMES), runs): the metrics (in ``NAMES`` order) of run i."""
    table[0, i] = acc[_PEAK_V]
    table[1, i] = acc[_V0]
    table[2, i] = acc[_PEAK_A]
    table[3, i] = acc[_PEAK_ALPHA]
    table[4, i] = _rms(acc, _TRACK)
    table[5, i] = _rms(acc, _STEADY)
    table[6, i] = math.hypot(final_pose[0] - final_ref[0], final_pose[1] - final_ref[1])
    table[7, i] = _rms(acc, _EST)
    table[8, i] = _rms(acc, _EST_H)
    table[9, i] = _rms(acc, _MEAS)
    table[10, i] = _rms(acc, _MEAS_H)
    table[11, i] = math.sqrt(acc[_M2_DV] / acc[_N_DV]) if acc[_N_DV] > 0 else math.nan
    for j, slot in enumerate((_USED, _PARTIAL, _MISSING, _REJECTED, _REPAIRED)):
        table[12 + j, i] = acc[slot]
    table[17, i] = acc[_SIGN_CHANGES] / (acc[_COMMANDS] * dt)
    physical = acc[_PHYSICAL] != 0.0
    for j, slot in enumerate((_PEAK_TORQUE, _SATURATED, _PEAK_WHEEL, _PEAK_SLIP)):
        table[18 + j, i] = acc[slot] if physical else math.nan


def new_table(runs):
    """The kernels' output: one row per metric, one column per run (each metric's row a contiguous array)."""
    return np.empty((len(NAMES), runs))
