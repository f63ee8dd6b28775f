"""The closed loop of Fig. 3.1, batched over runs: ``simulate`` and ``simulate_metrics``.

At each step k: the controller sees the error between the reference P_d(t_k) and the estimate (or the
raw measurement without a filter) and commands (v_k, w_k); the plant moves and takes process noise
lambda_k (3.13); the sensor reads z_{k+1} = p_{k+1} + mu_{k+1} (3.14), with any sensor fault; the
filter predicts with (v_k, w_k) and updates with z_{k+1}. The filter starts from the first measurement
z_0 with covariance P0. Each step's ``StepStatus`` (what the filter did with z_{k+1}) is recorded.

That step is ``sim.cycle``'s, written once. When every component has a ``Spec`` (the built-in ones)
the compiled loop (``sim.batch``) runs it whole; otherwise the loop over steps below runs it through
the objects (``cycle.command_objects``, ``cycle.estimate_objects``), the plant and the sensor still
stepped by the compiled world (``cycle.world_steps``), so both paths give the same numbers.
"""

import os
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..analysis.metrics import Metrics
from ..analysis.results import SimResult
from ..control import check_controller
from ..control.limits import MAX_SPEED, MAX_TURN_RATE
from ..estimation.base import NoFilter
from ..estimation.health import (
    REPAIRED,
    STOPPED,
    CovarianceRepairWarning,
    RobotStoppedWarning,
    StepStatus,
    check_bad_covariance,
    has_cholesky,
    repair_covariance,
)
from ..noise.pcg64 import run_state, seed_words
from ..plants import signals as plant_signals
from ..plants.protocol import check_plant
from ..plants.signals import FIRST as FIRST_SIGNAL
from ..plants.signals import WHEEL_LEFT, WHEEL_RIGHT
from ..runtime import resources
from ..runtime.progress import progress_bar
from ..scenario import Scenario, load_scenario
from ..sensors import Readings
from ..sensors.odometry import LAG as ODO_LAG
from ..sensors.odometry import STREAM as ODOMETRY_STREAM
from ..sensors.odometry import measure_all as measure_odometry
from ..specs import spec_of
from . import batch, cycle, kinds, streaming

if TYPE_CHECKING:
    from ..control import Controller
    from ..estimation import Filter
    from ..plants.protocol import Plant


def _run_ids(runs):
    if isinstance(runs, (int, np.integer)) and not isinstance(runs, bool):
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        return np.arange(runs)
    ids = np.asarray(runs)
    if ids.ndim != 1 or ids.size == 0 or not np.issubdtype(ids.dtype, np.integer) or np.any(ids < 0):
        raise ValueError(f"runs must be a count >= 1 or a list of run indices >= 0, got {runs!r}")
    return ids


def _setup(scenario, runs, seed):
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    ids = _run_ids(runs)
    seed = sc.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return sc, ids, seed


def simulate(scenario: "Scenario | str | os.PathLike", runs: "int | Sequence[int]" = 1, seed: "int | None" = None, *,
             controller: "Controller | None" = None, filter: "Filter | None" = None, plant: "Plant | None" = None) -> SimResult:
    """Simulate a scenario (a ``Scenario``, a shipped name or a file) for a batch of runs.

    ``runs`` is a count or a list of run indices: run i gives the same numbers alone as in any batch.
    ``seed`` defaults to the scenario's seed. Every signal of every step is kept; ``simulate_metrics``
    keeps the metrics only, for many runs. The built-in components run in the compiled loop
    (``biotrack.sim.batch``), any other through the loop over steps below, which calls the components'
    batch methods. ``controller``, ``filter`` and ``plant`` replace the scenario's own with objects of
    your own (``docs/extending.md``, ``biotrack.plants.protocol``); the controller is checked first.
    """
    sc, ids, seed = _setup(scenario, runs, seed)
    resources.check_memory(sc, ids.size, controller=controller, filter=filter, plant=plant)
    given = {"controller": controller is not None, "filter": filter is not None, "plant": plant is not None}
    steps, dt = sc.steps, sc.dt
    time = np.arange(steps + 1) * dt
    ref = sc.reference.sample(time)
    controller = sc.controller.build() if controller is None else check_controller(controller)
    filt = sc.build_filter() if filter is None else filter
    plant = sc.plant if plant is None else check_plant(plant)
    _check_start_covariance(sc, filt)
    readings = None
    if cycle.compiled_path(controller, filt, plant, sensor=sc.sensor):
        *hist, recorded, own = batch.run_batch(sc, controller, filt, ids, int(seed), ref, record=True, plant=plant)[0]
        _check_covariances(filt, hist[7])
        kept = plant_signals.recorded(plant)
        signals = {name: np.ascontiguousarray(recorded[..., j]) for j, name in enumerate(plant.signals) if name in kept}
        if not sc.sensor.is_thesis:
            readings = own.reshape(ids.size, steps + 1, len(sc.sensor.parts()), sc.sensor.kind.SIZE)
    else:
        hist, signals, readings = _object_loop(sc, controller, filt, plant, ids, int(seed), time, ref)
    _check_stopped(controller, ids, hist[7], dt)
    if "time_saturated" in signals:
        _check_saturation(sc, np.sum(signals["time_saturated"], axis=1))
    ran = {"controller": controller, "filter": filt, "plant": plant}
    components = {role: {"class": component.__class__.__name__, "source": "given" if given[role] else "scenario"} for role, component in ran.items()}
    return _result(sc, seed, ids, time, ref, controller, hist, signals, readings, components, filt)


def _object_loop(sc, controller, filt, plant, ids, seed, time, ref):
    """The loop over steps through the objects; the histories as ``batch.run_batch`` gives them, and the
    plant's signals. A plant with a ``Spec`` is stepped with the sensor by the compiled world, one of
    the user's own through its methods, the sensor reading its pose. A sensor other than the thesis's
    (``SensorConfig.is_thesis``) reads through ``sensors.Readings`` and is fused by ``cycle.SensorFusion``;
    its readings (runs, steps + 1, parts, m) are returned as well (else None)."""
    n, steps, dt = ids.size, sc.steps, sc.dt
    W = cycle.world(sc, plant)
    compiled_plant = spec_of(plant) is not None
    pose = np.empty((n, steps + 1, 3))
    meas = np.empty_like(pose)
    est = np.empty_like(pose)
    cov = np.empty((n, steps + 1, 3, 3))
    v = np.empty((n, steps))
    w = np.empty((n, steps))
    v_s = np.empty((n, steps)) if "v_s" in controller.state_names else np.empty((0, 0))
    status = np.empty((n, steps + 1), dtype=np.int8)
    injected = np.zeros((n, steps + 1) if sc.faults.active else (0, 0), dtype=np.int8)

    words, run_ids = seed_words(seed), np.ascontiguousarray(ids, dtype=np.int64)
    states, gens, held = np.empty((W.state_size, n)), np.empty((n, 6, 4), dtype=np.uint64), np.empty((n, 3))
    signals = {name: np.empty((n, steps)) for name in plant_signals.recorded(plant)}
    if compiled_plant:
        kinds.check_kinds(plant=W.plant_kind)  # the compiled world's dispatch takes it as it is
        pose[:, 0], meas[:, 0], x0, lam = cycle.world_starts(W, words, run_ids, states, gens, held)
    else:
        states = plant.start(0.0, cycle.start_poses(W, words, run_ids), seed, ids)
        pose[:, 0] = _poses(plant, states, n)
        meas[:, 0], x0 = cycle.first_readings(W, words, run_ids, pose[:, 0], gens, held)
    reader, readings, fusion = None, None, None
    if not sc.sensor.is_thesis:  # the sensor's own readings, and the filter starts from the start pose
        reader = Readings(sc.sensor, sc.sensor.R_matrix(sc.noise.R), sc.disturbance.measurement_dof, seed, ids, steps, dt, sc.faults)
        readings = np.empty((n, steps + 1, *reader.shape))
        readings[:, 0] = reader.read(0, pose[:, 0])
        meas[:, 0] = sc.sensor.kind.as_pose(readings[:, 0])
        x0 = np.tile(sc.start_estimate, (n, 1))
        fusion = cycle.SensorFusion(cycle.sensor_filters(filt, sc.sensor), sc.sensor.delay_steps(dt), dt)
    odometry = None
    if sc.filter.input == "odometry":  # the filter predicts with the wheels' odometry (``sensors.odometry``)
        od = sc.odometry.params(dt, sc.robot.wheel_radius, sc.robot.track_width)
        odometry = (od, np.zeros((2 * int(od[ODO_LAG]) + 2, n)), np.array([run_state(words, int(i), ODOMETRY_STREAM) for i in ids], dtype=np.uint64))
    P0 = np.broadcast_to(sc.initial_covariance, (n, 3, 3))
    belief = filt.start(x0, P0, seed=seed, runs=ids)
    status[:, 0] = StepStatus.USED
    if fusion is not None:
        belief = fusion.start(belief, readings[:, 0])
        status[:, 0] = belief.status
    est[:, 0], cov[:, 0] = belief.x, belief.P
    if fusion is None and not isinstance(filt, NoFilter) and not has_cholesky(sc.initial_covariance):
        cov[:, 0] = repair_covariance(np.ascontiguousarray(sc.initial_covariance))  # as the filter uses it, and the compiled loop stores it
    state = controller.initial_state(n)
    u = np.zeros((n, 2))  # the previous command: the robot is at rest before the first
    stopped = np.zeros(n, dtype=bool)
    for k in range(steps):
        step_ref = ref._replace(pose=ref.pose[k], v_d=ref.v_d[k], w_d=ref.w_d[k])
        v_new, w_new, state_new = cycle.command_objects(controller, sc.limits, time[k], step_ref, belief.x, state, u, dt, dt)
        stopped |= ~cycle.executable_runs(v_new, w_new, state_new)  # never executed: the robot stops and stays at rest
        v[:, k], w[:, k] = np.where(stopped, 0.0, v_new), np.where(stopped, 0.0, w_new)
        state = np.where(stopped[:, None], state, state_new)
        if v_s.size:
            v_s[:, k] = state[:, controller.state_names.index("v_s")]
        u = np.stack([v[:, k], w[:, k]], axis=1)
        if compiled_plant:
            pose[:, k + 1], meas[:, k + 1], flags = cycle.world_steps(W, k, time[k + 1], states, v[:, k], w[:, k], dt, lam, gens, held)
            for j, name in enumerate(plant.signals):  # a built-in physical plant's, in its state (``plants.signals``)
                if name in signals:
                    signals[name][:, k] = states[FIRST_SIGNAL + j]
        else:
            states = plant.step(time[k], states, u, dt)
            pose[:, k + 1] = _poses(plant, states, n)
            meas[:, k + 1], flags = cycle.readings(W, k, time[k + 1], pose[:, k + 1], gens, held)
            for name, values in plant.record(states).items():
                if name in signals:
                    signals[name][:, k] = values
        if injected.size:
            injected[:, k + 1] = flags
        u_filter = u
        if odometry is not None:
            wheels = [np.full(n, np.nan)] * 2
            if compiled_plant and W.state_size > FIRST_SIGNAL:
                wheels = [states[WHEEL_LEFT], states[WHEEL_RIGHT]]
            elif not compiled_plant and {"wheel_left", "wheel_right"} <= set(plant.signals):
                wheels = [signals["wheel_left"][:, k], signals["wheel_right"][:, k]]
            od, ring, ogens = odometry
            u_filter = measure_odometry(od, v[:, k], w[:, k], np.ascontiguousarray(wheels[0]), np.ascontiguousarray(wheels[1]), ring, k, ogens)
        if fusion is None:
            belief = cycle.estimate_objects(filt, belief, u_filter, dt, meas[:, k + 1])
        else:
            readings[:, k + 1] = reader.read(k + 1, pose[:, k + 1])
            if injected.size:
                injected[:, k + 1] = reader.flags
            meas[:, k + 1] = sc.sensor.kind.as_pose(readings[:, k + 1])
            belief = fusion.step(k + 1, u_filter, readings[:, k + 1])
        est[:, k + 1], cov[:, k + 1], status[:, k + 1] = belief.x, belief.P, cycle.with_stop.py_func(belief.status, stopped)
    return (pose, meas, est, cov, v, w, v_s, status, injected), signals, readings


def _poses(plant, state, runs):
    """The plant's poses (runs, 3), checked: a plant of the user's own must give finite poses of that shape."""
    poses = np.asarray(plant.pose(state), dtype=float)
    if poses.shape != (runs, 3) or not np.all(np.isfinite(poses)):
        raise ValueError(f"plant {type(plant).__name__}: pose(state) must give finite poses of shape ({runs}, 3), got shape {poses.shape}")
    return poses


def _check_covariances(filt, status):
    """Warn (or raise, as the filter says) when a compiled run repaired a covariance (the objects do it as they step)."""
    if np.any(status & REPAIRED):
        check_bad_covariance(status, getattr(filt, "on_bad_covariance", "repair"), "filter")


def _check_start_covariance(sc, filt):
    """Warn when filter.P0 has no Cholesky factor: every path repairs it before the first step (REPAIRED at step 1)."""
    if isinstance(filt, NoFilter):
        return
    try:
        np.linalg.cholesky(sc.initial_covariance)
    except np.linalg.LinAlgError:
        warnings.warn("filter.P0 is not positive definite (a zero or a dependent variance): the filter starts from it repaired "
                      "(symmetrised, eigenvalues clipped, jitter added); give a positive definite filter.P0 to start from it as it is",
                      CovarianceRepairWarning, stacklevel=3)


def _check_stopped(controller, ids, status, dt):
    """Warn, naming the controller and the step, when a run stopped its robot (``StepStatus.STOPPED``)."""
    stopped = (status & STOPPED) != 0
    runs = np.flatnonzero(stopped.any(axis=1))
    if runs.size:
        first = [int(np.argmax(stopped[i])) - 1 for i in runs[:5]]
        where = ", ".join(f"run {ids[i]} at step {k} (t = {k * dt:g} s)" for i, k in zip(runs[:5], first))
        warnings.warn(f"controller {type(controller).__name__} commanded a non-finite or absurd (v, w) (beyond {MAX_SPEED:g} m/s or "
                      f"{MAX_TURN_RATE:g} rad/s), or its state went non-finite, in {runs.size} run(s): {where}; the robot was stopped there "
                      "and held at rest",
                      RobotStoppedWarning, stacklevel=3)


SATURATED_SHARE = 0.5
"""The share of a run's time at a limit of its plant beyond which ``simulate`` and ``simulate_metrics`` say so
(``PlantLimitWarning``): the run then measures the robot's limits more than the law that drives it."""


class PlantLimitWarning(RuntimeWarning):
    """A run spent more than ``SATURATED_SHARE`` of its time at a limit of its plant (a wheel's speed or
    acceleration, a motor's torque): the scenario asks more of the robot than it can do."""


def _check_saturation(sc, time_saturated):
    """Warn when a run's time at a plant's limit (s, per run) exceeds ``SATURATED_SHARE`` of T, with the share,
    and the path's speed against ``robot.max_speed`` where the robot's is known."""
    shares = np.asarray(time_saturated, dtype=float) / sc.T
    if not np.any(shares > SATURATED_SHARE):
        return
    worst = float(np.nanmax(shares))
    over = int(np.sum(shares > SATURATED_SHARE))
    runs = f" (the most of {shares.size} runs, {over} of them over {100 * SATURATED_SHARE:.0f}%; mean {100 * float(np.nanmean(shares)):.0f}%)" if shares.size > 1 else ""
    message = (f"scenario {sc.name!r}: the robot was at a limit of its {sc.plant_config.type} plant (a wheel's speed or acceleration, "
               f"or a motor's torque) for {100 * worst:.0f}% of the run, {worst * sc.T:.3g} s of {sc.T:g} s{runs}: the commands ask more "
               "than the robot can do")
    if sc.robot.max_speed is not None:
        t = np.linspace(0.0, sc.T, min(sc.steps + 1, 10_001))
        peak = float(np.max(np.abs(sc.reference.sample(t).v_d)))
        if peak > sc.robot.max_speed:
            message += f"; the path runs at up to {peak:.3g} m/s, the robot at {sc.robot.max_speed:g} m/s (robot.max_speed)"
    warnings.warn(message, PlantLimitWarning, stacklevel=3)


def _result(sc, seed, ids, time, ref, controller, histories, signals, readings=None, components=None, filt=None):
    pose, meas, est, cov, v, w, v_s, status, injected = histories
    return SimResult(
        scenario=sc.to_dict(),
        seed=int(seed),
        run_ids=ids,
        time=time,
        reference=ref.pose,
        v_d=ref.v_d,
        w_d=ref.w_d,
        true_pose=pose,
        measurement=meas,
        estimate=est,
        covariance=cov,
        v=v,
        w=w,
        wheel_speeds=np.stack(sc.robot.drive.wheel_speeds(v, w), axis=-1),
        v_s=v_s if "v_s" in controller.state_names else None,
        measurement_status=status,
        injected_faults=injected if sc.faults.active else None,
        plant_signals=signals,
        readings=readings,
        components=components or {},
        filter=filt,
    )


def simulate_metrics(scenario: "Scenario | str | os.PathLike", runs: "int | Sequence[int]" = 1, seed: "int | None" = None, chunk: int = 1000,
                     progress=None) -> Metrics:
    """The per-run metrics of ``simulate(scenario, runs, seed)``, without keeping any history.

    In the compiled loop they are accumulated as each run goes (``sim.streaming``), so memory grows
    with the number of runs only (a few hundred bytes a run); components the compiled loop does not
    have run through ``simulate`` ``chunk`` runs at a time. ``progress`` is True for a progress bar on
    stderr, or a function called with the number of runs done after each part (the numbers do not
    depend on it: a run gives the same numbers in any batch).
    """
    sc, ids, seed = _setup(scenario, runs, seed)
    resources.check_memory(sc, ids.size, histories=False, chunk=chunk)
    controller = sc.controller.build()
    filt = sc.build_filter()
    compiled = cycle.compiled_path(controller, filt, sc.plant, sensor=sc.sensor)
    size = chunk if not compiled else (ids.size if progress in (None, False) else max(PART, -(-ids.size // 100)))
    ref = sc.reference.sample(np.arange(sc.steps + 1) * sc.dt) if compiled else None
    parts, finished = [], 0
    with progress_bar(progress, f"{sc.name}: {ids.size} runs", ids.size) as done:
        for lo in range(0, ids.size, size):
            part = ids[lo : lo + size]
            if compiled:
                table = batch.run_batch(sc, controller, filt, part, int(seed), ref, record=False)[1]
                parts.append(dict(zip(streaming.NAMES, table)))
            else:
                with warnings.catch_warnings():  # said once, for all the runs, below
                    warnings.simplefilter("ignore", PlantLimitWarning)
                    parts.append(simulate(sc, part, seed).metrics().per_run)
            finished += part.size
            done(finished, part.size)
    metrics = parts[0] if len(parts) == 1 else {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    if compiled:
        kept = plant_signals.recorded(sc.plant)  # a plant metric where the plant has its signal
        metrics = {name: values for name, values in metrics.items() if name not in streaming.PLANT_NAMES or name in kept}
        if np.any(metrics["covariance_repaired"] > 0):
            check_bad_covariance(np.array([REPAIRED], dtype=np.int8), getattr(filt, "on_bad_covariance", "repair"), "filter")
    if "time_saturated" in metrics:
        _check_saturation(sc, metrics["time_saturated"])
    return Metrics(metrics)


PART = 10_000
"""Runs per part of the compiled loop when a progress bar is shown (at least; a hundredth of the runs)."""
