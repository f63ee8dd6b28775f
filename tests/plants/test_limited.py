"""The limited plant: the kinematic plant's numbers with no limit, every limit held, the path's curvature
kept under curvature scaling, the latency and the motor lag as their closed forms."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import biotrack
from biotrack.plants import kinematic, limited
from biotrack.plants import signals as sig
from biotrack.robot import DifferentialDrive

LIMITED = {"plant.type": "limited"}


@pytest.mark.parametrize(("name", "overrides"), [
    ("circle-1", {}),
    ("line-noise", {"filter.type": "ukf"}),
    ("circle-noise", {"disturbance.wheel_radius_error": 0.05, "disturbance.heading_rate_bias": 0.02, "disturbance.start_std": [0.1, 0.1, 0.05]}),
])  # disturbances the plain loop takes (an exact arc or a kick has a loop of its own for each plant: 50 s to compile each)
def test_no_limit_gives_the_kinematic_plants_bytes(name, overrides):
    sc = biotrack.load_scenario(name, {"T": 3.0, **overrides})
    ideal = biotrack.simulate(sc, runs=3, seed=2)
    result = biotrack.simulate(sc.with_overrides(LIMITED), runs=3, seed=2)
    for field in ("true_pose", "measurement", "estimate", "covariance", "v", "w"):
        assert np.array_equal(getattr(ideal, field), getattr(result, field)), field
    asked = np.stack(sc.robot.drive.wheel_speeds(result.v, result.w), axis=-1)  # the drive turns the wheels as told
    wheels = np.stack([result.plant_signals["wheel_left"], result.plant_signals["wheel_right"]], axis=-1)
    np.testing.assert_allclose(wheels, asked, rtol=1e-12, atol=1e-12)


def _limited(scaling, speed_max, accel_max, **extra):
    return biotrack.load_scenario("circle-noise", {"T": 4.0, "controller.type": "backstepping", "plant.type": "limited",
                                                   "plant.scaling": scaling, "plant.wheel_speed_max": speed_max,
                                                   "plant.wheel_accel_max": accel_max, **extra})


@pytest.mark.parametrize("scaling", limited.SCALINGS)
def test_every_limit_holds_over_all_histories(scaling):
    sc = _limited(scaling, 18.0, 60.0, **{"plant.motor_tau": 0.03, "plant.latency": 1})
    result = biotrack.simulate(sc, runs=8, seed=1)
    s = result.plant_signals
    wheels = np.stack([s["wheel_left"], s["wheel_right"]])
    assert np.abs(wheels).max() <= 18.0 + 1e-12
    change = np.diff(wheels, axis=2, prepend=0.0) / sc.dt  # from rest
    assert np.abs(change).max() <= 60.0 + 1e-9
    assert s["time_saturated"].sum() > 0  # the limits bound (backstepping's start asks more)
    assert set(s) == set(sig.SIGNALS) - set(limited.LimitedPlant.undefined_signals)  # no torque, no slip: left out
    metrics = result.metrics().per_run
    assert "peak_torque" not in metrics and "peak_slip" not in metrics and np.all(metrics["peak_wheel_speed"] <= 18.0 + 1e-12)
    streamed = biotrack.simulate_metrics(sc, runs=8, seed=1).per_run
    assert set(streamed) == set(metrics)
    np.testing.assert_allclose(metrics["time_saturated"], s["time_saturated"].sum(axis=1))


def test_curvature_scaling_keeps_the_commanded_ratio():
    sc = _limited("curvature", 15.0, 1e6)  # the speed limit alone: a factor always exists
    result = biotrack.simulate(sc, runs=4, seed=0)
    v, w = result.plant_signals["v"], result.plant_signals["w"]
    assert result.plant_signals["time_saturated"].sum() > 0.5
    np.testing.assert_allclose(v * result.w, w * result.v, rtol=0, atol=1e-12)
    assert np.all(np.abs(v) <= np.abs(result.v) + 1e-12)
    clipped = biotrack.simulate(sc.with_overrides({"plant.scaling": "clip"}), runs=4, seed=0)
    assert np.abs(clipped.plant_signals["v"] * clipped.w - clipped.plant_signals["w"] * clipped.v).max() > 1e-3  # clip bends the path


@settings(max_examples=200, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(-20, 20), st.floats(-20, 20), st.floats(1.0, 30.0), st.floats(0.01, 1.0))
def test_curvature_limit_keeps_the_ratio_or_clips_within_bounds(left, right, previous_left, previous_right, speed_max, change_max):
    previous_left = max(-speed_max, min(speed_max, previous_left))  # the previous speeds were within the limit
    previous_right = max(-speed_max, min(speed_max, previous_right))
    out_left, out_right, bound = limited.limit(left, right, previous_left, previous_right, speed_max, change_max, True)
    for out, previous in ((out_left, previous_left), (out_right, previous_right)):
        assert abs(out) <= speed_max + 1e-12 and abs(out - previous) <= change_max + 1e-9
    if not bound:
        assert (out_left, out_right) == (left, right)
    elif abs(out_left * right - out_right * left) > 1e-9 * max(1.0, abs(left * right)):
        # the ratio could not be kept: no factor in [0, 1] reaches the path within one step's change
        factors = np.linspace(0, 1, 2001)
        ok = ((np.abs(factors * left - previous_left) <= change_max) & (np.abs(factors * right - previous_right) <= change_max)
              & (np.abs(factors * left) <= speed_max) & (np.abs(factors * right) <= speed_max))
        assert not ok[:-1].any()


def test_latency_executes_the_command_sent_that_many_steps_before():
    sc = biotrack.load_scenario("circle-1", {"T": 2.0, "plant.type": "limited", "plant.latency": 3})
    result = biotrack.simulate(sc)
    p = sc.plant.spec.params
    executed = np.array([kinematic.executed(p, v, w) for v, w in zip(result.v[0], result.w[0])])
    assert np.all(result.plant_signals["v"][0, :3] == 0.0)
    np.testing.assert_allclose(result.plant_signals["v"][0, 3:], executed[:-3, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(result.plant_signals["w"][0, 3:], executed[:-3, 1], rtol=0, atol=1e-15)


def test_motor_lag_is_the_first_order_response_to_a_held_command():
    tau, dt = 0.08, 0.01
    plant = limited.LimitedPlant(kinematic.KinematicPlant(DifferentialDrive(), dt=dt), motor_tau=tau)
    p, state = plant.spec.params, np.zeros(plant.state_size)
    limited.start(p, state)
    target = kinematic.wheel_targets(p, 0.5, 1.0)
    for k in range(50):
        limited.step(p, state, k, 0.5, 1.0, dt)
        response = 1 - math.exp(-(k + 1) * dt / tau)
        np.testing.assert_allclose([state[sig.WHEEL_LEFT], state[sig.WHEEL_RIGHT]], np.multiply(target, response), rtol=1e-12)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("plant.wheel_speed_max", -1.0, "plant.wheel_speed_max must be a finite number > 0"),
    ("plant.scaling", "stretch", "plant.scaling must be one of clip, curvature"),
    ("plant.motor_tau", -0.1, "plant.motor_tau must be a finite time >= 0"),
    ("plant.latency", 1.5, "plant.latency must be an integer"),
    ("plant.torque_max", 2.0, "plant.torque_max applies to the dynamic and mujoco plants, not to plant.type = 'limited'"),
])
def test_bad_limits_are_refused_naming_the_key(key, value, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.").replace("(", r"\(")):
        biotrack.load_scenario("circle-1", {"plant.type": "limited", key: value})
