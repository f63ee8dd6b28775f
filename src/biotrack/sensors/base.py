"""The ``sensor`` section of a scenario, and the readings a sensor gives as a batch of runs goes.

A sensor kind is a module of this package (``pose``, ``position``, ``landmarks``) that writes its
h(x, params) -> z and its Jacobian H once, with the angle components of z (their residuals wrapped),
the readings one sample holds (``parts``: one, or one per landmark, each with h's parameters) and
which of them a robot at a pose gets (``readable``). The same h makes the simulated readings
(``Readings``, ``compiled.read``) and drives the filter (``estimation.models.sensor_models``: one measurement
model per part), so no filter knows a sensor by name.

Timing: ``rate`` (Hz; 0: a reading every step) samples the sensor on its own clock (a step reads when
a sample time falls in it); ``delay`` (s, a whole number of steps) is how late a reading reaches the
filter. Noise, per reading: Gaussian with covariance R; Student-t with ``disturbance.measurement_dof``
degrees of freedom (the Gaussian vector scaled by sqrt((nu - 2) / chi2_nu), same covariance);
``correlation_time`` tau (s) makes it a first-order Gauss-Markov process from sample to sample,
e_j = a e_{j-1} + sqrt(1 - a^2) w_j with a = exp(-(t_j - t_{j-1}) / tau) (the same variance, a
lag-one autocorrelation of a); ``range_std_slope`` (landmarks) adds slope * range to the range's
standard deviation.
"""

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..checks import check_covariance
from ..geometry import TWO_PI
from ..noise.pcg64 import run_state, seed_words
from . import compiled, landmarks, pose, position
from .faults import ACTIVE, FaultsConfig, fault_streams

KINDS = {module.NAME: module for module in (pose, position, landmarks)}
"""The sensor kinds by ``sensor.type``."""
MAX_LANDMARKS = 64
"""The most landmarks a map may have."""
STREAM = 7
"""The sensor's own random stream of a run, spawn_key (run, STREAM) (beside the world's, ``sim.cycle``, and
the faults', ``sensors.faults``)."""


def kind_module(name):
    """The module of the sensor kind ``name``; an unknown kind raises, naming the kinds there are."""
    if name not in KINDS:
        raise ValueError(f"sensor.type must be one of {', '.join(KINDS)}, got {name!r}")
    return KINDS[name]


def _number(key, value, rule, ok):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not ok(value):
        raise ValueError(f"sensor.{key} must be {rule}, got {value!r}")


@dataclass(frozen=True)
class SensorConfig:
    """``sensor``: what reads the robot, how often, how late and with what noise (``biotrack.sensors``).

    ``type``: "pose" (the thesis's: the full pose, its noise ``noise.R``), "position" ((x, y);
    ``R`` a variance or [var_x, var_y], m^2) or "landmarks" (range and bearing to each of
    ``landmarks`` = [[x, y], ...] seen within ``max_range`` (m; None: unbounded) and the
    ``field_of_view`` (rad, centred ahead); ``R`` = [var_range, var_bearing]). ``rate`` (Hz, 0: every
    step), ``delay`` (s), ``correlation_time`` (s, 0: white) and ``range_std_slope`` (landmarks) as
    this module says.
    """

    type: str = "pose"
    R: Any = None
    landmarks: Any = None
    max_range: float = None
    field_of_view: float = TWO_PI
    rate: float = 0.0
    delay: float = 0.0
    correlation_time: float = 0.0
    range_std_slope: float = 0.0
    TYPES: ClassVar[tuple] = tuple(KINDS)

    def __post_init__(self):
        kind = kind_module(self.type)
        _number("rate", self.rate, "a rate >= 0 (Hz; 0: a reading every step)", lambda v: v >= 0)
        _number("delay", self.delay, "a time >= 0 (s)", lambda v: v >= 0)
        _number("correlation_time", self.correlation_time, "a time >= 0 (s; 0: white noise)", lambda v: v >= 0)
        _number("range_std_slope", self.range_std_slope, "a slope >= 0 (m of standard deviation per m of range)", lambda v: v >= 0)
        if kind is pose:
            if self.R is not None:
                raise ValueError("sensor.R is the position and landmark sensors' noise; the pose sensor's is noise.R")
        elif self.R is None:
            raise ValueError(f"sensor.R is required for the {self.type} sensor: its {'[var_range, var_bearing]' if kind is landmarks else 'variance (m^2)'}")
        else:
            self.R_matrix(None)
        if kind is landmarks:
            self._check_map()
        else:
            for key, default in (("landmarks", None), ("max_range", None), ("field_of_view", TWO_PI), ("range_std_slope", 0.0)):
                if getattr(self, key) != default:
                    raise ValueError(f"sensor.{key} is read by the landmarks sensor only (sensor.type is {self.type!r})")

    def _check_map(self):
        marks = self.landmarks
        if marks is None:
            raise ValueError("sensor.landmarks is required for the landmarks sensor: the map, [[x, y], ...] (m)")
        rule = f"a list of 1 to {MAX_LANDMARKS} landmarks [x, y] of finite numbers (m)"
        if not isinstance(marks, (list, tuple)) or not 1 <= len(marks) <= MAX_LANDMARKS:
            raise ValueError(f"sensor.landmarks must be {rule}, got {marks!r}")
        for i, mark in enumerate(marks):
            if not (isinstance(mark, (list, tuple)) and len(mark) == 2
                    and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in mark)):
                raise ValueError(f"sensor.landmarks[{i}] must be a landmark [x, y] of finite numbers (m), got {mark!r}")
        object.__setattr__(self, "landmarks", [[float(v) for v in mark] for mark in marks])
        if self.max_range is not None:
            _number("max_range", self.max_range, "a range > 0 (m), or left out for no limit", lambda v: 0 < v)
        _number("field_of_view", self.field_of_view, "an angle in (0, 2 pi] (rad)", lambda v: 0 < v <= TWO_PI)

    @property
    def kind(self):
        """The module of this sensor's kind."""
        return KINDS[self.type]

    @property
    def is_thesis(self):
        """The thesis's sensor: the pose, every step, white noise, on time (the compiled cycle's)."""
        return self.type == "pose" and self.rate == 0 and self.delay == 0 and self.correlation_time == 0

    @property
    def reads_pose(self):
        """True when a reading is the whole pose (a controller can run on it without a filter)."""
        return self.type == "pose"

    def R_matrix(self, noise_R):
        """The covariance of one reading: ``noise_R`` (3x3, ``noise.R``) for the pose sensor, else ``sensor.R``."""
        if self.kind is pose:
            return check_covariance("noise.R", noise_R, 3)
        return check_covariance("sensor.R", self.R, self.kind.SIZE, allow_singular=False)

    def parts(self):
        """h's parameters of each reading of one sample (one, or one per landmark)."""
        return self.kind.parts(self)


    def check_timing(self, dt, T):
        """Raise when the rate or the delay does not fit the scenario's step dt and horizon T."""
        if self.rate > 1.0 / dt * (1 + 1e-9):
            raise ValueError(f"sensor.rate must be at most 1 / dt = {1.0 / dt:g} Hz (a reading a step), got {self.rate!r}")
        if self.delay > T:
            raise ValueError(f"sensor.delay must not exceed T = {T!r} s, got {self.delay!r}")
        steps = self.delay / dt
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ValueError(f"sensor.delay must be a whole number of steps dt = {dt!r} s, got {self.delay!r}")

    def delay_steps(self, dt):
        return int(round(self.delay / dt))

    def due(self, steps, dt):
        """Which steps 0..steps take a sample (steps + 1,): every one at rate 0, else those in which a
        sample time i / rate falls (step 0 always)."""
        if self.rate == 0:
            return np.ones(steps + 1, dtype=bool)
        count = np.floor(np.arange(steps + 1) * dt * self.rate + 1e-9)
        return np.concatenate([[True], count[1:] > count[:-1]])


class Readings:
    """The readings of a batch of runs, sample by sample: z = h(p) + e where the sensor sees, with the
    faults the scenario injects (``compiled.sample``).

    Each run draws its errors and faults from its own streams (``compiled``, ``faults``), so run i reads the
    same numbers alone as in any batch, and as in the compiled cycle; a reading not taken (not due, a
    landmark not seen, or dropped) is NaN. ``flags`` holds the fault flags of the last sample read (runs,).
    """

    def __init__(self, config: SensorConfig, R, dof, seed, run_ids, steps, dt, faults: "FaultsConfig | None" = None):
        self.config, self.kind, self.dt = config, config.kind, dt
        self.due, self.coefficient = schedule(config, steps, dt)
        self.params, self.marks = compiled.params(config, R, dof), compiled.marks(config)
        self.faults = (FaultsConfig() if faults is None else faults).params(dt)
        words = seed_words(seed)
        self.gens = np.array([run_state(words, int(run), STREAM) for run in run_ids], dtype=np.uint64).reshape(-1, 4)
        self.fault_gens = np.zeros((len(run_ids), 3, 4), dtype=np.uint64)
        if self.faults[ACTIVE]:
            self.fault_gens[:] = [fault_streams(words, int(run), steps + 1) for run in run_ids]
        self.parts, m = len(config.parts()), self.kind.SIZE
        self.errors = np.zeros((self.parts * m, len(run_ids)))
        self.held = np.full((self.parts * m, len(run_ids)), np.nan)
        self.flags = np.zeros(len(run_ids), dtype=np.int8)

    @property
    def shape(self):
        """(parts, m): the readings of one sample."""
        return self.parts, self.kind.SIZE

    def read(self, k, poses):
        """The sample of step k (time k dt) from the true poses (runs, 3): (runs, parts, m), NaN where none is taken."""
        runs = poses.shape[0]
        self.flags = np.zeros(runs, dtype=np.int8)
        if not self.due[k]:
            return np.full((runs, *self.shape), np.nan)
        out, flags = np.empty((self.parts * self.kind.SIZE, runs)), np.zeros(runs, dtype=np.int64)
        t = -math.inf if k == 0 else k * self.dt  # the first sample starts the filter: no fault touches it
        compiled.sample_all(self.kind.KIND, self.params, self.marks, self.faults, np.ascontiguousarray(poses, dtype=float), t,
                            float(self.coefficient[k]), self.gens, self.fault_gens, self.errors, out, self.held, flags)
        self.flags = flags.astype(np.int8)
        return np.ascontiguousarray(out.T).reshape(runs, *self.shape)


def schedule(config, steps, dt):
    """(due, a): which steps take a sample (``SensorConfig.due``) and the Gauss-Markov coefficient
    a = exp(-(t_j - t_{j-1}) / tau) of each step's sample (0 at the first, for a white sensor and where
    no sample is due)."""
    due = config.due(steps, dt)
    a = np.zeros(steps + 1)
    if config.correlation_time > 0:
        k = np.flatnonzero(due)
        a[k[1:]] = np.exp(-np.diff(k) * dt / config.correlation_time)
    return due, a
