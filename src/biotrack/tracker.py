"""The online API: one robot, one measurement at a time, for a real control loop.

``Tracker.step(t, z)`` runs the same filter and controller kernels as ``simulate``: predict with the
previous command over the time since the previous call, update with z, then command (v, w) from the
error to the reference at t. Fed the measurements of a simulated run, it gives that run's commands.
"""

import math

import numpy as np

from .control.limits import CommandLimits
from .estimation import NoFilter
from .estimation.health import StepStatus
from .robot import tracking_error
from .scenario import Scenario, load_scenario
from .validation import check_time_step


class Tracker:
    """Filter and controller for one robot; ``estimate`` and ``covariance`` hold the filter's state.

    ``dt`` is the nominal control period (s): the controller's internal states (the shunting neuron)
    integrate over it, while the filter predicts over the time that actually passed between calls.
    ``seed`` seeds a filter that draws random numbers (the particle filter) as run 0 of a simulation.
    """

    def __init__(self, reference, controller, filter=None, P0=None, dt=0.01, limits=None, seed=0):
        self.dt = check_time_step(dt)
        self.seed = seed
        self.reference = reference
        self.controller = controller
        self.limits = limits if limits is not None else CommandLimits()
        self.filter = filter if filter is not None else NoFilter()
        if P0 is None:  # the filter starts from the first measurement, so from its covariance
            P0 = getattr(self.filter, "R", None)
        self._P0 = np.zeros((3, 3)) if P0 is None else np.asarray(P0, dtype=float).reshape(3, 3)
        self.reset()

    @classmethod
    def from_scenario(cls, scenario):
        """A tracker with the scenario's reference, controller, filter and initial covariance."""
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        return cls(sc.reference, sc.controller.build(), sc.filter.build(sc.noise), sc.filter.initial_covariance(sc.noise), sc.dt, sc.limits, sc.seed)

    def reset(self):
        """Forget the estimate and the controller's state; the next ``step`` starts from its measurement."""
        self._belief = None  # the filter's FilterState
        self._t = None
        self._u = None
        self._state = self.controller.initial_state(1)
        self._status = None
        self._stopped = False

    @property
    def stopped(self):
        """True when the last ``step`` commanded an emergency stop because the estimate was not finite."""
        return self._stopped

    @property
    def status(self):
        """The ``StepStatus`` of the last step (None before the first)."""
        return self._status

    @property
    def estimate(self):
        """The filter's pose estimate (x, y, theta), or None before the first step."""
        return None if self._belief is None else self._belief.x[0].copy()

    @property
    def covariance(self):
        return self._P0.copy() if self._belief is None else self._belief.P[0].copy()

    def step(self, t, z):
        """Filter the measurement z = (x, y, theta) taken at time t (s) and return the command (v, w).

        A NaN or infinite component of z is left out of the update (an all-NaN z: predict only), as in
        ``simulate``; ``status`` tells what was done. Until the first whole pose arrives, the
        command is (0, 0). The command is held to the tracker's ``limits`` (against the previous
        command, from rest at the first step). Should the estimate (or the command) ever not be
        finite, the command is a stop, (0, 0), ``stopped`` is set, and the filter starts afresh from
        the next whole measurement.
        """
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"t must be a finite time in seconds, got {t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        z = np.asarray(z, dtype=float)
        if z.shape != (3,):
            raise ValueError(f"z must be a pose (x, y, theta) of shape (3,), got shape {z.shape}")
        if self._belief is None:
            if not np.all(np.isfinite(z)):  # nothing to start from: stay at rest until a whole pose arrives
                self._status = StepStatus.MISSING
                return 0.0, 0.0
            self._belief = self.filter.start(z[None], self._P0[None], seed=self.seed, runs=[0])
            self._status = StepStatus.USED
        else:
            dt = t - self._t
            if not dt > 0:
                raise ValueError(f"t must increase from one step to the next (dt = {dt!r} s)")
            belief = self.filter.predict_state(self._belief, self._u, dt)
            status = belief.status
            if np.all(np.isfinite(belief.x)) and np.all(np.isfinite(belief.P)):  # else: stop, below
                belief = self.filter.update_state(belief, z[None])
                status = status | belief.status
            self._belief, self._status = belief, StepStatus(int(status[0]))
        elapsed = self.dt if self._t is None else t - self._t
        self._t = t
        self._stopped = not (np.all(np.isfinite(self._belief.x)) and np.all(np.isfinite(self._belief.P)))
        if not self._stopped:
            ref = self.reference.sample(np.array([t]))
            error = tracking_error(ref.pose, self._belief.x)
            v, w, state = self.controller.command(t, error, ref.v_d, ref.w_d, self._state, self.dt)
            if self.limits.active:
                previous = np.zeros((1, 2)) if self._u is None else self._u
                v, w = self.limits.apply(v, w, previous[:, 0], previous[:, 1], elapsed)
            self._stopped = not (math.isfinite(v[0]) and math.isfinite(w[0]) and np.all(np.isfinite(state)))
        if self._stopped:  # never drive on a broken estimate: stop, and restart the filter from the next pose
            self._belief = None
            self._u = np.zeros((1, 2))
            return 0.0, 0.0
        self._state = state
        self._u = np.array([[v[0], w[0]]])
        return float(v[0]), float(w[0])
