"""The online API: one robot, one measurement at a time, for a real control loop.

``Tracker.step(t, z)`` runs the same filter and controller kernels as ``simulate``: predict with the
previous command over the time since the previous call, update with z, then command (v, w) from the
error to the reference at t. Fed the measurements of a simulated run, it gives that run's commands.

For components with a ``Spec`` (``sim.cycle.compiled_path``) a step is one call of the compiled
cycle (``online.compiled.step``), the state held in a small array; other components go through their
objects, in the same order (``cycle.estimate_objects``, then ``cycle.command_objects``).

Readings that come at their own times, of any sensor (``biotrack.sensors``: a landmark reading, a GPS
fix), take the asynchronous form instead: ``update(t, z, sensor=...)`` predicts to t with the last
input and corrects with z, ``predict(t, u)`` advances the estimate with an input of one's own (the
wheel odometry; once one is given, the input the tracker predicts with until the next), ``command(t)``
gives the command from the estimate at t; ``step(t, z)`` is
``update(t, z)`` then ``command(t)``. For compiled components each is one kernel call on the same state
array (``online.predict``, ``update``, ``command``), for the pose, position and landmark sensors alike; a
reading the kernels do not take (a pose with its R given to a filter of another measurement) hands the
state over to the objects. A reading taken before the last call (a late one: ``history``) is fused at
its own time, the filter's calls since run again (``online.history``).

The gate that refuses a wild reading must not refuse a robot that really went elsewhere (pushed,
slipping, stalled): the ``reacquire_after``-th whole pose in a row that it refuses starts the filter
afresh instead, as the first pose did, with a ``ReacquiredWarning`` (once) and ``reacquired`` /
``reacquisitions`` to read.
"""

import dataclasses
import math
import numbers
import threading
import warnings

import numpy as np

from ..checks import check_covariance, check_number, check_time_step
from ..control.base import Controller
from ..control.limits import CommandLimits
from ..estimation import NoFilter
from ..estimation import _pose_kernels as pose_kernels
from ..estimation.base import Filter
from ..estimation.health import PARTIAL, REJECTED, REPAIRED, USED, StepStatus, check_bad_covariance
from ..references import SPEED_MESSAGE, Reference
from ..scenario import Scenario, load_scenario
from ..sensors import SensorConfig
from ..sensors import compiled as sensors
from ..sim import cycle
from . import compiled as online
from .history import Call, History, LateReadingError

_FLOAT64 = np.dtype(np.float64)


def _time(t):
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"t must be a finite time in seconds, got {t!r}") from None
    if not math.isfinite(t):
        raise ValueError(f"t must be finite, got {t!r}")
    return t


def _pose(z):
    """z as a new float64 array of shape (3,)."""
    try:
        z = np.array(z, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"z must be a pose (x, y, theta) of three numbers, got {z!r}") from None
    if z.shape != (3,):
        raise ValueError(f"z must be a pose (x, y, theta) of shape (3,), got shape {z.shape}")
    return z


PLAUSIBLE = 1 - 1e-12
"""The gate probability of a tracker whose filter has no gate of its own: a measurement this far out
(NIS beyond the chi-square quantile, 58 for a whole pose) is refused (REJECTED), so one wild reading
(a sensor's 1e308) cannot take the estimate away; after an outage P has grown with the time that
passed, so the measurements that follow are taken again."""


REACQUIRE_AFTER = 25
"""The poses the gate refuses in a row after which the filter starts afresh from the last of them:
0.25 s at the default 100 Hz. A filter consistent with its sensor refuses one pose in 1e12 with
``PLAUSIBLE`` (one in 1000 with a gate of 0.999), so such a run is never chance: the robot is not where
the model has it (pushed, its wheels slipping or stalled, its plant at a limit), and every later pose
would be refused as well, P staying at its steady state while the estimate dead-reckons away.

The count bounds how far the estimate can run from the robot before it is caught: about that many
steps at the speed commanded. A robot held in place while the tracker drives it (line-noise, 30 s):
the estimate at most 0.9 m from it at 25 (0.4 m at 10, 1.8 m at 50; 30 m with no restart); a 0.5 m
kick is caught at the 25th pose. A smaller count would also restart the filter on a shorter burst of
wild readings (it then starts again from the good readings that follow, as many later).

Why start afresh rather than grow P: the refused pose is the best thing known of where the robot is,
and the filter's start already says how to begin from one (x = z, P = P0), on the compiled path and
the objects alike; P grown until the gate lets the pose in would need a growth set by the size of the
departure, and would give a mean of the stale estimate and the pose, no better than the pose."""


class ReacquiredWarning(RuntimeWarning):
    """The gate refused ``Tracker.reacquire_after`` poses in a row and the filter started afresh from the measured pose."""


def _check_components(reference, controller, filt, limits, seed, gate_probability, reacquire_after):
    """Refuse, where they enter, components that are not components and numbers that are not numbers."""
    if not isinstance(reference, Reference):
        raise TypeError(f"reference must be a biotrack Reference (Line, Circle, Ellipse, FigureEight or FunctionReference from "
                        f"biotrack.references), got {reference!r}; Tracker.from_scenario builds one from a scenario")
    if not all(hasattr(controller, name) for name in ("state_size", "initial_state", "command")):
        raise TypeError(f"controller must be a controller (state_size, initial_state and command: biotrack.control.protocol; "
                        f"e.g. biotrack.control.Bioinspired()), got {controller!r}")
    if filt is not None and not all(hasattr(filt, name) for name in ("start", "predict_state", "update_state")):
        raise TypeError(f"filter must be a biotrack filter (start, predict_state and update_state: biotrack.estimation) or None "
                        f"(no filter: the controller sees z), got {filt!r}")
    if limits is not None and not isinstance(limits, CommandLimits):
        raise TypeError(f"limits must be a CommandLimits (biotrack.control.CommandLimits) or None (no limits), got {limits!r}")
    if not (isinstance(seed, numbers.Integral) and not isinstance(seed, bool) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0 (the seed of a filter that draws random numbers, as run 0), got {seed!r}")
    p = gate_probability
    if p is not None and not (isinstance(p, numbers.Real) and not isinstance(p, bool) and 0 < p < 1):
        raise ValueError(f"gate_probability must be a probability in (0, 1), or None for no gate, got {p!r}")
    n = reacquire_after
    if n is not None and not (isinstance(n, numbers.Integral) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"reacquire_after must be an integer >= 1 (poses the gate refuses in a row before the filter starts "
                         f"afresh from the measured pose), or None for never, got {n!r}")


def _gated(filt, probability):
    """The filter with a gate of that probability when it has none and takes one (None: as it is)."""
    if probability is None or not dataclasses.is_dataclass(filt) or getattr(filt, "gate_probability", 0) is not None:
        return filt
    try:
        return dataclasses.replace(filt, gate_probability=probability)
    except ValueError:  # a filter that weighs outliers its own way (the particle filter)
        return filt


def _over(filt, steps):
    """The filter with its process noise over ``steps`` nominal steps (Q is per step); itself when steps is 1
    or it has no Q to scale."""
    if steps == 1.0 or not (dataclasses.is_dataclass(filt) and isinstance(getattr(filt, "Q", None), np.ndarray)):
        return filt
    return dataclasses.replace(filt, Q=filt.Q * steps)


def _reading_R(R):
    """A two-component reading's covariance as ``online.update`` takes it: (r00, r01, r11, 0, 0, 0)."""
    return np.array([R[0, 0], R[0, 1], R[1, 1], 0.0, 0.0, 0.0])


class Tracker:
    """Filter and controller for one robot; ``estimate`` and ``covariance`` hold the filter's state.

    ``dt`` is the nominal control period (s): the controller's internal states (the shunting neuron)
    integrate over it, while the filter predicts over the time that actually passed between calls,
    with the process noise of that time (the filter's Q is per nominal step: over 1.5 dt it is 1.5 Q).
    A filter without a gate of its own gets the loose ``gate_probability`` one (``PLAUSIBLE``; None: no
    gate; ``filter`` is the filter so gated). When the gate refuses ``reacquire_after`` poses in a row
    (``REACQUIRE_AFTER``; a pose the filter takes ends the run, a missing one does not; None: never),
    the last of them, if whole (else the next whole one refused), starts the filter afresh as the first
    pose did: x = that pose, P = P0, status USED; ``reacquired`` tells, ``reacquisitions`` counts, and
    the first time a ``ReacquiredWarning`` says so.
    A tracker steps one measurement at a time, so threads sharing it take turns: the compiled step is
    one kernel call that holds the GIL, the object path takes a lock.
    ``seed`` seeds a filter that draws random numbers (the particle filter) as run 0 of a simulation.
    ``P0`` (default: the filter's R, as the first estimate is the first measurement) is the
    covariance of that estimate. The components are fixed at construction (``compiled`` says
    whether the calls are the compiled cycle's kernels: they are when the components allow it, unless
    ``compiled=False``, which runs every call through the objects). ``history`` (s, default 0: none) is
    how long before the last call a reading given to ``update`` may have been taken: such a late reading is
    fused at its own time, the filter's part of every call since run again (``online.history``; the
    commands sent and the controller's state stay as they were).
    """

    def __init__(self, reference: Reference, controller: Controller, filter: "Filter | None" = None, P0=None, dt: float = 0.01,
                 limits: "CommandLimits | None" = None, seed: int = 0, gate_probability: "float | None" = PLAUSIBLE,
                 reacquire_after: "int | None" = REACQUIRE_AFTER, sensor: "SensorConfig | None" = None, start=None,
                 compiled: bool = True, history: float = 0.0):
        if not isinstance(compiled, (bool, np.bool_)):
            raise TypeError(f"compiled must be True (the kernels, where the components allow them) or False (the objects), got {compiled!r}")
        _check_components(reference, controller, filter, limits, seed, gate_probability, reacquire_after)
        if sensor is not None and not isinstance(sensor, SensorConfig):
            raise TypeError(f"sensor must be a biotrack.sensors.SensorConfig (a scenario's sensor section) or None (the pose), got {sensor!r}")
        self._sensor = SensorConfig() if sensor is None else sensor
        self._start = None if start is None else _pose(start)
        if self._start is not None and not np.all(np.isfinite(self._start)):
            raise ValueError(f"start must be a finite pose (x, y, theta), got {start!r}")
        if self._start is None and not self._sensor.reads_pose:
            raise ValueError(f"the {self._sensor.type} sensor reads no pose to start the filter from: give the start pose (start=)")
        self._readings = {}  # per sensor given to ``update``: ``_reading``
        span = check_number("history", history, at_least=0, unit="(s)")
        self._history = History(span) if span > 0 else None  # the calls a late reading goes back through
        self._dt = check_time_step(dt)
        self._reacquire_after = None if reacquire_after is None else int(reacquire_after)
        self._seed = int(seed)
        self._reference = reference
        self._controller = controller
        self._limits = limits if limits is not None else CommandLimits()
        self._filter = _gated(filter if filter is not None else NoFilter(), gate_probability)
        self._lock = threading.RLock()
        if P0 is None and self._sensor.reads_pose:  # the filter starts from the first measurement, so from its covariance
            P0 = getattr(self._filter, "R", None)
        if P0 is None and not self._sensor.reads_pose:
            raise ValueError(f"P0 is required with the {self._sensor.type} sensor: the covariance of the start pose")
        self._P0 = np.zeros((3, 3)) if P0 is None else check_covariance("P0", P0, 3)
        self._reads_pose = self._sensor.reads_pose
        self._compiled = bool(compiled) and cycle.compiled_path(controller, self._filter, reference=reference, sensor=self._sensor)
        if self._compiled:
            self._constants = online.constants(reference, controller, self._filter, self._P0, self.dt, self._limits, self._reacquire_after,
                                               self._start)
        self.reset()

    @classmethod
    def from_scenario(cls, scenario: "Scenario | str", gate_probability: "float | None" = PLAUSIBLE,
                      reacquire_after: "int | None" = REACQUIRE_AFTER, compiled: bool = True, history: "float | None" = None) -> "Tracker":
        """A tracker with the scenario's reference, controller, filter and initial covariance; ``history``
        (default: the sensor's ``delay``) as ``Tracker``'s: the scenario's late readings, each given to
        ``update`` at the time it was taken, when it arrives, are fused as ``simulate`` fuses them."""
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        # the filter starts at the start pose, as simulate's does (a late sensor's first reading comes after the first command)
        start = sc.start_estimate if not sc.sensor.reads_pose or sc.sensor.delay > 0 else None
        return cls(sc.reference, sc.controller.build(), sc.build_filter(), sc.initial_covariance, sc.dt, sc.limits, sc.seed,
                   gate_probability, reacquire_after, sensor=sc.sensor, start=start, compiled=compiled,
                   history=sc.sensor.delay if history is None else history)

    dt = property(lambda self: self._dt, doc="The nominal control period (s).")
    seed = property(lambda self: self._seed, doc="The seed of a filter that draws random numbers.")
    reference = property(lambda self: self._reference, doc="The reference path.")
    controller = property(lambda self: self._controller, doc="The tracking controller.")
    filter = property(lambda self: self._filter, doc="The filter (``NoFilter``: the controller sees z).")
    limits = property(lambda self: self._limits, doc="The ``CommandLimits`` the commands are held to.")
    sensor = property(lambda self: self._sensor, doc="The ``SensorConfig`` whose readings ``update`` takes by default.")
    start = property(lambda self: None if self._start is None else self._start.copy(),
                     doc="The pose the first asynchronous call starts the filter at (None: the first whole pose read).")
    history = property(lambda self: 0.0 if self._history is None else self._history.span,
                       doc="How long (s) before the last call a reading given to ``update`` may have been taken (0: none).")
    reacquire_after = property(lambda self: self._reacquire_after,
                               doc="The poses the gate may refuse in a row before the filter starts afresh (None: never).")

    @property
    def compiled(self):
        """True when ``step``, ``predict``, ``update`` and ``command`` are each one call of a compiled kernel
        (``cycle.compiled_path`` holds for the components and the sensor; an ``update`` the kernels do not
        take, a pose with its R given to a filter of another measurement, hands the state over to the
        objects for good)."""
        return self._compiled

    def reset(self):
        """Forget the estimate, the controller's state and the calls kept for late readings (``history``); the
        next ``step`` starts from its measurement."""
        self._warned = False  # the ReacquiredWarning: once between resets
        if self._history is not None:
            self._history.clear()
        if self._compiled:
            self._s = online.initial_state()
            return
        self._belief = None  # the filter's FilterState
        self._t = None
        self._t_command = None  # the time of the last command (the asynchronous calls)
        self._u = None
        self._input = None  # the last input given to ``predict`` (None: none yet, the commands drive the prediction)
        self._state = self._controller.initial_state(1)
        self._status = None
        self._stopped = False
        self._refused = 0  # poses refused in a row
        self._reacquired = 0  # the length of the run of refusals the last step ended by starting afresh, else 0
        self._reacquisitions = 0

    @property
    def stopped(self):
        """True when the last ``step`` commanded an emergency stop because the estimate was not finite."""
        return bool(self._s[online.STOPPED]) if self._compiled else self._stopped

    @property
    def refused_in_a_row(self):
        """The poses the gate has refused in a row, up to the last step (0 once it takes one)."""
        return int(self._s[online.REFUSED]) if self._compiled else self._refused

    @property
    def reacquired(self):
        """True when the last step started the filter afresh from its pose, the gate having refused
        ``reacquire_after`` in a row: the robot was not where the model had it."""
        return bool(self._s[online.REACQUIRED]) if self._compiled else bool(self._reacquired)

    @property
    def reacquisitions(self):
        """How often the filter started afresh so (``reacquired``) since the tracker was built or reset."""
        return int(self._s[online.REACQUISITIONS]) if self._compiled else self._reacquisitions

    @property
    def status(self):
        """The ``StepStatus`` of the last step (None before the first)."""
        if self._compiled:
            code = int(self._s[online.STATUS])
            return None if code < 0 else StepStatus(code)
        return self._status

    @property
    def estimate(self):
        """The filter's pose estimate (x, y, theta), or None before the first step."""
        if self._compiled:
            s = self._s
            return s[online.X : online.X + 3].copy() if s[online.STARTED] else None
        return None if self._belief is None else self._belief.x[0].copy()

    @property
    def covariance(self):
        """The estimate's covariance (3, 3); ``P0`` before the first step and after a stop."""
        if self._compiled:
            s = self._s
            return pose_kernels.matrix3(s[online.COV : online.COV + 6]) if s[online.STARTED] else self._P0.copy()
        return self._P0.copy() if self._belief is None else self._belief.P[0].copy()

    def step(self, t: float, z) -> "tuple[float, float]":
        """Filter the measurement z = (x, y, theta) taken at time t (s) and return the command (v, w).

        A NaN or infinite component of z is left out of the update (an all-NaN z: predict only), as in
        ``simulate``; ``status`` tells what was done. Until the first whole pose arrives, the
        command is (0, 0). The command is held to the tracker's ``limits`` (against the previous
        command, from rest at the first step). Should the estimate ever not be finite, or the command
        not be finite or be absurd (beyond ``control.limits.MAX_SPEED`` or ``MAX_TURN_RATE``), the
        command is a stop, (0, 0), ``stopped`` is set, and the filter starts afresh from the next
        whole measurement. A whole z that would be the gate's ``reacquire_after``-th refusal in a row
        (or a later one) restarts the filter from z instead (``reacquired``). t must increase from one
        step to the next.
        """
        if self._history is None:
            return self._step(t, z)
        with self._lock:
            u, z = self._input_now(step=True), _pose(z)
            v, w = self._step(t, z)
            self._record(_time(t), u, (z, self._sensor, None), restarted=self.reacquired)
            return v, w

    def _step(self, t, z):
        """``step`` itself (``step`` keeps the call for the late readings, with a history)."""
        if not (self._compiled and self._reads_pose):
            if not self._reads_pose:
                raise ValueError(f"step(t, z) takes a pose; this tracker's {self._sensor.type} sensor reads none: "
                                 "update(t, z) its readings, command(t) the command")
            with self._lock:  # one step at a time: threads sharing the tracker take turns
                return self._step_objects(t, z)
        kind = type(z)  # the compiled step is one kernel call holding the GIL: atomic among threads
        try:  # the two entry points take t and the pose as floats, converted by numba: no Python copies
            if kind is np.ndarray:
                if z.dtype is not _FLOAT64:  # float32, integers, ...: the kernel takes float64
                    z = _pose(z)
                v, w, code = online.step(self._s, self._constants, t, z)
            elif (kind is list or kind is tuple) and len(z) == 3:
                v, w, code = online.step_components(self._s, self._constants, t, *z)
            else:
                raise TypeError
        except (TypeError, ValueError, OverflowError):  # t or z of another kind: convert (or refuse) them
            t, z = _time(t), _pose(z)
            v, w, code = online.step(self._s, self._constants, t, z)
        if code:
            return self._finish(code, t, z, v, w)
        return v, w

    def _finish(self, code, t, z, v, w):
        """What a compiled step asked for: an error to raise (the step changed nothing) or warnings."""
        if code >= online.TIME_NOT_FINITE:
            self._refuse(code, t, z)
        for flag, where in ((online.WARN_PREDICT, "filter predict"), (online.WARN_UPDATE, "filter update")):
            if code & flag:
                check_bad_covariance(np.array([REPAIRED]), "repair", where)
        if code & online.WARN_REACQUIRED:
            self._warn_reacquired(t, z, int(self._s[online.REACQUIRED]))
        return v, w

    def _warn_reacquired(self, t, z, run):
        """The ``ReacquiredWarning``, the first time only (until a reset)."""
        if self._warned:
            return
        self._warned = True
        pose = ", ".join(f"{float(c):.6g}" for c in z)
        warnings.warn(f"Tracker: the gate refused {run} poses in a row (reacquire_after = {self._reacquire_after}); at t = {float(t):.6g} s "
                      f"the filter starts afresh from the measured pose ({pose}): the robot is not where the model has it. "
                      "Tracker.reacquired tells each time, Tracker.reacquisitions counts (this warning is not repeated)",
                      ReacquiredWarning, stacklevel=4)

    def _refuse(self, code, t, z):
        if code == online.TIME_NOT_FINITE:
            _time(t)
        if code == online.NOT_A_POSE:
            _pose(z)
        if code == online.TIME_NOT_INCREASING:
            raise ValueError(f"t must increase from one step to the next (dt = {float(t) - float(self._s[online.TIME])!r} s)")
        if code == online.TIME_GONE_BACK:
            raise ValueError(f"t must not go back: {t!r} s after {float(self._s[online.TIME])!r} s")
        if code == online.STEP_NOT_FINITE:
            check_time_step(float(t) - float(self._s[online.TIME]))
        if code == online.PATH_AT_REST:
            raise ValueError(SPEED_MESSAGE)
        check_bad_covariance(np.array([REPAIRED]), "raise", "filter predict" if code == online.RAISE_PREDICT else "filter update")

    def _step_objects(self, t, z):
        """``step`` through the component objects (any filter, controller and reference)."""
        t, z = _time(t), _pose(z)
        if self._t is not None:
            dt = t - self._t
            if not dt > 0:
                raise ValueError(f"t must increase from one step to the next (dt = {dt!r} s)")
            check_time_step(dt)
        if self._belief is None:
            if not np.all(np.isfinite(z)):  # nothing to start from: stay at rest until a whole pose arrives
                self._status, self._reacquired = StepStatus.MISSING, 0
                return 0.0, 0.0
            self._belief = self._filter.start(z[None], self._P0[None], seed=self.seed, runs=[0])
            self._status = StepStatus.USED
            refused = reacquired = 0
        else:
            dt = t - self._t
            belief = cycle.estimate_objects(_over(self._filter, dt / self.dt), self._belief, self._u, dt, z[None])
            status, refused, reacquired = int(belief.status[0]), self._refused, 0
            if status & REJECTED:
                refused += 1
                if self._reacquire_after is not None and refused >= self._reacquire_after and np.all(np.isfinite(z)):
                    belief = self._filter.start(z[None], self._P0[None], seed=self.seed, runs=[0])  # as at the first pose
                    status, refused, reacquired = (status & ~REJECTED) | USED, 0, refused
            elif status & (USED | PARTIAL):
                refused = 0
            self._belief, self._status = belief, StepStatus(status)
        elapsed = self.dt if self._t is None else t - self._t
        self._t = self._t_command = t
        self._stopped = not (np.all(np.isfinite(self._belief.x)) and np.all(np.isfinite(self._belief.P)))
        if not self._stopped:
            previous = np.zeros((1, 2)) if self._u is None else self._u
            ref = self._reference.sample(np.array([t]))
            v, w, state = cycle.command_objects(self._controller, self._limits, t, ref, self._belief.x, self._state, previous, self.dt, elapsed)
            self._stopped = not cycle.executable_runs(v, w, state)[0]
        self._reacquired, self._reacquisitions = reacquired, self._reacquisitions + bool(reacquired)
        if reacquired:
            self._warn_reacquired(t, z, reacquired)
        if self._stopped:  # never drive on a broken estimate: stop, and restart the filter from the next pose
            self._belief = None
            self._u = np.zeros((1, 2))
            self._refused = 0
            return 0.0, 0.0
        self._refused = refused
        self._state = state
        self._u = np.array([[v[0], w[0]]])
        return float(v[0]), float(w[0])

    # ---- readings at their own times -----------------------------------------------------------------

    def _to_objects(self):
        """Hand a compiled tracker's state to the objects (the asynchronous calls run through them)."""
        if not self._compiled:
            return
        s = self._s
        calls = [] if self._history is None else [c._replace(belief=self._objects_belief(c.belief)) for c in self._history.calls]
        self._compiled = False
        self.reset()
        if self._history is not None:
            self._history.calls = calls
        self._belief, self._t, self._status = self._objects_belief(s)
        if s[online.TIMED]:
            self._u = s[None, online.COMMAND : online.COMMAND + 2].copy()
        if s[online.COMMANDED]:
            self._t_command = float(s[online.T_COMMAND])
        if s[online.INPUT_GIVEN]:
            self._input = s[None, online.INPUT : online.INPUT + 2].copy()
        if self._controller.state_size:
            self._state = np.array([[s[online.LAW_STATE]]])
        self._stopped, self._refused = bool(s[online.STOPPED]), int(s[online.REFUSED])
        self._reacquired, self._reacquisitions = int(s[online.REACQUIRED]), int(s[online.REACQUISITIONS])

    def _objects_belief(self, s):
        """(belief, time, status) of the objects from the compiled state s: ``_belief_now``'s form."""
        belief = None
        if s[online.STARTED]:
            P = pose_kernels.matrix3(s[online.COV : online.COV + 6])
            belief = self._filter.start(s[None, online.X : online.X + 3], P[None], seed=self.seed, runs=[0])
        return belief, float(s[online.TIME]) if s[online.TIMED] else None, None if s[online.STATUS] < 0 else StepStatus(int(s[online.STATUS]))

    def _advance(self, t, u=None):
        """The belief predicted from the time of the last call to t with u (runs, 2; default the last input
        given to ``predict``, or, before one is, the last command)."""
        t = _time(t)
        if self._t is not None:
            dt = t - self._t
            if dt < 0:
                raise ValueError(f"t must not go back: {t!r} s after {self._t!r} s")
            if dt > 0 and self._belief is not None:
                check_time_step(dt)
                if u is None:
                    u = self._input if self._input is not None else self._u
                if u is None:  # no command yet: at rest
                    u = np.zeros((1, 2))
                self._belief = _over(self._filter, dt / self.dt).predict_state(self._belief, u, dt)
        elif self._start is not None and self._belief is None:  # the first call: the filter starts at the start pose
            self._belief = self._filter.start(self._start[None], self._P0[None], seed=self.seed, runs=[0])
        self._t = t
        return t

    def predict(self, t: float, u=None):
        """Advance the estimate to time t (s) with the input u = (v, w) over the time since the last call
        (the wheel odometry, say; default: the last input given, or, before one is, the last command sent).
        The input given is the one ``update`` and ``command`` then predict with until the next: the last
        known motion of the robot, rather than a command it may not have followed. Returns the estimate."""
        if u is not None:
            u = np.asarray(u, dtype=float).reshape(-1)
            if u.shape != (2,) or not np.all(np.isfinite(u)):
                raise ValueError(f"u must be an input (v, w) of two finite numbers, got {u!r}")
            u = u[None]
        with self._lock:
            used = None if self._history is None else self._input_now() if u is None else (float(u[0, 0]), float(u[0, 1]))
            if self._compiled:
                t = _time(t)
                given = u is not None
                code = online.predict(self._s, self._constants, t, u[0, 0] if given else 0.0, u[0, 1] if given else 0.0, given)
                if code:
                    self._finish(code, t, None, 0.0, 0.0)
            else:
                t = self._advance(t, u)
                if u is not None:
                    self._input = u
            self._record(t, used, None)
            return self.estimate

    def update(self, t: float, z, sensor: "SensorConfig | None" = None, R=None):
        """Correct the estimate with the reading z that ``sensor`` (a ``SensorConfig``; default the
        tracker's own) took at time t (s): first predicted to t with the last input (``predict``), then corrected,
        part by part (a landmark sensor's z is (landmarks, 2), NaN where a landmark was not seen). The
        filter takes the sensor's h and the covariance of its reading (its ``R``; ``noise.R``, which the
        pose sensor does not carry, is the filter's), or ``R``, that of this one reading (a localizer's
        pose with its covariance), where given. Returns the ``StepStatus`` of the correction; a pose
        starts the filter, as ``step`` does, when nothing has yet. A reading taken before the last call is
        fused at its own time (``history``); one older than the history kept, or from before the filter
        (re)started, raises ``LateReadingError`` and changes nothing."""
        sensor = self._sensor if sensor is None else sensor
        if not isinstance(sensor, SensorConfig):
            raise TypeError(f"sensor must be a biotrack.sensors.SensorConfig, got {sensor!r}")
        if R is not None:
            R = check_covariance("R", R, sensor.kind.SIZE)
        with self._lock:
            filters, way = self._reading(sensor)
            if filters is None and R is None:
                raise ValueError(f"a pose reading needs its covariance R (update(t, z, R=...)): this tracker's filter measures "
                                 f"something else ({self._filter.model.m} components, the {self._sensor.type} sensor's)")
            shape = (len(way[1]) if way else len(sensor.parts()), sensor.kind.SIZE)  # the kernel's landmarks: a row a part
            try:
                z = np.array(z, dtype=float).reshape(shape)
            except (TypeError, ValueError):
                raise ValueError(f"z must be a reading of the {sensor.type} sensor, {shape[0]} x {shape[1]} numbers, got {z!r}") from None
            t = _time(t)
            if not (way and self._compiled):
                self._to_objects()
            last = self._last_time()
            if self._history is not None and last is not None and t < last:
                return self._update_late(t, z, sensor, R, last)
            u = None if self._history is None else self._input_now()
            if self._compiled:
                status = self._update_compiled(t, z, way, R)  # a kernel writes nothing on an error
            else:
                before = self._belief_now()
                try:
                    status = self._update_objects(t, z, sensor, R, filters)
                except Exception:  # a correction that raises (a covariance to repair, ``on_bad_covariance = "raise"``) changes nothing
                    self._set_belief(before)
                    raise
            self._record(t, u, (z, sensor, R))
            return status

    def _update_objects(self, t, z, sensor, R, filters):
        """``update`` through the objects (``filters``: ``_reading``'s)."""
        self._advance(t)
        if self._belief is None:
            if not (sensor.reads_pose and np.all(np.isfinite(z))):  # nothing to start from yet
                self._status = StepStatus.MISSING
                return self._status
            self._belief = self._filter.start(z, self._P0[None], seed=self.seed, runs=[0])
            self._status = StepStatus.USED
            return self._status
        return self._correct(z, sensor, R, filters)

    def _correct(self, z, sensor, R, filters):
        """The objects' belief corrected with the reading z of the sensor (its own R where given)."""
        own_R = R is not None and dataclasses.is_dataclass(self._filter) and hasattr(self._filter, "R")  # NoFilter has none to replace
        if own_R:
            filters = cycle.sensor_filters(self._filter, sensor, R)
        belief = cycle.fuse(filters, self._belief, z[None])
        self._belief, self._status = belief, StepStatus(int(belief.status[0]))
        return self._status

    # ---- late readings: the calls since run again (``online.history``) -------------------------------

    def _last_time(self):
        """The time of the last call (None before the first)."""
        if self._compiled:
            return float(self._s[online.TIME]) if self._s[online.TIMED] else None
        return self._t

    def _input_now(self, step=False):
        """The input (v, w) the next call predicts with: the last input given to ``predict`` or, before one
        is (and always for ``step``), the last command."""
        if self._compiled:
            s = self._s
            at = online.INPUT if s[online.INPUT_GIVEN] and not step else online.COMMAND
            return float(s[at]), float(s[at + 1])
        u = self._u if step or self._input is None else self._input
        return (0.0, 0.0) if u is None else (float(u[0, 0]), float(u[0, 1]))

    def _belief_now(self):
        """The filter's state, to go back to: the compiled state array (a copy), or (belief, time, status)."""
        return self._s.copy() if self._compiled else (self._belief, self._t, self._status)

    def _set_belief(self, belief):
        if self._compiled:
            self._s[:] = belief
        else:
            self._belief, self._t, self._status = belief

    def _record(self, t, u, reading, restarted=False):
        """Keep the call (its time, the input it predicted with, its reading) for the late readings to come;
        a filter that does not run (not started, or stopped) or started afresh keeps nothing from before."""
        if self._history is None:
            return
        running = self._s[online.STARTED] != 0.0 if self._compiled else self._belief is not None
        if not running or restarted:
            self._history.clear()
        if running:
            self._history.add(Call(t, u, reading, self._belief_now()))

    def _update_late(self, t, z, sensor, R, last):
        """``update`` with a reading taken at t, before the last call: the filter back at the last call at or
        before t, corrected with z, and the filter's part of each call since run again."""
        if not np.any(np.isfinite(z)):  # nothing read: nothing to go back for
            self._set_status(StepStatus.MISSING)
            return StepStatus.MISSING
        calls = self._history.calls
        base = self._history.base(t)
        if base is None:
            if last - t > self._history.span:
                raise LateReadingError(f"t = {t!r} s is {last - t:.6g} s before the last call ({last!r} s): a reading that late needs "
                                       f"the calls since, and the tracker keeps them for history = {self._history.span:g} s")
            since = f"at {calls[0].t!r} s" if calls else "since"
            raise LateReadingError(f"t = {t!r} s is before the filter (re)started ({since}): a late reading goes back to the calls "
                                   "since the filter started, and there is none at or before t")
        later = calls[base + 1 :]
        present = self._belief_now()
        try:
            self._set_belief(calls[base].belief)
            status = self._redo(t, later[0].u, (z, sensor, R))
            redone = [Call(t, later[0].u, (z, sensor, R), self._belief_now())]
            for call in later:
                self._redo(call.t, call.u, call.reading)
                redone.append(call._replace(belief=self._belief_now()))
            after = self._belief_now()
        finally:
            self._set_belief(present)
        calls[base + 1 :] = redone
        if self._compiled:
            self._s[online.X : online.COV + 6] = after[online.X : online.COV + 6]
        else:
            self._belief = after[0]
        self._set_status(status)
        return status

    def _redo(self, t, u, reading):
        """The filter's part of a call again: predicted to t with u, then corrected with the reading, if any."""
        if self._compiled:
            code = online.predict(self._s, self._constants, t, u[0], u[1], True)
            if code:
                self._finish(code, t, None, 0.0, 0.0)
        else:
            self._advance(t, np.array([u]))
        if reading is None:
            return None
        z, sensor, R = reading
        filters, way = self._reading(sensor)
        return self._update_compiled(t, z, way, R) if self._compiled else self._correct(z, sensor, R, filters)

    def _set_status(self, status):
        if self._compiled:
            self._s[online.STATUS] = int(status)
        else:
            self._status = StepStatus(status)

    def _reading(self, sensor):
        """(filters, way) for the sensor's readings, made once per sensor: the tracker's filter on each part of
        its sample (``cycle.sensor_filters``: the objects'; None for a pose read by a filter of another
        measurement, which needs the reading's R), and (kind, landmarks (parts, 2), R of one reading (6,))
        for ``online.update``, None where the objects fuse them. A ValueError where the filter cannot read
        the sensor (a landmark or position sensor with no filter)."""
        key = id(sensor)
        if key not in self._readings:
            model = getattr(self._filter, "model", None)
            measures_pose = model is None or model.is_unicycle_pose  # the filter's own measurement is the pose
            own = None if sensor.type == "pose" else sensor.R_matrix(None)
            filters = cycle.sensor_filters(self._filter, sensor, own) if sensor.type != "pose" or measures_pose else None
            way = None
            if self._compiled and sensor.type != "pose":
                way = (sensor.kind.KIND, sensors.marks(sensor) if sensor.type == "landmarks" else np.zeros((1, 2)), _reading_R(own))
            elif self._compiled and measures_pose:
                R = getattr(self._filter, "R", None)  # none: no filter, which takes the pose itself
                way = (sensors.POSE, np.zeros((1, 2)), np.array(pose_kernels.sym6(R) if R is not None else np.zeros(6)))
            self._readings[key] = (sensor, filters, way)
        return self._readings[key][1:]

    def _update_compiled(self, t, z, way, R):
        kind, marks, own = way
        R = own if R is None else (np.array(pose_kernels.sym6(R)) if kind == sensors.POSE else _reading_R(R))
        code = online.update(self._s, self._constants, t, kind, z.reshape(-1), marks, R)
        if code:
            self._finish(code, t, None, 0.0, 0.0)
        return StepStatus(int(self._s[online.STATUS]))

    def command(self, t: float) -> "tuple[float, float]":
        """The command (v, w) at time t (s) from the estimate predicted to t, held to the limits against
        the last command over the time since it; (0, 0) until the filter has started, and a stop, as in
        ``step``, should the estimate or the command not be finite or be absurd."""
        with self._lock:
            if self._history is None:
                return self._command(t)
            u = self._input_now()
            v, w = self._command(t)
            self._record(_time(t), u, None)
            return v, w

    def _command(self, t):
        """``command`` itself (``command`` keeps the call for the late readings, with a history)."""
        if self._compiled:
            t = _time(t)
            v, w, code = online.command(self._s, self._constants, t)
            if code:
                self._finish(code, t, None, v, w)
            return v, w
        t = self._advance(t)
        if self._belief is None:
            return 0.0, 0.0
        elapsed = self.dt if self._t_command is None else t - self._t_command
        self._t_command = t
        self._stopped = not (np.all(np.isfinite(self._belief.x)) and np.all(np.isfinite(self._belief.P)))
        if not self._stopped:
            previous = np.zeros((1, 2)) if self._u is None else self._u
            ref = self._reference.sample(np.array([t]))
            v, w, state = cycle.command_objects(self._controller, self._limits, t, ref, self._belief.x, self._state, previous, self.dt,
                                                elapsed if elapsed > 0 else self.dt)
            self._stopped = not cycle.executable_runs(v, w, state)[0]
        if self._stopped:  # as ``step``: the filter starts afresh from the next pose (a sensor that reads none: after ``reset``)
            self._belief = None
            self._u = np.zeros((1, 2))
            return 0.0, 0.0
        self._state = state
        self._u = np.array([[v[0], w[0]]])
        return float(v[0]), float(w[0])
