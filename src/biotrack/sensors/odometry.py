"""The wheels' odometry: what the filter predicts with when ``filter.input = "odometry"``.

On a real robot the command and the motion differ (the motors lag, the wheels saturate or slip), and a
filter should predict from what the wheels did. The odometry is the executed (v, w) as the wheel encoders
measure it, the wheels' speeds through the nominal geometry (2.53-2.54); on the kinematic plant, whose
wheels turn as commanded, that is the command. It reaches the filter scaled by ``scale`` = [s_v, s_w]
(an encoder's miscalibration), ``lag`` s late and with white noise of variances ``noise`` =
[var_v, var_w] per step, drawn from the run's own stream (``STREAM``): ``measure`` is the one copy, for
the compiled loop's lanes and the object path's runs alike.
"""

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit, jit_inline
from ..noise.pcg64 import standard_normal

STREAM = 8
"""The odometry's random stream of a run, spawn_key (run, STREAM)."""
SCALE_V, SCALE_W, STD_V, STD_W, LAG, RADIUS, TRACK = range(7)
"""Slots of the odometry's parameter vector: the scales, the noise's standard deviations, the lag in steps,
the nominal wheel radius and track width the encoders are read with."""
SIZE = 7


def _pair(key, value, rule, ok):
    if not (isinstance(value, (list, tuple)) and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and ok(v) for v in value)):
        raise ValueError(f"odometry.{key} must be {rule}, got {value!r}")
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class OdometryConfig:
    """``odometry``: the wheel odometry the filter predicts with when ``filter.input = "odometry"``:
    ``scale`` = [s_v, s_w] (default 1), ``lag`` (s, a whole number of steps), ``noise`` = [var_v, var_w]
    (m^2/s^2, rad^2/s^2 per step; default 0)."""

    scale: tuple = (1.0, 1.0)
    lag: float = 0.0
    noise: tuple = (0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "scale", _pair("scale", self.scale, "two scales [s_v, s_w]", lambda v: True))
        object.__setattr__(self, "noise", _pair("noise", self.noise, "two variances [var_v, var_w] >= 0", lambda v: v >= 0))
        if isinstance(self.lag, bool) or not isinstance(self.lag, (int, float)) or not (math.isfinite(self.lag) and self.lag >= 0):
            raise ValueError(f"odometry.lag must be a time >= 0 (s), got {self.lag!r}")

    @property
    def is_default(self):
        return self == OdometryConfig()

    def check_timing(self, dt, T):
        steps = self.lag / dt
        if self.lag > T or abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ValueError(f"odometry.lag must be a whole number of steps dt = {dt!r} s, at most T = {T!r} s, got {self.lag!r}")

    def params(self, dt, wheel_radius, track_width):
        p = np.zeros(SIZE)
        p[SCALE_V], p[SCALE_W] = self.scale
        p[STD_V], p[STD_W] = math.sqrt(self.noise[0]), math.sqrt(self.noise[1])
        p[LAG], p[RADIUS], p[TRACK] = round(self.lag / dt), wheel_radius, track_width
        return p


@jit_inline
def executed(p, v, w, left, right):
    """The executed (v, w) the encoders measure: the wheels' speeds left, right (rad/s) through the nominal
    geometry (2.53-2.54) where the plant has them (finite), else the command (v, w) (the kinematic plant)."""
    wheels = (abs(left) < math.inf) & (abs(right) < math.inf)
    if not wheels:
        return v, w
    return 0.5 * p[RADIUS] * (left + right), p[RADIUS] * (right - left) / p[TRACK]


@jit_inline
def measure(p, v, w, ring, j, k, gen):
    """Robot j's odometry at step k from its executed (v, w) of that step: the value ``lag`` steps back
    (the robot at rest before its first step; ``ring`` (2 (lag + 1), robots) keeps them, zeroed at the
    start), scaled, with the step's noise from ``gen``; returns (v, w, gen)."""
    size = int(p[LAG]) + 1
    slot = k % size
    ring[2 * slot, j], ring[2 * slot + 1, j] = v, w
    old = (k + 1) % size  # the slot of step k - lag
    n0, gen = standard_normal(gen)
    n1, gen = standard_normal(gen)
    return p[SCALE_V] * ring[2 * old, j] + p[STD_V] * n0, p[SCALE_W] * ring[2 * old + 1, j] + p[STD_W] * n1, gen


@jit
def measure_all(p, v, w, left, right, ring, k, gens):
    """``measure`` of every run from its command (v, w) and wheel speeds (NaN: none); (runs, 2)."""
    out = np.empty((v.size, 2))
    for j in range(v.size):
        ve, we = executed(p, v[j], w[j], left[j], right[j])
        out[j, 0], out[j, 1], g = measure(p, ve, we, ring, j, k, (gens[j, 0], gens[j, 1], gens[j, 2], gens[j, 3]))
        gens[j, 0], gens[j, 1], gens[j, 2], gens[j, 3] = g
    return out
