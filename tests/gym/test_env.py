"""The Gymnasium environment: gymnasium's own checker, the same runs as simulate, the vector env equal to
single envs, and bad arguments refused by name."""

import warnings

import numpy as np
import pytest

import biotrack
from biotrack.geometry import wrap_angle
from biotrack.robot import tracking_error
from conftest import require

gymnasium = require("gymnasium", "gym")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from biotrack.gym import ID, TrackingEnv, TrackingVectorEnv  # noqa: E402 (registers the id)

SHORT = {"T": 0.5}  # 50 steps: episodes that end within a test


@pytest.mark.parametrize("action", ["residual", "direct"])
def test_gymnasiums_checker_passes_with_warnings_as_errors(action):
    env = gymnasium.make(ID, scenario="line-noise", action=action)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_the_module_form_of_the_id_imports_and_registers():
    env = gymnasium.make(f"biotrack.gym:{ID}", scenario="circle-noise", overrides=SHORT)
    assert env.unwrapped.scenario.name == "circle-noise" and env.unwrapped.scenario.T == 0.5


def _episode(env, info, action=(0.0, 0.0)):
    """(true poses, estimates, commands, rewards, the end) of the episode the reset that gave ``info`` started."""
    poses, estimates, commands, rewards = [info["true_pose"]], [info["estimate"]], [], []
    while True:
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        assert obs in env.observation_space
        poses.append(info["true_pose"])
        estimates.append(info["estimate"])
        commands.append(info["command"])
        rewards.append(reward)
        if terminated or truncated:
            return np.array(poses), np.array(estimates), np.array(commands), np.array(rewards), (terminated, truncated)


@pytest.mark.parametrize(("scenario", "overrides"), [
    ("line-noise", {}),
    ("circle-noise", {}),
    ("circle-noise", {"T": 3.0, "plant.type": "dynamic", "plant.torque_max": 0.5, "plant.friction": 0.3}),  # a physical robot
    ("circle-noise", {"T": 3.0, "plant.type": "limited", "plant.wheel_speed_max": 20.0, "plant.latency": 2}),
    ("circle-landmarks", {"T": 3.0}),  # a sensor of its own, at its own rate
    ("line-position", {"T": 3.0, "faults.dropout_probability": 0.3, "faults.outlier_probability": 0.1, "faults.outlier_size": 0.2}),
    ("create-line", {"T": 5.0}),  # the landmark camera, the filter on the wheel odometry, a limited plant
    ("circle-landmarks", {"T": 3.0, "sensor.delay": 0.05}),  # a late sensor: the lagged belief and its rings
    ("line-position", {"T": 3.0, "sensor.delay": 0.2, "filter.input": "odometry", "faults.dropout_probability": 0.2}),
    ("line-noise", {"T": 3.0, "filter.input": "odometry", "odometry.scale": [1.1, 0.9], "odometry.lag": 0.03, "odometry.noise": [1e-4, 1e-4]}),
])
def test_a_zero_residual_is_simulates_run(scenario, overrides):
    """Episode i after reset(seed=s) is run i of simulate(..., seed=s): poses, estimates and commands."""
    env = TrackingEnv(scenario, overrides=overrides)
    sim = biotrack.simulate(biotrack.load_scenario(scenario, overrides), runs=3, seed=7)
    _, info = env.reset(seed=7)
    for i in range(3):
        if i:
            _, info = env.reset()
        poses, estimates, commands, _, end = _episode(env, info)
        assert end == (False, True) and len(commands) == sim.steps
        np.testing.assert_allclose(poses, sim.true_pose[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimates, sim.estimate[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(commands, np.stack([sim.v[i], sim.w[i]], axis=1), rtol=0, atol=1e-12)


def test_a_run_can_be_asked_for_and_limits_disturbances_and_faults_follow_the_scenario():
    overrides = {"T": 2.0, "limits.dv_max": 2.0, "limits.w_max": 1.5, "disturbance.wheel_radius_error": 0.05,
                 "disturbance.start_std": [0.1, 0.1, 0.05], "faults.dropout_probability": 0.2, "filter.type": "ekf"}
    sc = biotrack.load_scenario("line-noise", overrides)
    sim = biotrack.simulate(sc, runs=[5], seed=11)
    env = TrackingEnv("line-noise", overrides=overrides)
    _, info = env.reset(seed=11, options={"run": 5})
    assert info["run"] == 5
    poses, estimates, commands, _, _ = _episode(env, info)
    np.testing.assert_allclose(poses, sim.true_pose[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(estimates, sim.estimate[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(commands, np.stack([sim.v[0], sim.w[0]], axis=1), rtol=0, atol=1e-12)
    assert np.abs(commands[:, 1]).max() <= 1.5


def test_reward_and_observation_are_as_stated():
    env = TrackingEnv("line-noise", overrides=SHORT, position_weight=2.0, heading_weight=0.5, command_weight=3.0)
    sc = env.scenario
    ref = sc.reference.sample(np.arange(sc.steps + 1) * sc.dt)
    obs, info = env.reset(seed=1)
    e = tracking_error(ref.pose[0], info["estimate"][None])[0]
    np.testing.assert_allclose(obs, np.r_[e, ref.v_d[0], ref.w_d[0], 0.0, 0.0].astype(np.float32))
    u_prev = np.zeros(2)
    for k in range(1, 6):
        obs, reward, _, _, info = env.step(np.array([0.3, -0.2], dtype=np.float32))
        d = ref.pose[k, :2] - info["true_pose"][:2]
        heading = wrap_angle(ref.pose[k, 2] - info["true_pose"][2])
        change = info["command"] - u_prev
        assert reward == pytest.approx(-(2.0 * d @ d + 0.5 * heading**2 + 3.0 * change @ change), rel=1e-12)
        np.testing.assert_allclose(obs[5:], info["command"].astype(np.float32))
        u_prev = info["command"]


def test_the_episode_terminates_when_the_error_leaves_its_bound():
    env = TrackingEnv("line-noise", action="direct", max_error=2.0)
    _, info = env.reset(seed=0)
    *_, rewards, end = _episode(env, info, action=(-1.0, 0.0))  # full speed backwards, away from the reference
    assert end == (True, False) and len(rewards) < env.scenario.steps
    assert rewards[-1] >= -(2.0**2 + 0.1 * np.pi**2)  # the position term held at the bound (the command constant)


def test_the_vector_env_equals_single_envs_with_the_same_seeds():
    n, seeds = 4, [3, 9, 3, 40]
    envs = gymnasium.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", overrides=SHORT, action="direct")
    assert isinstance(envs.unwrapped, TrackingVectorEnv)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    singles = [TrackingEnv(overrides=SHORT, action="direct") for _ in range(n)]
    rng = np.random.default_rng(5)
    obs, _ = envs.reset(seed=seeds)
    expected = [env.reset(seed=s)[0] for env, s in zip(singles, seeds)]
    np.testing.assert_array_equal(obs, expected)
    ended = np.zeros(n, dtype=bool)
    for _ in range(3 * 51):  # episodes of 50 steps, each then a step that starts the next: past two autoresets
        actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        obs, reward, terminated, truncated, info = envs.step(actions)
        for j, env in enumerate(singles):
            if ended[j]:  # next-step autoreset: the single env is reset by its user
                o, i = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, i = env.step(actions[j])
            np.testing.assert_array_equal(obs[j], o)
            assert (reward[j], terminated[j], truncated[j]) == (r, te, tr)
            np.testing.assert_array_equal(info["true_pose"][j], i["true_pose"])
            assert info["run"][j] == i["run"]
        ended = terminated | truncated
    assert info["run"].min() >= 1  # every robot is on a later run


def test_threads_change_no_number():
    """Robots on threads (ranges of 128) give what one thread gives, new episodes' run ids included."""
    n = 512
    one, two = (TrackingVectorEnv(num_envs=n, overrides=SHORT, action="direct", max_error=1.7, threads=t) for t in (1, 2))
    rng = np.random.default_rng(3)
    a, b = one.reset(seed=4), two.reset(seed=4)
    ends, bias = np.zeros(2, dtype=int), rng.uniform(-1, 1, (n, 2))  # some robots drive away, at different speeds
    for _ in range(120):
        actions = np.clip(bias + 0.3 * rng.standard_normal((n, 2)), -1, 1).astype(np.float32)
        a, b = one.step(actions), two.step(actions)
        for x, y in zip(a[:4], b[:4]):
            np.testing.assert_array_equal(x, y)
        for key in a[4]:
            np.testing.assert_array_equal(a[4][key], b[4][key])
        ends += a[2].sum(), a[3].sum()
    assert ends.min() > 100  # episodes terminated at all times, and truncated: new runs taken out of step
    one.close()
    two.close()


def test_one_seed_for_the_vector_env_gives_the_runs_of_one_simulation():
    envs = TrackingVectorEnv(num_envs=3, overrides=SHORT)
    _, info = envs.reset(seed=2)
    np.testing.assert_array_equal(info["run"], [0, 1, 2])
    poses = [info["true_pose"]]
    while True:
        _, _, terminated, truncated, info = envs.step(np.zeros((3, 2), dtype=np.float32))
        poses.append(info["true_pose"])
        if truncated.all():
            break
    np.testing.assert_allclose(np.stack(poses, axis=1), biotrack.simulate(biotrack.load_scenario("line-noise", SHORT), runs=3, seed=2).true_pose,
                               rtol=0, atol=1e-12)
    _, _, _, _, info = envs.step(np.full((3, 2), np.nan, dtype=np.float32))  # the autoreset (actions not read): the next runs
    np.testing.assert_array_equal(info["run"], [3, 4, 5])


@pytest.mark.parametrize("scenario", biotrack.shipped_scenarios())
@pytest.mark.parametrize("action", ["residual", "direct"])
def test_every_shipped_scenario_makes_an_env_whose_observations_stay_in_their_box(scenario, action):
    env = TrackingEnv(scenario, overrides={"T": 0.5}, action=action)  # 50 steps: more than any shipped plant's latency
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    while True:
        assert obs in env.observation_space
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        assert np.isfinite(reward) and np.all(np.isfinite(info["true_pose"]))
        if terminated or truncated:
            break


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"action": "torque"}, "action must be one of 'residual', 'direct'"),
    ({"scenario": 3}, "scenario must be a shipped scenario's name"),
    ({"scenario": "no-such"}, "no such shipped scenario"),
    ({"overrides": ["T=1"]}, "overrides must be a mapping"),
    ({"overrides": {"noise.R": -1.0}}, "noise.R"),
    ({"overrides": {"controller.type": "mpc"}}, "has no compiled cycle"),
    ({"overrides": {"filter.type": "particle"}}, "has no compiled cycle"),
    ({"residual_scale": 0.5}, "residual_scale must be two numbers"),
    ({"residual_scale": (0.5, float("nan"))}, r"residual_scale\[1\] must be a finite number > 0"),
    ({"v_max": 0.0}, "v_max must be a finite number > 0"),
    ({"v_max": 0.5}, r"v_max must be at least the reference's peak \|v_d\| = 1 m/s"),
    ({"w_max": "fast"}, "w_max must be a finite number > 0"),
    ({"position_weight": -1.0}, "position_weight must be a finite number >= 0"),
    ({"command_weight": float("inf")}, "command_weight must be a finite number >= 0"),
    ({"max_error": 0}, "max_error must be a finite number > 0"),
    ({"render_mode": "ansi"}, "render_mode must be None, 'human', 'rgb_array'"),
    ({"position_weight": 1e308}, r"position_weight \* max_error\^2 can reach inf"),  # the reward was -inf
    ({"max_error": 1e200}, r"position_weight \* max_error\^2 can reach inf"),
    ({"command_weight": 1e25}, r"command_weight \* \(\(2 MAX_SPEED\)\^2"),
    ({"v_max": 1e39}, "v_max must be at most 1000 m/s"),  # was an overflow in the float32 cast of the box
    ({"w_max": 1e5}, "w_max must be at most 10000 rad/s"),
])
def test_bad_arguments_are_refused_by_name(kwargs, message):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refused, not warned about
        with pytest.raises(ValueError, match=message):
            TrackingEnv(**kwargs)


def test_bad_seeds_actions_and_sizes_are_refused_by_name():
    env = TrackingEnv(overrides=SHORT)
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"call reset\(\) before step\(\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match=r"options\['run'\] must be an integer >= 0"):
        env.reset(seed=0, options={"run": 1.5})
    with pytest.raises(ValueError, match="options must be a mapping with at most the keys 'run', got"):
        env.reset(options={"steps": 3})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([np.nan, 0.0]))
    assert env.step(np.zeros(2))[4]["step"] == 1  # the refused action moved nothing
    for shape in (3, (1, 2), (2, 2)):
        with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
            env.step(np.zeros(shape))
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        TrackingVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        TrackingVectorEnv(num_envs=2, threads=0)
    envs = TrackingVectorEnv(num_envs=2, overrides=SHORT)
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0 or a list of 2"):
        envs.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match=r"seed\[1\] must be an integer >= 0"):
        envs.reset(seed=[1, -2])
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="action of robot 1 must be finite"):
        envs.step(np.array([[0.0, 0.0], [np.inf, 0.0]]))
    with pytest.raises(ValueError, match=r"action must have shape \(2, 2\)"):
        envs.step(np.zeros(2))
