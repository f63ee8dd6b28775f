"""The environment's robots compiled: N robots, each one run of the compiled cycle, stepped in one call.

A robot is one run of ``sim.batch``'s loop cut at its steps: ``start`` is the loop's start (the
world's, ``cycle.world_start``, the filter's P0 and, for a sensor of its own, its first sample fused,
``cycle.first_sample``); ``step`` is one pass of command -> world_step -> estimate with the agent's action
on the command, the estimate predicted with the command or the wheel odometry and corrected with the
world's pose reading or, where one is due, a sensor's own sample. ``restart`` starts the robots whose
episode ended, in robot order, then ``advance`` steps the others, in ranges that threads may share. The
cycle's halves are called as the loop calls them, so an episode whose actions change nothing (a zero
residual) is that run of ``simulate``.

Each robot's state lives in the arrays of ``Robots`` (row j: robot j), which the kernels update in
place; what does not change over an episode is in ``Task`` (the agent's side) and in ``batch.Loop``
and ``cycle.World`` (the scenario's components, as ``sim.batch`` takes them).
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from .._jit import jit_inline
from ..control.base import condition_error, soft_start
from ..control.limits import limit_command
from ..estimation import _pose_kernels as pose
from ..estimation.health import MISSING, USED
from ..noise.pcg64 import run_state
from ..robot import body_error
from ..sensors import compiled as sensors
from ..sensors import faults, odometry
from ..sim import cycle, kinds

OBSERVATIONS = ("e_X", "e_Y", "e_theta", "v_d", "w_d", "v", "w")
"""The observation's components: the estimate's body-frame error (2.55), the reference's feed-forward
(2.57-2.58) and the previous command sent."""


class Robots(NamedTuple):
    """The state of N robots, row j for robot j (arrays updated in place by the kernels)."""

    words: np.ndarray  # uint64 (N, w): each robot's seed words (``noise.pcg64.seed_words``), zero-padded
    word_count: np.ndarray  # int64 (N,): how many of its words are its seed's
    counter: np.ndarray  # int64 (N,): which entry of ``next_run`` gives the robot its next run id
    next_run: np.ndarray  # int64 (C,): the run id the next episode started from each counter takes
    run: np.ndarray  # int64 (N,): the run id of the robot's episode
    k: np.ndarray  # int64 (N,): the step the robot is at (0 .. steps)
    plant: np.ndarray  # float64 (state size, N): the plant's state
    gens: np.ndarray  # uint64 (N, 6, 4): the run's generators (``cycle.put_gens``)
    held: np.ndarray  # float64 (N, 3): the reading a stuck sensor repeats
    lam: np.ndarray  # float64 (N, 3): the process noise of the next step (3.13)
    pose: np.ndarray  # float64 (N, 3): the true pose
    x: np.ndarray  # float64 (N, 3): the filter's estimate
    P: np.ndarray  # float64 (N, 6): its covariance, upper triangle
    law_state: np.ndarray  # float64 (N,): the law's state (v_s of the bioinspired law)
    u: np.ndarray  # float64 (N, 2): the last command sent (v, w); (0, 0) at rest before the first
    status: np.ndarray  # int8 (N,): the ``StepStatus`` of the last step
    repaired: np.ndarray  # int8 (N,): REPAIRED when P0 was repaired: or-ed into the first step's status
    done: np.ndarray  # bool (N,): the episode ended; the next step starts the next one
    fresh: np.ndarray  # bool (N,): the robot started its episode in this step (``restart``)
    # a sensor of its own (``biotrack.sensors``; one row unread for the thesis's) and the wheel odometry
    readings: np.ndarray  # float64 (parts * m, N): the sensor's last sample (``sensors.compiled.sample``)
    errors: np.ndarray  # float64 (parts * m, N): its Gauss-Markov errors
    sensor_gens: np.ndarray  # uint64 (N, 4): its noise's stream
    fault_gens: np.ndarray  # uint64 (N, 3, 4): its faults' streams
    sensor_held: np.ndarray  # float64 (parts * m, N): the sample a stuck sensor repeats
    ring: np.ndarray  # float64 (2 lag + 2, N): the odometry's lag line (``sensors.odometry.measure``)
    odometry_gens: np.ndarray  # uint64 (N, 4): the odometry's noise's stream
    # a sensor whose readings reach the filter d steps late (``cycle.fuse_late``; d = 0: one column, unread)
    lagged_x: np.ndarray  # float64 (3, N): the lagged belief's estimate
    lagged_P: np.ndarray  # float64 (6, N): and its covariance, upper triangle
    input_ring: np.ndarray  # float64 (2 (d + 1), N): the filter's inputs of the last d + 1 steps
    reading_ring: np.ndarray  # float64 ((d + 1) parts * m, N): the samples of the last d + 1 steps


def robots(n, words, state_size, counters, readings=1, lag=0, delay=0):
    """``Robots`` for n robots, a sensor's sample of ``readings`` numbers ``delay`` steps late and an
    odometry ``lag`` steps late; ``words`` (n, w) and their counts set later by ``seed``."""
    late = n if delay else 1
    return Robots(
        np.zeros((n, words), dtype=np.uint64), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64),
        np.zeros(counters, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64),
        np.zeros((state_size, n)), np.zeros((n, 6, 4), dtype=np.uint64), np.zeros((n, 3)), np.zeros((n, 3)),
        np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 6)), np.zeros(n), np.zeros((n, 2)),
        np.zeros(n, dtype=np.int8), np.zeros(n, dtype=np.int8), np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_),
        np.zeros((readings, n)), np.zeros((readings, n)), np.zeros((n, 4), dtype=np.uint64), np.zeros((n, 3, 4), dtype=np.uint64),
        np.zeros((readings, n)), np.zeros((2 * lag + 2, n)), np.zeros((n, 4), dtype=np.uint64),
        np.zeros((3, late)), np.zeros((6, late)), np.zeros((2 * (delay + 1), late)), np.zeros(((delay + 1) * readings, late)),
    )


class Sensing(NamedTuple):
    """What reads the robots and what their filter predicts with: the sensor's kind (``sim.kinds.THESIS_SENSOR``:
    the world's pose reading, every step) and, for another, its ``sim.batch.SensorLoop``; whether the
    filter predicts with the wheel odometry (its parameters in the loop's ``odometry``) instead of the command."""

    kind: int
    loop: tuple  # ``sim.batch.SensorLoop``
    odometry: bool


class Task(NamedTuple):
    """The agent's side: what an action means, the observation's bounds, the reward's weights."""

    residual: bool  # the action is added to the law's command (else it is the command)
    scale: np.ndarray  # (2,): an action in [-1, 1]^2 times this is (v, w) or (dv, dw)
    high: np.ndarray  # (7,): the observation is held to [-high, high] (``OBSERVATIONS``)
    weights: np.ndarray  # (3,): of the squared position error, the squared heading error, the squared command change
    max_error: float  # m: the episode terminates when the true position error exceeds it
    tau: float  # the law's soft start (3.11)


@jit_inline
def _held(a, bound):
    """a held to [-bound, bound]; 0 for a NaN (an observation is always in its box)."""
    if a != a:
        return 0.0
    return min(max(a, -bound), bound)


@jit_inline
def _observe(R, j, T, ref, v_d, w_d, obs):
    """Robot j's observation into row j of obs (float32): the body-frame error (2.55) of the estimate
    against the reference at its step, conditioned as the laws take it, the feed-forward, the command."""
    k = R.k[j]
    e_X, e_Y, e_theta = body_error(ref[k, 0], ref[k, 1], ref[k, 2], R.x[j, 0], R.x[j, 1], R.x[j, 2])
    e_X, e_Y, e_theta = condition_error(e_X, e_Y, e_theta)
    values = (e_X, e_Y, e_theta, v_d[k], w_d[k], R.u[j, 0], R.u[j, 1])
    for i in range(7):
        obs[j, i] = _held(values[i], T.high[i])


@jit_inline
def _store(R, j, p, x, P, lam, gens, held):
    """Robot j's row of the world and the filter after a start or a step: pose, estimate, covariance, the
    next process noise, the generators and the held reading."""
    R.pose[j, 0], R.pose[j, 1], R.pose[j, 2] = p
    R.x[j, 0], R.x[j, 1], R.x[j, 2] = x
    R.P[j, 0], R.P[j, 1], R.P[j, 2], R.P[j, 3], R.P[j, 4], R.P[j, 5] = P
    R.lam[j, 0], R.lam[j, 1], R.lam[j, 2] = lam
    R.held[j, 0], R.held[j, 1], R.held[j, 2] = held
    cycle.put_gens(R.gens, j, gens)


@jit_inline
def _begin(R, j, L, W, S, P0):
    """Start robot j's next episode: the next run id of its counter, that run's start as ``sim.batch``'s."""
    c = R.counter[j]
    run = R.next_run[c]
    R.next_run[c] = run + 1
    R.run[j], R.k[j] = run, 0
    words = R.words[j, : R.word_count[j]]
    p, _, x, lam, gens, held = cycle.world_start(W, cycle.variant(W), words, run, R.plant, j)
    P, repaired = P0, 0
    if L.filter_kind != pose.NO_FILTER:  # as sim.batch: the kernels take a healthy P
        P, repaired = pose.checked_covariance(P0)
    status = USED
    if S.kind != kinds.THESIS_SENSOR:  # the filter starts at the start pose and corrects with the first sample
        cycle.first_sample(S.kind, S.loop, words, run, p, R.errors, R.readings, R.sensor_gens, R.fault_gens, R.sensor_held, j)
        if S.loop.delay > 0:  # which reaches the filter d steps on: until then the prior
            x, P, status = cycle.late_start(S.loop.start, P, R.readings, R.lagged_x, R.lagged_P, R.reading_ring, j)
        else:
            x, P, status = cycle.fuse_sample(L.filter_kind, S.kind, S.loop.params, S.loop.marks, L.filter, S.loop.start, P, R.readings, j)
        status |= repaired
    if S.odometry:
        g = run_state(words, run, odometry.STREAM)
        R.odometry_gens[j, 0], R.odometry_gens[j, 1], R.odometry_gens[j, 2], R.odometry_gens[j, 3] = g
        for q in range(R.ring.shape[0]):
            R.ring[q, j] = 0.0
    _store(R, j, p, x, P, lam, gens, held)
    R.law_state[j], R.u[j, 0], R.u[j, 1] = 0.0, 0.0, 0.0
    R.status[j], R.repaired[j], R.done[j] = status, repaired, False


@numba.njit(cache=True, error_model="numpy", nogil=True)
def start(R, L, W, S, T, ref, v_d, w_d, P0, which, obs):
    """Start the next episode of each robot j with which[j], writing its observation into obs."""
    for j in range(which.size):
        if which[j]:
            _begin(R, j, L, W, S, P0)
            _observe(R, j, T, ref, v_d, w_d, obs)


@jit_inline
def _estimate(R, j, L, S, k, x, P, v, w, z):
    """Robot j's filter step k after the plant moved with (v, w) (the world's reading z, the thesis's
    sensor's): predict with the command or the wheel odometry, correct with z or, for a sensor of its own,
    with its sample of step k + 1 where one is due (late: ``cycle.fuse_late``); (x, P, status)."""
    dt = L.dt
    if S.odometry:
        g = (R.odometry_gens[j, 0], R.odometry_gens[j, 1], R.odometry_gens[j, 2], R.odometry_gens[j, 3])
        v, w, g = cycle.odometry_input(S.loop.odometry, k, v, w, R.plant, j, R.ring, g)
        R.odometry_gens[j, 0], R.odometry_gens[j, 1], R.odometry_gens[j, 2], R.odometry_gens[j, 3] = g
    if S.kind == kinds.THESIS_SENSOR:
        return cycle.estimate(L.filter_kind, L.filter, x, P, v, w, dt, z)
    Sn = S.loop
    if Sn.due[k + 1]:
        p = (R.pose[j, 0], R.pose[j, 1], R.pose[j, 2])
        g = (R.sensor_gens[j, 0], R.sensor_gens[j, 1], R.sensor_gens[j, 2], R.sensor_gens[j, 3])
        g, fg, _ = sensors.sample(S.kind, Sn.params, Sn.marks, Sn.faults, p, (k + 1) * dt, Sn.coefficient[k + 1], g,
                                  faults.take_fault_gens(R.fault_gens, j), R.errors, R.readings, R.sensor_held, j)
        R.sensor_gens[j, 0], R.sensor_gens[j, 1], R.sensor_gens[j, 2], R.sensor_gens[j, 3] = g
        faults.put_fault_gens(R.fault_gens, j, fg)
    if Sn.delay > 0:
        return cycle.fuse_late(L.filter_kind, S.kind, Sn, L.filter, dt, k, v, w, x, P, R.readings, R.lagged_x, R.lagged_P, R.input_ring,
                               R.reading_ring, j)
    x, P, status = pose.predict(L.filter_kind, L.filter, x, P, v, w, dt)
    if not Sn.due[k + 1]:
        return x, P, status | MISSING
    x, P, fused = cycle.fuse_sample(L.filter_kind, S.kind, Sn.params, Sn.marks, L.filter, x, P, R.readings, j)
    return x, P, status | fused


@jit_inline
def _advance(R, j, L, W, S, T, ref, v_d, w_d, a0, a1):
    """Robot j's step k with the action (a0, a1) in [-1, 1]^2: the command (the law's plus the scaled
    action, or the scaled action), held to the scenario's limits; the world; the filter. Returns the
    reward and whether the episode terminated."""
    dt = L.dt
    k = R.k[j]
    x = (R.x[j, 0], R.x[j, 1], R.x[j, 2])
    u_prev = (R.u[j, 0], R.u[j, 1])
    law_state = R.law_state[j]
    a0, a1 = min(max(a0, -1.0), 1.0) * T.scale[0], min(max(a1, -1.0), 1.0) * T.scale[1]
    if T.residual:
        v, w, law_new = cycle.command(L.law_kind, L.law, (ref[k, 0], ref[k, 1], ref[k, 2]), x, v_d[k], w_d[k],
                                      soft_start(k * dt, T.tau), law_state, u_prev, L.bounds, dt, dt)
        v, w = v + a0, w + a1
    else:
        v, w, law_new = a0, a1, law_state
    stopped = not cycle.executable(v, w, law_new)  # as sim.batch: never executed, the robot stops (and the episode ends)
    if stopped:
        v = w = 0.0
    else:  # the limits again: the residual may leave them (a no-op on a command inside them)
        v = limit_command(v, u_prev[0], L.bounds[0], L.bounds[2], dt)
        w = limit_command(w, u_prev[1], L.bounds[1], L.bounds[3], dt)
        law_state = law_new
    lam = (R.lam[j, 0], R.lam[j, 1], R.lam[j, 2])
    held = (R.held[j, 0], R.held[j, 1], R.held[j, 2])
    p, z, _, lam, gens, held = cycle.world_step(W, cycle.variant(W), k, (k + 1) * dt, R.plant, j, v, w, dt, lam, cycle.take_gens(R.gens, j), held)
    R.pose[j, 0], R.pose[j, 1], R.pose[j, 2] = p
    P = (R.P[j, 0], R.P[j, 1], R.P[j, 2], R.P[j, 3], R.P[j, 4], R.P[j, 5])
    x, P, status = _estimate(R, j, L, S, k, x, P, v, w, z)
    R.status[j] = cycle.with_stop(status | R.repaired[j], stopped)
    R.repaired[j] = 0
    _store(R, j, p, x, P, lam, gens, held)
    R.law_state[j], R.u[j, 0], R.u[j, 1] = law_state, v, w
    k += 1
    R.k[j] = k
    # the reward: the true pose against the reference at the new step (2.55), the position term held at the bound
    e_X, e_Y, e_theta = body_error(ref[k, 0], ref[k, 1], ref[k, 2], p[0], p[1], p[2])
    d2 = e_X * e_X + e_Y * e_Y
    out = not d2 <= T.max_error * T.max_error  # NaN included
    if out:
        d2 = T.max_error * T.max_error
    if e_theta != e_theta:
        e_theta = math.pi
    dv, dw = v - u_prev[0], w - u_prev[1]
    reward = -(T.weights[0] * d2 + T.weights[1] * e_theta * e_theta + T.weights[2] * (dv * dv + dw * dw))
    return reward, stopped or out


@numba.njit(cache=True, error_model="numpy", nogil=True)
def restart(R, L, W, S, T, ref, v_d, w_d, P0, actions, obs, reward, terminated, truncated):
    """A step's first part, for every robot in turn: a robot whose episode ended at the previous step
    starts its next one (gymnasium's next-step autoreset: reward 0, neither terminated nor truncated;
    its action is not read), taking its run id in robot order. Marks those robots ``fresh``.

    Returns -1, or the first other robot whose action is not finite (then nothing has moved).
    """
    n = R.k.size
    for j in range(n):
        if not (R.done[j] or (math.isfinite(actions[j, 0]) and math.isfinite(actions[j, 1]))):
            return j
    for j in range(n):
        R.fresh[j] = R.done[j]
        if R.done[j]:
            _begin(R, j, L, W, S, P0)
            reward[j], terminated[j], truncated[j] = 0.0, False, False
            _observe(R, j, T, ref, v_d, w_d, obs)
    return -1


@numba.njit(cache=True, error_model="numpy", nogil=True)
def advance(lo, hi, R, L, W, S, T, ref, v_d, w_d, actions, obs, reward, terminated, truncated):
    """A step's second part, for robots lo..hi-1 not ``fresh``: the step of the loop with their actions.

    Each robot reads and writes its own rows only, so ranges may run on threads at once.
    """
    steps = v_d.size - 1
    for j in range(lo, hi):
        if not R.fresh[j]:
            r, ended = _advance(R, j, L, W, S, T, ref, v_d, w_d, actions[j, 0], actions[j, 1])
            reward[j], terminated[j], truncated[j] = r, ended, (not ended) and R.k[j] == steps
            R.done[j] = terminated[j] or truncated[j]
            _observe(R, j, T, ref, v_d, w_d, obs)


@numba.njit(cache=True, error_model="numpy", nogil=True)
def step(R, L, W, S, T, ref, v_d, w_d, P0, actions, obs, reward, terminated, truncated):
    """``restart`` then ``advance`` of every robot, in one call (on one thread); returns as ``restart``."""
    bad = restart(R, L, W, S, T, ref, v_d, w_d, P0, actions, obs, reward, terminated, truncated)
    if bad < 0:
        advance(0, R.k.size, R, L, W, S, T, ref, v_d, w_d, actions, obs, reward, terminated, truncated)
    return bad
