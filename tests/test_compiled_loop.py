"""The compiled loop against the general kernels and the Python loop; streaming metrics against histories."""

import dataclasses
import tracemalloc

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack import loop
from biotrack.metrics import METRICS
from biotrack.estimation import (
    ExtendedKalmanFilter,
    SigmaPoints,
    StateSpaceModel,
    UnscentedKalmanFilter,
    ekf_predict,
    ekf_update,
    ukf_predict,
    ukf_update,
    unicycle_pose_model,
)
from biotrack.estimation import pose
from biotrack.estimation.health import REJECTED, REPAIRED, USED
from biotrack.estimation.models import pose_measurement, pose_measurement_jacobian
from biotrack.geometry import POSE_ANGLES
from biotrack.robot import unicycle_jacobian, unicycle_model


NO_GATE = np.full(4, np.inf)


def _user_pose_model():
    """The thesis's model given as a user would: own Python functions, so the general kernels run."""

    def f(x, u, dt, params):
        return unicycle_model(x, u, dt, params)

    def h(x, params):
        return x.copy()

    return StateSpaceModel(f=f, h=h, F=unicycle_jacobian, H=pose_measurement_jacobian, n=3, m=3, nu=2,
                           state_angles=POSE_ANGLES, meas_angles=POSE_ANGLES)


def _covariance(rng, spread):
    A = rng.normal(size=(3, 3)) * spread
    return A @ A.T + np.eye(3) * 1e-6


@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 2.0), st.sampled_from(["julier", "merwe"]))
def test_the_pose_kernels_equal_the_general_sigma_point_kernels(seed, spread, kind):
    """Prediction and correction, the Kalman-form shortcut and the sigma-point fallback alike."""
    rng = np.random.default_rng(seed)
    points = SigmaPoints(kind, kappa=1.0 if kind == "julier" else 0.0, alpha=0.7)
    Wm, Wc, scale = points.weights(3)
    x = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
    P, Q, R = _covariance(rng, spread), _covariance(rng, 0.01), _covariance(rng, 0.05)
    u = rng.normal(size=2)
    z = x + rng.normal(size=3) * 0.1
    m = unicycle_pose_model()
    x_gen, P_gen, s_gen = ukf_predict(x, P, u, 0.05, unicycle_model, m.params, Q, Wm, Wc, scale, POSE_ANGLES)
    x_fast, P_fast, s_fast = pose.ukf_predict(tuple(x), pose.sym6(P), u[0], u[1], 0.05, pose.sym6(Q), tuple(Wm), tuple(Wc), scale)
    assert s_fast == s_gen == 0
    np.testing.assert_allclose(x_fast, x_gen, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=1e-11, atol=1e-14)
    x_gen, P_gen, s_gen = ukf_update(x, P, z, pose_measurement, m.params, R, Wm, Wc, scale, POSE_ANGLES, POSE_ANGLES, NO_GATE)
    x_fast, P_fast, s_fast = pose.ukf_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), tuple(Wm), tuple(Wc), scale, np.inf)
    assert s_fast == s_gen  # USED, plus REPAIRED where the wrapped points left P near singular
    # rounding only: the subtraction P - K S K^T loses digits relative to the size of P
    size = max(1.0, np.abs(P).max())
    np.testing.assert_allclose(np.subtract(x_fast, x_gen), 0.0, atol=1e-12 * size)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=0, atol=1e-11 * size)


def test_the_ukf_update_takes_the_sigma_point_form_when_the_heading_spread_is_wide():
    P = np.diag([0.1, 0.1, 4.0])  # points 4 rad either side of the mean: their headings wrap
    Wm, Wc, scale = SigmaPoints().weights(3)
    assert scale * P[2, 2] > pose.SHORTCUT_SPREAD**2
    x, z, R = np.array([0.0, 0.0, 3.0]), np.array([0.1, 0.0, -3.0]), np.eye(3) * 0.01
    x_gen, P_gen, _ = ukf_update(x, P, z, pose_measurement, np.zeros(0), R, Wm, Wc, scale, POSE_ANGLES, POSE_ANGLES, NO_GATE)
    x_fast, P_fast, _ = pose.ukf_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), tuple(Wm), tuple(Wc), scale, np.inf)
    np.testing.assert_allclose(x_fast, x_gen, atol=1e-12)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), atol=1e-12)
    x_kf, _, _ = pose.correct(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), np.inf)
    assert abs(x_kf[2] - x_gen[2]) > 1e-3  # the points' headings wrapped: the Kalman form would differ here


@given(st.integers(0, 2**32 - 1))
def test_the_pose_ekf_kernels_equal_the_general_ones(seed):
    rng = np.random.default_rng(seed)
    x = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
    P, Q, R = _covariance(rng, 0.3), _covariance(rng, 0.01), _covariance(rng, 0.05)
    u, z = rng.normal(size=2), x + rng.normal(size=3) * 0.1
    x_gen, P_gen, _ = ekf_predict(x, P, u, 0.05, unicycle_model, unicycle_jacobian, np.zeros(0), Q)
    x_fast, P_fast, _ = pose.ekf_predict(tuple(x), pose.sym6(P), u[0], u[1], 0.05, pose.sym6(Q))
    np.testing.assert_allclose(x_fast, x_gen, atol=1e-13)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=1e-12, atol=1e-15)
    x_gen, P_gen, _ = ekf_update(x, P, z, pose_measurement, pose_measurement_jacobian, np.zeros(0), R, POSE_ANGLES, POSE_ANGLES, NO_GATE)
    x_fast, P_fast, _ = pose.correct(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), np.inf)
    np.testing.assert_allclose(x_fast, x_gen, atol=1e-12)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=1e-10, atol=1e-14)


@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 2.0), st.sampled_from(["ukf", "ekf"]))
def test_the_pose_innovations_equal_the_general_ones(seed, spread, kind):
    """``innovation`` of the filter objects on the thesis's model (pose kernels) and on the same model
    given as a user would (general kernels): the Kalman form, the UKF's sigma-point form beyond
    ``SHORTCUT_SPREAD``, and NaN components, which give NaN in y and leave S whole."""
    rng = np.random.default_rng(seed)
    runs = 4
    x = np.column_stack([rng.normal(size=runs), rng.normal(size=runs), rng.uniform(-np.pi, np.pi, runs)])
    P = np.stack([_covariance(rng, spread) for _ in range(runs)])
    z = x + rng.normal(size=(runs, 3)) * 0.1
    z[1, 1] = np.nan
    z[2] = np.nan
    build = UnscentedKalmanFilter if kind == "ukf" else ExtendedKalmanFilter
    fast = build(Q=1e-4, R=_covariance(rng, 0.05))
    general = build(model=_user_pose_model(), Q=fast.Q, R=fast.R)
    assert fast._pose and not general._pose
    (y_fast, S_fast), (y_gen, S_gen) = fast.innovation(x, P, z), general.innovation(x, P, z)
    assert np.array_equal(np.isnan(y_fast), np.isnan(z)) and np.array_equal(np.isnan(y_gen), np.isnan(z))
    size = max(1.0, np.abs(P).max())
    np.testing.assert_allclose(y_fast, y_gen, rtol=0, atol=1e-12 * size)
    np.testing.assert_allclose(S_fast, S_gen, rtol=0, atol=1e-12 * size)


@pytest.mark.parametrize(("name", "filter_type"), [("circle-noise", "ukf"), ("line-noise", "ekf")])
def test_the_compiled_loop_equals_the_general_kernels_step_by_step(name, filter_type):
    """The user-model route (FunctionType kernels) fed the compiled run's commands and measurements."""
    sc = biotrack.load_scenario(name, {"T": 3.0, "filter.type": filter_type})
    r = biotrack.simulate(sc, runs=3, seed=2)
    kind = UnscentedKalmanFilter if filter_type == "ukf" else ExtendedKalmanFilter
    general = kind(model=_user_pose_model(), Q=sc.noise.Q_matrix, R=sc.noise.R_matrix)
    assert not general._pose and not loop.supports(sc, sc.controller.build(), general)
    x, P = r.estimate[:, 0], r.covariance[:, 0]
    for k in range(sc.steps):
        x, P = general.predict(x, P, np.stack([r.v[:, k], r.w[:, k]], axis=1), sc.dt)
        x, P = general.update(x, P, r.measurement[:, k + 1])
        np.testing.assert_allclose(x, r.estimate[:, k + 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(P, r.covariance[:, k + 1], rtol=1e-9, atol=1e-16)


def test_the_gate_and_the_repair_in_the_pose_kernels():
    Wm, Wc, scale = SigmaPoints().weights(3)
    x, P, R = (0.0, 0.0, 0.0), pose.sym6(np.eye(3) * 1e-4), pose.sym6(np.eye(3) * 1e-4)
    far = (1.0, 0.0, 0.0)  # 70 sigma away
    assert pose.ukf_update(x, P, far, R, tuple(Wm), tuple(Wc), scale, 11.34) == (x, P, REJECTED)
    assert pose.ukf_update(x, P, far, R, tuple(Wm), tuple(Wc), scale, np.inf)[2] == USED
    broken = (1e-4, 2e-4, 0.0, 1e-4, 0.0, 1e-4)  # not positive definite
    x_new, P_new, status = pose.ukf_predict(x, broken, 1.0, 0.0, 0.01, R, tuple(Wm), tuple(Wc), scale)
    assert status == REPAIRED and pose._positive_definite(P_new)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [("circle-noise", {}), ("line-noise", {"controller.type": "backstepping", "filter.type": "ekf"}), ("ellipse", {}), ("high-noise", {"filter.type": "none"})],
)
def test_streaming_metrics_equal_the_metrics_of_the_full_histories(name, overrides):
    sc = biotrack.load_scenario(name, {"T": 2.0, **overrides})
    full = biotrack.simulate(sc, runs=[0, 4, 9], seed=3).metrics().per_run
    streamed = biotrack.simulate_metrics(sc, runs=[0, 4, 9], seed=3).per_run
    assert streamed.keys() == full.keys()
    assert list(streamed) == list(METRICS)  # every metric has its streaming kernel
    for key in full:
        np.testing.assert_allclose(streamed[key], full[key], rtol=1e-12, atol=1e-15, err_msg=key)


def test_streaming_memory_grows_with_runs_not_steps():
    sc = biotrack.load_scenario("line-noise", {"T": 2.0})
    biotrack.simulate_metrics(sc, runs=2)
    tracemalloc.start()
    biotrack.simulate_metrics(sc, runs=20_000)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20_000 * 400  # the histories would take 20000 * 201 * 18 * 8 bytes = 579 MB


def test_threads_do_not_change_a_single_bit(monkeypatch):
    sc = biotrack.load_scenario("circle-noise", {"T": 1.0})
    monkeypatch.setenv("BIOTRACK_THREADS", "1")
    one = biotrack.simulate(sc, runs=7, seed=5)
    monkeypatch.setenv("BIOTRACK_THREADS", "3")
    three = biotrack.simulate(sc, runs=7, seed=5)
    for f in ("true_pose", "estimate", "covariance", "v", "w"):
        assert np.array_equal(getattr(one, f), getattr(three, f)), f
    monkeypatch.setenv("BIOTRACK_THREADS", "zero")
    with pytest.raises(ValueError, match="BIOTRACK_THREADS must be an integer >= 1"):
        biotrack.simulate(sc)


def test_components_the_loop_lacks_run_through_the_python_loop():
    sc = biotrack.load_scenario("line-noise", {"T": 1.0, "faults.dropout_probability": 0.1})
    assert not loop.supports(sc, sc.controller.build(), sc.filter.build(sc.noise))
    r = biotrack.simulate(sc, runs=2)
    m = biotrack.simulate_metrics(sc, runs=2, chunk=1)
    for key, values in r.metrics().per_run.items():
        np.testing.assert_array_equal(m.per_run[key], values, err_msg=key)


@pytest.mark.parametrize(
    "controller",
    [
        {"controller.type": "sliding_mode", "controller.switching": "sign"},
        {"controller.type": "sliding_mode", "controller.switching": "saturation", "limits.dv_max": 3.0},
        {"controller.type": "feedback_linearization", "controller.soft_start_tau": 0.5},
    ],
)
@pytest.mark.parametrize("filter_type", ["ukf", "ekf", "none"])
def test_the_other_laws_run_compiled_as_they_run_through_the_python_loop(controller, filter_type):
    """Sliding mode and feedback linearisation in the compiled loop give the Python loop's numbers, which
    a subclass of the controller (a type the compiled loop does not know) runs through."""
    sc = biotrack.load_scenario("circle-noise", {"T": 2.0, "filter.type": filter_type, **controller})
    ctrl = sc.controller.build()
    twin = type("Twin", (type(ctrl),), {})(**{f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl)})
    assert loop.supports(sc, ctrl, sc.filter.build(sc.noise)) and not loop.supports(sc, twin, sc.filter.build(sc.noise))
    compiled, python = biotrack.simulate(sc, runs=3), biotrack.simulate(sc, runs=3, controller=twin)
    for f in ("true_pose", "measurement", "estimate", "covariance", "v", "w"):
        np.testing.assert_allclose(getattr(compiled, f), getattr(python, f), rtol=0, atol=1e-12, err_msg=f)
    m = biotrack.simulate_metrics(sc, runs=3)
    for key, values in python.metrics().per_run.items():
        np.testing.assert_allclose(m.per_run[key], values, rtol=1e-12, atol=1e-12, err_msg=key)
