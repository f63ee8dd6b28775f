"""The Tracker's asynchronous form: ``update(t, z, sensor=...)``, ``predict(t, u)`` and ``command(t)``,
for readings at their own times and of any sensor, against ``step`` and against the batch loop."""

import numpy as np
import pytest

import biotrack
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


def test_step_is_update_then_command_and_a_compiled_tracker_hands_its_state_over():
    r = biotrack.simulate("line-noise", runs=[1])
    stepped = biotrack.Tracker.from_scenario("line-noise")
    halves = biotrack.Tracker.from_scenario("line-noise")
    assert stepped.compiled and halves.compiled
    for k in range(300):
        t, z = r.time[k], r.measurement[0, k]
        a = stepped.step(t, z)
        if k < 100:
            b = halves.step(t, z)  # compiled, then handed to the objects at the first update
        else:
            halves.update(t, z)
            b = halves.command(t)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(halves.estimate, stepped.estimate, rtol=0, atol=1e-12)
    assert not halves.compiled and stepped.compiled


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
    with pytest.raises(ValueError, match="t must not go back"):
        tracker.update(0.05, np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="u must be an input .v, w."):
        tracker.predict(0.2, u=(1.0, np.nan))
    with pytest.raises(ValueError, match="sensor.delay is the simulated sensor's"):
        biotrack.Tracker.from_scenario(biotrack.load_scenario("circle-landmarks", {"sensor.delay": 0.1}))
    with pytest.raises(ValueError, match="give the start pose"):
        biotrack.Tracker(biotrack.load_scenario("circle-landmarks").reference, biotrack.control.Bioinspired(), sensor=SensorConfig(type="position", R=1e-4))


def test_update_with_the_readings_own_R_is_the_filter_with_that_R():
    """``update(t, z, R=...)`` (a localizer's pose with its covariance) fuses as a tracker whose filter has R."""
    import dataclasses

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
