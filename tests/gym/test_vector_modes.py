"""The vector env's reset modes against gymnasium's own SyncVectorEnv of single envs: next-step, same-step
and disabled autoreset, and resets of some robots (``options={"reset_mask": ...}``), at random times."""

import numpy as np
import pytest

from conftest import require

gymnasium = require("gymnasium", "gym")

from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402

from biotrack.gym import ID, TrackingEnv, TrackingVectorEnv  # noqa: E402
from biotrack.runtime import resources  # noqa: E402

TASK = {"overrides": {"T": 0.4}, "action": "direct", "max_error": 1.2}  # 40 steps; a robot driven away terminates sooner


def _same(ours, theirs, where):
    """Our info (or final_info) equals SyncVectorEnv's on every robot it holds (their dtypes differ: int8 status)."""
    for key, value in theirs.items():
        if isinstance(value, dict):
            _same(ours[key], value, f"{where}[{key!r}]")
        elif key == "final_obs":
            for j in np.flatnonzero(theirs["_final_obs"]):
                np.testing.assert_array_equal(ours[key][j], value[j], err_msg=f"{where}[{key!r}][{j}]")
        else:
            mask = theirs[f"_{key}"] if not key.startswith("_") else np.ones(len(value), dtype=bool)
            np.testing.assert_array_equal(np.asarray(ours[key])[mask], np.asarray(value)[mask], err_msg=f"{where}[{key!r}]")
    assert set(ours) == set(theirs), where


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_the_vector_env_is_syncvectorenv_of_single_envs_in_every_reset_mode(mode):
    n, steps = 6, 260
    rng = np.random.default_rng(int(len(mode.value)))
    ours = TrackingVectorEnv(num_envs=n, autoreset_mode=mode, **TASK)
    theirs = SyncVectorEnv([lambda: TrackingEnv(**TASK) for _ in range(n)], autoreset_mode=mode)
    assert ours.metadata["autoreset_mode"] == mode == theirs.metadata["autoreset_mode"]
    seeds = rng.integers(0, 1000, n).tolist()
    (o1, i1), (o2, i2) = ours.reset(seed=seeds), theirs.reset(seed=seeds)
    np.testing.assert_array_equal(o1, o2)
    _same(i1, i2, "reset")
    resets = ended_total = 0
    ended = np.zeros(n, dtype=bool)
    bias = rng.uniform(-1, 1, (n, 2))  # some robots drive away and terminate, at their own times; the others are truncated
    for k in range(steps):
        if (mode == AutoresetMode.DISABLED and ended.any()) or rng.random() < 0.1:  # reset some robots: those ended, or at random
            mask = ended.copy() if mode == AutoresetMode.DISABLED else rng.random(n) < 0.4
            mask[rng.integers(n)] = True
            seed = None if rng.random() < 0.5 else [int(s) if m else None for s, m in zip(rng.integers(0, 1000, n), mask)]
            (o1, i1), (o2, i2) = (env.reset(seed=seed, options={"reset_mask": mask.copy()}) for env in (ours, theirs))
            np.testing.assert_array_equal(o1, o2)
            _same(i1, i2, f"reset at {k}")
            resets += 1
            ended &= ~mask
        actions = np.clip(bias + 0.5 * rng.standard_normal((n, 2)), -1, 1).astype(np.float32)
        r1, r2 = ours.step(actions), theirs.step(actions)
        for a, b in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(a, b)
        _same(r1[4], r2[4], f"step {k}")
        ended = r1[2] | r1[3]
        ended_total += ended.sum()
    assert resets > 5 and ended_total > 30  # both kinds of event, many times


def test_a_reset_mask_is_checked_as_gymnasium_defines_it():
    envs = TrackingVectorEnv(num_envs=3, **TASK)
    with pytest.raises(gymnasium.error.ResetNeeded, match="the first reset"):
        envs.reset(options={"reset_mask": np.array([True, False, False])})
    envs.reset(seed=0)
    for mask in (np.array([True, False]), np.array([1, 0, 1]), np.zeros(3, dtype=bool), [True, True, True]):
        with pytest.raises(ValueError, match=r"options\['reset_mask'\] must be a numpy bool array of shape \(3,\) with at least one True"):
            envs.reset(options={"reset_mask": mask})
    with pytest.raises(ValueError, match="at most the keys 'reset_mask', 'run'"):
        envs.reset(options={"mask": np.ones(3, dtype=bool)})
    with pytest.raises(ValueError, match="autoreset_mode must be one of gymnasium's AutoresetMode"):
        TrackingVectorEnv(num_envs=2, autoreset_mode="later")
    assert TrackingVectorEnv(num_envs=2, autoreset_mode="SameStep").metadata["autoreset_mode"] == AutoresetMode.SAME_STEP


def test_a_reset_mask_with_one_seed_puts_those_robots_on_runs_of_it_the_others_going_on():
    envs = TrackingVectorEnv(num_envs=4, overrides=TASK["overrides"])  # the law tracks: no episode ends here
    envs.reset(seed=5)
    for _ in range(3):
        envs.step(np.zeros((4, 2), dtype=np.float32))
    _, info = envs.reset(seed=9, options={"reset_mask": np.array([False, True, False, True])})
    np.testing.assert_array_equal(info["_run"], [False, True, False, True])
    np.testing.assert_array_equal(info["run"][[1, 3]], [0, 1])
    single = TrackingEnv(overrides=TASK["overrides"])
    _, first = single.reset(seed=9, options={"run": 1})
    np.testing.assert_array_equal(info["true_pose"][3], first["true_pose"])
    _, _, _, _, info = envs.step(np.zeros((4, 2), dtype=np.float32))
    np.testing.assert_array_equal(info["step"], [4, 1, 4, 1])  # robots 0 and 2 went on


def test_a_vector_env_too_large_for_the_memory_is_refused_before_anything_is_allocated():
    import tracemalloc

    tracemalloc.start()
    with pytest.raises(resources.ResourceError, match=r"num_envs = 100000000 robots need about .* GB .* lower num_envs"):
        gymnasium.make_vec(ID, num_envs=100_000_000, vectorization_mode="vector_entry_point")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 50e6  # refused up front, not after a MemoryError


def test_the_memory_estimate_holds_the_measured_peak():
    """ROBOT_BYTES (with the seed words and plant state) is above what N robots take through reset and
    steps, gymnasium's info copies included, and within 2 times of it."""
    import tracemalloc

    from biotrack.gym import env as module

    n = 20_000
    envs = TrackingVectorEnv(num_envs=2, **TASK)  # the kernels loaded, before measuring
    envs.reset(seed=0)
    envs.step(np.zeros((2, 2), dtype=np.float32))
    tracemalloc.start()
    envs = TrackingVectorEnv(num_envs=n, **TASK)
    obs, info = envs.reset(seed=0)
    kept = []
    for _ in range(3):
        kept.append(envs.step(np.zeros((n, 2), dtype=np.float32)))  # a user keeping the last steps' results
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    robots = envs.unwrapped._robots
    per_robot = module.ROBOT_BYTES + 8 * (robots.R.words.shape[1] + robots.W.state_size)
    assert peak / n <= per_robot <= 2 * peak / n, (peak / n, per_robot)
