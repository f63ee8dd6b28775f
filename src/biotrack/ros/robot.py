"""The simulated robot behind ``biotrack ros sim``: a scenario's plant and sensor, one command at a time.

``SimulatedRobot`` is run ``run`` of ``biotrack.simulate(scenario, seed=seed)`` taken apart: the
compiled world of the closed-loop cycle (``biotrack.sim.cycle``: the plant with the scenario's
disturbances, process and measurement noise (3.13-3.14), sensor faults) stepped for one robot, so
that fed that run's commands it gives that run's true poses and measurements. It needs no ROS.
"""

import math

import numpy as np

from ..noise.pcg64 import seed_words
from ..plants import signals
from ..plants.kinematic import executed
from ..scenario import Scenario, load_scenario
from ..sim import cycle
from ..specs import spec_of


class SimulatedRobot:
    """A scenario's robot driven one command (v, w) at a time over its horizon (``steps`` commands).

    ``reset()`` puts it at its start pose and returns the first measurement z_0; ``step(v, w)``
    executes a command for dt and returns the next measurement. ``pose`` is the true pose,
    ``measurement`` the last z (NaN components where the scenario's faults drop them).
    """

    def __init__(self, scenario, seed=None, run=0):
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.seed = self.scenario.seed if seed is None else seed
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or run < 0:
            raise ValueError(f"run must be an integer >= 0, got {run!r}")
        self.seed, self.run = int(self.seed), int(run)
        self.plant = self.scenario.plant
        sensor = self.scenario.sensor
        if not sensor.is_thesis:
            raise ValueError(f"scenario {self.scenario.name!r}: the simulated robot publishes the thesis's sensor (the pose every step, "
                             f"white, on time, on odom); this one is {sensor.type!r} (rate {sensor.rate:g} Hz, delay {sensor.delay:g} s, "
                             f"correlation_time {sensor.correlation_time:g} s)")
        if spec_of(self.plant) is None:
            raise ValueError(f"plant.type = {self.scenario.plant_config.type!r}: the simulated robot steps the compiled plants "
                             "(kinematic, limited, dynamic) one command at a time")
        self._world = cycle.world(self.scenario)
        self.reset()

    @property
    def steps(self):
        """The commands the robot takes: the scenario's T / dt."""
        return self.scenario.steps

    @property
    def k(self):
        """Commands executed since ``reset``."""
        return self._k

    @property
    def time(self):
        """The robot's time, k dt (s)."""
        return self._k * self.scenario.dt

    @property
    def done(self):
        return self._k >= self.steps

    @property
    def pose(self):
        """The true pose (x, y, theta)."""
        return self._pose[0].copy()

    @property
    def measurement(self):
        """The last measured pose z_k."""
        return self._meas[0].copy()

    def executed(self, v, w):
        """The body speeds (v, w) the kinematic plant executes for a command (model mismatch included)."""
        return executed(self.plant.spec.params, float(v), float(w))

    @property
    def speeds(self):
        """The body speeds (v, w) the robot moved at over the last step: a physical plant's (its signals,
        ``plants.signals``), else the kinematic plant's for the last command."""
        return self._speeds

    def reset(self):
        """Back to the start pose, the noise and faults drawn afresh from the seed; returns z_0."""
        W = self._world
        self._state, self._gens, self._held = np.empty((W.state_size, 1)), np.empty((1, 6, 4), dtype=np.uint64), np.empty((1, 3))
        self._pose, self._meas, _, self._lam = cycle.world_starts(W, seed_words(self.seed), np.array([self.run], dtype=np.int64),
                                                                   self._state, self._gens, self._held)
        self._k = 0
        self._speeds = (0.0, 0.0)
        return self.measurement

    def step(self, v, w):
        """Execute the command (v, w) for one step dt; returns the measurement of the new pose."""
        if self.done:
            raise ValueError(f"the run is over: {self.steps} steps of the scenario's T = {self.scenario.T} s were taken")
        for name, value in (("v", v), ("w", w)):
            if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
                raise ValueError(f"the command's {name} must be a finite number, got {value!r}")
        k, dt = self._k, self.scenario.dt
        self._pose, self._meas, _ = cycle.world_steps(self._world, k, (k + 1) * dt, self._state, np.array([float(v)]), np.array([float(w)]),
                                                      dt, self._lam, self._gens, self._held)
        physical = self._world.state_size > signals.FIRST
        self._speeds = (float(self._state[signals.V, 0]), float(self._state[signals.W, 0])) if physical else self.executed(v, w)
        self._k = k + 1
        return self.measurement
