"""The closed loop of Fig. 3.1, batched over runs.

At each step k: the controller sees the error between the reference P_d(t_k) and the estimate (or the
raw measurement without a filter) and commands (v_k, w_k); the plant moves by the unicycle step and
takes process noise lambda_k (3.13); the sensor reads z_{k+1} = p_{k+1} + mu_{k+1} (3.14); the filter
predicts with (v_k, w_k) and updates with z_{k+1}. The filter starts from the first measurement z_0
with covariance P0. The plant (``plants.py``) executes the commands, with any disturbance the scenario
asks for (model mismatch, heavy-tailed noise, a kick, a spread start). Each step's ``StepStatus`` (what the filter did with z_{k+1}) is recorded.
The filter's ``FilterState`` goes through ``start`` / ``predict_state`` / ``update_state``, seeded per run.
Sensor faults (``biotrack.faults``) act on z_1, z_2, ... when the scenario has any.
"""

import numpy as np

from . import loop, streaming
from .control import check_controller
from .estimation import NoFilter
from .estimation.health import StepStatus, check_bad_covariance
from .faults import FaultPlan
from .geometry import wrap_angle
from .metrics import Metrics
from .noise import covariance_sqrt, standard_draws
from .results import SimResult
from .robot import tracking_error
from .scenario import Scenario, load_scenario


def _scaled(draws, L):
    """draws @ L^T, elementwise so that each run's numbers do not depend on the batch."""
    return sum(draws[..., j : j + 1] * L[:, j] for j in range(L.shape[1]))


def _add_noise(pose, noise):
    out = pose + noise
    out[..., 2] = wrap_angle(out[..., 2])
    return out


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


def simulate(scenario, runs=1, seed=None, *, controller=None, filter=None) -> SimResult:
    """Simulate a scenario (a ``Scenario``, a shipped name or a file) for a batch of runs.

    ``runs`` is a count or a list of run indices: run i gives the same numbers alone as in any batch.
    ``seed`` defaults to the scenario's seed. Every signal of every step is kept; ``simulate_metrics``
    keeps the metrics only, for many runs. The built-in components run in the compiled loop
    (``biotrack.loop``), any other through the loop over steps below, which calls the components'
    batch methods. ``controller`` and ``filter`` replace the scenario's own with objects of your own
    (``docs/extending.md``); the controller is checked first.
    """
    sc, ids, seed = _setup(scenario, runs, seed)
    n, steps, dt = ids.size, sc.steps, sc.dt
    time = np.arange(steps + 1) * dt
    ref = sc.reference.sample(time)
    controller = sc.controller.build() if controller is None else check_controller(controller)
    filt = sc.filter.build(sc.noise) if filter is None else filter
    if loop.supports(sc, controller, filt):
        return _compiled(sc, controller, filt, ids, int(seed), time, ref)
    plant = sc.plant

    draws = plant.noise_draws(standard_draws(int(seed), ids, steps), int(seed), ids)
    process = _scaled(draws[..., :3], covariance_sqrt(sc.noise.Q_matrix))
    sensor = _scaled(draws[..., 3:], covariance_sqrt(sc.noise.R_matrix))

    pose = np.empty((n, steps + 1, 3))
    meas = np.empty_like(pose)
    est = np.empty_like(pose)
    cov = np.empty((n, steps + 1, 3, 3))
    v = np.empty((n, steps))
    w = np.empty((n, steps))
    v_s_index = controller.state_names.index("v_s") if "v_s" in controller.state_names else None
    v_s = None if v_s_index is None else np.empty((n, steps))
    status = np.empty((n, steps + 1), dtype=np.int8)

    plan = FaultPlan.build(sc.faults, int(seed), ids, time) if sc.faults.active else None

    pose[:, 0] = plant.start_poses(sc.start, int(seed), ids)
    meas[:, 0] = _add_noise(pose[:, 0], sensor[:, 0])
    P0 = np.broadcast_to(sc.filter.initial_covariance(sc.noise), (n, 3, 3))
    belief = filt.start(plant.initial_estimate(meas[:, 0]), P0, seed=int(seed), runs=ids)
    est[:, 0], cov[:, 0], status[:, 0] = belief.x, belief.P, StepStatus.USED
    state = controller.initial_state(n)
    for k in range(steps):
        error = tracking_error(ref.pose[k], belief.x)
        v[:, k], w[:, k], state = controller.command(time[k], error, ref.v_d[k], ref.w_d[k], state, dt)
        if sc.limits.active:  # against the previous command sent, from rest before the first
            v[:, k], w[:, k] = sc.limits.apply(v[:, k], w[:, k], v[:, k - 1] if k else 0.0, w[:, k - 1] if k else 0.0, dt)
        if v_s is not None:
            v_s[:, k] = state[:, v_s_index]
        pose[:, k + 1] = _add_noise(plant.step(pose[:, k], v[:, k], w[:, k], k), process[:, k])
        if plan is None:
            meas[:, k + 1] = _add_noise(pose[:, k + 1], sensor[:, k + 1])
        else:
            z = _add_noise(pose[:, k + 1], sensor[:, k + 1] + plan.offset[:, k + 1])
            meas[:, k + 1] = plan.apply(k + 1, z, meas)
        predicted = filt.predict_state(belief, np.stack([v[:, k], w[:, k]], axis=1), dt)
        belief = filt.update_state(predicted, meas[:, k + 1])
        est[:, k + 1], cov[:, k + 1], status[:, k + 1] = belief.x, belief.P, predicted.status | belief.status

    return _result(sc, seed, ids, time, ref, (pose, meas, est, cov, v, w, v_s, status), None if plan is None else plan.injected)


def _result(sc, seed, ids, time, ref, histories, injected_faults):
    pose, meas, est, cov, v, w, v_s, status = histories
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
        v_s=v_s,
        measurement_status=status,
        injected_faults=injected_faults,
    )


def _compiled(sc, controller, filt, ids, seed, time, ref):
    hist = loop.run_batch(sc, controller, filt, ids, seed, ref, record=True)[0]
    if filt.__class__ is not NoFilter:
        check_bad_covariance(hist[7], filt.on_bad_covariance, "filter")
    if "v_s" not in controller.state_names:
        hist = hist[:6] + (None,) + hist[7:]
    return _result(sc, seed, ids, time, ref, hist, None)


def simulate_metrics(scenario, runs=1, seed=None, chunk=1000) -> Metrics:
    """The per-run metrics of ``simulate(scenario, runs, seed)``, without keeping any history.

    In the compiled loop they are accumulated as each run goes (``biotrack.streaming``), so memory
    grows with the number of runs only (a few hundred bytes a run); components the compiled loop does
    not have run through ``simulate`` ``chunk`` runs at a time.
    """
    sc, ids, seed = _setup(scenario, runs, seed)
    controller = sc.controller.build()
    filt = sc.filter.build(sc.noise)
    if loop.supports(sc, controller, filt):
        time = np.arange(sc.steps + 1) * sc.dt
        table = loop.run_batch(sc, controller, filt, ids, int(seed), sc.reference.sample(time), record=False)[1]
        return Metrics(dict(zip(streaming.NAMES, table)))
    parts = [simulate(sc, ids[i : i + chunk], seed).metrics().per_run for i in range(0, ids.size, chunk)]
    return Metrics({name: np.concatenate([p[name] for p in parts]) for name in parts[0]})
