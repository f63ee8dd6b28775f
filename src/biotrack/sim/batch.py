"""The closed loop compiled whole: blocks of runs stepped side by side in SIMD lanes, every step inside numba.

A batch is split into blocks of ``LANES`` runs; ``_block`` steps a block through the cycle of
``sim.cycle`` (command -> world_step -> estimate), each half a loop over the block's lanes that LLVM
vectorises, the Gaussian noise drawn in the loop from each run's counter-based stream
(``noise.philox``), the metrics accumulated as the runs go (``streaming``), the histories written only
when asked for. Blocks are shared out over threads. A run's numbers depend on nothing but its seed and
id: it gives the same bits alone, in any lane of any block and on any number of threads.
``sim.simulate`` uses this loop whenever ``cycle.compiled_path`` says so.
"""

import math
import os
from concurrent.futures import ThreadPoolExecutor, wait
from typing import NamedTuple

import numpy as np

from .. import vmath
from .._jit import borrowed, jit, jit_inline, jit_piece, jit_variant, keep_alive, made_by, prefer_wide_vectors
from ..control import backstepping, bioinspired, feedback_linearization, sliding_mode
from ..control.base import soft_start
from ..estimation import _pose_kernels as pose
from ..estimation.health import MISSING, USED
from ..noise.pcg64 import run_state, seed_words
from ..plants import signals
from ..sensors import compiled as sensors
from ..sensors import faults, odometry
from ..sensors.base import schedule
from . import cycle, kinds, streaming
from .cycle import get3, get6, set3, set6


class Loop(NamedTuple):
    """The controller, limits and filter of a batch as the compiled loop takes them (their ``Spec``, the
    parameters as tuples: ``_slots``)."""

    law_kind: int
    law: tuple
    filter_kind: int
    filter: tuple
    bounds: tuple  # v_max, w_max, dv_max, dw_max (inf: no limit)
    dt: float
    record: bool


THESIS_SENSOR = kinds.THESIS_SENSOR
"""The sensor kind of a batch read by the thesis's sensor: the world's own pose reading (``cycle.sense``)."""


class SensorLoop(NamedTuple):
    """A sensor other than the thesis's as the compiled loop takes it (``sensors.compiled``)."""

    params: tuple  # ``sensors.compiled`` slots
    marks: np.ndarray  # the landmarks (parts, 2)
    due: np.ndarray  # the steps that take a sample (steps + 1,)
    coefficient: np.ndarray  # each sample's Gauss-Markov coefficient (steps + 1,)
    start: tuple  # the filter's first estimate: the start pose and the estimate's offset
    odometry: tuple  # ``sensors.odometry`` slots: the filter predicts with the wheels' odometry when ``filter.input`` says so
    faults: np.ndarray  # ``sensors.faults`` slots: the faults of its readings
    delay: int  # how many steps late a reading reaches the filter (``_late_steps``)


@jit
def _soft_start_series(time, tau):
    out = np.empty(time.size)
    for k in range(time.size):
        out[k] = soft_start(time[k], tau)
    return out


@jit_inline
def _put(h, i, k, a):
    h[i, k, 0], h[i, k, 1], h[i, k, 2] = a


# The kinds as this module's globals: numba takes a global int as a constant (a call with it compiles
# for that kind alone, its other branches dropped), another module's attribute as a plain int.
BIOINSPIRED, BACKSTEPPING, SLIDING_MODE, FEEDBACK_LINEARIZATION = bioinspired.KIND, backstepping.KIND, sliding_mode.KIND, feedback_linearization.KIND
NO_FILTER, UKF, EKF = pose.NO_FILTER, pose.UKF, pose.EKF

LANES = 16
"""Runs a block steps side by side, lane j the j-th: two 512-bit registers of doubles (8 lanes did not vectorise)."""


def _out_of_line_estimate(kind):
    """``cycle.estimate`` for a filter of this kind, for the rare lane ``pose.fast_step`` leaves out: compiled
    once, out of line, with the kind as a constant (so with that filter's kernels alone)."""

    @jit
    def estimate(p, x, P, v, w, dt, z):
        return cycle.estimate(kind, p, x, P, v, w, dt, z)

    return estimate


_estimate_none, _estimate_ukf, _estimate_ekf = (_out_of_line_estimate(kind) for kind in (NO_FILTER, UKF, EKF))


def _out_of_line_predict(kind):
    """``pose.predict`` for a filter of this kind, for the rare lane ``pose.fast_predict`` leaves out (as
    ``_out_of_line_estimate``)."""

    @jit
    def predict(p, x, P, v, w, dt):
        return pose.predict(kind, p, x, P, v, w, dt)

    return predict


_predict_ukf, _predict_ekf = _out_of_line_predict(UKF), _out_of_line_predict(EKF)


@jit_piece
def _commands(law_kind, lanes, L, command, x_, law_s, v_, w_, stopped_, acc):
    """The controller's half of a step for every lane, by the law of this kind (a constant: the loop
    vectorises): the command from each lane's estimate, a robot stopped for good at an insane one."""
    ref_k, v_d_k, w_d_k, ramp_k = command
    dt = L.dt
    for j in range(lanes):
        x = get3(x_, j)
        v_new, w_new, law_new = cycle.command(law_kind, L.law, ref_k, x, v_d_k, w_d_k, ramp_k, law_s[j], (v_[j], w_[j]), L.bounds, dt, dt)
        stopped = stopped_[j] | (not cycle.executable(v_new, w_new, law_new))  # never executed: the robot stops and stays at rest
        v = vmath.select(stopped, 0.0, v_new)
        w = vmath.select(stopped, 0.0, w_new)
        law_s[j] = vmath.select(stopped, law_s[j], law_new)
        v_[j], w_[j], stopped_[j] = v, w, stopped
        streaming.add_command(acc, j, v, w, w_d_k, dt)


@jit_piece
def _filter_steps(filter_kind, lanes, L, x_, P_, status_, extra_, v_, w_, z_, stopped_, x_before, P_before, exact_):
    """The filter's half of a step for every lane, by the filter of this kind (a constant): the branch-free
    ``pose.fast_step`` in a loop that vectorises, then the lanes it leaves out taken again one by one."""
    for j in range(lanes):
        x, P = get3(x_, j), get6(P_, j)
        set3(x_before, j, x)
        set6(P_before, j, P)
        x, P, status, exact_[j] = pose.fast_step(filter_kind, L.filter, x, P, v_[j], w_[j], L.dt, get3(z_, j))
        set3(x_, j, x)
        set6(P_, j, P)
        extra_[j] = cycle.with_stop(extra_[j], stopped_[j])
        status_[j] = status | extra_[j]
    for j in range(lanes):
        if not exact_[j]:
            x, P = get3(x_before, j), get6(P_before, j)
            if filter_kind == UKF:
                x, P, status = _estimate_ukf(L.filter, x, P, v_[j], w_[j], L.dt, get3(z_, j))
            elif filter_kind == EKF:
                x, P, status = _estimate_ekf(L.filter, x, P, v_[j], w_[j], L.dt, get3(z_, j))
            else:  # NO_FILTER, the last filter kind (no other gets here: ``run_batch`` checks the kinds)
                x, P, status = _estimate_none(L.filter, x, P, v_[j], w_[j], L.dt, get3(z_, j))
            set3(x_, j, x)
            set6(P_, j, P)
            status_[j] = status | extra_[j]


@jit_piece
def _sensor_steps(filter_kind, sensor_kind, lanes, L, Sn, k, x_, P_, status_, extra_, v_, w_, r_, stopped_, x_before, P_before, exact_):
    """The filter's half of step k for every lane, read by a sensor of its own (``Sn``): the prediction in a
    loop over lanes (the branch-free ``pose.fast_predict``, the lanes it leaves out predicted again one by
    one), then, when step k + 1 takes a sample, each lane's readings fused (``cycle.fuse_sample``)."""
    for j in range(lanes):
        x, P = get3(x_, j), get6(P_, j)
        set3(x_before, j, x)
        set6(P_before, j, P)
        x, P, exact_[j] = pose.fast_predict(filter_kind, L.filter, x, P, v_[j], w_[j], L.dt)
        set3(x_, j, x)
        set6(P_, j, P)
        extra_[j] = cycle.with_stop(extra_[j], stopped_[j])
        status_[j] = extra_[j] | MISSING
    for j in range(lanes):
        if not exact_[j]:
            if filter_kind == UKF:
                x, P, status = _predict_ukf(L.filter, get3(x_before, j), get6(P_before, j), v_[j], w_[j], L.dt)
            else:  # EKF: fast_predict leaves no lane out without a filter
                x, P, status = _predict_ekf(L.filter, get3(x_before, j), get6(P_before, j), v_[j], w_[j], L.dt)
            set3(x_, j, x)
            set6(P_, j, P)
            status_[j] = status | extra_[j] | MISSING
    if Sn.due[k + 1]:
        for j in range(lanes):
            x, P, status = cycle.fuse_sample(filter_kind, sensor_kind, Sn.params, Sn.marks, L.filter, get3(x_, j), get6(P_, j), r_, j)
            set3(x_, j, x)
            set6(P_, j, P)
            status_[j] = (status_[j] & ~MISSING) | status


@jit_piece
def _late_steps(filter_kind, sensor_kind, lanes, L, Sn, k, x_, P_, status_, extra_, v_, w_, r_, stopped_, xl_, Pl_, u_ring, r_ring):
    """The filter's half of step k for every lane when a reading reaches the filter ``Sn.delay`` steps after
    it is taken (``cycle.fuse_late``), lane by lane."""
    for j in range(lanes):
        x, P, status = cycle.fuse_late(filter_kind, sensor_kind, Sn, L.filter, L.dt, k, v_[j], w_[j], get3(x_, j), get6(P_, j), r_, xl_, Pl_,
                                       u_ring, r_ring, j)
        set3(x_, j, x)
        set6(P_, j, P)
        extra_[j] = cycle.with_stop(extra_[j], stopped_[j])
        status_[j] = status | extra_[j]


@jit_piece
def _odometry_steps(lanes, Sn, k, v_, w_, states, ring, ogen, uo_v, uo_w):
    """Every lane's wheel odometry of step k (``sensors.odometry``) into uo_v, uo_w: the input the filter predicts with."""
    for j in range(lanes):
        uo_v[j], uo_w[j], g = cycle.odometry_input(Sn.odometry, k, v_[j], w_[j], states, j, ring, (ogen[j, 0], ogen[j, 1], ogen[j, 2], ogen[j, 3]))
        ogen[j, 0], ogen[j, 1], ogen[j, 2], ogen[j, 3] = g


@jit_piece
def _block(V, filter_kind, sensor_kind, use_odometry, lanes, lo, hi, words, run_ids, L, W, Sn, ref, v_d, w_d, ramp, P0, hist, out):
    """Runs lo..hi-1 of the batch in blocks of ``LANES``: each step of ``cycle`` taken for every lane of a
    block in a loop over the lanes, the state of a block held lane by lane (structure of arrays).

    The world's variant (``cycle.variant``: plant kind, tails, faults, exact arc, kick) and the filter's
    kind come as constants (``_kernel``), and each half of a step is a loop over the lanes for the batch's
    law (``_commands``, chosen as a step starts) and filter (``_filter_steps``): so a loop holds one law,
    one filter and one plant and no branch LLVM cannot turn into selects, and it runs in SIMD lanes. What
    the lanes' form leaves out is taken lane by lane after it: a filter step ``pose.fast_step`` marks as not
    exact is taken again by ``cycle.estimate`` (a covariance repaired, the UKF's sigma-point update, a pose
    not whole). A block's last lanes past hi repeat its last run and are dropped. ``lanes`` (``LANES``)
    comes as an argument: LLVM unrolls a loop of a constant count before it inlines the calls in it, and
    does not vectorise the unrolled copies.
    """
    pose_h, meas_h, est_h, cov_h, v_h, w_h, law_h, status_h, faults_h, signals_h, readings_h = hist
    B = LANES  # the arrays' rows: a constant length, so that LLVM knows rows apart
    # ``sensor_kind != THESIS_SENSOR`` is written out at each branch: a comparison of two constants, which numba
    # prunes before compiling (a flag computed from it would not be), so the thesis's loop compiles none of the rest
    size = int(Sn.params[sensors.M] * Sn.params[sensors.PARTS]) if sensor_kind != THESIS_SENSOR else 1
    r_, e_, sgen = np.empty((size, B)), np.empty((size, B)), np.empty((B, 4), dtype=np.uint64)  # a sensor of its own: readings, errors, stream;
    s_held, sfgen = np.empty((size, B)), np.zeros((B, 3, 4), dtype=np.uint64)  # the sample a stuck sensor repeats, the faults' streams
    sensor_faults = sensor_kind != THESIS_SENSOR and Sn.faults[faults.ACTIVE] != 0.0
    lag = int(Sn.odometry[odometry.LAG]) if use_odometry else 0
    ring, ogen, uo_v, uo_w = np.zeros((2 * lag + 2, B)), np.empty((B, 4), dtype=np.uint64), np.empty(B), np.empty(B)  # the odometry's
    late = Sn.delay > 0 if sensor_kind != THESIS_SENSOR else False
    held_for = Sn.delay + 1 if late else 0  # a late sensor's rings and lagged beliefs (``cycle.fuse_late``)
    u_ring, r_ring, xl_, Pl_ = np.empty((2 * held_for, B)), np.empty((held_for * size, B)), np.empty((3, B)), np.empty((6, B))
    physical = W.state_size > signals.FIRST
    dt = L.dt
    steps = v_d.size - 1
    p_, z_, x_, lam_, held_ = np.empty((3, B)), np.empty((3, B)), np.empty((3, B)), np.empty((3, B)), np.empty((3, B))
    P_, x_before, P_before = np.empty((6, B)), np.empty((3, B)), np.empty((6, B))
    law_s, v_, w_ = np.empty(B), np.empty(B), np.empty(B)
    status_, extra_, flags_ = np.empty(B, dtype=np.int64), np.empty(B, dtype=np.int64), np.zeros(B, dtype=np.int64)
    stopped_, exact_ = np.empty(B, dtype=np.bool_), np.empty(B, dtype=np.bool_)
    keys = np.empty((2, B), dtype=np.uint64)
    gens = np.empty((B, 6, 4), dtype=np.uint64)  # a run's generators: the tails' and the faults' streams used
    states = np.empty((W.state_size, B))
    acc = np.empty((streaming.SLOTS, B))
    # the loop works on borrowed views (no atomic reference counts as they pass into the pieces), the owners kept to the end
    owners = (p_, z_, x_, lam_, held_, P_, x_before, P_before, law_s, v_, w_, status_, extra_, flags_, stopped_, exact_, keys, gens, states, acc,
              r_, e_, sgen, s_held, sfgen, ring, ogen, uo_v, uo_w, u_ring, r_ring, xl_, Pl_)
    p_, z_, x_, lam_, held_, P_ = borrowed(p_), borrowed(z_), borrowed(x_), borrowed(lam_), borrowed(held_), borrowed(P_)
    x_before, P_before, law_s, v_, w_ = borrowed(x_before), borrowed(P_before), borrowed(law_s), borrowed(v_), borrowed(w_)
    status_, extra_, flags_, stopped_, exact_ = borrowed(status_), borrowed(extra_), borrowed(flags_), borrowed(stopped_), borrowed(exact_)
    keys, gens, states, acc = borrowed(keys), borrowed(gens), borrowed(states), borrowed(acc)
    r_, e_, sgen, s_held, sfgen = borrowed(r_), borrowed(e_), borrowed(sgen), borrowed(s_held), borrowed(sfgen)
    ring, ogen, uo_v, uo_w = borrowed(ring), borrowed(ogen), borrowed(uo_v), borrowed(uo_w)
    u_ring, r_ring, xl_, Pl_ = borrowed(u_ring), borrowed(r_ring), borrowed(xl_), borrowed(Pl_)
    fv, fw = (uo_v, uo_w) if use_odometry else (v_, w_)  # what the filter predicts with: the odometry, or the command
    draws_kept = V[cycle.V_TAILS] or V[cycle.V_FAULTS]  # else the Gaussian stream's key is all a lane draws from
    for base in range(lo, hi, lanes):
        m = min(lanes, hi - base)
        for j in range(lanes):
            p, z, x, lam, g, held = cycle.world_start(W, V, words, run_ids[base + min(j, m - 1)], states, j)
            set3(p_, j, p)
            set3(z_, j, z)
            set3(x_, j, x)
            set3(lam_, j, lam)
            set3(held_, j, held)
            cycle.put_gens(gens, j, g)
            keys[0, j], keys[1, j] = g[0][0], g[0][1]
            P, repaired = P0, 0
            if filter_kind != NO_FILTER:  # the kernels take a healthy P: P0 is checked (and flagged) once (written out: a
                # comparison of this kernel's constant, which numba prunes, so a run without a filter compiles no repair)
                P, repaired = pose.checked_covariance(P0)
            set6(P_, j, P)
            status_[j], extra_[j] = USED, repaired
            if sensor_kind != THESIS_SENSOR:  # the filter starts at the start pose and corrects with the first sample
                cycle.first_sample(sensor_kind, Sn, words, run_ids[base + min(j, m - 1)], p, e_, r_, sgen, sfgen, s_held, j)
                set3(z_, j, cycle.sample_pose(sensor_kind, r_, j))
                if late:  # which reaches the filter d steps on: until then the prior
                    x, P, status = cycle.late_start(Sn.start, P, r_, xl_, Pl_, r_ring, j)
                else:
                    x, P, status = cycle.fuse_sample(filter_kind, sensor_kind, Sn.params, Sn.marks, L.filter, Sn.start, P, r_, j)
                set3(x_, j, x)
                set6(P_, j, P)
                status_[j] = status | repaired
            if use_odometry:
                g = run_state(words, run_ids[base + min(j, m - 1)], odometry.STREAM)
                ogen[j, 0], ogen[j, 1], ogen[j, 2], ogen[j, 3] = g
                for q in range(2 * lag + 2):
                    ring[q, j] = 0.0
            law_s[j] = v_[j] = w_[j] = 0.0
            stopped_[j] = False
            streaming.begin(acc, j)
        flags_[:] = 0
        for k in range(steps + 1):
            steady = k >= steps // 2
            ref_xy = (ref[k, 0], ref[k, 1])
            for j in range(lanes):
                streaming.add_pose(acc, j, get3(p_, j), get3(z_, j), get3(x_, j), ref_xy, status_[j], steady)
            if L.record:
                for j in range(m):
                    i = base + j
                    _put(pose_h, i, k, get3(p_, j))
                    _put(meas_h, i, k, get3(z_, j))
                    pose.store(est_h[i], cov_h[i], k, get3(x_, j), get6(P_, j))  # at k = 0 the P0 the filter starts from (repaired where it had to be)
                    status_h[i, k] = status_[j]
                    if sensor_kind != THESIS_SENSOR:
                        for q in range(size):
                            readings_h[i, k, q] = r_[q, j] if Sn.due[k] else math.nan
                    if faults_h.shape[0]:
                        faults_h[i, k] = flags_[j]
            if k == steps:
                break
            ref_k = (ref[k, 0], ref[k, 1], ref[k, 2])
            v_d_k, w_d_k, ramp_k = v_d[k], w_d[k], ramp[k]
            t_next = (k + 1) * dt
            command = (ref_k, v_d_k, w_d_k, ramp_k)
            if L.law_kind == BIOINSPIRED:  # the controller's half, a loop over lanes for each law
                _commands(BIOINSPIRED, lanes, L, command, x_, law_s, v_, w_, stopped_, acc)
            elif L.law_kind == BACKSTEPPING:
                _commands(BACKSTEPPING, lanes, L, command, x_, law_s, v_, w_, stopped_, acc)
            elif L.law_kind == SLIDING_MODE:
                _commands(SLIDING_MODE, lanes, L, command, x_, law_s, v_, w_, stopped_, acc)
            else:  # the last law kind (no other gets here: ``run_batch`` checks the kinds)
                _commands(FEEDBACK_LINEARIZATION, lanes, L, command, x_, law_s, v_, w_, stopped_, acc)
            for j in range(lanes):  # the world's half
                v, w = v_[j], w_[j]
                key = (keys[0, j], keys[1, j], keys[0, j], keys[1, j])
                g = cycle.take_gens(gens, j) if draws_kept else (key, key, key, (key, key, key))
                p, z, flags, lam, g, held = cycle.world_step(W, V, k, t_next, states, j, v, w, dt, get3(lam_, j), g, get3(held_, j))
                if draws_kept:
                    cycle.put_gens(gens, j, g)
                set3(p_, j, p)
                set3(z_, j, z)
                set3(lam_, j, lam)
                set3(held_, j, held)
                flags_[j] = flags
            if sensor_kind != THESIS_SENSOR:  # the sensor's sample of the new poses, where one is due
                for j in range(lanes):
                    if Sn.due[k + 1]:
                        g = (sgen[j, 0], sgen[j, 1], sgen[j, 2], sgen[j, 3])
                        fg = faults.take_fault_gens(sfgen, j)
                        g, fg, flags_[j] = sensors.sample(sensor_kind, Sn.params, Sn.marks, Sn.faults, get3(p_, j), t_next, Sn.coefficient[k + 1],
                                                          g, fg, e_, r_, s_held, j)
                        sgen[j, 0], sgen[j, 1], sgen[j, 2], sgen[j, 3] = g
                        if sensor_faults:
                            faults.put_fault_gens(sfgen, j, fg)
                        set3(z_, j, cycle.sample_pose(sensor_kind, r_, j))
                    else:
                        set3(z_, j, (math.nan, math.nan, math.nan))
            if physical:
                for j in range(m):
                    streaming.add_plant(acc, j, states)
                    if L.record:
                        for s in range(signals.SIZE - signals.FIRST):  # as pcg64.seed_state: no slice assignment
                            signals_h[base + j, k, s] = states[signals.FIRST + s, j]
            if L.record:
                for j in range(m):
                    v_h[base + j, k], w_h[base + j, k] = v_[j], w_[j]
                    if law_h.shape[0]:
                        law_h[base + j, k] = law_s[j]
            if use_odometry:
                _odometry_steps(lanes, Sn, k, v_, w_, states, ring, ogen, uo_v, uo_w)
            if sensor_kind != THESIS_SENSOR and late:
                _late_steps(filter_kind, sensor_kind, lanes, L, Sn, k, x_, P_, status_, extra_, fv, fw, r_, stopped_, xl_, Pl_, u_ring, r_ring)
            elif sensor_kind != THESIS_SENSOR:
                _sensor_steps(filter_kind, sensor_kind, lanes, L, Sn, k, x_, P_, status_, extra_, fv, fw, r_, stopped_, x_before, P_before, exact_)
            elif filter_kind == UKF:  # the filter's half, a loop over lanes for each filter
                _filter_steps(UKF, lanes, L, x_, P_, status_, extra_, fv, fw, z_, stopped_, x_before, P_before, exact_)
            elif filter_kind == EKF:
                _filter_steps(EKF, lanes, L, x_, P_, status_, extra_, fv, fw, z_, stopped_, x_before, P_before, exact_)
            else:  # the last filter kind (no other gets here: ``run_batch`` checks the kinds)
                _filter_steps(NO_FILTER, lanes, L, x_, P_, status_, extra_, fv, fw, z_, stopped_, x_before, P_before, exact_)
            extra_[:] = 0
        for j in range(m):
            streaming.end(acc, j, get3(p_, j), (ref[steps, 0], ref[steps, 1]), dt, out, base + j)
    keep_alive(owners)


_KERNELS = {}


def _kernel(V, filter_kind, sensor_kind=THESIS_SENSOR, use_odometry=False):
    """The compiled loop of one world variant, filter and sensor: ``_block`` with them as constants, compiled
    (or loaded from the cache) on first use, so a process compiles only the loops it runs and the filter's
    kernels it uses. It holds a loop over lanes for each law, chosen as a step starts (the laws are a few
    lines each; a kernel per law too would compile the whole loop four times over)."""
    key = (int(V[0]), bool(V[1]), bool(V[2]), bool(V[3]), bool(V[4]), int(filter_kind), int(sensor_kind), bool(use_odometry))
    if key not in _KERNELS:
        PLANT, TAILS, FAULTS, ARC, KICK, FILTER, SENSOR, ODOMETRY = key

        @jit_variant
        def runs(lanes, lo, hi, words, run_ids, L, W, Sn, ref, v_d, w_d, ramp, P0, hist, out):
            prefer_wide_vectors()
            _block((PLANT, TAILS, FAULTS, ARC, KICK), FILTER, SENSOR, ODOMETRY, lanes, lo, hi, words, run_ids, L, W, Sn, ref, v_d, w_d, ramp, P0,
                   hist, out)

        _KERNELS[key] = made_by(runs, _kernel, key[:5], *key[5:])
    return _KERNELS[key]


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
    piece = LANES * max(1, min(16, -(-n // (8 * count * LANES))))  # whole blocks of lanes but the last
    pool = ThreadPoolExecutor(count)
    futures = []
    try:
        futures = [pool.submit(work, lo, min(lo + piece, n)) for lo in range(0, n, piece)]
        for f in futures:
            f.result()
    except BaseException:  # Ctrl-C included: drop the pieces not started, and wait for those running (a piece is
        pool.shutdown(wait=False, cancel_futures=True)  # milliseconds), so that no thread is inside a kernel, writing
        wait(futures, timeout=PIECE_WAIT)  # into this call's arrays, when the interpreter exits
        raise
    pool.shutdown()


PIECE_WAIT = 30.0
"""The longest an interrupted ``_in_threads`` waits for the pieces already running to end (a piece is thousands
of robot-steps: milliseconds)."""


def _histories(n, steps, record, law_state, faults, physical, readings=0):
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
        np.empty(size + (readings,) if readings else (0, 0, 0)),
    )


LAW_SLOTS, PLANT_SLOTS = 8, 24
"""The most parameters a built-in law and a built-in plant have."""


def _slots(params, size):
    """A parameter vector as the loop takes it: a tuple (values, not memory a store in the loop might
    alias, so LLVM keeps them in registers), padded with zeros to ``size`` so that every kind's branch
    of a dispatch compiles against it."""
    params = [float(p) for p in np.ravel(params)]
    if len(params) > size:
        raise ValueError(f"{len(params)} parameters where the compiled loop takes at most {size}")
    return tuple(params + [0.0] * (size - len(params)))


def run_batch(sc, controller, filt, run_ids, seed, ref, record, plant=None):
    """Run the compiled loop; returns (histories or None, per-run metrics (len(streaming.NAMES), runs)).

    The histories are (pose, measurement, estimate, covariance, v, w, the law's state, status, injected
    faults, the plant's signals (runs, steps, ``plants.signals.SIGNALS``), a sensor's own readings (runs,
    steps + 1, parts * m)) as ``SimResult`` holds them (the law's state is its v_s; the faults None when
    none are on; the signals empty for a plant without; the readings empty for the thesis's sensor).
    A component whose kind the compiled loop does not know is a ValueError (``kinds.check_kinds``).
    """
    n, steps, dt = run_ids.size, sc.steps, sc.dt
    time = np.arange(steps + 1) * dt
    law, est = controller.spec, filt.spec
    L = Loop(law.kind, _slots(law.params, LAW_SLOTS), est.kind, _slots(est.params, pose.PARAMS_SIZE), _slots(sc.limits.bounds, 4),
             float(dt), bool(record))
    W = cycle.world(sc, plant)
    W = cycle.World(W.plant_kind, _slots(W.plant, PLANT_SLOTS), _slots(W.noise, cycle.NOISE_SIZE), W.faults, W.state_size, W.measurements)
    Sn, sensor_kind = sensor_loop(sc)
    kinds.check_kinds(law=law.kind, filter=est.kind, plant=W.plant_kind, sensor=sensor_kind)  # once: the loop's dispatches take them as they are
    parts = int(Sn.params[sensors.M] * Sn.params[sensors.PARTS]) if sensor_kind != THESIS_SENSOR else 0
    hist = _histories(n, steps, record, "v_s" in controller.state_names, sc.faults.active, W.state_size > signals.FIRST, parts)
    out = streaming.new_table(n)
    args = (
        seed_words(seed),
        np.ascontiguousarray(run_ids, dtype=np.int64),
        L,
        W,
        Sn,
        np.ascontiguousarray(ref.pose),
        np.ascontiguousarray(ref.v_d, dtype=float),
        np.ascontiguousarray(ref.w_d, dtype=float),
        _soft_start_series(time, float(controller.soft_start_tau)),
        pose.sym6(sc.initial_covariance),
        hist,
        out,
    )
    runs = _kernel(cycle.variant(W), est.kind, sensor_kind, sc.filter.input == "odometry")
    runs(LANES, 0, 0, *args)  # compiled or loaded here, in the calling thread, where a Ctrl-C stops it (in the threads it waits for it)
    _in_threads(n, lambda lo, hi: runs(LANES, lo, hi, *args))
    return (hist if record else None), out


def sensor_loop(sc):
    """(``SensorLoop``, its kind) of the scenario's sensor; THESIS_SENSOR (and a record of the same types,
    unread) for the thesis's."""
    s = sc.sensor
    od = _slots(sc.odometry.params(sc.dt, sc.robot.wheel_radius, sc.robot.track_width), odometry.SIZE)
    if s.is_thesis:
        empty = np.zeros(1)
        return (SensorLoop(_slots((), sensors.SIZE), np.zeros((0, 2)), np.zeros(1, dtype=np.bool_), empty, (0.0, 0.0, 0.0), od, empty, 0),
                THESIS_SENSOR)
    due, coefficient = schedule(s, sc.steps, sc.dt)
    params = sensors.params(s, s.R_matrix(sc.noise.R), sc.disturbance.measurement_dof)
    return SensorLoop(_slots(params, sensors.SIZE), sensors.marks(s), due, coefficient, sc.start_estimate, od, sc.faults.params(sc.dt),
                      s.delay_steps(sc.dt)), s.kind.KIND
