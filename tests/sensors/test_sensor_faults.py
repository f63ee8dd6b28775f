"""The sensor faults on the sensors of their own (position, landmarks, a pose at a rate): what each fault does
to a reading, in closed form against the same run without it, their rates, and the compiled loop against
the objects. The thesis's sensor's faults are tests/sensors/test_faults.py's.

Counts of Bernoulli(p) events over N trials must lie within 4 binomial standard deviations of N p."""

import dataclasses

import numpy as np
import pytest

import biotrack
from biotrack.sensors import landmarks
from biotrack.sensors.faults import BIAS, DROPOUT, OUTLIER, STUCK

EVERY_FAULT = {"faults.dropout_probability": 0.2, "faults.outlier_probability": 0.1, "faults.outlier_size": 0.3, "faults.bias_from": 2.0,
               "faults.bias": [0.1, -0.05, 0.05], "faults.stuck_from": 5.0, "faults.stuck_duration": 1.0}
RUNS = [0, 3, 17]


def _object_twin(component):
    """The component as an instance of a subclass the compiled loop does not know: the objects run it."""
    twin = type("Own" + type(component).__name__, (type(component),), {})
    return twin(**{f.name: getattr(component, f.name) for f in dataclasses.fields(component)})


def _within_binomial(count, trials, p, sigmas=4.0):
    return abs(count - trials * p) <= sigmas * np.sqrt(trials * p * (1 - p))


def _due(sc):
    return sc.sensor.due(sc.steps, sc.dt)


@pytest.mark.parametrize(("name", "keys"), [
    ("circle-landmarks", {}),
    ("line-position", {}),
    ("line-noise", {"sensor.rate": 20.0}),
    ("circle-landmarks", {"sensor.delay": 0.05}),  # a late sensor: the faults are those of the reading when taken
])
def test_the_compiled_loop_injects_the_faults_of_every_sensor_as_the_objects_do(name, keys):
    sc = biotrack.load_scenario(name, {**EVERY_FAULT, **keys})
    compiled = biotrack.simulate(sc, runs=RUNS)
    objects = biotrack.simulate(sc, runs=RUNS, controller=_object_twin(sc.controller.build()))
    for field in ("true_pose", "estimate", "covariance", "v", "w", "readings"):
        np.testing.assert_allclose(getattr(compiled, field), getattr(objects, field), rtol=0, atol=1e-12, err_msg=field)
    np.testing.assert_array_equal(compiled.injected_faults, objects.injected_faults)
    np.testing.assert_array_equal(compiled.measurement_status, objects.measurement_status)
    flags = compiled.injected_faults
    assert not flags[:, ~_due(sc)].any() and not flags[:, 0].any()  # only readings taken, never the first
    for flag in (BIAS, OUTLIER, STUCK, DROPOUT):
        assert (flags & flag).any()
    alone = biotrack.simulate(sc, runs=[17])  # a run's faults are its own, in any batch
    np.testing.assert_array_equal(alone.injected_faults[0], flags[2])
    np.testing.assert_array_equal(alone.readings[0], compiled.readings[2])


def _first_faulted(keys, name):
    """The runs of the scenario with and without the faults, and the first reading after time 0 they fault."""
    sc = biotrack.load_scenario(name, keys)
    faulted, clean = biotrack.simulate(sc, runs=RUNS), biotrack.simulate(biotrack.load_scenario(name), runs=RUNS)
    k = np.flatnonzero(faulted.injected_faults.any(axis=0))[0]
    np.testing.assert_array_equal(faulted.true_pose[:, : k + 1], clean.true_pose[:, : k + 1])  # the same robot up to there
    return faulted, clean, k


def test_a_bias_offsets_the_position_the_sensor_reads_and_leaves_its_noise_as_it_was():
    faulted, clean, k = _first_faulted({"faults.bias_from": 2.0, "faults.bias": [0.3, -0.2, 0.1]}, "line-position")
    assert faulted.time[k] >= 2.0 > faulted.time[k - 1] and (faulted.injected_faults[:, k] == BIAS).all()
    np.testing.assert_allclose(faulted.readings[:, k, 0] - clean.readings[:, k, 0], [[0.3, -0.2]] * len(RUNS), rtol=0, atol=1e-12)


def test_a_bias_on_the_landmark_sensor_reads_the_map_from_the_offset_pose():
    bias = np.array([0.2, -0.1, 0.05])
    faulted, clean, k = _first_faulted({"faults.bias_from": 3.0, "faults.bias": bias.tolist()}, "circle-landmarks")
    marks = np.asarray(biotrack.load_scenario("circle-landmarks").sensor.landmarks)
    for i in range(len(RUNS)):
        true, offset = faulted.true_pose[i, k], faulted.true_pose[i, k] + bias
        for j, (lx, ly) in enumerate(marks):
            noise = clean.readings[i, k, j] - np.array(landmarks.range_bearing(*true, lx, ly))
            expected = np.array(landmarks.range_bearing(*offset, lx, ly)) + noise
            expected[1] = np.angle(np.exp(1j * expected[1]))
            np.testing.assert_allclose(faulted.readings[i, k, j], expected, rtol=0, atol=1e-12)


def test_dropouts_and_outliers_come_at_their_probabilities_among_the_readings_taken():
    sc = biotrack.load_scenario("circle-landmarks", {"faults.dropout_probability": 0.2, "faults.outlier_probability": 0.1,
                                                     "faults.outlier_size": 0.5, "T": 60.0})
    r = biotrack.simulate(sc, runs=range(20))
    due = _due(sc)
    due[0] = False
    flags, readings = r.injected_faults[:, due], r.readings[:, due]
    trials = flags.size
    dropped = (flags & DROPOUT) != 0
    assert _within_binomial(dropped.sum(), trials, 0.2) and _within_binomial(((flags & OUTLIER) != 0).sum(), trials, 0.1)
    assert np.isnan(readings[dropped]).all() and not np.isnan(readings[~dropped]).all(axis=(1, 2)).any()  # every landmark is in view


def test_a_stuck_sensor_repeats_its_last_reading_before_stuck_from():
    sc = biotrack.load_scenario("line-position", {"faults.stuck_from": 4.05, "faults.stuck_duration": 1.0})
    r = biotrack.simulate(sc, runs=RUNS)
    due = _due(sc)
    stuck = (r.injected_faults & STUCK) != 0
    window = (r.time >= 4.05) & (r.time < 5.05)
    np.testing.assert_array_equal(stuck, np.broadcast_to(window & due, stuck.shape))
    last = np.flatnonzero(due & (r.time < 4.05))[-1]
    assert np.isclose(r.time[last], 4.0)
    for k in np.flatnonzero(window & due):
        np.testing.assert_array_equal(r.readings[:, k], r.readings[:, last])
    after = np.flatnonzero(due & (r.time >= 5.05))[0]
    assert not np.array_equal(r.readings[:, after], r.readings[:, last])
    assert (r.measurement_status[:, window & due] & biotrack.StepStatus.USED).all()  # a stuck sensor is not a missing one


def test_with_faults_the_gated_filter_keeps_the_landmark_robot_on_its_path():
    """Outliers the gate refuses and dropouts the filter predicts through: the tracking stays within a few
    times its error without faults, where the filter without a gate is led away."""
    faults = {"faults.outlier_probability": 0.1, "faults.outlier_size": 1.0, "faults.dropout_probability": 0.3}
    gate = {"filter.gate_probability": 0.999}

    def summary(keys):
        return biotrack.simulate_metrics(biotrack.load_scenario("circle-landmarks", keys), runs=20).summary()

    clean, gated, ungated = summary(gate), summary({**gate, **faults}), summary(faults)
    error = {name: s["steady_tracking_rmse"]["mean"] for name, s in (("clean", clean), ("gated", gated), ("ungated", ungated))}
    assert error["gated"] < 1.5 * error["clean"] and error["ungated"] > 2 * error["gated"]
    assert gated["measurements_rejected"]["mean"] > 1
