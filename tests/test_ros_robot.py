"""``SimulatedRobot`` (the robot of ``biotrack ros sim``, no ROS needed) against ``simulate``: fed a run's
commands it gives that run's true poses and measurements."""

import math

import numpy as np
import pytest

import biotrack
from biotrack.ros import SimulatedRobot

DISTURBED = {"disturbance.wheel_radius_error": 0.1, "disturbance.heading_rate_bias": 0.05, "disturbance.kick_time": 1.0,
             "disturbance.kick": [0.1, -0.2, 0.3], "disturbance.process_dof": 4.0, "disturbance.measurement_dof": 5.0,
             "disturbance.start_std": [0.1, 0.1, 0.05]}
FAULTY = {"faults.outlier_probability": 0.05, "faults.outlier_size": 0.3, "faults.dropout_probability": 0.1,
          "faults.stuck_from": 1.0, "faults.stuck_duration": 0.3, "faults.bias_from": 1.5, "faults.bias": [0.05, 0.0, 0.1]}


@pytest.mark.parametrize(("name", "overrides", "seed", "run"), [
    ("line-noise", {}, None, 0),  # the compiled loop
    ("circle-noise", DISTURBED, 3, 2),  # the loop over steps: disturbances, heavy tails, a kick
    ("line-noise", FAULTY, 5, 1),  # sensor faults: outliers, dropouts, a stuck sensor, a bias
])
def test_fed_a_runs_commands_the_robot_gives_its_poses_and_measurements(name, overrides, seed, run):
    sc = biotrack.load_scenario(name, {"T": 2.0, **overrides})
    r = biotrack.simulate(sc, runs=[run], seed=seed)
    robot = SimulatedRobot(sc, seed=seed, run=run)
    z = [robot.measurement]
    poses = [robot.pose]
    for k in range(sc.steps):
        z.append(robot.step(r.v[0, k], r.w[0, k]))
        poses.append(robot.pose)
    assert robot.done and robot.k == sc.steps and robot.time == pytest.approx(sc.T)
    np.testing.assert_allclose(poses, r.true_pose[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(z, r.measurement[0], rtol=0, atol=1e-12)  # NaN where a fault dropped one


def test_reset_starts_the_same_run_again_and_bad_commands_are_refused():
    robot = SimulatedRobot("line-noise")
    z0 = robot.measurement
    first = [robot.step(1.0, 0.1) for _ in range(5)]
    assert np.array_equal(robot.reset(), z0)
    assert np.array_equal([robot.step(1.0, 0.1) for _ in range(5)], first)
    for v, w in ((math.nan, 0.0), (0.0, math.inf), ("1", 0.0)):
        with pytest.raises(ValueError, match="must be a finite number"):
            robot.step(v, w)
    assert robot.k == 5  # a refused command moves nothing
    short = SimulatedRobot(biotrack.load_scenario("line-4", {"T": 0.02}))
    short.step(0.0, 0.0)
    short.step(0.0, 0.0)
    with pytest.raises(ValueError, match="the run is over"):
        short.step(0.0, 0.0)
    with pytest.raises(ValueError, match="seed must be"):
        SimulatedRobot("line-4", seed=-1)


def test_the_executed_speeds_carry_the_model_mismatch():
    robot = SimulatedRobot(biotrack.load_scenario("line-4", {"disturbance.wheel_radius_error": 0.1, "disturbance.track_width_error": 0.1}))
    v, w = robot.executed(1.0, 0.5)
    assert v == pytest.approx(1.1) and w == pytest.approx(0.5)


def test_a_physical_plant_gives_its_own_speeds_and_run_0_of_simulate():
    sc = biotrack.load_scenario("circle-noise", {"T": 1.0, "plant.type": "limited", "plant.wheel_speed_max": 15.0, "plant.latency": 2})
    result = biotrack.simulate(sc, runs=[0], seed=5)
    robot = SimulatedRobot(sc, seed=5)
    for k in range(sc.steps):
        robot.step(result.v[0, k], result.w[0, k])
        assert robot.speeds == (result.plant_signals["v"][0, k], result.plant_signals["w"][0, k])
        np.testing.assert_array_equal(robot.pose, result.true_pose[0, k + 1])
    assert robot.speeds[0] > 0


def test_a_plant_outside_the_compiled_cycle_is_refused():
    with pytest.raises(ValueError, match="plant.type = 'mujoco': the simulated robot steps the compiled plants"):
        SimulatedRobot(biotrack.load_scenario("circle-1", {"plant.type": "mujoco"}))


@pytest.mark.parametrize("name", ["circle-landmarks", "line-position"])
def test_a_sensor_other_than_the_thesiss_is_refused_naming_it(name):
    with pytest.raises(ValueError, match=f"scenario '{name}': the simulated robot publishes the thesis's sensor"):
        SimulatedRobot(name)
