"""Sensor faults injected into a scenario's readings, of every sensor kind: outliers, dropouts, a stuck
sensor, a bias step.

The ``faults`` section of a scenario configures them (every key off by default). They act on the
readings the filter receives after the first (the reading at time 0, which starts the filter, is left
alone), in this order at each reading:

1. bias step: from time ``bias_from`` on, the sensor reads as if the robot were offset by ``bias``
   (m, m, rad): the pose sensor's reading gets ``bias`` added, the position sensor's its (x, y), the
   landmark sensor's ranges and bearings are those seen from the offset pose (a camera mounted askew);
2. outliers: with probability ``outlier_probability`` a reading gets an extra offset drawn from
   N(0, ``outlier_size``^2) on each pose component (m, m, rad), taken the same way (for the landmark
   sensor the whole sample: a frame misplaced);
3. stuck sensor: from ``stuck_from`` for ``stuck_duration`` seconds (default: to the end) the sensor
   repeats its last reading from before ``stuck_from`` (a ``stuck_from`` of ``NEVER_STEPS`` steps or
   more, beyond any run, is a sensor that never sticks);
4. dropouts: with probability ``dropout_probability``, and always inside ``dropout_windows``
   ([[start, end], ...] in s, end excluded), the reading is missing: all NaN.

A sensor with a rate of its own takes these at the readings it takes (one draw of each kind a reading);
the thesis's sensor at every step. The faults are injected by compiled code (``inject`` for the thesis's
sensor, ``offset`` and ``finish`` around a sensor's own reading, ``sensors.compiled.sample``) whichever
path runs the loop. The random faults of run i draw from ``SeedSequence(seed, spawn_key=(i, 4))``, a
stream of their own beside the run's noise (``spawn_key=(i,)``) and disturbances: run i gives the same
faults alone or in any batch, and adding faults leaves the noise draws as they were.
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._jit import jit, jit_inline
from ..checks import check_number
from ..geometry import wrap_scalar
from ..noise.pcg64 import next_double, next_uint64, run_state, standard_normal
from ..noise.streams import run_generator

Windows = Any  # a list of [start, end] pairs, s

OUTLIER, DROPOUT, STUCK, BIAS = 1, 2, 4, 8
"""Flags of ``SimResult.injected_faults``: which faults were injected into each measurement."""


NEVER_STEPS = 2.0**52
"""A time this many steps dt or more from the start is never reached: a run has at most
``scenario.MAX_STEPS`` (1e9) steps. Below it, consecutive steps k dt are distinct floats, so the
measurement before ``stuck_from`` is found in a step or two; beyond it they are not (1e23 s at
dt = 0.01 would be 1e25 steps)."""


@dataclass(frozen=True)
class FaultsConfig:
    """``faults``: what goes wrong with the sensor (see the module's docstring for the order)."""

    outlier_probability: float = 0.0
    outlier_size: float = 0.0
    dropout_probability: float = 0.0
    dropout_windows: Windows = ()
    stuck_from: float = None
    stuck_duration: float = None
    bias_from: float = None
    bias: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("outlier_probability", "dropout_probability"):
            p = getattr(self, name)
            check_number(f"faults.{name}", p, at_least=0)
            if p > 1:
                raise ValueError(f"faults.{name} must be a probability in [0, 1], got {p!r}")
        check_number("faults.outlier_size", self.outlier_size, at_least=0)
        if self.outlier_probability > 0 and self.outlier_size == 0:
            raise ValueError("faults.outlier_size must be > 0 when faults.outlier_probability is")
        windows = self.dropout_windows
        if not isinstance(windows, (list, tuple)):
            raise ValueError(f"faults.dropout_windows must be a list of [start, end] pairs (s), got {windows!r}")
        clean = []
        for w in windows:
            ok = isinstance(w, (list, tuple)) and len(w) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in w)
            if not ok or not 0 <= w[0] < w[1]:
                raise ValueError(f"faults.dropout_windows: each window must be [start, end] with 0 <= start < end (s), got {w!r}")
            clean.append((float(w[0]), float(w[1])))
        object.__setattr__(self, "dropout_windows", tuple(clean))
        check_number("faults.stuck_from", self.stuck_from, at_least=0, allow_none=True)
        check_number("faults.bias_from", self.bias_from, at_least=0, allow_none=True)
        if self.stuck_duration is not None:
            if self.stuck_from is None:
                raise ValueError("faults.stuck_duration needs faults.stuck_from")
            check_number("faults.stuck_duration", self.stuck_duration, above=0, unit="(s)")
        bias = np.asarray(self.bias, dtype=float)
        if bias.shape != (3,) or not np.all(np.isfinite(bias)):
            raise ValueError(f"faults.bias must be three finite numbers [x, y, theta] (m, m, rad), got {self.bias!r}")
        object.__setattr__(self, "bias", tuple(float(b) for b in bias))
        if self.bias_from is None and np.any(bias != 0):
            raise ValueError("faults.bias needs faults.bias_from, the time of the step (s)")

    @property
    def active(self):
        """True when any fault is configured."""
        return self != FaultsConfig()

    def params(self, dt):
        """The parameter vector (slots below) for measurements at times k dt."""
        never = self.stuck_from is None or not self.stuck_from / dt < NEVER_STEPS  # (inf at 1e308 / 0.01)
        stuck_end = math.inf if never or self.stuck_duration is None else self.stuck_from + self.stuck_duration
        stuck_from = math.inf if never else self.stuck_from
        # the reading a stuck sensor repeats: the last before stuck_from (time k dt, as the loop has it), or z_0
        source = 0
        if not never:
            source = max(0, math.ceil(self.stuck_from / dt) - 1)
            while source > 0 and not source * dt < stuck_from:
                source -= 1
            while (source + 1) * dt < stuck_from:
                source += 1
        windows = [v for w in self.dropout_windows for v in w]
        bias_from = math.inf if self.bias_from is None else self.bias_from
        return np.array([float(self.active), self.outlier_probability, self.outlier_size, self.dropout_probability, bias_from,
                         *self.bias, stuck_from, stuck_end, source, len(self.dropout_windows), *windows], dtype=float)


FAULT_STREAM = 4
"""The run's stream of sensor faults (``noise.run_generator``; 0 is the noise, 1-3 the plant's disturbances)."""

# slots of the faults' parameter vector (``FaultsConfig.params``)
ACTIVE, OUTLIER_P, OUTLIER_SIZE, DROPOUT_P, BIAS_FROM, BIAS_VALUE, STUCK_FROM, STUCK_END, STUCK_SOURCE, WINDOWS = 0, 1, 2, 3, 4, 5, 8, 9, 10, 11
"""1 when any fault is on; the outliers' probability and size; the dropouts' probability; the bias's
start (inf: none) and size (3); the stuck window [from, end) and the measurement it repeats; the count
of dropout windows, then each window's [start, end)."""


def fault_generator(seed, run):
    """The generator of run ``run``'s random faults, apart from its noise and disturbances."""
    return run_generator(seed, run, FAULT_STREAM)


@jit
def _skip_uniforms(g, count):
    for _ in range(count):
        _, g = next_uint64(g)
    return g


@jit
def _skip_normals(g, count):
    for _ in range(count):
        _, g = standard_normal(g)
    return g


@jit
def fault_streams(words, run, size):
    """Run ``run``'s fault draws as three generators, each at the first of its block of the fault stream:
    ``size`` uniforms for the outliers, then ``size`` normal 3-vectors for their sizes, then ``size``
    uniforms for the dropouts (every run draws them all, so one kind of fault does not move another's)."""
    g_outlier = run_state(words, run, FAULT_STREAM)
    g_size = _skip_uniforms(g_outlier, size)
    g_dropout = _skip_normals(g_size, 3 * size)
    return g_outlier, g_size, g_dropout


@jit_inline
def take_fault_gens(a, j):
    """Robot j's fault streams (``fault_streams``) from row j of a (robots, 3, 4)."""
    return ((a[j, 0, 0], a[j, 0, 1], a[j, 0, 2], a[j, 0, 3]), (a[j, 1, 0], a[j, 1, 1], a[j, 1, 2], a[j, 1, 3]),
            (a[j, 2, 0], a[j, 2, 1], a[j, 2, 2], a[j, 2, 3]))


@jit_inline
def put_fault_gens(a, j, g):
    """Write robot j's fault streams g into row j of a (robots, 3, 4)."""
    for r in range(3):
        a[j, r, 0], a[j, r, 1], a[j, r, 2], a[j, r, 3] = g[r]


@jit_inline
def draw(q, t, streams):
    """A reading's fault draws (one of each kind, whether or not it is faulted, so that one kind of fault does
    not move another's) at time t: the pose offset of the bias and the outlier, the flags so far, whether
    it is dropped and the streams advanced."""
    g_outlier, g_size, g_dropout = streams
    u_outlier, g_outlier = next_double(g_outlier)
    n0, g_size = standard_normal(g_size)
    n1, g_size = standard_normal(g_size)
    n2, g_size = standard_normal(g_size)
    u_dropout, g_dropout = next_double(g_dropout)
    flags = 0
    o0 = o1 = o2 = 0.0
    if t >= q[BIAS_FROM]:
        o0, o1, o2 = o0 + q[BIAS_VALUE], o1 + q[BIAS_VALUE + 1], o2 + q[BIAS_VALUE + 2]
        flags |= BIAS
    if u_outlier < q[OUTLIER_P]:
        size = q[OUTLIER_SIZE]
        o0, o1, o2 = o0 + n0 * size, o1 + n1 * size, o2 + n2 * size
        flags |= OUTLIER
    else:
        o0, o1, o2 = o0 + 0.0, o1 + 0.0, o2 + 0.0
    dropped = u_dropout < q[DROPOUT_P]
    for i in range(int(q[WINDOWS])):
        dropped |= t >= q[WINDOWS + 1 + 2 * i] and t < q[WINDOWS + 2 + 2 * i]
    return (o0, o1, o2), flags, dropped, (g_outlier, g_size, g_dropout)


@jit_inline
def stuck(q, t):
    """True when a reading at time t repeats the one held (inside the stuck window)."""
    return t >= q[STUCK_FROM] and t < q[STUCK_END]


@jit
def inject(q, t, z_clean, mu, streams, held):
    """The thesis's sensor's measurement after the first, at time t, from the pose and its noise mu, faulted
    as q says.

    ``streams`` are the run's fault generators (``fault_streams``), each drawn once a measurement;
    ``held`` the reading a stuck sensor repeats. Returns (z, flags, streams); in the order of the
    module's docstring: bias and outlier offsets added to the noise, then stuck, then dropped.
    """
    (o0, o1, o2), flags, dropped, streams = draw(q, t, streams)
    z = (z_clean[0] + (mu[0] + o0), z_clean[1] + (mu[1] + o1), wrap_scalar(z_clean[2] + (mu[2] + o2)))
    if stuck(q, t):
        z = held
        flags |= STUCK
    if dropped:
        z = (math.nan, math.nan, math.nan)
        flags |= DROPOUT
    return z, flags, streams
