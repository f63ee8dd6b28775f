"""The wheel odometry as the filter's prediction input (``filter.input = "odometry"``): its statistics and
lag, the compiled loop against the objects, and what it buys on a robot that does not do as it is told."""

import dataclasses

import numpy as np
import pytest

import biotrack
from biotrack.noise.pcg64 import run_state, seed_words
from biotrack.sensors import odometry

LIMITED = {"plant.type": "limited", "plant.wheel_speed_max": 15.0, "plant.motor_tau": 0.1}


def _object_twin(component):
    twin = type("Own" + type(component).__name__, (type(component),), {})
    return twin(**{f.name: getattr(component, f.name) for f in dataclasses.fields(component)})


def test_the_odometry_is_the_executed_motion_lagged_scaled_and_noisy():
    p = odometry.OdometryConfig(scale=(1.1, 0.8), lag=0.03, noise=(4e-4, 1e-4)).params(0.01, 0.05, 0.3)
    runs, steps = 4000, 6
    gens = np.array([run_state(seed_words(0), i, odometry.STREAM) for i in range(runs)], dtype=np.uint64)
    ring = np.zeros((2 * 3 + 2, runs))
    nan = np.full(runs, np.nan)
    out = np.stack([odometry.measure_all(p, np.full(runs, 1.0 + k), np.full(runs, -k * 0.5), nan, nan, ring, k, gens) for k in range(steps)])
    mean = out.mean(axis=1)
    np.testing.assert_allclose(mean[:3], 0.0, atol=0.002)  # the robot at rest before its first step, 3 steps back
    np.testing.assert_allclose(mean[3:, 0], 1.1 * np.arange(1, 4), atol=0.002)
    np.testing.assert_allclose(mean[3:, 1], -0.8 * 0.5 * np.arange(0, 3), atol=0.001)
    np.testing.assert_allclose(out.var(axis=1).mean(axis=0), [4e-4, 1e-4], rtol=0.05)
    wheels = odometry.measure_all(p, np.ones(1), np.zeros(1), np.array([10.0]), np.array([12.0]), np.zeros((8, 1)), 3, gens[:1])
    assert wheels[0, 0] == pytest.approx(0.0, abs=0.1)  # 3 steps late: the wheels' motion not yet there
    executed = odometry.executed(p, 1.0, 0.0, 10.0, 12.0)
    assert executed == pytest.approx((0.05 * 11.0, 0.05 * 2.0 / 0.3))  # the wheels through the nominal geometry (2.53-2.54)


def test_an_odometry_that_reads_the_command_as_it_is_changes_nothing():
    base = biotrack.simulate("line-noise", runs=[0, 3])
    odo = biotrack.simulate(biotrack.load_scenario("line-noise", {"filter.input": "odometry"}), runs=[0, 3])
    np.testing.assert_array_equal(odo.estimate, base.estimate)
    np.testing.assert_array_equal(odo.v, base.v)


def test_the_compiled_loop_predicts_from_the_odometry_as_the_objects_do():
    """On a limited plant (the odometry from its wheels), miscalibrated, late and noisy (the thesis's sensor's
    compiled step with the odometry: ``test_an_odometry_that_reads_the_command_as_it_is_changes_nothing``)."""
    keys = {**LIMITED, "odometry.scale": [1.05, 0.9], "odometry.lag": 0.03, "odometry.noise": [1e-4, 1e-3]}
    sc = biotrack.load_scenario("circle-landmarks", {**keys, "filter.input": "odometry"})
    compiled = biotrack.simulate(sc, runs=[0, 3])
    objects = biotrack.simulate(sc, runs=[0, 3], controller=_object_twin(sc.controller.build()))
    for field in ("true_pose", "estimate", "covariance", "v", "w"):
        np.testing.assert_allclose(getattr(compiled, field), getattr(objects, field), rtol=0, atol=1e-12, err_msg=field)


def test_on_a_robot_at_its_limits_the_odometry_keeps_the_estimate_where_the_command_loses_it():
    """Wheels held to 15 rad/s (0.75 m/s) behind a 0.1 s motor lag: the command says 1 m/s, the wheels do less
    (200 runs: 0.193 m predicting with the command, 0.007 m with the odometry)."""
    rmse = {inp: biotrack.simulate_metrics(biotrack.load_scenario("circle-landmarks", {**LIMITED, "filter.input": inp}), runs=50).mean()["estimation_rmse"]
            for inp in ("command", "odometry")}
    assert rmse["odometry"] < 0.1 * rmse["command"], rmse


@pytest.mark.parametrize(("keys", "message"), [
    ({"filter.input": "wheels"}, "filter.input must be one of command, odometry"),
    ({"filter.input": "odometry", "filter.type": "none"}, "filter.input 'odometry' is what a filter predicts with"),
    ({"odometry.lag": 0.015}, "odometry.lag must be a whole number of steps"),
    ({"odometry.scale": [1.0]}, r"odometry.scale must be two scales \[s_v, s_w\]"),
    ({"odometry.noise": [-1.0, 0.0]}, r"odometry.noise must be two variances \[var_v, var_w\] >= 0"),
])
def test_a_bad_odometry_key_is_refused_naming_it(keys, message):
    with pytest.raises(ValueError, match=message):
        biotrack.load_scenario("line-noise", keys)
