"""The closed loop of Fig. 3.1 compiled whole: runs split over threads, every step inside numba.

For the built-in components (backstepping, bioinspired, sliding-mode or feedback-linearising control;
no filter, the EKF or the UKF on the thesis's pose model; Euler or exact-arc plant) a run is one call
of ``_run``: the per-robot kernels of ``robot``, ``control`` and ``estimation.pose`` (tuple maths,
nothing allocated per step), the noise drawn step by step from the run's own numpy-equal stream
(``rng``), the metrics accumulated as the run goes (``streaming``), and the histories written only
when asked for. Runs are independent, so a run gives the same numbers alone, in any batch and on any
number of threads. ``sim.simulate`` uses this loop whenever ``supports`` says so.
"""

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from . import streaming
from ._jit import jit, jit_inline
from .control import (
    Backstepping,
    Bioinspired,
    Controller,
    FeedbackLinearization,
    SlidingMode,
    backstepping_law,
    bioinspired_law,
    feedback_linearization_law,
    sliding_mode_law,
    soft_start,
)
from .control.limits import limit_command
from .estimation import ExtendedKalmanFilter, NoFilter, UnscentedKalmanFilter, pose
from .estimation.pose import EKF, NO_FILTER, UKF
from .estimation.health import USED
from .geometry import wrap_scalar
from .noise import covariance_sqrt
from .rng import run_state, seed_words, standard_normal
from .robot import body_error, unicycle_step

MAX_POSITION_ERROR = Controller.max_position_error
BACKSTEPPING, BIOINSPIRED, SLIDING_MODE, FEEDBACK_LINEARIZATION = 0, 1, 2, 3


def law(controller):
    """(code, six parameters) of a controller whose law the compiled loop has, as ``_law`` takes them;
    None for any other (a subclass included: its ``command`` may differ)."""
    kind = type(controller)
    if kind in (Backstepping, Bioinspired):
        code = BIOINSPIRED if kind is Bioinspired else BACKSTEPPING
        return code, tuple(float(getattr(controller, g, 0.0)) for g in ("C1", "C2", "C3", "A", "B", "D"))
    if kind is SlidingMode:
        names = ("K_X", "K_theta", "eta_X", "eta_theta", "c_Y", "layer")  # layer: 0 for sign switching
        return SLIDING_MODE, tuple(float(getattr(controller, g)) for g in names)
    if kind is FeedbackLinearization:
        return FEEDBACK_LINEARIZATION, (float(controller.lookahead), float(controller.point_gain), 0.0, 0.0, 0.0, 0.0)
    return None


def supports(sc, controller, filt):
    """True when the compiled loop has the scenario's components built in.

    It has backstepping, bioinspired, sliding-mode and feedback-linearising control (``law``), no
    filter or the EKF or UKF on the thesis's model (with the gate and the covariance repair), command
    limits, and the nominal plant; sensor faults, disturbances, other controllers or models, and
    ``on_bad_covariance = "raise"`` go through the Python loop.
    """
    if law(controller) is None or sc.faults.active or not sc.plant.disturbance.is_default:
        return False
    if type(filt) is NoFilter:
        return True
    return type(filt) in (UnscentedKalmanFilter, ExtendedKalmanFilter) and filt._pose and filt.on_bad_covariance == "repair"


@jit
def _soft_start_series(time, tau):
    out = np.empty(time.size)
    for k in range(time.size):
        out[k] = soft_start(time[k], tau)
    return out


@jit
def _scaled(L, d0, d1, d2):
    """L d for a row-major 3x3 L, each component 0 + d0 L_j0 + d1 L_j1 + d2 L_j2 in that order (as ``sim``)."""
    return (
        0.0 + d0 * L[0] + d1 * L[1] + d2 * L[2],
        0.0 + d0 * L[3] + d1 * L[4] + d2 * L[5],
        0.0 + d0 * L[6] + d1 * L[7] + d2 * L[8],
    )


@jit_inline
def _draw(g, L_Q, L_R):
    """One row of the run's stream: process noise lambda (3), then measurement noise mu (3), scaled."""
    d0, g = standard_normal(g)
    d1, g = standard_normal(g)
    d2, g = standard_normal(g)
    e0, g = standard_normal(g)
    e1, g = standard_normal(g)
    e2, g = standard_normal(g)
    return _scaled(L_Q, d0, d1, d2), _scaled(L_R, e0, e1, e2), g


@jit
def _add_noise(pose, noise):
    return pose[0] + noise[0], pose[1] + noise[1], wrap_scalar(pose[2] + noise[2])


@jit_inline
def _filter_step(kind, x, P, v, w, dt, z, Q, R, Wm, Wc, scale, gate):
    """The estimator's step after the plant moved with (v, w) and the sensor read z (3.14).

    This is the one place a run's per-step estimation happens (the online ``Tracker`` runs its two
    halves too): predict with the command, correct with the measurement. Returns the new (x, P, status).
    """
    x, P, predicted = pose.predict(kind, x, P, v, w, dt, Q, Wm, Wc, scale)
    x, P, updated = pose.update(kind, x, P, z, R, Wm, Wc, scale, gate)
    return x, P, predicted | updated


@jit_inline
def _law(ctrl, gains, ref, x, v_ff, w_ff, v_s, dt):
    """The command (v, w) and the new v_s from the estimate x against the reference pose ref.

    The body-frame error (2.55), its position part held to +-``MAX_POSITION_ERROR`` and its heading
    wrapped (as ``Controller.command``: a no-op but for headings so large that one wrap leaves them
    out of range), into the law ``ctrl`` with its six ``gains`` (``law``); v_s is the shunting
    neuron's state (kept as it is by the other laws).
    """
    e_X, e_Y, e_theta = body_error(ref[0], ref[1], ref[2], x[0], x[1], x[2])
    e_X = min(max(e_X, -MAX_POSITION_ERROR), MAX_POSITION_ERROR)
    e_Y = min(max(e_Y, -MAX_POSITION_ERROR), MAX_POSITION_ERROR)
    e_theta = wrap_scalar(e_theta)
    if ctrl == BIOINSPIRED:
        C1, C2, C3, A, B, D = gains
        return bioinspired_law(e_X, e_Y, e_theta, v_ff, w_ff, v_s, C2, C3, A, B, D, dt)
    if ctrl == BACKSTEPPING:
        v, w = backstepping_law(e_X, e_Y, e_theta, v_ff, w_ff, gains[0], gains[1], gains[2])
    elif ctrl == SLIDING_MODE:
        K_X, K_theta, eta_X, eta_theta, c_Y, layer = gains
        v, w = sliding_mode_law(e_X, e_Y, e_theta, v_ff, w_ff, K_X, K_theta, eta_X, eta_theta, c_Y, layer)
    else:
        v, w = feedback_linearization_law(e_X, e_Y, e_theta, v_ff, w_ff, gains[0], gains[1])
    return v, w, v_s


@jit
def _executed(v, w, drive):
    """The (v, w) the plant executes (``Plant.executed``): wheel speeds of the nominal geometry (2.51-2.52),
    turned back into body speeds (2.53-2.54) on the true wheels, as ``DifferentialDrive`` does."""
    radius, track, true_radius, true_track = drive
    half = 0.5 * track * w
    v_left = (v - half) / radius * true_radius
    v_right = (v + half) / radius * true_radius
    return 0.5 * (v_left + v_right), (v_right - v_left) / true_track + 0.0


@jit
def _put(h, i, k, a):
    h[i, k, 0], h[i, k, 1], h[i, k, 2] = a


@jit
def _run(i, g, loop, gains, bounds, drive, ref, v_ff, w_ff, w_d, start, L_Q, L_R, Q, R, P0, Wm, Wc, hist, acc, out):
    """Run i of the batch from generator g; ``loop`` = (dt, exact_arc, controller, filter, scale, gate, record)."""
    dt, exact_arc, ctrl, kind, scale, gate, record = loop
    v_max, w_max, dv_max, dw_max = bounds
    pose_h, meas_h, est_h, cov_h, v_h, w_h, vs_h, status_h = hist
    steps = v_ff.size - 1
    lam, mu, g = _draw(g, L_Q, L_R)
    p = start
    z = _add_noise(p, mu)
    x, P, status = z, P0, USED
    v_s = v = w = 0.0
    streaming.begin(acc)
    for k in range(steps + 1):
        streaming.add_pose(acc, p, z, x, (ref[k, 0], ref[k, 1]), status, k >= steps // 2)
        if record:
            _put(pose_h, i, k, p)
            _put(meas_h, i, k, z)
            pose.store(est_h[i], cov_h[i], k, x, P)
            status_h[i, k] = status
        if k == steps:
            break
        v_new, w_new, v_s = _law(ctrl, gains, (ref[k, 0], ref[k, 1], ref[k, 2]), x, v_ff[k], w_ff[k], v_s, dt)
        v = limit_command(v_new, v, v_max, dv_max, dt)  # against the previous command, from rest
        w = limit_command(w_new, w, w_max, dw_max, dt)
        streaming.add_command(acc, v, w, w_d[k], dt)
        if record:
            v_h[i, k], w_h[i, k] = v, w
            if vs_h.shape[0]:
                vs_h[i, k] = v_s
        v_true, w_true = _executed(v, w, drive)
        p = _add_noise(unicycle_step(p[0], p[1], p[2], v_true, w_true, dt, exact_arc), lam)
        lam, mu, g = _draw(g, L_Q, L_R)
        z = _add_noise(p, mu)
        x, P, status = _filter_step(kind, x, P, v, w, dt, z, Q, R, Wm, Wc, scale, gate)
    streaming.end(acc, p, (ref[steps, 0], ref[steps, 1]), dt, out, i)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _runs(lo, hi, words, run_ids, loop, gains, bounds, drive, ref, v_ff, w_ff, w_d, start, L_Q, L_R, Q, R, P0, Wm, Wc, hist, out):
    """Runs lo..hi-1 of the batch, without the GIL (threads take disjoint ranges)."""
    acc = np.empty(streaming.SLOTS)
    for i in range(lo, hi):
        g = run_state(words, run_ids[i])
        _run(i, g, loop, gains, bounds, drive, ref, v_ff, w_ff, w_d, start, L_Q, L_R, Q, R, P0, Wm, Wc, hist, acc, out)


def threads():
    """Threads the compiled loop uses: ``BIOTRACK_THREADS`` if set, else the CPUs this process may use."""
    value = os.environ.get("BIOTRACK_THREADS")
    if value is not None:
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"BIOTRACK_THREADS must be an integer >= 1, got {value!r}")
        return int(value)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _in_threads(n, work):
    """work(lo, hi) over the runs 0..n-1 in pieces that the threads take in turn as they finish.

    Many small pieces (not one per thread) keep both cores busy on a shared machine, where one
    thread may be held up; a piece is still thousands of robot-steps, so taking it costs nothing.
    """
    count = max(1, min(threads(), n))
    if count == 1:
        work(0, n)
        return
    piece = max(1, min(256, -(-n // (8 * count))))
    with ThreadPoolExecutor(count) as pool:
        for f in [pool.submit(work, lo, min(lo + piece, n)) for lo in range(0, n, piece)]:
            f.result()


def _histories(n, steps, record, shunting):
    size, csize = (n, steps + 1) if record else (0, 0), (n, steps) if record else (0, 0)
    return (
        np.empty(size + (3,)),
        np.empty(size + (3,)),
        np.empty(size + (3,)),
        np.empty(size + (3, 3)),
        np.empty(csize),
        np.empty(csize),
        np.empty(csize if shunting else (0, 0)),
        np.empty(size, dtype=np.int8),
    )


def run_batch(sc, controller, filt, run_ids, seed, ref, record):
    """Run the compiled loop; returns (histories or None, per-run metrics (len(streaming.NAMES), runs)).

    The histories are (pose, measurement, estimate, covariance, v, w, v_s, status) as ``SimResult``
    holds them.
    """
    n, steps, dt = run_ids.size, sc.steps, sc.dt
    time = np.arange(steps + 1) * dt
    ramp = _soft_start_series(time, float(controller.soft_start_tau))
    ctrl, gains = law(controller)
    kind = {NoFilter: NO_FILTER, UnscentedKalmanFilter: UKF, ExtendedKalmanFilter: EKF}[type(filt)]
    Wm, Wc, scale = filt._pose_weights if kind == UKF else pose.NO_WEIGHTS
    Q = pose.sym6(filt.Q) if kind != NO_FILTER else (0.0,) * 6
    R = pose.sym6(filt.R) if kind != NO_FILTER else (0.0,) * 6
    gate = float(filt._gate[3]) if kind != NO_FILTER else math.inf
    loop = (float(dt), sc.robot.integrator == "exact_arc", ctrl, kind, float(scale), gate, bool(record))
    hist = _histories(n, steps, record, ctrl == BIOINSPIRED)
    out = streaming.new_table(n)
    args = (
        seed_words(seed),
        np.ascontiguousarray(run_ids, dtype=np.int64),
        loop,
        gains,
        tuple(float(b) for b in sc.limits.bounds),
        (sc.plant.drive.wheel_radius, sc.plant.drive.track_width, sc.plant.true_drive.wheel_radius, sc.plant.true_drive.track_width),
        np.ascontiguousarray(ref.pose),
        ref.v_d * ramp,
        ref.w_d * ramp,
        np.ascontiguousarray(ref.w_d, dtype=float),
        tuple(float(c) for c in sc.start),
        tuple(covariance_sqrt(sc.noise.Q_matrix).ravel().tolist()),
        tuple(covariance_sqrt(sc.noise.R_matrix).ravel().tolist()),
        Q,
        R,
        pose.sym6(sc.filter.initial_covariance(sc.noise)),
        Wm,
        Wc,
        hist,
        out,
    )
    _in_threads(n, lambda lo, hi: _runs(lo, hi, *args))
    return (hist if record else None), out
