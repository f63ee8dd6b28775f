"""Sensor faults injected into a scenario's measurements: outliers, dropouts, a stuck sensor, a bias step.

The ``faults`` section of a scenario configures them (every key off by default). They act on the
measurements z_1, z_2, ... that the filter receives (z_0, which starts the filter, is left alone), in
this order at each step:

1. bias step: ``bias`` (m, m, rad) is added from time ``bias_from`` on;
2. outliers: with probability ``outlier_probability`` a measurement gets an extra error drawn from
   N(0, ``outlier_size``^2) on each component (m, m, rad);
3. stuck sensor: from ``stuck_from`` for ``stuck_duration`` seconds (default: to the end) the sensor
   repeats its last reading from before ``stuck_from``;
4. dropouts: with probability ``dropout_probability``, and always inside ``dropout_windows``
   ([[start, end], ...] in s, end excluded), the measurement is missing: all NaN.

The random faults of run i draw from ``SeedSequence(seed, spawn_key=(i, 4))``, a stream of their own
beside the run's noise (``spawn_key=(i,)``) and disturbances: run i gives the same faults alone or in any batch, and
adding faults leaves the noise draws as they were.
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .noise import run_generator

Windows = Any  # a list of [start, end] pairs, s

OUTLIER, DROPOUT, STUCK, BIAS = 1, 2, 4, 8
"""Flags of ``SimResult.injected_faults``: which faults were injected into each measurement."""


def _finite_at_least(name, value, low, allow_none=True):
    if value is None and allow_none:
        return
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= low):
        raise ValueError(f"faults.{name} must be a finite number >= {low}, got {value!r}")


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
            _finite_at_least(name, p, 0.0, allow_none=False)
            if p > 1:
                raise ValueError(f"faults.{name} must be a probability in [0, 1], got {p!r}")
        _finite_at_least("outlier_size", self.outlier_size, 0.0, allow_none=False)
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
        _finite_at_least("stuck_from", self.stuck_from, 0.0)
        _finite_at_least("bias_from", self.bias_from, 0.0)
        if self.stuck_duration is not None:
            if self.stuck_from is None:
                raise ValueError("faults.stuck_duration needs faults.stuck_from")
            if not (isinstance(self.stuck_duration, (int, float)) and self.stuck_duration > 0 and math.isfinite(self.stuck_duration)):
                raise ValueError(f"faults.stuck_duration must be a finite number > 0 (s), got {self.stuck_duration!r}")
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


FAULT_STREAM = 4
"""The run's stream of sensor faults (``noise.run_generator``; 0 is the noise, 1-3 the plant's disturbances)."""


def fault_generator(seed, run):
    """The generator of run ``run``'s random faults, apart from its noise and disturbances."""
    return run_generator(seed, run, FAULT_STREAM)


@dataclass(frozen=True)
class FaultPlan:
    """The faults of a batch of runs, worked out before the loop.

    ``offset`` (runs, steps + 1, 3) is added to the measurement noise (bias and outliers); where
    ``stuck_source[k]`` >= 0 measurement k repeats measurement ``stuck_source[k]``; where ``dropped``
    (runs, steps + 1) it is NaN. ``injected`` holds the flags (OUTLIER, DROPOUT, STUCK, BIAS).
    """

    offset: np.ndarray
    stuck_source: np.ndarray
    dropped: np.ndarray
    injected: np.ndarray

    @classmethod
    def build(cls, config: FaultsConfig, seed, run_ids, time):
        n, size = len(run_ids), time.size
        later = np.arange(size) >= 1  # z_0 starts the filter and is left alone
        offset = np.zeros((n, size, 3))
        injected = np.zeros((n, size), dtype=np.int8)
        if config.bias_from is not None:
            biased = later & (time >= config.bias_from)
            offset[:, biased] += config.bias
            injected[:, biased] |= BIAS
        # every run draws all its random numbers, so one kind of fault does not move another's
        gens = [fault_generator(seed, int(r)) for r in run_ids]
        draws = [(g.random(size), g.standard_normal((size, 3)), g.random(size)) for g in gens]
        hit = later & (np.stack([d[0] for d in draws]) < config.outlier_probability)
        offset += np.where(hit[..., None], np.stack([d[1] for d in draws]) * config.outlier_size, 0.0)
        injected[hit] |= OUTLIER
        stuck_source = np.full(size, -1)
        if config.stuck_from is not None:
            end = math.inf if config.stuck_duration is None else config.stuck_from + config.stuck_duration
            stuck = later & (time >= config.stuck_from) & (time < end)
            before = np.flatnonzero(time < config.stuck_from)
            stuck_source[stuck] = before[-1] if before.size else 0
            injected[:, stuck] |= STUCK
        dropped = np.stack([d[2] for d in draws]) < config.dropout_probability
        for start, stop in config.dropout_windows:
            dropped |= (time >= start) & (time < stop)
        dropped &= later
        injected[dropped] |= DROPOUT
        return cls(offset, stuck_source, dropped, injected)

    def apply(self, k, z, measurements):
        """Measurement k of the batch: z (runs, 3) with its noise and offset, stuck or dropped as planned."""
        if self.stuck_source[k] >= 0:
            z = measurements[:, self.stuck_source[k]].copy()
        z[self.dropped[:, k]] = np.nan
        return z

