"""The physical bounds of a scenario's numbers, in one place.

Each key's own check (type, sign, "a probability in [0, 1]") lives with the record that owns it; this
table adds the range a differential-drive robot can physically have, wide enough for any real robot
and narrow enough that no law, filter or plant can overflow: with every number inside it, the largest
product a step forms (a gain times a speed times an error held to 1e6 m) stays below 1e25, far from
the 1.8e308 of a float. A value outside is refused by the loader with the key, the bound and why
(``check_scenario``), so no such value reaches the loop.

``BOUNDS`` maps a dotted key to its ``Bound``; every number of the key's value (a number, a vector or
a matrix) must lie within it. Keys of a reference apply to the reference types that have them. Limits
on the commands (``limits.*``, the MPC's ``v_min``, ``v_max``, ``w_max``) have no bound: a command is
clipped to them, so a large one only means "no limit".
"""

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Bound:
    """|value| <= ``high``, and |value| >= ``low`` unless the value is 0 and ``zero_ok``; ``what`` says why."""

    high: float
    what: str
    low: float = 0.0
    zero_ok: bool = True

    def rule(self):
        if self.low > 0:
            zero = ", or 0" if self.zero_ok else ""
            return f"between {_g(self.low)} and {_g(self.high)}{zero}"
        return f"at most {_g(self.high)} in magnitude"

    def holds(self, x):
        size = abs(x)
        if size > self.high:
            return False
        return size >= self.low or (self.zero_ok and x == 0)


def _g(x):
    """1e6, 1e-6, 1000, 10: as the README's table writes the bounds."""
    return f"{x:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


LENGTH = Bound(1e6, "a position or length in m: 1000 km, the laws hold position errors to that")
POSE = Bound(1e6, "a pose or pose offset in m, m, rad")
SIZE = Bound(1e6, "a size the laws divide by, in m: 1 µm to 1000 km", low=1e-6, zero_ok=False)
ANGLE = Bound(1e6, "an angle in rad")
PATH_SPEED = Bound(1e3, "the path's speed in m/s: 1 µm/s to 1 km/s", low=1e-6, zero_ok=False)
TURN_RATE = Bound(1e3, "a turn rate in rad/s")
PATH_RATE = Bound(1e3, "the path's angular rate in rad/s", low=1e-6, zero_ok=False)
GAIN = Bound(1e4, "a gain or weight of a law: a time constant of 0.1 ms")
VARIANCE = Bound(1e12, "a variance in m² or rad²: a standard deviation of 0.1 nm to 1000 km", low=1e-20)
SIGMA = Bound(1e6, "a sigma-point parameter")
DOF = Bound(1e6, "degrees of freedom of a Student-t", low=1e-3, zero_ok=False)
NOISE_DOF = Bound(1e6, "degrees of freedom of the noise, 0 for Gaussian")
RELATIVE = Bound(10.0, "a relative size error: the true size at most 11 times the nominal")
TIME = Bound(1e6, "a time constant or planning step in s: 11 days")
TIME_STEP = Bound(1e6, "a control step in s: 1 µs and up", low=1e-6, zero_ok=False)
COUNT = Bound(1e6, "a count of particles")
LATENCY = Bound(1e6, "a command latency in control steps, each command held in flight that long")
MASS = Bound(1e6, "a robot's mass in kg: 1 g to 1000 t", low=1e-3, zero_ok=False)
INERTIA = Bound(1e6, "an inertia in kg m^2: 1e-12 and up, or 0", low=1e-12)
PLANT_RATE = Bound(1e6, "a loop's bandwidth in rad/s")
SLOPE = Bound(1e3, "a standard deviation per metre of range")
ODOMETRY_SCALE = Bound(10.0, "an odometry scale: at most 10 times the wheels' motion")
ODOMETRY_NOISE = Bound(1e2, "a variance of the odometry per step in m²/s² or rad²/s²: a standard deviation of 10 m/s", low=1e-20)

BOUNDS = {
    "start": POSE,
    "dt": TIME_STEP,
    "reference.start": LENGTH,
    "reference.centre": LENGTH,
    "reference.heading": ANGLE,
    "reference.phase": ANGLE,
    "reference.speed": PATH_SPEED,
    "reference.radius": SIZE,
    "reference.semi_axes": SIZE,
    "reference.size": SIZE,
    "reference.rate": PATH_RATE,
    **{f"controller.{k}": GAIN for k in ("C1", "C2", "C3", "A", "B", "D", "K_X", "K_theta", "eta_X", "eta_theta",
                                          "c_Y", "point_gain", "q_position", "q_heading", "r_speed", "r_rate")},
    "controller.soft_start_tau": TIME,
    "controller.step": TIME,
    "controller.boundary_layer": LENGTH,
    "controller.lookahead": SIZE,
    "filter.kappa": SIGMA,
    "filter.beta": SIGMA,
    "filter.Q": VARIANCE,
    "filter.R": VARIANCE,
    "filter.P0": VARIANCE,
    "filter.psi": LENGTH,
    "filter.particles": COUNT,
    "filter.dof": DOF,
    "noise.Q": VARIANCE,
    "noise.R": VARIANCE,
    "robot.wheel_radius": SIZE,
    "robot.track_width": SIZE,
    "disturbance.wheel_radius_error": RELATIVE,
    "disturbance.track_width_error": RELATIVE,
    "disturbance.heading_rate_bias": TURN_RATE,
    "disturbance.process_dof": NOISE_DOF,
    "disturbance.measurement_dof": NOISE_DOF,
    "disturbance.kick": POSE,
    "disturbance.start_std": POSE,
    "disturbance.estimate_offset": POSE,
    "faults.outlier_size": LENGTH,
    "faults.bias": POSE,
    "robot.mass": MASS,
    "robot.yaw_inertia": INERTIA,
    "robot.wheel_inertia": INERTIA,
    "robot.com_offset": LENGTH,
    "robot.max_speed": PATH_SPEED,
    "plant.motor_tau": TIME,
    "plant.latency": LATENCY,
    "plant.bandwidth": PLANT_RATE,
    "plant.kp": GAIN,
    "plant.ki": GAIN,
    "plant.substep": TIME_STEP,
    "plant.physics_step": TIME_STEP,
    "sensor.R": VARIANCE,
    "sensor.landmarks": LENGTH,
    "sensor.max_range": LENGTH,
    "sensor.correlation_time": TIME,
    "sensor.range_std_slope": SLOPE,
    "odometry.scale": ODOMETRY_SCALE,
    "odometry.noise": ODOMETRY_NOISE,
    "odometry.lag": TIME,
}
"""Dotted key -> its physical bound (see the README's table of keys)."""


def _numbers(value):
    """Every number of a value (a number, a list, a matrix), flattened."""
    if value is None or isinstance(value, (str, bool)):
        return []
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return []
    return arr.ravel().tolist()


def check(key, value, bound=None):
    """Raise ValueError naming ``key``, the bound and why unless every number of ``value`` is within it."""
    bound = BOUNDS[key] if bound is None else bound
    for x in _numbers(value):
        if math.isfinite(x) and not bound.holds(x):
            raise ValueError(f"{key} must be {bound.rule()} ({bound.what}; see biotrack.scenario.bounds), got {value!r}")


def check_scenario(scenario):
    """Check every key of ``BOUNDS`` that the scenario has; raises the first ValueError found."""
    for key, bound in BOUNDS.items():
        section, _, name = key.rpartition(".")
        owner = getattr(scenario, "plant_config" if section == "plant" else section) if section else scenario
        value = getattr(owner, name, None)
        if value is not None:
            check(key, value, bound)
