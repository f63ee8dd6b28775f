"""One step of the closed loop of Fig. 3.1 for one robot, written once.

The step is: law -> command limits -> plant -> sensor (noise, faults) -> filter predict and update.
It is written here in three compiled halves, each the one copy of what it does:

- ``command``: the body-frame error (2.55) of the estimate against the reference, conditioned as every
  law takes it (``condition_error``), the soft start (3.11) on the feed-forward, the law (by its kind,
  ``control.compiled.law``) and the limits (``limit_command``);
- ``world_start`` / ``world_step``: the true robot (the plant, by its kind, ``plants.compiled``) with
  its process noise lambda (3.13), and the sensor z = p + mu (3.14) with the sensor faults
  (``sensors.faults.inject``); the run's Gaussian draws come from its counter-based stream
  (``noise.philox``), its other draws from its own numpy-equal streams (``noise.pcg64``); ``variant``
  says which of the world's branches a step takes (a compiled loop gives it as constants);
- ``estimate``: the filter's predict with the command sent and its update with the measurement.

The batch loop (``sim.batch``) runs command -> world_step -> estimate for each step of a block of runs,
in SIMD lanes (with ``estimate``'s branch-free form, ``_pose_kernels.fast_step``); the
online tracker (``online``) runs estimate -> command for each measurement it is given. Components of
the user's own run through the same order at the object level (``command_objects``,
``estimate_objects``), called by ``simulate``'s loop over steps and by ``Tracker``'s object path; the
plant and the sensor are then stepped by ``world_steps`` over the runs. ``compiled_path`` is the one
predicate that says which path runs.

Arguments follow one order everywhere: time, state, input, step (``docs/architecture.md``).
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from .. import vmath
from .._jit import jit, jit_inline, jit_piece
from ..control.base import condition_error
from ..control.compiled import law
from ..control.limits import MAX_SPEED, MAX_TURN_RATE, limit_command
from ..estimation import _pose_kernels as pose
from ..estimation.health import MISSING, STOPPED
from ..estimation.models import sensor_models
from ..estimation.state import estimate_objects  # noqa: F401 (the filter's half at the object level, beside command_objects)
from ..geometry import wrap_scalar
from ..noise.pcg64 import chisquare, run_state, standard_normal
from ..noise.philox import normal_row, run_key
from ..noise.streams import covariance_sqrt
from ..plants import compiled as plants
from ..plants import kinematic, signals
from ..robot import body_error
from ..sensors import compiled as sensors
from ..sensors import odometry
from ..sensors.base import STREAM as SENSOR_STREAM
from ..sensors.faults import ACTIVE, STUCK_SOURCE, FaultsConfig, fault_streams, inject, put_fault_gens
from ..specs import spec_of

# ---- the world: slots of the noise's parameter vector --------------------------------------------
L_Q, L_R, PROCESS_DOF, MEASUREMENT_DOF, START, START_STD, ESTIMATE_OFFSET = 0, 9, 18, 19, 20, 23, 26
"""Square roots of Q and R (row-major 3x3 each, ``noise.covariance_sqrt``), the degrees of freedom of
heavy-tailed process and measurement noise (0: Gaussian), the start pose, its per-run spread (std) and
the offset of the filter's first estimate."""
NOISE_SIZE = 29
START_STREAM, PROCESS_TAIL_STREAM, MEASUREMENT_TAIL_STREAM = 1, 2, 3
"""A run's streams beside its Gaussian noise (stream 0) and its faults (``sensors.faults.FAULT_STREAM``)."""


class World(NamedTuple):
    """The plant and the sensor as the compiled cycle takes them."""

    plant_kind: int
    plant: np.ndarray  # the plant's parameters (its module's slots)
    noise: np.ndarray  # the slots above
    faults: np.ndarray  # ``sensors.faults`` slots
    state_size: int  # floats of plant state per run
    measurements: int  # z_0 .. z_steps: the count of each kind of fault draw a run makes


V_PLANT, V_TAILS, V_FAULTS, V_ARC, V_KICK = 0, 1, 2, 3, 4
"""Slots of a world's variant (``variant``): the plant's kind, whether heavy tails and sensor faults are on,
and the plant's ``kinematic.motion``: whether it integrates the exact arc and takes a kick."""


@jit_inline
def variant(W):
    """What the world's step does, as a tuple (plant kind, tails on, faults on, exact arc, kick) the kernels
    branch on; a compiled loop may give it as constants instead, so that a step compiles with its own
    branches alone."""
    exact_arc, kick = kinematic.motion(W.plant) if W.plant_kind >= 0 else (False, False)  # else: no plant's parameters
    return (W.plant_kind, W.noise[PROCESS_DOF] > 0.0 or W.noise[MEASUREMENT_DOF] > 0.0, W.faults[ACTIVE] != 0.0, exact_arc, kick)


def world(sc, plant=None):
    """The ``World`` of a scenario with its plant, or with ``plant`` given (of the user's own: the
    world then holds its noise and sensor only, and the plant steps through its object). Its faults are
    the thesis's sensor's; a sensor of its own takes them at its own readings (``sensors.compiled.sample``)."""
    plant = sc.plant if plant is None else plant
    s = spec_of(plant)
    kind, params, size = (s.kind, s.params, int(plant.state_size)) if s is not None else (-1, np.zeros(0), 0)
    noise = np.concatenate([covariance_sqrt(sc.noise.Q_matrix).ravel(), covariance_sqrt(sc.noise.R_matrix).ravel(),
                            sc.disturbance.noise_params[:2], sc.start, sc.disturbance.noise_params[2:]])
    faults = sc.faults if sc.sensor.is_thesis else FaultsConfig()
    return World(kind, params, noise, faults.params(sc.dt), size, sc.steps + 1)


@jit_inline
def _scaled(n, slot, d0, d1, d2):
    """L d for the row-major 3x3 L at n[slot:] (``vmath.dot3``)."""
    return (
        vmath.dot3(d0, d1, d2, n[slot], n[slot + 1], n[slot + 2]),
        vmath.dot3(d0, d1, d2, n[slot + 3], n[slot + 4], n[slot + 5]),
        vmath.dot3(d0, d1, d2, n[slot + 6], n[slot + 7], n[slot + 8]),
    )


@jit_inline
def _tail_scale(g, dof):
    """sqrt((nu - 2) / chi2_nu): a unit Gaussian vector times it is a unit-covariance Student-t vector."""
    c, g = chisquare(g, dof)
    return math.sqrt((dof - 2.0) / c), g


@jit_piece
def _draw(n, V, gens, row):
    """Row ``row`` of the run's draws (``noise.philox``): process noise lambda (3), then measurement noise
    mu (3), scaled by the square roots of Q and R, each heavy-tailed when its degrees of freedom are given."""
    key, g_process, g_measurement, faults = gens
    d0, d1, d2, e0, e1, e2 = normal_row((key[0], key[1]), row)
    if V[V_TAILS] and n[PROCESS_DOF] > 0.0:
        s, g_process = _tail_scale(g_process, n[PROCESS_DOF])
        d0, d1, d2 = d0 * s, d1 * s, d2 * s
    if V[V_TAILS] and n[MEASUREMENT_DOF] > 0.0:
        s, g_measurement = _tail_scale(g_measurement, n[MEASUREMENT_DOF])
        e0, e1, e2 = e0 * s, e1 * s, e2 * s
    return _scaled(n, L_Q, d0, d1, d2), _scaled(n, L_R, e0, e1, e2), (key, g_process, g_measurement, faults)


@jit_inline
def _add_noise(p, noise):
    return p[0] + noise[0], p[1] + noise[1], wrap_scalar(p[2] + noise[2])


@jit_inline
def start_pose(W, words, run):
    """Run ``run``'s start pose: the scenario's, spread by ``start_std`` from the run's own stream."""
    n = W.noise
    x, y, theta = n[START], n[START + 1], n[START + 2]
    if n[START_STD] > 0.0 or n[START_STD + 1] > 0.0 or n[START_STD + 2] > 0.0:
        g = run_state(words, run, START_STREAM)
        s0, g = standard_normal(g)
        s1, g = standard_normal(g)
        s2, g = standard_normal(g)
        x, y, theta = x + n[START_STD] * s0, y + n[START_STD + 1] * s1, wrap_scalar(theta + n[START_STD + 2] * s2)
    return x, y, theta


@jit_piece
def first_reading(W, V, words, run, p):
    """The sensor's first reading z_0 of the pose p (no fault touches it: it starts the filter) and the
    filter's first estimate (z_0, off by ``estimate_offset``).

    Returns (z0, x0, lam, gens, held): ``lam`` the process noise of step 0, ``gens`` the run's
    generators, ``held`` the reading a stuck sensor would repeat (z0 until a later one is due).
    """
    n = W.noise
    k0, k1 = run_key(words, run)
    g = (k0, k1, k0, k1)  # the Gaussian stream's key (a generator's four words, as the tails' streams)
    g_process = g_measurement = g
    if V[V_TAILS] and n[PROCESS_DOF] > 0.0:
        g_process = run_state(words, run, PROCESS_TAIL_STREAM)
    if V[V_TAILS] and n[MEASUREMENT_DOF] > 0.0:
        g_measurement = run_state(words, run, MEASUREMENT_TAIL_STREAM)
    faults = (g, g, g)
    if V[V_FAULTS]:
        faults = fault_streams(words, run, W.measurements)
    lam, mu, gens = _draw(n, V, (g, g_process, g_measurement, faults), 0)
    z = _add_noise(p, mu)
    if V[V_FAULTS]:  # the faults' draws of measurement 0, which they leave alone
        _, _, faults = inject(W.faults, -math.inf, z, mu, gens[3], z)
        gens = (gens[0], gens[1], gens[2], faults)
    x0 = z
    if n[ESTIMATE_OFFSET] != 0.0 or n[ESTIMATE_OFFSET + 1] != 0.0 or n[ESTIMATE_OFFSET + 2] != 0.0:
        x0 = (z[0] + n[ESTIMATE_OFFSET], z[1] + n[ESTIMATE_OFFSET + 1], wrap_scalar(z[2] + n[ESTIMATE_OFFSET + 2]))
    return z, x0, lam, gens, z


@jit_piece
def world_start(W, V, words, run, states, j):
    """Run ``run``'s start: the plant's state at the start pose (written into column j of ``states``) and its
    first reading; returns (pose, z0, x0, lam, gens, held) (``first_reading``)."""
    p = plants.start(V[V_PLANT], W.plant, states, j, start_pose(W, words, run))
    z, x0, lam, gens, held = first_reading(W, V, words, run, p)
    return p, z, x0, lam, gens, held


@jit_piece
def sense(W, V, k, t_next, p, gens, held):
    """The sensor's reading of pose p at step k + 1 (time t_next) with the run's next draws and the
    faults. Returns (z, fault flags, the next process noise lam, gens, held)."""
    lam, mu, gens = _draw(W.noise, V, gens, k + 1)
    flags = 0
    if not V[V_FAULTS]:
        z = _add_noise(p, mu)
    else:
        z, flags, faults = inject(W.faults, t_next, p, mu, gens[3], held)
        gens = (gens[0], gens[1], gens[2], faults)
        if k + 1 == W.faults[STUCK_SOURCE]:
            held = z
    return z, flags, lam, gens, held


@jit_piece
def world_step(W, V, k, t_next, states, j, v, w, dt, lam, gens, held):
    """Step k of the world: the plant moves under (v, w) and takes the process noise lam; the sensor
    reads the new pose (``sense``). Returns (pose, z, fault flags, the next lam, gens, held)."""
    p = _add_noise(plants.step(V[V_PLANT], (V[V_ARC], V[V_KICK]), W.plant, states, j, k, v, w, dt), lam)
    states[0, j], states[1, j], states[2, j] = p  # the process noise moves the plant's pose (3.13)
    z, flags, lam, gens, held = sense(W, V, k, t_next, p, gens, held)
    return p, z, flags, lam, gens, held


# ---- the controller's half --------------------------------------------------------------------


@jit_inline
def command(law_kind, law_params, ref, x, v_d, w_d, ramp, law_state, u_prev, bounds, dt, elapsed):
    """The command (v, w) and the law's new state from the estimate x against the reference pose ref.

    The body-frame error (2.55), conditioned (``condition_error``), into the law with the feed-forward
    scaled by the soft start's ``ramp`` (3.11); then held to ``bounds`` (v_max, w_max, dv_max, dw_max)
    against the previous command ``u_prev`` over the ``elapsed`` time. ``dt`` is the law's own step.
    """
    e_X, e_Y, e_theta = body_error(ref[0], ref[1], ref[2], x[0], x[1], x[2])
    e_X, e_Y, e_theta = condition_error(e_X, e_Y, e_theta)
    v, w, law_state = law(law_kind, law_params, e_X, e_Y, e_theta, v_d * ramp, w_d * ramp, law_state, dt)
    finite = (abs(v) < math.inf) & (abs(w) < math.inf)  # else left as it is: the caller stops the robot
    v_limited = limit_command(v, u_prev[0], bounds[0], bounds[2], elapsed)
    w_limited = limit_command(w, u_prev[1], bounds[1], bounds[3], elapsed)
    return vmath.select(finite, v_limited, v), vmath.select(finite, w_limited, w), law_state


@jit_inline
def executable(v, w, law_state):
    """The stop rule of every driver, written once: a command is executed only when it is finite and within
    ``control.limits.MAX_SPEED`` and ``MAX_TURN_RATE`` and the law's state it leaves is finite; any other
    stops the robot, (0, 0). Branch-free (the batch loop's lanes vectorise it), elementwise on arrays
    (``executable_runs``)."""
    return (np.abs(v) <= MAX_SPEED) & (np.abs(w) <= MAX_TURN_RATE) & (np.abs(law_state) < np.inf)


def executable_runs(v, w, state):
    """``executable`` for the runs of the object level: the commands v, w (runs,) and the controller's
    states (runs, states), any number of them."""
    law_finite = np.isfinite(np.asarray(state, dtype=float).reshape(len(v), -1)).all(axis=1)
    return executable.py_func(np.asarray(v, dtype=float), np.asarray(w, dtype=float), np.where(law_finite, 0.0, np.inf))


@jit_inline
def with_stop(status, stopped):
    """The status a simulated step records, written once for the batch loop, the object loop and the Gym
    robots: ``status`` with ``StepStatus.STOPPED`` where the stop rule (``executable``) holds the robot at
    rest. Branch-free, elementwise on arrays (``with_stop.py_func``). (The Tracker tells a stop apart, as
    ``Tracker.stopped``: its filter starts afresh.)"""
    return status | (STOPPED * stopped)


# ---- the filter's half ------------------------------------------------------------------------


@jit_piece
def estimate(kind, p, x, P, v, w, dt, z):
    """The filter's step after the plant moved with (v, w) over dt and the sensor read z (3.14):
    predict with the command, correct with the measurement; returns the new (x, P, status)."""
    x, P, predicted = pose.predict(kind, p, x, P, v, w, dt)
    x, P, corrected = pose.update(kind, p, x, P, z)
    return x, P, predicted | corrected


# ---- a sensor of its own (``biotrack.sensors``): its sample of a robot, fused ---------------------


@jit_inline
def sample_pose(sensor_kind, r, j):
    """The pose robot j's sample in column j of r reads (NaN where it reads none): the pose, a position
    with no heading, or nothing (landmarks)."""
    if sensor_kind == sensors.POSE:
        return r[0, j], r[1, j], r[2, j]
    if sensor_kind == sensors.POSITION:
        return r[0, j], r[1, j], math.nan
    return math.nan, math.nan, math.nan  # LANDMARKS, the last kind with readings of its own (``sim.kinds`` checks the kinds)


@jit_inline
def fuse_sample(filter_kind, sensor_kind, S, marks, p, x, P, r, j):
    """Robot j's sample in column j of r corrected part by part (the landmarks seen one after the other,
    as ``SensorFusion``); (x, P, status), MISSING only where every part was."""
    if sensor_kind == sensors.POSE:
        return pose.update(filter_kind, p, x, P, (r[0, j], r[1, j], r[2, j]))
    done, missing = 0, True  # POSITION or LANDMARKS (``sim.kinds`` checks the kinds)
    for i in range(int(S[sensors.PARTS])):
        x, P, status = pose.update_reading(filter_kind, sensor_kind, p, x, P, (r[2 * i, j], r[2 * i + 1, j]), (marks[i, 0], marks[i, 1]))
        done |= status & ~MISSING
        missing &= (status & MISSING) != 0
    return x, P, done | (MISSING if missing else 0)


@jit_inline
def get3(a, j):
    """Column j of a (3, robots) array: a pose."""
    return a[0, j], a[1, j], a[2, j]


@jit_inline
def set3(a, j, t):
    a[0, j], a[1, j], a[2, j] = t


@jit_inline
def get6(a, j):
    """Column j of a (6, robots) array: a covariance's upper triangle."""
    return a[0, j], a[1, j], a[2, j], a[3, j], a[4, j], a[5, j]


@jit_inline
def set6(a, j, t):
    a[0, j], a[1, j], a[2, j], a[3, j], a[4, j], a[5, j] = t


@jit_inline
def _put4(a, i, g):
    a[i, 0], a[i, 1], a[i, 2], a[i, 3] = g


@jit_piece
def first_sample(sensor_kind, Sn, words, run, p, errors, r, gens, fault_gens, held, j):
    """Robot j's first sample, of its start pose p, into column j of r, as ``sensors.compiled.sample``: its
    errors zeroed and its streams begun (rows j of gens (robots, 4) and fault_gens (robots, 3, 4)). ``Sn``
    is a ``sim.batch.SensorLoop``. The filter starts at ``Sn.start`` and fuses it (``fuse_sample``), or,
    for a late sensor, keeps it until it arrives (``late_start``)."""
    g = run_state(words, run, SENSOR_STREAM)
    for q in range(errors.shape[0]):
        errors[q, j] = 0.0
    fg = fault_streams(words, run, Sn.due.size) if Sn.faults[ACTIVE] != 0.0 else (g, g, g)
    g, fg, _ = sensors.sample(sensor_kind, Sn.params, Sn.marks, Sn.faults, p, -math.inf, Sn.coefficient[0], g, fg, errors, r, held, j)
    _put4(gens, j, g)
    put_fault_gens(fault_gens, j, fg)


@jit_inline
def late_start(x, P, r, xl_, Pl_, r_ring, j):
    """Robot j's start when its readings reach the filter ``delay`` steps late (``fuse_late``): the lagged
    belief is the prior (x, P) and its first sample, in column j of r, waits in the ring; (x, P, MISSING)."""
    set3(xl_, j, x)
    set6(Pl_, j, P)
    for q in range(r.shape[0]):
        r_ring[q, j] = r[q, j]
    return x, P, MISSING


@jit_piece
def fuse_late(filter_kind, sensor_kind, Sn, fp, dt, k, v, w, x, P, r, xl_, Pl_, u_ring, r_ring, j):
    """Robot j's filter step k when a reading reaches the filter d = ``Sn.delay`` >= 1 steps after it was
    taken, as ``SensorFusion``, from its estimate (x, P) of step k: the filter's input (v, w) of step k
    and the sample of step k + 1 (column j of r, where one is due) join the rings; the lagged belief
    (column j of xl_, Pl_) moves on to a = k + 1 - d. Where the sample taken at a holds a reading, the
    lagged belief is corrected with it and the estimate is that belief predicted through the inputs of
    steps a..k; else the estimate is (x, P) predicted with (v, w), the same predictions in the same order
    (MISSING). u_ring (2 (d + 1), robots) holds the inputs and r_ring ((d + 1) x the sample's size,
    robots) the samples of the last d + 1 steps, by step modulo d + 1; (x, P, status)."""
    ring, size = Sn.delay + 1, r.shape[0]
    a = k + 1 - Sn.delay  # the time the reading arriving now was taken
    slot = 2 * (k % ring)
    u_ring[slot, j], u_ring[slot + 1, j] = v, w
    if Sn.due[k + 1]:
        for q in range(size):
            r_ring[((k + 1) % ring) * size + q, j] = r[q, j]
    rows = (a % ring) * size if a >= 0 else 0
    arrives = False
    if a >= 0 and Sn.due[a]:
        for q in range(size):
            arrives |= math.isfinite(r_ring[rows + q, j])
    status = 0 if arrives else MISSING
    xl, Pl = get3(xl_, j), get6(Pl_, j)
    if a > 0:  # the lagged belief at a
        u = 2 * ((a - 1) % ring)
        xl, Pl, predicted = pose.predict(filter_kind, fp, xl, Pl, u_ring[u, j], u_ring[u + 1, j], dt)
        status |= predicted
    first = k
    if arrives:
        if math.isfinite(xl[0] + xl[1] + xl[2] + Pl[0] + Pl[1] + Pl[2] + Pl[3] + Pl[4] + Pl[5]):  # else left as it is: the robot stops
            xl, Pl, fused = fuse_sample(filter_kind, sensor_kind, Sn.params, Sn.marks, fp, xl, Pl, r_ring[rows:rows + size], j)
            status |= fused
        x, P, first = xl, Pl, a
    set3(xl_, j, xl)
    set6(Pl_, j, Pl)
    for q in range(first, k + 1):
        u = 2 * (q % ring)
        x, P, predicted = pose.predict(filter_kind, fp, x, P, u_ring[u, j], u_ring[u + 1, j], dt)
        status |= predicted
    return x, P, status


@jit_inline
def odometry_input(od, k, v, w, states, j, ring, gen):
    """What the filter predicts with at step k when ``filter.input`` is "odometry": robot j's wheel odometry
    (``sensors.odometry``, its parameters od) of the command (v, w) as the plant in column j of ``states``
    executed it (its wheels' speeds where it has them); returns (v, w, gen)."""
    physical = states.shape[0] > signals.FIRST
    left, right = (states[signals.WHEEL_LEFT, j], states[signals.WHEEL_RIGHT, j]) if physical else (math.nan, math.nan)
    v, w = odometry.executed(od, v, w, left, right)
    return odometry.measure(od, v, w, ring, j, k, gen)


# ---- the object level: components of the user's own ---------------------------------------------


def compiled_path(controller, filt, plant=None, reference=None, sensor=None):
    """True when every component has a ``Spec`` (the compiled cycle runs it), else the object path runs.

    The one predicate for ``simulate``, ``simulate_metrics`` and ``Tracker`` (which passes its
    reference, whose kernel it needs, and no plant). ``sensor`` (a ``SensorConfig``; None: the thesis's)
    must be one the compiled cycle reads (``sensors.compiled``; late or on time), and the filter's measurement
    its h (``estimation.models.sensor_models``).
    """
    if spec_of(controller) is None or spec_of(filt) is None:
        return False
    model = getattr(filt, "model", None)
    if sensor is None or sensor.type == "pose":
        if model is not None and not model.is_unicycle_pose:
            return False
    elif model is None or model.h is not sensor.kind.h or model.m != sensor.kind.SIZE:
        return False
    if plant is not None and spec_of(plant) is None:
        return False
    return reference is None or reference.kernel_params is not None


def command_objects(controller, limits, t, ref, x, state, u_prev, dt, elapsed):
    """``command`` through the objects, batched over runs: ``controller.command`` from the body-frame
    error of the estimates x (runs, 3) against the reference (``ReferenceSample`` of one time), then the
    limits against the previous commands u_prev (runs, 2) over ``elapsed``; returns (v, w, new state)."""
    from ..robot import tracking_error

    v, w, state = controller.command(t, tracking_error(ref.pose, x), ref.v_d, ref.w_d, state, dt)
    if limits.active:
        v, w = limits.apply(v, w, u_prev[:, 0], u_prev[:, 1], elapsed)
    return np.asarray(v, dtype=float), np.asarray(w, dtype=float), state


def sensor_filters(filt, sensor, R=None):
    """The filter once per part of the sensor's sample: the filter itself for the pose sensor (its own
    model reads the pose), else copies of it on each part's measurement model (``estimation.models.sensor_models``:
    the sensor's h with that part's parameters, a landmark's position), with the covariance R of one
    reading where given (else the filter's own)."""
    if sensor.type == "pose" and R is None:
        return [filt]
    if not (dataclasses.is_dataclass(filt) and hasattr(filt, "model")):
        raise ValueError(f"the {sensor.type} sensor needs a filter with a measurement model (a dataclass with a model "
                         f"field, as the built-in filters): {filt.__class__.__name__} has none")
    keys = {} if R is None else {"R": R}
    return [dataclasses.replace(filt, model=model, **keys) for model in sensor_models(sensor)]


def fuse(filters, belief, z):
    """Correct ``belief`` with the sample z (runs, parts, m), one part after the other, each by its
    filter; the status of the sample: what was done with each part (MISSING only when every part was)."""
    done, missing = np.zeros(belief.runs, dtype=np.int8), np.ones(belief.runs, dtype=bool)
    for i, filt in enumerate(filters):
        if not np.isfinite(z[:, i]).any():  # read by no run (not due, or a landmark no robot sees): nothing to correct
            continue
        belief = filt.update_state(belief, z[:, i])
        done |= belief.status & ~np.int8(MISSING)
        missing &= (belief.status & MISSING) != 0
    return dataclasses.replace(belief, status=done | np.where(missing, np.int8(MISSING), np.int8(0)))


class SensorFusion:
    """The filter's half at the object level for a sensor with its own timing (``biotrack.sensors``).

    A sample's readings are corrected one by one (``sensor_filters``). A reading ``delay`` steps late is
    fused at the time it was taken: the fusion keeps a lagged belief, at the time of the newest sample
    that has arrived and with every reading up to it fused, and the estimate the controller sees is that
    belief predicted forward through the filter's inputs since (exact: the estimate is the one the filter
    would have had with the readings on time, less those still on their way). At a step whose arriving
    sample holds no reading, that is the last estimate predicted one step on (the same predictions, in
    the same order). With no delay this is predict-then-update, as ``estimate_objects``.
    """

    def __init__(self, filters, delay, dt):
        self.filters, self.delay, self.dt = filters, int(delay), dt
        self.commands, self.samples = [], {}

    def start(self, belief, z0):
        """The belief at time 0 from the prior ``belief`` and the first sample z0 (fused if it is on time)."""
        self.samples[0], self.lagged, self.current = z0, belief, None
        return self._advance(0)

    def step(self, s, u, z):
        """The belief at step s, after the command u (runs, 2) of step s - 1 and with the sample z taken at s."""
        self.commands.append(u)
        self.samples[s] = z
        return self._advance(s)

    def _predict(self, belief, k):
        return self.filters[0].predict_state(belief, self.commands[k], self.dt)

    def _advance(self, s):
        j = s - self.delay  # the time of the sample that arrives now
        z = self.samples.pop(j, None)
        if z is not None and np.isfinite(z).any():  # a reading: the lagged belief to j, corrected, then predicted to s
            lagged = self.lagged if j == 0 else self._predict(self.lagged, j - 1)
            status = lagged.status if j > 0 else np.zeros(lagged.runs, dtype=np.int8)
            if np.all(np.isfinite(lagged.x)) and np.all(np.isfinite(lagged.P)):  # else left as it is: the caller stops the robot
                lagged = fuse(self.filters, lagged, z)
            status = status | lagged.status
            self.lagged = belief = lagged
            for k in range(j, s):
                belief = self._predict(belief, k)
                status = status | belief.status
        else:  # none: the lagged belief and the estimate one step on (the same predictions as above, in the same order)
            status = np.full(self.lagged.runs, MISSING, dtype=np.int8)
            if j > 0:
                self.lagged = self._predict(self.lagged, j - 1)
                status = status | self.lagged.status
            belief = self.lagged
            if self.current is not None and self.delay > 0:
                belief = self._predict(self.current, s - 1)
                status = status | belief.status
        self.current = belief
        return dataclasses.replace(belief, status=status)


@jit_inline
def put_gens(gens, i, g):
    """Write a run's generators (as ``world_start`` returns them) into row i of gens (runs, 6, 4)."""
    a, b, c, (d, e, f) = g
    gens[i, 0, 0], gens[i, 0, 1], gens[i, 0, 2], gens[i, 0, 3] = a
    gens[i, 1, 0], gens[i, 1, 1], gens[i, 1, 2], gens[i, 1, 3] = b
    gens[i, 2, 0], gens[i, 2, 1], gens[i, 2, 2], gens[i, 2, 3] = c
    gens[i, 3, 0], gens[i, 3, 1], gens[i, 3, 2], gens[i, 3, 3] = d
    gens[i, 4, 0], gens[i, 4, 1], gens[i, 4, 2], gens[i, 4, 3] = e
    gens[i, 5, 0], gens[i, 5, 1], gens[i, 5, 2], gens[i, 5, 3] = f


@jit_inline
def _gen(gens, i, j):
    return gens[i, j, 0], gens[i, j, 1], gens[i, j, 2], gens[i, j, 3]


@jit_inline
def take_gens(gens, i):
    """The generators of row i of gens (runs, 6, 4), as ``world_step`` takes them."""
    return _gen(gens, i, 0), _gen(gens, i, 1), _gen(gens, i, 2), (_gen(gens, i, 3), _gen(gens, i, 4), _gen(gens, i, 5))


@jit_inline
def _put3(a, i, t):
    a[i, 0], a[i, 1], a[i, 2] = t


@jit
def world_starts(W, words, run_ids, states, gens, held):
    """``world_start`` for each run, writing the plant states (size, runs), generators (runs, 6, 4) and
    held readings (runs, 3); returns (poses, z0, x0, lam), each (runs, 3)."""
    n = run_ids.size
    poses, z0, x0, lam = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    V = variant(W)
    for i in range(n):
        p, z, x, noise, g, h = world_start(W, V, words, run_ids[i], states, i)
        _put3(poses, i, p)
        _put3(z0, i, z)
        _put3(x0, i, x)
        _put3(lam, i, noise)
        _put3(held, i, h)
        put_gens(gens, i, g)
    return poses, z0, x0, lam


@jit
def world_steps(W, k, t_next, states, v, w, dt, lam, gens, held):
    """``world_step`` for each run, the states, lam, generators and held readings updated in place;
    returns (poses, z, fault flags) of the new time."""
    n = v.size
    poses, z, flags = np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=np.int8)
    V = variant(W)
    for i in range(n):
        p, zi, f, noise, g, h = world_step(W, V, k, t_next, states, i, v[i], w[i], dt, (lam[i, 0], lam[i, 1], lam[i, 2]),
                                       take_gens(gens, i), (held[i, 0], held[i, 1], held[i, 2]))
        _put3(poses, i, p)
        _put3(z, i, zi)
        _put3(lam, i, noise)
        _put3(held, i, h)
        flags[i] = f
        put_gens(gens, i, g)
    return poses, z, flags


@jit
def start_poses(W, words, run_ids):
    """``start_pose`` of each run (runs, 3), for a plant of the user's own."""
    poses = np.empty((run_ids.size, 3))
    for i in range(run_ids.size):
        _put3(poses, i, start_pose(W, words, run_ids[i]))
    return poses


@jit
def first_readings(W, words, run_ids, poses, gens, held):
    """``first_reading`` of each run's pose (runs, 3), writing the generators and held readings;
    returns (z0, x0), each (runs, 3)."""
    n = run_ids.size
    z0, x0 = np.empty((n, 3)), np.empty((n, 3))
    V = variant(W)
    for i in range(n):
        z, x, _, g, h = first_reading(W, V, words, run_ids[i], (poses[i, 0], poses[i, 1], poses[i, 2]))
        _put3(z0, i, z)
        _put3(x0, i, x)
        _put3(held, i, h)
        put_gens(gens, i, g)
    return z0, x0


@jit
def readings(W, k, t_next, poses, gens, held):
    """``sense`` of each run's pose (runs, 3) at step k + 1, the generators and held readings updated in
    place; returns (z, fault flags). The process noise drawn is not added: a plant of the user's own is
    its own truth."""
    n = poses.shape[0]
    z, flags = np.empty((n, 3)), np.empty(n, dtype=np.int8)
    V = variant(W)
    for i in range(n):
        zi, f, _, g, h = sense(W, V, k, t_next, (poses[i, 0], poses[i, 1], poses[i, 2]), take_gens(gens, i), (held[i, 0], held[i, 1], held[i, 2]))
        _put3(z, i, zi)
        _put3(held, i, h)
        flags[i] = f
        put_gens(gens, i, g)
    return z, flags
