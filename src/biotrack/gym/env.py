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

from ..checks import check_number
from ..control.limits import MAX_SPEED, MAX_TURN_RATE
from ..estimation import _pose_kernels as pose
from ..noise.pcg64 import seed_words
from ..runtime import resources
from ..scenario import Scenario, load_scenario
from ..sensors import odometry
from ..sim import batch, cycle, kinds
from . import compiled, render

ACTIONS = ("residual", "direct")
DEFAULT_SPEED, DEFAULT_TURN_RATE = 2.0, 4.0
"""m/s, rad/s: the bounds of a direct command (and of the observed feed-forward and command) when the
scenario sets no ``limits.v_max`` / ``limits.w_max``."""
MIN_PIECE = 128
"""Robots a thread takes at least: below it a step runs on one thread (a robot's step is under a microsecond)."""
REWARD_BOUND = 1e30
"""The largest |reward| the weights may give (its worst case): finite as a float32, as agents store it."""
ROBOT_BYTES = 1400
"""Bytes a robot of the vector env takes beyond its seed words, its plant's state and its sensor's sample: its
rows, a step's arrays and info, and gymnasium's copies (measured: ~1220; ``tests/gym`` holds it above the peak)."""
RENDER_MODES = ("human", "rgb_array")
AUTORESET_MODES = tuple(AutoresetMode)




def _seed(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


class _Robots:
    """N robots on a scenario's task: the constructor's checks, the seeds, the compiled calls."""

    def __init__(self, n, scenario, overrides, action, residual_scale, v_max, w_max, position_weight, heading_weight,
                 command_weight, max_error, threads=1, trails=False):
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
        if not cycle.compiled_path(controller, filt, sc.plant, sensor=sc.sensor):
            raise ValueError(f"scenario {sc.name!r}: controller.type {sc.controller.type!r} with filter.type {sc.filter.type!r} has no compiled "
                             "cycle; the environment runs the compiled cycle only (controllers other than mpc, filters none, ekf or ukf)")
        if isinstance(residual_scale, (str, bytes)) or not isinstance(residual_scale, Sequence) or len(residual_scale) != 2:
            raise ValueError(f"residual_scale must be two numbers (dv in m/s, dw in rad/s at an action of 1), got {residual_scale!r}")
        scale_residual = [check_number(f"residual_scale[{i}]", s, above=0) for i, s in enumerate(residual_scale)]
        v_max = check_number("v_max", (sc.limits.v_max or DEFAULT_SPEED) if v_max is None else v_max, above=0)
        w_max = check_number("w_max", (sc.limits.w_max or DEFAULT_TURN_RATE) if w_max is None else w_max, above=0)
        for name, value, bound, unit in (("v_max", v_max, MAX_SPEED, "m/s"), ("w_max", w_max, MAX_TURN_RATE, "rad/s")):
            if value > bound:
                raise ValueError(f"{name} must be at most {bound:g} {unit} (a command beyond it is never sent), got {value:g}")
        weights = [check_number(name, value, at_least=0) for name, value in
                   (("position_weight", position_weight), ("heading_weight", heading_weight), ("command_weight", command_weight))]
        max_error = check_number("max_error", max_error, above=0)
        worst = {"position_weight * max_error^2": weights[0] * max_error * max_error, "heading_weight * pi^2": weights[1] * math.pi**2,
                 "command_weight * ((2 MAX_SPEED)^2 + (2 MAX_TURN_RATE)^2)": weights[2] * 4 * (MAX_SPEED**2 + MAX_TURN_RATE**2)}
        for term, value in worst.items():  # each term of the reward at its bound (a command changes by at most twice its limit)
            if not value <= REWARD_BOUND:
                raise ValueError(f"the reward's term {term} can reach {value:.3g}: the weights and max_error must keep each term at most "
                                 f"{REWARD_BOUND:g} (a finite float32 reward), got position_weight {weights[0]:g}, heading_weight "
                                 f"{weights[1]:g}, command_weight {weights[2]:g}, max_error {max_error:g}")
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
        sensor, sensor_kind = batch.sensor_loop(sc)
        kinds.check_kinds(plant=self.W.plant_kind, sensor=sensor_kind)
        self.S = compiled.Sensing(sensor_kind, sensor, sc.filter.input == "odometry")
        self._readings = 1 if sc.sensor.is_thesis else sc.sensor.kind.SIZE * len(sc.sensor.parts())
        self._lag = int(sensor.odometry[odometry.LAG]) if self.S.odometry else 0
        self._delay = sensor.delay
        self._check_memory(n, sc, trails)
        high = np.array([max_error, max_error, math.pi, v_max, w_max, v_max, w_max])
        scale = np.array(scale_residual if action == "residual" else [v_max, w_max])
        self.T = compiled.Task(action == "residual", scale, high, np.array(weights), max_error, float(controller.soft_start_tau))
        self.P0 = pose.sym6(sc.initial_covariance)
        self.high = high.astype(np.float32)
        self.R = compiled.robots(n, len(seed_words(sc.seed)), self.W.state_size, n, self._readings, self._lag, self._delay)
        self._seeds(sc.seed, None, np.ones(n, dtype=np.bool_))
        self.obs = np.zeros((n, 7), dtype=np.float32)
        self.trails = render.Trails(n, sc.steps) if trails else None
        self.started = False

    def _check_memory(self, n, sc, trails):
        """Refuse N robots that would not fit in the memory available (``resources``), before allocating."""
        late = 9 + 2 * (self._delay + 1) + (self._delay + 1) * self._readings if self._delay else 0  # a late sensor's belief and rings
        per_robot = ROBOT_BYTES + 8 * (len(seed_words(sc.seed)) + self.W.state_size + 3 * self._readings + 2 * self._lag + late)
        per_robot += render.Trails.bytes_per_robot(sc.steps) if trails else 0
        need, have = n * per_robot, resources.available_memory()
        if have is not None and need > resources.USABLE * have:
            trail = f", {render.Trails.bytes_per_robot(sc.steps)} of them its trail for rendering ({sc.steps} steps)" if trails else ""
            raise resources.ResourceError(
                f"num_envs = {n} robots need about {resources._size(need)} ({per_robot} bytes a robot{trail}), more than the "
                f"{resources._size(have)} of memory available; lower num_envs" + (", or T, or render none" if trails else ""))

    def _seeds(self, seed, run, which):
        """Seed the robots of the mask ``which`` (the others keep their seeds and counters): one seed (an
        int) for all, their runs taken in turn, in robot order, from one counter; or one seed per robot
        (a sequence of N; None keeps a robot's seed and counter), each robot with a counter of its own.
        The next episode of each robot of ``which`` takes ``run`` of its counter (None: 0 when seeded)."""
        rows = np.flatnonzero(which)
        if seed is None:
            reseed, seeds = rows[:0], []
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            reseed, seeds = rows, [_seed("seed", seed)] * rows.size
        else:
            if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence) or len(seed) != self.n:
                raise ValueError(f"seed must be an integer >= 0 or a list of {self.n} (one per robot), got {seed!r}")
            reseed = np.array([j for j in rows if seed[j] is not None], dtype=np.int64)
            seeds = [_seed(f"seed[{j}]", seed[j]) for j in reseed]
        words = [seed_words(s) for s in seeds]
        width = max((w.size for w in words), default=0)
        if width > self.R.words.shape[1]:
            grown = np.zeros((self.n, width), dtype=np.uint64)
            grown[:, : self.R.words.shape[1]] = self.R.words
            self.R = self.R._replace(words=grown)
        for j, w in zip(reseed, words):
            self.R.words[j] = 0
            self.R.words[j, : w.size], self.R.word_count[j] = w, w.size
        kept = np.ones(self.n, dtype=np.bool_)
        kept[reseed] = False
        free = np.setdiff1d(np.arange(self.n), self.R.counter[kept])  # counters no robot kept uses: at least one per robot reseeded
        shared = isinstance(seed, (int, np.integer))
        self.R.counter[reseed] = free[0] if shared else free[: reseed.size]
        self.R.next_run[self.R.counter[reseed]] = 0
        if run is not None:
            self.R.next_run[self.R.counter[rows]] = run

    def reset(self, seed, options, autoreset=None):
        """Start the next episode of every robot, or of those of ``options["reset_mask"]`` (a vector env's),
        after seeding them when ``seed`` is given; the observations of all (the others' as they were)."""
        options = {} if options is None else options
        allowed = {"run"} if autoreset is None else {"run", "reset_mask"}
        if not isinstance(options, Mapping) or set(options) - allowed:
            raise ValueError(f"options must be a mapping with at most the keys {', '.join(map(repr, sorted(allowed)))}, got {options!r}")
        run = options.get("run")
        if run is not None:
            run = _seed("options['run']", run)
        which = np.ones(self.n, dtype=np.bool_)
        if options.get("reset_mask") is not None:
            which = options["reset_mask"]
            if not isinstance(which, np.ndarray) or which.dtype != np.bool_ or which.shape != (self.n,) or not which.any():
                got = f"{type(which).__name__} of dtype {which.dtype}, shape {which.shape}" if isinstance(which, np.ndarray) else repr(which)
                raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({self.n},) with at least one True "
                                 f"(the robots to reset), got {got}")
            if not self.started and not which.all():
                raise gymnasium.error.ResetNeeded("the first reset() starts every robot: call it without options['reset_mask']")
        self._seeds(seed, run, which)
        obs = self.obs.copy()
        compiled.start(self.R, self.L, self.W, self.S, self.T, self.ref, self.v_d, self.w_d, self.P0, which, obs)
        self.obs, self.started = obs, True
        if self.trails is not None:
            self.trails.record(self.R, which)
        return obs.copy(), which

    def step(self, actions, autoreset=AutoresetMode.NEXT_STEP):
        """Step every robot; (observations, rewards, terminated, truncated, the robots that ended and were
        restarted at once, with what the ended episodes' last step gave: (observations, info), else None).
        ``autoreset``: a robot whose episode ended starts the next at the next step (NEXT_STEP), in the same
        step (SAME_STEP), or only at a reset of it (DISABLED: a step before that is refused)."""
        if not self.started:
            raise gymnasium.error.ResetNeeded("call reset() before step(): no episode has started")
        if autoreset == AutoresetMode.DISABLED and self.R.done.any():
            ended = np.flatnonzero(self.R.done)
            raise gymnasium.error.ResetNeeded(
                f"robot(s) {ended[:10].tolist()}{' ...' if ended.size > 10 else ''} ended their episode and autoreset_mode is DISABLED: "
                "reset them first (reset(options={'reset_mask': mask}))")
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        if actions.shape != (self.n, 2):
            raise ValueError(f"action must have shape ({self.n}, 2), got shape {actions.shape}")
        obs = np.empty((self.n, 7), dtype=np.float32)
        reward, terminated, truncated = np.empty(self.n), np.empty(self.n, dtype=np.bool_), np.empty(self.n, dtype=np.bool_)
        args = (self.R, self.L, self.W, self.S, self.T, self.ref, self.v_d, self.w_d)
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
        final = None
        if autoreset == AutoresetMode.SAME_STEP and self.R.done.any():
            ended = self.R.done.copy()
            final = (ended, obs[ended], self.info(ended))
            compiled.start(self.R, self.L, self.W, self.S, self.T, self.ref, self.v_d, self.w_d, self.P0, ended, obs)
        self.obs = obs
        if self.trails is not None:
            self.trails.record(self.R)
        return obs.copy(), reward, terminated, truncated, final

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def info(self, which=None):
        """What the step did, per robot: true pose, estimate, command sent, status, run id, step; of the
        robots of the mask ``which`` (the others' rows zero), or of all."""
        R = self.R
        info = {"true_pose": R.pose.copy(), "estimate": R.x.copy(), "command": R.u.copy(), "status": R.status.copy(),
                "run": R.run.copy(), "step": R.k.copy()}
        if which is not None:
            for value in info.values():
                value[~which] = 0
        return info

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


def _render_mode(value):
    if value is not None and value not in RENDER_MODES:
        raise ValueError(f"render_mode must be None, {', '.join(map(repr, RENDER_MODES))}, got {value!r}")
    if value == "human":
        render.check_window()
    return value


def _metadata(cls, scenario, **more):
    """The env's metadata: frames a second of real time (one a step); "human" among the render modes
    where a window can open."""
    modes = [m for m in RENDER_MODES if m != "human" or render.window_possible()]
    return {**cls.metadata, "render_modes": modes, "render_fps": max(1, round(1.0 / scenario.dt)), **more}


class _Rendering:
    """What both envs share to render: the frames of robots of ``_Robots`` with trails, and the window."""

    def _start_rendering(self, render_mode):
        self.render_mode = render_mode
        robots = self._robots
        self._frames = render.Frames(robots.scenario, robots.ref) if render_mode else None
        self._window = None

    def _frame(self, j, text=""):
        R = self._robots.R
        return self._frames.frame(self._robots.trails.xy[j, : R.k[j] + 1], R.pose[j], R.x[j], R.P[j], R.k[j], f"{text}run {R.run[j]}, ")

    def _show(self, frame):
        if self._window is None:
            self._window = render.Window(f"biotrack: {self._robots.scenario.name}", self.metadata["render_fps"])
        self._window.show(frame)

    def _close_window(self):
        if self._window is not None:
            self._window.close()
            self._window = None


class TrackingEnv(_Rendering, gymnasium.Env):
    __doc__ = f"""One robot tracking the reference of a scenario, as one run of ``simulate`` (``biotrack.gym``).

    Arguments:{_DOC_ARGS}    render_mode: None, "rgb_array" (``render()`` returns the frame of the animation's drawing:
        the robot on the reference, its trail and the estimate with its 95% ellipse; (512, 512, 3) uint8)
        or "human" (that frame in a window, at each reset and step, at most ``metadata["render_fps"]``
        a second: the scenario's steps in real time; where a window can open, which ``metadata["render_modes"]``
        tells).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 100}

    def __init__(self, scenario="line-noise", overrides=None, action="residual", residual_scale=(0.5, 1.0), v_max=None, w_max=None,
                 position_weight=1.0, heading_weight=0.1, command_weight=0.1, max_error=5.0, render_mode=None):
        render_mode = _render_mode(render_mode)
        self._robots = _Robots(1, scenario, overrides, action, residual_scale, v_max, w_max, position_weight, heading_weight,
                               command_weight, max_error, trails=render_mode is not None)
        self.scenario = self._robots.scenario
        self.metadata = _metadata(type(self), self.scenario)
        self.observation_space, self.action_space = self._robots.spaces()
        self._start_rendering(render_mode)

    def reset(self, *, seed=None, options=None):
        """Start an episode: after ``reset(seed=s)``, the i-th reset since (that one the 0th) is run i of
        ``simulate(scenario, seed=s)``; ``options={"run": r}`` makes this one run r (the next r + 1, ...).
        Before any seed, the scenario's seed."""
        if seed is not None:
            _seed("seed", seed)
        super().reset(seed=seed)
        obs, _ = self._robots.reset(seed, options)
        if self.render_mode == "human":
            self.render()
        return obs[0], self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {action.shape}")
        obs, reward, terminated, truncated, _ = self._robots.step(action[None])
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info()

    def render(self):
        """The frame of the episode so far (``render_mode="rgb_array"``), or that frame shown ("human"); None
        without a render mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() of an env made without render_mode: e.g. TrackingEnv(render_mode='rgb_array')")
            return None
        if not self._robots.started:
            raise gymnasium.error.ResetNeeded("call reset() before render(): no episode has started")
        frame = self._frame(0)
        if self.render_mode == "human":
            self._show(frame)
            return None
        return frame

    def close(self):
        self._close_window()

    def _info(self):
        info = self._robots.info()
        return {"true_pose": info["true_pose"][0], "estimate": info["estimate"][0], "command": info["command"][0],
                "status": int(info["status"][0]), "run": int(info["run"][0]), "step": int(info["step"][0])}


class TrackingVectorEnv(_Rendering, VectorEnv):
    __doc__ = f"""N robots tracking the reference of a scenario, stepped together in compiled code (``biotrack.gym``).

    ``reset(seed=s)`` starts robot j on run j of ``simulate(scenario, seed=s)``, and each episode that
    starts later (autoreset, or a reset of some robots) on the next run id not yet taken, in the order
    the episodes end (robot order within a step); ``reset(seed=[s_0, ..., s_N-1])`` makes robot j the
    single env after ``reset(seed=s_j)``. ``reset(options={{"reset_mask": mask}})`` (a numpy bool array
    of N) starts the next episode of the robots of the mask only (seeded as above when a seed is given:
    an int, those robots on runs 0, 1, ... of it in robot order; a list, robot j on seed[j], None keeping
    its own), the others going on; its observations are all robots', its info the reset robots'.

    Arguments: num_envs (N); autoreset_mode (gymnasium's ``AutoresetMode``, declared in ``metadata``):
    NEXT_STEP (default: the step after an episode ends starts the next, reward 0, its action not read),
    SAME_STEP (the step that ends an episode starts the next: its observation is the new episode's, and
    ``info["final_obs"]``, ``info["final_info"]`` with their masks hold the ended one's last) or DISABLED
    (a robot whose episode ended is reset by ``reset_mask``; a step before is refused); threads (default
    1; None: ``BIOTRACK_THREADS``, else the CPUs) share each step's robots, which never changes a number
    (a step waits for its slowest thread: on cores other jobs use, one thread is faster); render_mode as
    ``TrackingEnv``'s ("rgb_array": ``render()`` returns a tuple of the N robots' frames, as gymnasium's
    vector envs; "human": them tiled in one window); and as ``TrackingEnv``:{_DOC_ARGS}"""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=1, scenario="line-noise", overrides=None, action="residual", residual_scale=(0.5, 1.0), v_max=None,
                 w_max=None, position_weight=1.0, heading_weight=0.1, command_weight=0.1, max_error=5.0, threads=1, render_mode=None,
                 autoreset_mode=AutoresetMode.NEXT_STEP):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(autoreset_mode, str):
            autoreset_mode = next((m for m in AutoresetMode if autoreset_mode in (m.value, m.name, m.value.lower())), autoreset_mode)
        if autoreset_mode not in AUTORESET_MODES:
            raise ValueError(f"autoreset_mode must be one of gymnasium's AutoresetMode ({', '.join(m.name for m in AutoresetMode)}), "
                             f"got {autoreset_mode!r}")
        render_mode = _render_mode(render_mode)
        self._robots = _Robots(int(num_envs), scenario, overrides, action, residual_scale, v_max, w_max, position_weight, heading_weight,
                               command_weight, max_error, threads, trails=render_mode is not None)
        self.scenario = self._robots.scenario
        self.autoreset_mode = autoreset_mode
        self.metadata = _metadata(type(self), self.scenario, autoreset_mode=autoreset_mode)
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = self._robots.spaces()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._start_rendering(render_mode)

    def reset(self, *, seed=None, options=None):
        obs, which = self._robots.reset(seed, options, self.autoreset_mode)  # checks the seed: an integer, or one per robot
        if isinstance(seed, (int, np.integer)):  # gymnasium's own generator (unused by the robots), from the (first) seed
            super().reset(seed=int(seed))
        elif seed is not None and seed[0] is not None:
            super().reset(seed=int(seed[0]))
        if self.render_mode == "human":
            self.render()
        return obs, self._info(self._robots.info(which), which)

    def step(self, actions):
        obs, reward, terminated, truncated, final = self._robots.step(actions, self.autoreset_mode)
        info = self._info(self._robots.info())
        if final is not None:  # as gymnasium's SyncVectorEnv: the ended episodes' last observation and info
            ended, final_obs, final_info = final
            info["final_obs"] = np.full(self.num_envs, None, dtype=object)
            for j, o in zip(np.flatnonzero(ended), final_obs):
                info["final_obs"][j] = o
            info["_final_obs"], info["final_info"], info["_final_info"] = ended, self._info(final_info, ended), ended.copy()
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        """The frames of the N robots (a tuple, ``render_mode="rgb_array"``), or them tiled in a window ("human")."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() of a vector env made without render_mode: e.g. TrackingVectorEnv(2, render_mode='rgb_array')")
            return None
        if not self._robots.started:
            raise gymnasium.error.ResetNeeded("call reset() before render(): no episode has started")
        frames = tuple(self._frame(j, f"robot {j}, " if self.num_envs > 1 else "") for j in range(self.num_envs))
        if self.render_mode == "human":
            self._show(render.tile(frames))
            return None
        return frames

    def close_extras(self, **kwargs):
        self._robots.close()
        self._close_window()

    @staticmethod
    def _info(info, which=None):
        mask = np.ones(next(iter(info.values())).shape[0], dtype=np.bool_) if which is None else which
        return {**info, **{f"_{key}": mask.copy() for key in info}}
