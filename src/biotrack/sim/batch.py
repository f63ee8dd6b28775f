"""The closed loop compiled whole: runs split over threads, every step inside numba.

A run is one call of ``_run``: the cycle of ``sim.cycle`` (command -> world_step -> estimate) step by
step, the noise drawn from the run's own numpy-equal streams, the metrics accumulated as the run goes
(``streaming``), and the histories written only when asked for. Runs are independent, so a run gives
the same numbers alone, in any batch and on any number of threads. ``sim.simulate`` uses this loop
whenever ``cycle.compiled_path`` says so.
"""

import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numba
import numpy as np

from .._jit import jit
from ..control.base import soft_start
from ..control.limits import sane_command
from ..estimation import _pose_kernels as pose
from ..estimation.health import STOPPED, USED
from ..noise.pcg64 import seed_words
from ..plants import signals
from . import cycle, streaming


class Loop(NamedTuple):
    """The controller, limits and filter of a batch as the compiled loop takes them (their ``Spec``)."""

    law_kind: int
    law: np.ndarray
    filter_kind: int
    filter: np.ndarray
    bounds: np.ndarray  # v_max, w_max, dv_max, dw_max (inf: no limit)
    dt: float
    record: bool


@jit
def _soft_start_series(time, tau):
    out = np.empty(time.size)
    for k in range(time.size):
        out[k] = soft_start(time[k], tau)
    return out


@jit
def _put(h, i, k, a):
    h[i, k, 0], h[i, k, 1], h[i, k, 2] = a


@jit
def _run(i, words, run, L, W, ref, v_d, w_d, ramp, P0, hist, state, acc, out):
    """Run i of the batch (run id ``run``): step after step of ``cycle``, the histories written when recording."""
    pose_h, meas_h, est_h, cov_h, v_h, w_h, law_h, status_h, faults_h, signals_h = hist
    physical = W.state_size > signals.FIRST
    dt = L.dt
    steps = v_d.size - 1
    p, z, x, lam, gens, held = cycle.world_start(W, words, run, state)
    P, status = P0, USED
    repaired = 0
    if L.filter_kind != pose.NO_FILTER:  # the kernels take a healthy P: P0 is checked (and flagged) once
        P, repaired = pose.checked_covariance(P0)
    law_state = v = w = 0.0
    flags = 0
    stopped = False
    streaming.begin(acc)
    for k in range(steps + 1):
        streaming.add_pose(acc, p, z, x, (ref[k, 0], ref[k, 1]), status, k >= steps // 2)
        if L.record:
            _put(pose_h, i, k, p)
            _put(meas_h, i, k, z)
            pose.store(est_h[i], cov_h[i], k, x, P0 if k == 0 else P)
            status_h[i, k] = status
            if faults_h.shape[0]:
                faults_h[i, k] = flags
        if k == steps:
            break
        if not stopped:
            ref_k = (ref[k, 0], ref[k, 1], ref[k, 2])
            v_new, w_new, law_new = cycle.command(L.law_kind, L.law, ref_k, x, v_d[k], w_d[k], ramp[k], law_state, (v, w), L.bounds, dt, dt)
            stopped = not sane_command(v_new, w_new)  # never executed: the robot stops and stays at rest
            if not stopped:
                v, w, law_state = v_new, w_new, law_new
            else:
                v = w = 0.0
        streaming.add_command(acc, v, w, w_d[k], dt)
        if L.record:
            v_h[i, k], w_h[i, k] = v, w
            if law_h.shape[0]:
                law_h[i, k] = law_state
        p, z, flags, lam, gens, held = cycle.world_step(W, k, (k + 1) * dt, state, v, w, dt, lam, gens, held)
        if physical:
            streaming.add_plant(acc, state)
            if L.record:
                signals_h[i, k, :] = state[signals.FIRST : signals.SIZE]
        x, P, status = cycle.estimate(L.filter_kind, L.filter, x, P, v, w, dt, z)
        status |= repaired | (STOPPED if stopped else 0)
        repaired = 0
    streaming.end(acc, p, (ref[steps, 0], ref[steps, 1]), dt, out, i)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _runs(lo, hi, words, run_ids, L, W, ref, v_d, w_d, ramp, P0, hist, out):
    """Runs lo..hi-1 of the batch, without the GIL (threads take disjoint ranges)."""
    acc = np.empty(streaming.SLOTS)
    state = np.empty(W.state_size)
    for i in range(lo, hi):
        _run(i, words, run_ids[i], L, W, ref, v_d, w_d, ramp, P0, hist, state, acc, out)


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
    thread may be held up; a piece is still thousands of robot-steps, so taking it costs nothing. An
    interrupt cancels the pieces not started, so it ends the call once the running ones are done.
    """
    count = max(1, min(threads(), n))
    if count == 1:
        work(0, n)
        return
    piece = max(1, min(256, -(-n // (8 * count))))
    pool = ThreadPoolExecutor(count)
    try:
        for f in [pool.submit(work, lo, min(lo + piece, n)) for lo in range(0, n, piece)]:
            f.result()
    except BaseException:  # Ctrl-C included: drop the pieces not started (those running end within their piece)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _histories(n, steps, record, law_state, faults, physical):
    size, csize = (n, steps + 1) if record else (0, 0), (n, steps) if record else (0, 0)
    return (
        np.empty(size + (3,)),
        np.empty(size + (3,)),
        np.empty(size + (3,)),
        np.empty(size + (3, 3)),
        np.empty(csize),
        np.empty(csize),
        np.empty(csize if law_state else (0, 0)),
        np.empty(size, dtype=np.int8),
        np.empty(size if faults else (0, 0), dtype=np.int8),
        np.empty(csize + (len(signals.SIGNALS),) if physical else (0, 0, 0)),
    )


def run_batch(sc, controller, filt, run_ids, seed, ref, record, plant=None):
    """Run the compiled loop; returns (histories or None, per-run metrics (len(streaming.NAMES), runs)).

    The histories are (pose, measurement, estimate, covariance, v, w, the law's state, status, injected
    faults, the plant's signals (runs, steps, ``plants.signals.SIGNALS``)) as ``SimResult`` holds them
    (the law's state is its v_s; the faults None when none are on; the signals empty for a plant without).
    """
    n, steps, dt = run_ids.size, sc.steps, sc.dt
    time = np.arange(steps + 1) * dt
    law, est = controller.spec, filt.spec
    L = Loop(law.kind, law.params, est.kind, est.params, np.ascontiguousarray(sc.limits.bounds, dtype=float), float(dt), bool(record))
    W = cycle.world(sc, plant)
    hist = _histories(n, steps, record, "v_s" in controller.state_names, sc.faults.active, W.state_size > signals.FIRST)
    out = streaming.new_table(n)
    args = (
        seed_words(seed),
        np.ascontiguousarray(run_ids, dtype=np.int64),
        L,
        W,
        np.ascontiguousarray(ref.pose),
        np.ascontiguousarray(ref.v_d, dtype=float),
        np.ascontiguousarray(ref.w_d, dtype=float),
        _soft_start_series(time, float(controller.soft_start_tau)),
        pose.sym6(sc.filter.initial_covariance(sc.noise)),
        hist,
        out,
    )
    _in_threads(n, lambda lo, hi: _runs(lo, hi, *args))
    return (hist if record else None), out
