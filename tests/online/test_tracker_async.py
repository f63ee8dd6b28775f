"""The Tracker's asynchronous form: ``update(t, z, sensor=...)``, ``predict(t, u)`` and ``command(t)``,
for readings at their own times and of any sensor, against ``step`` and against the batch loop."""

import dataclasses
import math
import warnings

import numpy as np
import pytest

import biotrack
from biotrack.estimation import BadCovarianceError
from biotrack.sensors import SensorConfig


def _drive(tracker, result, run, steps):
    commands, estimates = [], []
    for k in range(steps):
        t = result.time[k]
        tracker.update(t, result.readings[run, k] if result.readings is not None else result.measurement[run, k])
        commands.append(tracker.command(t))
        estimates.append(tracker.estimate)
    return np.array(commands), np.array(estimates)


@pytest.mark.parametrize("name", ["circle-landmarks", "line-position", "line-landmarks"])
def test_fed_the_readings_of_a_run_the_tracker_gives_its_commands_and_estimates(name):
    r = biotrack.simulate(name, runs=[2])
    tracker = biotrack.Tracker.from_scenario(name, gate_probability=None)
    u, x = _drive(tracker, r, 0, r.steps)
    np.testing.assert_allclose(u[:, 0], r.v[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(u[:, 1], r.w[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(x, r.estimate[0, : r.steps], rtol=0, atol=1e-9)


def test_step_is_update_then_command_and_the_asynchronous_calls_stay_compiled():
    r = biotrack.simulate("line-noise", runs=[1])
    stepped = biotrack.Tracker.from_scenario("line-noise")
    halves = biotrack.Tracker.from_scenario("line-noise")
    assert stepped.compiled and halves.compiled
    for k in range(300):
        t, z = r.time[k], r.measurement[0, k]
        a = stepped.step(t, z)
        if k < 100:
            b = halves.step(t, z)
        else:
            halves.update(t, z)
            b = halves.command(t)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(halves.estimate, stepped.estimate, rtol=0, atol=1e-12)
    assert halves.compiled and stepped.compiled


# ---- the compiled calls against the objects ------------------------------------------------------

GPS = SensorConfig(type="position", R=[4e-4, 9e-4])


def _objects_twin(tracker):
    """The same tracker through the component objects (``compiled=False``)."""
    other = biotrack.Tracker(tracker.reference, tracker.controller, tracker.filter, tracker.covariance, tracker.dt, tracker.limits,
                             tracker.seed, None, tracker.reacquire_after, sensor=tracker.sensor, start=tracker.start, compiled=False,
                             history=tracker.history)
    assert tracker.compiled and not other.compiled
    return other


def _same(a, b, got_a, got_b):
    """The two trackers' answers and states agree: statuses and stops exactly, numbers to 1e-12."""
    assert type(got_a) is type(got_b)
    if isinstance(got_a, tuple) and isinstance(got_a[0], type):  # an error: its kind and message
        assert got_a == got_b
    elif isinstance(got_a, tuple):
        assert all(type(u) is float for u in got_a)
        np.testing.assert_allclose(got_a, got_b, rtol=0, atol=1e-12)
    elif got_a is not None and not isinstance(got_a, biotrack.StepStatus):
        np.testing.assert_allclose(got_a, got_b, rtol=0, atol=1e-12)
    else:
        assert got_a == got_b
    assert a.status == b.status and a.stopped == b.stopped
    assert (a.estimate is None) == (b.estimate is None)
    if a.estimate is not None:
        np.testing.assert_allclose(a.estimate, b.estimate, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=0, atol=1e-12)


def _call(tracker, call):
    """One call of a schedule: ("predict", t, u), ("update", t, z, sensor, R) or ("command", t); an error is an answer too."""
    name, t, *rest = call
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            got = getattr(tracker, name)(t, *rest)
        return got, [(w.category, str(w.message)) for w in seen]
    except (ValueError, BadCovarianceError) as error:
        return (type(error), str(error)), []


def _schedule(sc, r, steps, rng, extra_sensor=None, R=None):
    """The readings of a simulated run at their own times, with odometry predictions, commands at other times
    and sometimes none, a reading missed now and then (or one of its components), another sensor's fixes, a
    reading with its own R."""
    z = r.readings[0] if r.readings is not None else r.measurement[0]
    calls = []
    for k in range(steps):
        t = float(r.time[k])
        if rng.random() < 0.3:
            calls.append(("predict", t - 0.3 * sc.dt, (float(r.v[0, k - 1]) * 1.02, float(r.w[0, k - 1])) if k else None))
        reading = z[k].copy()
        if rng.random() < 0.1:
            reading[...] = np.nan
        elif rng.random() < 0.1:  # one component of one part missing: a range without its bearing, an x without its y
            parts = reading.reshape(-1, reading.shape[-1])  # a view: (1, 3) for a pose
            parts[rng.integers(len(parts)), rng.integers(parts.shape[1])] = np.nan
        calls.append(("update", t, reading, None, R if R is not None and rng.random() < 0.2 else None))
        if extra_sensor is not None and k % 5 == 2:
            calls.append(("update", t, r.true_pose[0, k, :2] + rng.normal(0, 0.02, 2), extra_sensor, None))
        if rng.random() < 0.8:
            calls.append(("command", t + (0.0 if rng.random() < 0.5 else 0.4 * sc.dt)))
    return calls


@pytest.mark.parametrize("name, filt", [("circle-landmarks", "ukf"), ("circle-landmarks", "ekf"), ("line-position", "ukf"),
                                        ("line-position", "ekf"), ("circle-noise", "ukf"), ("circle-noise", "ekf"), ("circle-noise", "none")])
def test_the_compiled_predict_update_and_command_give_the_objects_numbers(name, filt):
    """Each asynchronous call of a compiled tracker is one kernel call (``online.predict``, ``update``, ``command``),
    for the pose, position and landmark sensors: the same answers, statuses, warnings, errors and states as the
    objects, on schedules of readings at their own times."""
    sc = biotrack.load_scenario(name, {"filter.type": filt, "limits.dv_max": 2.0, "limits.dw_max": 8.0})
    r = biotrack.simulate(name, runs=[0])  # the readings (of the scenario's own loop: no variant of the loop to compile)
    compiled = biotrack.Tracker.from_scenario(sc)
    objects = _objects_twin(compiled)
    rng = np.random.default_rng(7)
    R = np.diag([1e-4, 2e-4, 1e-3]) if sc.sensor.type == "pose" else np.diag([4e-3, 1e-3])
    extra = GPS if filt != "none" else None
    calls = _schedule(sc, r, 250, rng, extra, R if filt != "none" else None)
    at = next(i for i in range(5, len(calls)) if calls[i][0] == "update") + 1
    calls[at:at] = [("update", calls[at - 1][1] - 0.5, calls[at - 1][2], None, None),  # refused alike, changing nothing: a time
                    ("predict", math.nan, None), ("command", -math.inf)]  # gone back, not a time
    errors = 0
    for call in calls:
        (got, warned), (expected, warned_objects) = _call(compiled, call), _call(objects, call)
        assert warned == warned_objects
        _same(compiled, objects, got, expected)
        errors += isinstance(got, tuple) and isinstance(got[0], type)
    assert errors == 3
    assert compiled.compiled


def test_several_sensors_on_one_tracker_and_a_prediction_from_odometry():
    gps = SensorConfig(type="position", R=1e-4)
    tracker = biotrack.Tracker.from_scenario("circle-landmarks", gate_probability=None)
    tracker.update(0.0, np.full((5, 2), np.nan))
    assert tracker.status == biotrack.StepStatus.MISSING
    start = tracker.estimate
    before = tracker.predict(0.5, u=(1.0, 0.0))
    np.testing.assert_allclose(before, start + [0.5 * np.cos(start[2]), 0.5 * np.sin(start[2]), 0.0], atol=2e-4)  # the UKF's mean: 0.5 E[cos]
    P = tracker.covariance
    assert tracker.update(0.5, before[:2] + [0.02, 0.0], sensor=gps) == biotrack.StepStatus.USED
    assert 0 < tracker.estimate[0] - before[0] < 0.02 and np.trace(tracker.covariance[:2, :2]) < np.trace(P[:2, :2])


def test_the_asynchronous_calls_refuse_what_they_cannot_take_naming_it():
    tracker = biotrack.Tracker.from_scenario("circle-landmarks")
    with pytest.raises(ValueError, match="step.t, z. takes a pose; this tracker's landmarks sensor reads none"):
        tracker.step(0.0, [0.0, -0.8, 0.0])
    with pytest.raises(ValueError, match="z must be a reading of the landmarks sensor, 5 x 2 numbers"):
        tracker.update(0.0, [1.0, 2.0])
    tracker.update(0.1, np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="t must not go back"):  # no history kept: ``test_tracker_late``
        tracker.update(0.05, np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="u must be an input .v, w."):
        tracker.predict(0.2, u=(1.0, np.nan))
    with pytest.raises(ValueError, match="give the start pose"):
        biotrack.Tracker(biotrack.load_scenario("circle-landmarks").reference, biotrack.control.Bioinspired(), sensor=SensorConfig(type="position", R=1e-4))


def test_update_with_the_readings_own_R_is_the_filter_with_that_R():
    """``update(t, z, R=...)`` (a localizer's pose with its covariance) fuses as a tracker whose filter has R."""
    sc = biotrack.load_scenario("circle-noise")
    R = np.array([[4e-4, 1e-4, 0.0], [1e-4, 9e-4, 0.0], [0.0, 0.0, 2.5e-3]])
    given = biotrack.Tracker.from_scenario(sc)
    own = biotrack.Tracker(sc.reference, sc.controller.build(), dataclasses.replace(sc.build_filter(), R=R), sc.initial_covariance, sc.dt,
                           sc.limits, sc.seed)
    r = biotrack.simulate(sc, runs=[0])
    for k in range(0, 200, 4):  # a pose every 4 steps, the commands predicting between
        t = r.time[k]
        if k:
            u = (r.v[0, k - 1], r.w[0, k - 1])
            for tracker in (given, own):
                tracker.predict(t, u)
        assert given.update(t, r.measurement[0, k], R=R) == own.update(t, r.measurement[0, k])
        np.testing.assert_array_equal(given.estimate, own.estimate)
        np.testing.assert_array_equal(given.covariance, own.covariance)
    default = biotrack.Tracker.from_scenario(sc)  # and R matters: with the filter's own the estimate differs
    default.update(r.time[0], r.measurement[0, 0])
    default.predict(r.time[4], (r.v[0, 3], r.w[0, 3]))
    default.update(r.time[4], r.measurement[0, 4])
    fresh = biotrack.Tracker.from_scenario(sc)
    fresh.update(r.time[0], r.measurement[0, 0], R=R)
    fresh.predict(r.time[4], (r.v[0, 3], r.w[0, 3]))
    fresh.update(r.time[4], r.measurement[0, 4], R=R)
    assert not np.allclose(default.covariance, fresh.covariance)
    with pytest.raises(ValueError, match="R must be finite"):
        given.update(r.time[200], r.measurement[0, 200], R=np.full((3, 3), np.nan))


def test_update_predicts_with_the_last_input_given_not_the_last_command():
    """Once ``predict(t, u)`` has given an input (the odometry), ``update`` and ``command`` predict with it up to
    their time, not with the command last sent (which the robot may not follow); before one is given, with the command."""
    sc = biotrack.load_scenario("circle-noise")
    r = biotrack.simulate(sc, runs=[0])
    z0, z1 = r.measurement[0, 0], r.measurement[0, 10]
    odometry = (0.3, 0.1)
    fed, by_hand = biotrack.Tracker.from_scenario(sc, gate_probability=None), biotrack.Tracker.from_scenario(sc, gate_probability=None)
    for tracker in (fed, by_hand):
        tracker.update(0.0, z0)
        sent = tracker.command(0.0)
        tracker.predict(0.05, odometry)
    assert sent != odometry
    fed.update(0.1, z1)  # predicted over (0.05, 0.1] with the odometry
    by_hand.predict(0.1, odometry)
    by_hand.update(0.1, z1)
    np.testing.assert_array_equal(fed.estimate, by_hand.estimate)
    np.testing.assert_array_equal(fed.covariance, by_hand.covariance)
    commanded = biotrack.Tracker.from_scenario(sc, gate_probability=None)  # no input given: the command sent
    commanded.update(0.0, z0)
    u = commanded.command(0.0)
    by_command = biotrack.Tracker.from_scenario(sc, gate_probability=None)
    by_command.update(0.0, z0)
    by_command.command(0.0)
    by_command.predict(0.1, u)
    commanded.update(0.1, z1)
    by_command.update(0.1, z1)
    np.testing.assert_array_equal(commanded.estimate, by_command.estimate)


def test_a_pose_reading_on_a_landmark_filter_takes_its_R_through_the_objects_and_without_it_is_refused():
    """A localizer's pose given to a tracker whose filter reads landmarks: with its R the objects fuse it (the
    compiled tracker hands its state over, nothing lost); without, a ValueError that names R, the tracker as it was."""
    sc = biotrack.load_scenario("circle-landmarks")
    r = biotrack.simulate(sc, runs=[0])
    compiled = biotrack.Tracker.from_scenario(sc)
    objects = _objects_twin(compiled)
    calls = _schedule(sc, r, 120, np.random.default_rng(3))
    pose_fix = ("update", calls[60][1], r.true_pose[0, 40], SensorConfig(), np.diag([1e-4, 1e-4, 1e-3]))
    for i, call in enumerate(calls):
        if i == 60:
            for tracker in (compiled, objects):
                before = tracker.estimate, tracker.covariance
                with pytest.raises(ValueError, match=r"a pose reading needs its covariance R \(update\(t, z, R=...\)\)"):
                    tracker.update(*pose_fix[1:4])
                np.testing.assert_array_equal(tracker.estimate, before[0])
                np.testing.assert_array_equal(tracker.covariance, before[1])
            assert compiled.compiled
            _same(compiled, objects, _call(compiled, pose_fix)[0], _call(objects, pose_fix)[0])
            assert not compiled.compiled
        _same(compiled, objects, _call(compiled, call)[0], _call(objects, call)[0])


def test_a_correction_that_raises_changes_nothing_compiled_or_not():
    """``on_bad_covariance = "raise"`` and a P0 the filter must repair: the predict of the next update raises, and
    both trackers are left as they were (the compiled kernels write nothing on an error; the objects restore)."""
    sc = biotrack.load_scenario("circle-landmarks", {"filter.on_bad_covariance": "raise"})
    tracker = biotrack.Tracker(sc.reference, sc.controller.build(), sc.build_filter(), np.zeros((3, 3)), sc.dt, sc.limits,
                               sensor=sc.sensor, start=sc.start_estimate)
    twin = _objects_twin(tracker)
    for t in (tracker, twin):
        t.predict(0.0)
        with pytest.raises(BadCovarianceError):
            t.update(0.05, np.full((5, 2), np.nan))
        assert t.status is None
        np.testing.assert_array_equal(t.estimate, sc.start_estimate)
        with pytest.raises(BadCovarianceError):  # and again: the first left the time where it was
            t.command(0.05)
