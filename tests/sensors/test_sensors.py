"""The sensor kinds: h and its Jacobian, what a robot sees, the readings' statistics and timing, the
scenario's rules, and the filters on each kind (consistency on the landmark circle)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import biotrack
from biotrack.analysis.consistency import ChiSquareCheck, _normalised_squares
from biotrack.estimation.state import FilterState
from biotrack.geometry import pose_residual
from biotrack.sensors import Readings, SensorConfig, landmarks, position
from biotrack.sim import cycle

MAP = [[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0], [0.5, 0.5]]
coordinate = st.floats(-5, 5, allow_nan=False)


def _landmark_sensor(**keys):
    return SensorConfig(**{"type": "landmarks", "R": [1e-4, 1e-4], "landmarks": MAP, **keys})


@settings(max_examples=100, deadline=None)
@given(coordinate, coordinate, st.floats(-10, 10), coordinate, coordinate)
def test_the_landmark_jacobian_is_the_derivative_of_h(x, y, theta, lx, ly):
    pose, mark = np.array([x, y, theta]), np.array([lx, ly])
    if math.hypot(lx - x, ly - y) < 0.1:
        return
    J, eps = landmarks.H(pose, mark), 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        diff = landmarks.h(pose + d, mark) - landmarks.h(pose - d, mark)
        diff[1] = biotrack.geometry.wrap_angle(diff[1])
        np.testing.assert_allclose(diff / (2 * eps), J[:, i], rtol=1e-5, atol=1e-6)


def test_range_and_bearing_are_measured_from_the_heading_counter_clockwise():
    np.testing.assert_allclose(landmarks.h(np.array([1.0, 1.0, 0.5]), np.array([1.0, 3.0])), [2.0, math.pi / 2 - 0.5])
    assert landmarks.h(np.array([0.0, 0.0, 3.0]), np.array([-1.0, -0.01]))[1] == pytest.approx(biotrack.geometry.wrap_angle(math.atan2(-0.01, -1.0) - 3.0))
    np.testing.assert_array_equal(position.h(np.array([1.0, 2.0, 3.0]), np.zeros(0)), [1.0, 2.0])
    np.testing.assert_array_equal(position.H(np.array([1.0, 2.0, 3.0]), np.zeros(0)), [[1, 0, 0], [0, 1, 0]])


def test_a_landmark_is_seen_within_the_range_and_the_field_of_view_only():
    sensor = _landmark_sensor(max_range=2.1, field_of_view=math.pi / 2)
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [0.5, 0.5, 0.0], [-3.0, 0.0, 0.0]])
    seen = landmarks.readable(sensor, poses)
    np.testing.assert_array_equal(seen, [[True, False, False, False, True],    # ahead: (2, 0) and (0.5, 0.5) at 45 degrees
                                         [False, True, False, False, True],    # facing +y
                                         [True, False, False, False, False],   # on (0.5, 0.5), whose bearing is undefined: (2, 0) alone
                                         [False, False, True, False, False]])


def _unit_statistics(sensor, dof=0.0, runs=400, steps=1000, dt=0.01):
    r = Readings(sensor, sensor.R_matrix(None), dof, 0, np.arange(runs), steps, dt)
    return r


def test_white_readings_have_the_covariance_r():
    sensor = SensorConfig(type="position", R=[4e-4, 1e-4])
    r = _unit_statistics(sensor)
    poses = np.zeros((400, 3))
    errors = np.stack([r.read(k, poses)[:, 0] for k in range(0, 1001, 10)])  # (samples, runs, 2)
    var = errors.reshape(-1, 2).var(axis=0)
    n = errors.size // 2
    np.testing.assert_allclose(var, [4e-4, 1e-4], rtol=4 * math.sqrt(2 / n))  # 4 standard errors of a variance
    lag1 = np.mean(np.sum(errors[1:] * errors[:-1], axis=0) / np.sum(errors**2, axis=0), axis=0)
    assert np.all(np.abs(lag1) < 0.02)


@pytest.mark.parametrize("tau", [0.2, 1.0])
def test_gauss_markov_readings_keep_their_variance_and_have_a_lag_one_autocorrelation_of_exp_minus_dt_over_tau(tau):
    sensor = SensorConfig(type="position", R=1e-4, rate=5.0, correlation_time=tau)
    r = _unit_statistics(sensor, steps=2000)
    poses = np.zeros((400, 3))
    due = np.flatnonzero(r.due)
    assert np.all(np.diff(due) == 20)  # 5 Hz at dt 0.01
    errors = np.stack([r.read(k, poses)[:, 0, 0] for k in due])  # (samples, runs)
    a = math.exp(-0.2 / tau)
    np.testing.assert_allclose(errors.var(), 1e-4, rtol=0.05)
    lag1 = np.sum(errors[1:] * errors[:-1]) / np.sum(errors[:-1] ** 2)
    assert lag1 == pytest.approx(a, abs=0.02)


def test_student_t_readings_have_the_covariance_r_and_heavy_tails():
    sensor = SensorConfig(type="position", R=1e-4)
    r = _unit_statistics(sensor, dof=8.0)
    poses = np.zeros((400, 3))
    e = np.stack([r.read(k, poses)[:, 0, 0] for k in range(1001)]).ravel() / 1e-2
    assert e.var() == pytest.approx(1.0, rel=0.03)
    kurtosis = np.mean(e**4) / e.var() ** 2
    assert kurtosis == pytest.approx(3 + 6 / (8 - 4), rel=0.1)  # a Student-t's with 8 degrees of freedom: 4.5 (a Gaussian's: 3)


def test_range_errors_grow_with_range_by_the_slope():
    sensor = SensorConfig(type="landmarks", R=[1e-4, 1e-6], landmarks=[[1.0, 0.0], [5.0, 0.0]], range_std_slope=0.02)
    r = _unit_statistics(sensor)
    poses = np.zeros((400, 3))
    z = np.stack([r.read(k, poses) for k in range(1001)])  # (steps, runs, landmarks, 2)
    std = (z[..., 0] - [1.0, 5.0]).reshape(-1, 2).std(axis=0)
    np.testing.assert_allclose(std, [0.01 + 0.02 * 1.0, 0.01 + 0.02 * 5.0], rtol=0.02)


def test_a_run_reads_the_same_alone_as_in_any_batch():
    sensor = _landmark_sensor(rate=5.0, correlation_time=0.5)
    poses = np.tile([0.1, -0.2, 0.3], (3, 1))
    batch = Readings(sensor, sensor.R_matrix(None), 6.0, 11, [0, 5, 9], 100, 0.01)
    alone = Readings(sensor, sensor.R_matrix(None), 6.0, 11, [5], 100, 0.01)
    for k in range(0, 101, 20):
        np.testing.assert_array_equal(batch.read(k, poses)[1], alone.read(k, poses[:1])[0])


def test_a_sensor_samples_on_its_own_clock():
    assert np.flatnonzero(SensorConfig(rate=30.0).due(10, 0.01)).tolist() == [0, 4, 7, 10]  # 0, 1/30, 2/30, 3/30 s
    assert SensorConfig().due(3, 0.01).all()


@pytest.mark.parametrize(("keys", "message"), [
    ({"sensor.type": "sonar"}, "sensor.type must be one of pose, position, landmarks, got 'sonar'"),
    ({"sensor.R": 1e-4}, "sensor.R is the position and landmark sensors' noise; the pose sensor's is noise.R"),
    ({"sensor.type": "position"}, "sensor.R is required for the position sensor"),
    ({"sensor.type": "position", "sensor.R": [1e-4, -1.0]}, "sensor.R is a covariance"),
    ({"sensor.type": "landmarks", "sensor.R": [1e-4, 1e-4]}, "sensor.landmarks is required"),
    ({"sensor.type": "landmarks", "sensor.R": [1e-4, 1e-4], "sensor.landmarks": [[1, 2, 3]]}, r"sensor.landmarks\[0\] must be a landmark \[x, y\]"),
    ({"sensor.type": "landmarks", "sensor.R": [1e-4, 1e-4], "sensor.landmarks": MAP, "sensor.field_of_view": 7.0}, r"sensor.field_of_view must be an angle in \(0, 2"),
    ({"sensor.type": "landmarks", "sensor.R": [1e-4, 1e-4], "sensor.landmarks": MAP, "sensor.max_range": 0.0}, "sensor.max_range must be a range > 0"),
    ({"sensor.max_range": 3.0}, "sensor.max_range is read by the landmarks sensor only"),
    ({"sensor.rate": 200.0}, r"sensor.rate must be at most 1 / dt = 100 Hz"),
    ({"sensor.rate": -1.0}, "sensor.rate must be a rate >= 0"),
    ({"sensor.delay": 0.015}, "sensor.delay must be a whole number of steps dt"),
    ({"sensor.correlation_time": -1.0}, "sensor.correlation_time must be a time >= 0"),
    ({"sensor.type": "position", "sensor.R": 1e-4, "filter.type": "none"}, "the position sensor needs a filter"),
    ({"sensor.type": "position", "sensor.R": 1e-4, "filter.R": [1e-4, 1e-4, 1e-4]}, "filter.R must be a number, 2 variances or a 2x2 matrix"),
])
def test_a_bad_sensor_key_is_refused_naming_it(keys, message):
    with pytest.raises(ValueError, match=message):
        biotrack.load_scenario("circle-noise", keys)


def _nees(result):
    values = _normalised_squares(pose_residual(result.true_pose, result.estimate), result.covariance)
    return ChiSquareCheck.from_values(values, 3, 0.95)


@pytest.mark.parametrize(("filter_type", "keys"), [("ukf", {}), ("ekf", {}), ("ukf", {"sensor.delay": 0.1})])
def test_with_the_model_right_the_filters_are_consistent_on_the_landmark_circle(filter_type, keys):
    """200 runs, seed 0: the pooled NEES inside its 95% bound around 3 (allowing for the errors'
    correlation in time); white noise and the filter's R the sensor's. A late sensor fused at the time
    each reading was taken stays consistent (2.985 at 0.1 s, the on-time 2.988)."""
    check = _nees(biotrack.simulate(biotrack.load_scenario("circle-landmarks", {"filter.type": filter_type, **keys}), runs=200))
    assert check.pooled_lower_effective <= check.pooled <= check.pooled_upper_effective, check.pooled
    assert check.fraction_inside >= 0.85


def test_correlated_readings_fused_as_white_make_the_filter_overconfident():
    white = _nees(biotrack.simulate("circle-landmarks", runs=100))
    correlated = _nees(biotrack.simulate(biotrack.load_scenario("circle-landmarks", {"sensor.correlation_time": 1.0}), runs=100))
    assert correlated.pooled > 1.2 * white.pooled and correlated.pooled > correlated.pooled_upper_effective


def test_a_position_sensor_lets_the_filter_find_the_heading_through_the_motion():
    sc = biotrack.load_scenario("circle-position", {"disturbance.estimate_offset": [0.0, 0.0, 0.3], "filter.P0": [4e-4, 4e-4, 0.1]})
    r = biotrack.simulate(sc, runs=10)
    error = np.abs(biotrack.geometry.wrap_angle(r.estimate[..., 2] - r.true_pose[..., 2]))
    assert np.all(error[:, 0] == pytest.approx(0.3, abs=0.1)) and np.all(error[:, -100:] < 0.03)


def test_a_landmark_scenario_records_its_readings_and_reads_no_pose(tmp_path):
    r = biotrack.simulate(biotrack.load_scenario("line-landmarks", {"T": 2.0}), runs=2)
    assert r.readings.shape == (2, 201, 5, 2) and np.all(np.isnan(r.measurement))
    due = np.zeros(201, dtype=bool)
    due[::20] = True
    assert np.all(np.isnan(r.readings[:, ~due])) and np.any(np.isfinite(r.readings[:, due]))
    assert np.isnan(r.metrics().mean()["measurement_rmse"]) and np.all(np.isfinite(r.estimate))
    r.save(tmp_path / "r.npz")
    back = biotrack.SimResult.load(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.readings, r.readings)


def test_a_late_reading_is_fused_at_its_own_time():
    """With a delay of d steps, the belief at step s is the belief of the same readings on time at step
    s - d, predicted forward through the commands since."""
    sc = biotrack.load_scenario("circle-landmarks")
    filt = sc.build_filter()
    filters = cycle.sensor_filters(filt, sc.sensor)
    rng = np.random.default_rng(3)
    steps, d, dt, runs = 30, 4, 0.01, 3
    u = rng.uniform(0.2, 1.0, (steps, runs, 2))
    poses = np.tile([0.0, -0.8, 0.0], (runs, 1)) + rng.normal(0, 0.01, (runs, 3))
    reader = Readings(sc.sensor, sc.sensor.R_matrix(None), 0.0, 0, np.arange(runs), steps, dt)
    z = [reader.read(k, poses) for k in range(steps + 1)]
    start = FilterState(poses.copy(), np.tile(np.eye(3) * 1e-3, (runs, 1, 1)))
    on_time, late = cycle.SensorFusion(filters, 0, dt), cycle.SensorFusion(filters, d, dt)
    beliefs = [on_time.start(start, z[0])]
    late_beliefs = [late.start(start, z[0])]
    for s in range(1, steps + 1):
        beliefs.append(on_time.step(s, u[s - 1], z[s]))
        late_beliefs.append(late.step(s, u[s - 1], z[s]))
    for s in range(d, steps + 1):
        expected = beliefs[s - d]
        for k in range(s - d, s):
            expected = filt.predict_state(expected, u[k], dt)
        np.testing.assert_allclose(late_beliefs[s].x, expected.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(late_beliefs[s].P, expected.P, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ["circle-landmarks", "line-position"])
def test_a_trackers_step_takes_a_pose_and_says_what_takes_another_reading(name):
    tracker = biotrack.Tracker.from_scenario(name)
    with pytest.raises(ValueError, match="step.t, z. takes a pose; this tracker's .* sensor reads none: update.t, z. its readings"):
        tracker.step(0.0, [0.0, 0.0, 0.0])


def _object_twin(component):
    """The component as an instance of a subclass the compiled loop does not know: the objects run it."""
    twin = type("Own" + type(component).__name__, (type(component),), {})
    return twin(**{f.name: getattr(component, f.name) for f in dataclasses.fields(component)})


@pytest.mark.parametrize(("name", "keys"), [
    ("circle-landmarks", {}),
    ("circle-landmarks", {"filter.type": "ekf", "filter.gate_probability": 0.99}),
    ("line-position", {}),
    ("line-landmarks", {"sensor.correlation_time": 0.5, "sensor.range_std_slope": 0.01}),
    ("line-noise", {"sensor.rate": 20.0, "sensor.correlation_time": 0.2}),
    ("circle-landmarks", {"sensor.delay": 0.05}),  # a late sensor: the lagged belief and its rings
    ("line-position", {"sensor.delay": 0.3, "filter.input": "odometry"}),  # (the UKF: its loop is tests/gym/test_env.py's too)
    ("line-noise", {"sensor.rate": 20.0, "sensor.delay": 0.01}),  # the pose, a step late
])
def test_the_compiled_loop_reads_every_sensor_as_the_objects_do_to_1e_12(name, keys):
    sc = biotrack.load_scenario(name, keys)
    assert cycle.compiled_path(sc.controller.build(), sc.build_filter(), sc.plant, sensor=sc.sensor)
    compiled = biotrack.simulate(sc, runs=[0, 3, 17])
    objects = biotrack.simulate(sc, runs=[0, 3, 17], controller=_object_twin(sc.controller.build()))
    for field in ("true_pose", "estimate", "covariance", "v", "w", "readings", "measurement"):
        np.testing.assert_allclose(getattr(compiled, field), getattr(objects, field), rtol=0, atol=1e-12, err_msg=field)
    np.testing.assert_array_equal(compiled.measurement_status, objects.measurement_status)
    streamed = biotrack.simulate_metrics(sc, runs=[0, 3, 17]).per_run
    for metric, values in compiled.metrics().per_run.items():
        np.testing.assert_allclose(streamed[metric], values, rtol=1e-9, atol=1e-12, err_msg=metric)


def test_a_late_sensor_starts_from_the_prior_and_fuses_its_first_reading_when_it_arrives():
    """Until the first reading arrives (d steps on) the estimate is the start pose predicted with the
    commands, MISSING; at step d the reading of time 0 is fused (the landmarks' 5 Hz: the next at 20 + d)."""
    d = 5
    sc = biotrack.load_scenario("circle-landmarks", {"sensor.delay": d * 0.01})
    late = biotrack.simulate(sc, runs=[0, 1])
    on_time = biotrack.simulate(biotrack.load_scenario("circle-landmarks"), runs=[0, 1])
    assert np.all(late.measurement_status[:, :d] & biotrack.StepStatus.MISSING)
    for k in (d, 20 + d):
        assert not np.any(late.measurement_status[:, k] & biotrack.StepStatus.MISSING)
    assert np.all(late.measurement_status[:, d + 1:20 + d] & biotrack.StepStatus.MISSING)
    np.testing.assert_array_equal(late.estimate[:, 0], np.tile(sc.start_estimate, (2, 1)))
    np.testing.assert_array_equal(late.readings[:, 0], on_time.readings[:, 0])
    assert np.mean(late.metrics().per_run["estimation_rmse"]) > np.mean(on_time.metrics().per_run["estimation_rmse"])
