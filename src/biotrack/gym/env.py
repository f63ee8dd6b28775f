"""``TrackingEnv`` (one robot) and ``TrackingVectorEnv`` (N robots in compiled code, one call a step or
a range of robots a thread).

Both are the same robots (``gym.compiled``) on the same task (``Task``): the vector env with N rows,
the single env with one. See ``biotrack.gym`` for the task's definition.
"""

import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..estimation import _pose_kernels as pose
from ..noise.pcg64 import seed_words
from ..scenario import Scenario, load_scenario
from ..sim import batch, cycle, kinds
from . import compiled

ACTIONS = ("residual", "direct")
DEFAULT_SPEED, DEFAULT_TURN_RATE = 2.0, 4.0
"""m/s, rad/s: the bounds of a direct command (and of the observed feed-forward and command) when the
scenario sets no ``limits.v_max`` / ``limits.w_max``."""
MIN_PIECE = 128
"""Robots a thread takes at least: below it a step runs on one thread (a robot's step is under a microsecond)."""


def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _nonnegative(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _seed(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


class _Robots:
    """N robots on a scenario's task: the constructor's checks, the seeds, the compiled calls."""

    def __init__(self, n, scenario, overrides, action, residual_scale, v_max, w_max, position_weight, heading_weight,
                 command_weight, max_error, threads=1):
        if threads is None:
            threads = batch.threads()
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1 (or None: BIOTRACK_THREADS, else the CPUs), got {threads!r}")
        self.threads, self._pool = int(threads), None
        if overrides is not None and not isinstance(overrides, Mapping):
            raise ValueError(f"overrides must be a mapping of dotted keys to values (as the CLI's --set), got {overrides!r}")
        if not isinstance(scenario, (str, Scenario)) and not hasattr(scenario, "__fspath__"):
            raise ValueError(f"scenario must be a shipped scenario's name, a TOML file's path or a Scenario, got {scenario!r}")
        sc = load_scenario(scenario, dict(overrides) if overrides else None)
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {', '.join(map(repr, ACTIONS))}, got {action!r}")
        controller, filt = sc.controller.build(), sc.build_filter()
        if not sc.sensor.is_thesis:
            raise ValueError(f"scenario {sc.name!r}: the environment reads the thesis's sensor (sensor.type 'pose', every step, white, "
                             f"on time); this one is {sc.sensor.type!r} (rate {sc.sensor.rate:g} Hz, delay {sc.sensor.delay:g} s, "
                             f"correlation_time {sc.sensor.correlation_time:g} s)")
        if not cycle.compiled_path(controller, filt, sc.plant):
            raise ValueError(f"scenario {sc.name!r}: controller.type {sc.controller.type!r} with filter.type {sc.filter.type!r} has no compiled "
                             "cycle; the environment runs the compiled cycle only (controllers other than mpc, filters none, ekf or ukf)")
        if isinstance(residual_scale, (str, bytes)) or not isinstance(residual_scale, Sequence) or len(residual_scale) != 2:
            raise ValueError(f"residual_scale must be two numbers (dv in m/s, dw in rad/s at an action of 1), got {residual_scale!r}")
        scale_residual = [_positive(f"residual_scale[{i}]", s) for i, s in enumerate(residual_scale)]
        v_max = _positive("v_max", (sc.limits.v_max or DEFAULT_SPEED) if v_max is None else v_max)
        w_max = _positive("w_max", (sc.limits.w_max or DEFAULT_TURN_RATE) if w_max is None else w_max)
        weights = [_nonnegative(name, value) for name, value in
                   (("position_weight", position_weight), ("heading_weight", heading_weight), ("command_weight", command_weight))]
        max_error = _positive("max_error", max_error)
        time = np.arange(sc.steps + 1) * sc.dt
        ref = sc.reference.sample(time)
        for name, bound, values, unit in (("v_max", v_max, ref.v_d, "m/s"), ("w_max", w_max, ref.w_d, "rad/s")):
            peak = float(np.max(np.abs(values)))
            if peak > bound:
                raise ValueError(f"{name} must be at least the reference's peak |{name[0]}_d| = {peak:.6g} {unit} (scenario {sc.name!r}), got {bound:g}")
        self.scenario, self.action, self.n = sc, action, n
        self.ref, self.v_d, self.w_d = np.ascontiguousarray(ref.pose), np.ascontiguousarray(ref.v_d, dtype=float), np.ascontiguousarray(ref.w_d, dtype=float)
        law, est = controller.spec, filt.spec
        kinds.check_kinds(law=law.kind, filter=est.kind)  # the plant's as the world is built below
        self.L = batch.Loop(law.kind, law.params, est.kind, est.params, np.ascontiguousarray(sc.limits.bounds, dtype=float), float(sc.dt), False)
        self.W = cycle.world(sc)
        kinds.check_kinds(plant=self.W.plant_kind)
        high = np.array([max_error, max_error, math.pi, v_max, w_max, v_max, w_max])
        scale = np.array(scale_residual if action == "residual" else [v_max, w_max])
        self.T = compiled.Task(action == "residual", scale, high, np.array(weights), max_error, float(controller.soft_start_tau))
        self.P0 = pose.sym6(sc.initial_covariance)
        self.high = high.astype(np.float32)
        self.R = compiled.robots(n, len(seed_words(sc.seed)), self.W.state_size, n)
        self._seeds(sc.seed, 0)
        self.started = False

    def _seeds(self, seed, run):
        """Seed every robot: one seed (an int) for all, runs taken in turn from one counter; or one seed
        per robot (a sequence), each robot with a counter of its own. The next episode takes ``run``."""
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds, shared = [_seed("seed", seed)] * self.n, True
        else:
            if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence) or len(seed) != self.n:
                raise ValueError(f"seed must be an integer >= 0 or a list of {self.n} (one per robot), got {seed!r}")
            seeds, shared = [_seed(f"seed[{j}]", s) for j, s in enumerate(seed)], False
        words = [seed_words(s) for s in seeds]
        width = max(w.size for w in words)
        if width > self.R.words.shape[1]:
            self.R = self.R._replace(words=np.zeros((self.n, width), dtype=np.uint64))
        self.R.words[:] = 0
        for j, w in enumerate(words):
            self.R.words[j, : w.size], self.R.word_count[j] = w, w.size
        self.R.counter[:] = 0 if shared else np.arange(self.n)
        self.R.next_run[:] = run

    def reset(self, seed, options):
        """Start every robot's next episode (after seeding when ``seed`` is given); the observations."""
        options = {} if options is None else options
        if not isinstance(options, Mapping) or set(options) - {"run"}:
            raise ValueError(f"options must be a mapping with at most the key 'run', got {options!r}")
        run = options.get("run")
        if run is not None:
            run = _seed("options['run']", run)
        if seed is not None:
            self._seeds(seed, 0 if run is None else run)
        elif run is not None:
            self.R.next_run[:] = run
        obs = np.empty((self.n, 7), dtype=np.float32)
        compiled.start(self.R, self.L, self.W, self.T, self.ref, self.v_d, self.w_d, self.P0, np.ones(self.n, dtype=np.bool_), obs)
        self.started = True
        return obs

    def step(self, actions):
        """Step every robot; (observations, rewards, terminated, truncated)."""
        if not self.started:
            raise gymnasium.error.ResetNeeded("call reset() before step(): no episode has started")
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        if actions.shape != (self.n, 2):
            raise ValueError(f"action must have shape ({self.n}, 2), got shape {actions.shape}")
        obs = np.empty((self.n, 7), dtype=np.float32)
        reward, terminated, truncated = np.empty(self.n), np.empty(self.n, dtype=np.bool_), np.empty(self.n, dtype=np.bool_)
        args = (self.R, self.L, self.W, self.T, self.ref, self.v_d, self.w_d)
        out = (actions, obs, reward, terminated, truncated)
        piece = -(-self.n // (2 * self.threads))
        if self.threads == 1 or piece < MIN_PIECE:
            bad = compiled.step(*args, self.P0, *out)
        else:  # the new episodes in robot order (their run ids), then the others in ranges on the threads
            bad = compiled.restart(*args, self.P0, *out)
            if bad < 0:
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(self.threads)
                for f in [self._pool.submit(compiled.advance, lo, min(lo + piece, self.n), *args, *out) for lo in range(0, self.n, piece)]:
                    f.result()
        if bad >= 0:
            where = "" if self.n == 1 else f" of robot {bad}"
            raise ValueError(f"action{where} must be finite, got {actions[bad].tolist()!r}")
        return obs, reward, terminated, truncated

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def info(self):
        """What the step did, per robot: true pose, estimate, command sent, status, run id, step."""
        R = self.R
        return {"true_pose": R.pose.copy(), "estimate": R.x.copy(), "command": R.u.copy(), "status": R.status.copy(),
                "run": R.run.copy(), "step": R.k.copy()}

    def spaces(self):
        observation = spaces.Box(-self.high, self.high, dtype=np.float32)
        action = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        return observation, action


_DOC_ARGS = """
    scenario: a shipped scenario's name, a TOML file's path or a ``Scenario`` (default "line-noise");
    overrides: dotted keys and values set on it, as the CLI's ``--set`` (e.g. ``{"noise.R": 2e-4}``);
    action: "residual" (the action times ``residual_scale`` is added to the scenario's law) or "direct"
        (the action times (v_max, w_max) is the command); the command is then held to the scenario's limits;
    residual_scale: (dv, dw) at an action of 1 (default 0.5 m/s, 1 rad/s);
    v_max, w_max: the bounds of a direct command and of the observed v_d, w_d and command (default the
        scenario's limits, else 2 m/s and 4 rad/s);
    position_weight, heading_weight, command_weight: the reward's weights;
    max_error: m, the true position error beyond which the episode terminates (and the bound of the
        observed e_X, e_Y).
"""


class TrackingEnv(gymnasium.Env):
    __doc__ = f"""One robot tracking the reference of a scenario, as one run of ``simulate`` (``biotrack.gym``).

    Arguments:{_DOC_ARGS}"""

    metadata = {"render_modes": []}

    def __init__(self, scenario="line-noise", overrides=None, action="residual", residual_scale=(0.5, 1.0), v_max=None, w_max=None,
                 position_weight=1.0, heading_weight=0.1, command_weight=0.1, max_error=5.0, render_mode=None):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (the environment does not render), got {render_mode!r}")
        self._robots = _Robots(1, scenario, overrides, action, residual_scale, v_max, w_max, position_weight, heading_weight,
                               command_weight, max_error)
        self.scenario = self._robots.scenario
        self.observation_space, self.action_space = self._robots.spaces()

    def reset(self, *, seed=None, options=None):
        """Start an episode: after ``reset(seed=s)``, the i-th reset since (that one the 0th) is run i of
        ``simulate(scenario, seed=s)``; ``options={"run": r}`` makes this one run r (the next r + 1, ...).
        Before any seed, the scenario's seed."""
        if seed is not None:
            _seed("seed", seed)
        super().reset(seed=seed)
        obs = self._robots.reset(seed, options)
        return obs[0], self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {action.shape}")
        obs, reward, terminated, truncated = self._robots.step(action[None])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info()

    def _info(self):
        info = self._robots.info()
        return {"true_pose": info["true_pose"][0], "estimate": info["estimate"][0], "command": info["command"][0],
                "status": int(info["status"][0]), "run": int(info["run"][0]), "step": int(info["step"][0])}


class TrackingVectorEnv(VectorEnv):
    __doc__ = f"""N robots tracking the reference of a scenario, stepped together in compiled code (``biotrack.gym``).

    ``reset(seed=s)`` starts robot j on run j of ``simulate(scenario, seed=s)``, and each episode that
    starts later (autoreset, next step) on the next run id not yet taken, in the order the episodes
    end; ``reset(seed=[s_0, ..., s_N-1])`` makes robot j the single env after ``reset(seed=s_j)``.

    Arguments: num_envs (N); threads (default 1; None: ``BIOTRACK_THREADS``, else the CPUs) share each
    step's robots, which never changes a number (a step waits for its slowest thread: on cores other jobs
    use, one thread is faster); and as ``TrackingEnv``:{_DOC_ARGS}"""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=1, scenario="line-noise", overrides=None, action="residual", residual_scale=(0.5, 1.0), v_max=None,
                 w_max=None, position_weight=1.0, heading_weight=0.1, command_weight=0.1, max_error=5.0, threads=1, render_mode=None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (the environment does not render), got {render_mode!r}")
        self._robots = _Robots(int(num_envs), scenario, overrides, action, residual_scale, v_max, w_max, position_weight, heading_weight,
                               command_weight, max_error, threads)
        self.scenario = self._robots.scenario
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = self._robots.spaces()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed=None, options=None):
        obs = self._robots.reset(seed, options)  # checks the seed: an integer, or one per robot
        if seed is not None:  # gymnasium's own generator (unused by the robots), from the (first) seed
            super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) else int(seed[0]))
        return obs, self._info()

    def step(self, actions):
        obs, reward, terminated, truncated = self._robots.step(actions)
        return obs, reward, terminated, truncated, self._info()

    def close_extras(self, **kwargs):
        self._robots.close()

    def _info(self):
        info = self._robots.info()
        mask = np.ones(self.num_envs, dtype=np.bool_)
        return {**info, **{f"_{key}": mask.copy() for key in info}}
