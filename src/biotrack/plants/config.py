"""``plant``: which true robot a scenario's loop drives, and its physical limits.

``plant.type`` is one of

- ``kinematic`` (the default): the thesis's unicycle, which executes any command (``plants.kinematic``);
- ``limited``: the same behind a drive with wheel speed and acceleration limits, a motor lag and a
  command latency (``plants.limited``);
- ``dynamic``: the dynamic unicycle with torque-limited wheel-speed loops and optional slip
  (``plants.dynamic``), on the body of the scenario's ``robot`` section;
- ``mujoco``: a differential-drive robot in MuJoCo (``plants.mujoco``, the extra ``biotrack[mujoco]``).

Every limit is off (None) unless given; a key that the chosen plant does not use is refused, so that a
limit cannot be set and silently ignored. The filter and the controller keep the nominal kinematic
model: the plant is the truth they do not know.
"""

import math
from dataclasses import dataclass

from ..checks import check_number

PLANT_TYPES = ("kinematic", "limited", "dynamic", "mujoco")
KEYS = {
    "kinematic": (),
    "limited": ("wheel_speed_max", "wheel_accel_max", "scaling", "motor_tau", "latency"),
    "dynamic": ("wheel_speed_max", "scaling", "torque_max", "bandwidth", "kp", "ki", "friction", "substep"),
    "mujoco": ("wheel_speed_max", "scaling", "torque_max", "bandwidth", "kp", "ki", "mjcf", "physics_step"),
}
"""The keys each plant uses (besides ``type``)."""


@dataclass(frozen=True)
class PlantConfig:
    """``plant`` (see the module's docstring): limits in rad/s, rad/s^2, N m; times in s."""

    type: str = "kinematic"
    wheel_speed_max: float = None  # rad/s, each wheel
    wheel_accel_max: float = None  # rad/s^2, each wheel
    scaling: str = "clip"  # or "curvature": both wheels scaled by one factor, v / w kept
    motor_tau: float = 0.0  # s, first-order motor lag (0: none)
    latency: int = 0  # control steps between a command and its execution
    torque_max: float = None  # N m, each wheel's motor
    bandwidth: float = 50.0  # rad/s, where the wheel-speed loop's gains are placed (``drivetrain``)
    kp: float = None  # N m s/rad, the loop's gains when given
    ki: float = None  # N m/rad
    friction: float = None  # Coulomb coefficient of the wheels on the floor (None: they never slip)
    substep: float = 0.001  # s, the dynamic plant's integration step
    mjcf: str = None  # a MuJoCo model of the user's own (actuators named left_wheel, right_wheel)
    physics_step: float = 0.002  # s, MuJoCo's step

    def __post_init__(self):
        if self.type not in PLANT_TYPES:
            raise ValueError(f"plant.type must be one of {', '.join(PLANT_TYPES)}, got {self.type!r}")
        for name, default in _DEFAULTS.items():
            if getattr(self, name) != default and name not in KEYS[self.type]:
                users = [kind for kind, keys in KEYS.items() if name in keys]
                who = users[0] if len(users) == 1 else f"{', '.join(users[:-1])} and {users[-1]}"
                raise ValueError(f"plant.{name} applies to the {who} plant{'s' if len(users) > 1 else ''}, "
                                 f"not to plant.type = {self.type!r}")
        for name in ("wheel_speed_max", "wheel_accel_max", "torque_max", "friction"):
            check_number(f"plant.{name}", getattr(self, name), above=0, unit="(leave it out for no limit)", allow_none=True)
        if not (math.isfinite(self.physics_step) and self.physics_step > 0):
            raise ValueError(f"plant.physics_step must be a finite time > 0 (s), got {self.physics_step!r}")

    def limit(self, name):
        """A limit as the plants take it: inf when off."""
        value = getattr(self, name)
        return math.inf if value is None else float(value)

    def build(self, robot, kinematic_plant):
        """The plant of this configuration around the scenario's kinematic plant (geometry, disturbances,
        step) and its ``robot`` section (the body of the dynamic and MuJoCo plants)."""
        from . import dynamic, limited
        from .drivetrain import SpeedLoop

        if self.type == "kinematic":
            return kinematic_plant
        if self.type == "limited":
            return limited.LimitedPlant(kinematic_plant, self.limit("wheel_speed_max"), self.limit("wheel_accel_max"), self.scaling,
                                        self.motor_tau, self.latency)
        body = robot.body
        loop = SpeedLoop.placed(body, robot.wheel_radius, robot.track_width, self.bandwidth, self.limit("torque_max"), self.kp, self.ki)
        if self.type == "dynamic":
            return dynamic.DynamicPlant(kinematic_plant, body, loop, self.limit("wheel_speed_max"), self.scaling, self.limit("friction"),
                                        self.substep)
        from .mujoco import MujocoPlant  # the extra biotrack[mujoco]

        return MujocoPlant(kinematic_plant, body, loop, self.limit("wheel_speed_max"), self.scaling, self.mjcf, self.physics_step)


_DEFAULTS = {name: getattr(PlantConfig, name) for name in PlantConfig.__dataclass_fields__ if name != "type"}
