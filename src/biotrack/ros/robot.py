"""The simulated robot behind ``biotrack ros sim``: a scenario's plant and sensor, one command at a time.

``SimulatedRobot`` is run ``run`` of ``biotrack.simulate(scenario, seed=seed)`` taken apart: the same
start pose, plant steps (with the scenario's disturbances), process and measurement noise (3.13-3.14)
and sensor faults, so that fed that run's commands it gives that run's true poses and measurements.
It needs no ROS. The few lines that ``simulate``'s loop over steps also holds (the scaled draws, the
noise added with the heading wrapped) are kept in this one class.
"""

import math

import numpy as np

from ..faults import FaultPlan
from ..geometry import wrap_angle
from ..noise import covariance_sqrt, standard_draws
from ..scenario import Scenario, load_scenario


def _scaled(draws, L):
    """draws @ L^T, summed column by column as ``simulate`` does (the same bits)."""
    return sum(draws[..., j : j + 1] * L[:, j] for j in range(L.shape[1]))


def _noisy(pose, noise):
    out = pose + noise
    out[..., 2] = wrap_angle(out[..., 2])
    return out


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
        return self._meas[0, self._k].copy()

    def executed(self, v, w):
        """The body speeds (v, w) the plant executes for a command (model mismatch included)."""
        v_true, w_true = self.plant.executed(np.array([float(v)]), np.array([float(w)]))
        return float(v_true[0]), float(w_true[0])

    def reset(self):
        """Back to the start pose, the noise and faults drawn afresh from the seed; returns z_0."""
        sc, ids, seed, steps = self.scenario, np.array([self.run]), self.seed, self.scenario.steps
        draws = self.plant.noise_draws(standard_draws(seed, ids, steps), seed, ids)
        self._process = _scaled(draws[..., :3], covariance_sqrt(sc.noise.Q_matrix))
        self._sensor = _scaled(draws[..., 3:], covariance_sqrt(sc.noise.R_matrix))
        time = np.arange(steps + 1) * sc.dt
        self._plan = FaultPlan.build(sc.faults, seed, ids, time) if sc.faults.active else None
        self._pose = self.plant.start_poses(sc.start, seed, ids)
        self._meas = np.full((1, steps + 1, 3), np.nan)
        self._meas[:, 0] = _noisy(self._pose, self._sensor[:, 0])
        self._k = 0
        return self.measurement

    def step(self, v, w):
        """Execute the command (v, w) for one step dt; returns the measurement of the new pose."""
        if self.done:
            raise ValueError(f"the run is over: {self.steps} steps of the scenario's T = {self.scenario.T} s were taken")
        for name, value in (("v", v), ("w", w)):
            if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
                raise ValueError(f"the command's {name} must be a finite number, got {value!r}")
        k = self._k
        self._pose = _noisy(self.plant.step(self._pose, np.array([float(v)]), np.array([float(w)]), k), self._process[:, k])
        if self._plan is None:
            self._meas[:, k + 1] = _noisy(self._pose, self._sensor[:, k + 1])
        else:
            z = _noisy(self._pose, self._sensor[:, k + 1] + self._plan.offset[:, k + 1])
            self._meas[:, k + 1] = self._plan.apply(k + 1, z, self._meas)
        self._k = k + 1
        return self.measurement
