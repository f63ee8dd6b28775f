"""What the speed jump costs a real robot: the thesis's controllers on plants that do not obey every command.

The thesis argues (§4.2, Figs 4.7-4.8) that backstepping's speed jump at t = 0 asks the motors for a
torque they do not have, and the bioinspired law does not. This study puts both laws on robots with
limits (``biotrack.scenario.presets``, and the thesis's own geometry with an assumed motor) and on the plants
that have them (``limited``, ``dynamic``, ``mujoco`` when installed), and measures:

- the demand: the largest wheel speed the commands ask for (the command through the nominal geometry,
  2.51-2.52) and, on the dynamic plant with its torque limit lifted, the largest torque the wheel-speed
  loops put out in the first ``START`` seconds: what the law asks, before any limit;
- on each limited robot: the peak torque and wheel speed, the time at a limit, and the loss against
  the ideal: the largest distance between the run's true path and the same run on the kinematic plant.

A slower robot than the thesis's (whose references run at 1 m/s) gets the reference slowed in time to
``SPEED_SHARE`` of its published maximum speed: the same path, the speed scaled, the horizon
stretched to match (``on_robot``). The gains stay the thesis's.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..plants.config import KEYS
from ..scenario import load_scenario
from ..scenario.presets import PRESETS

SCENARIOS = ("circle-1", "circle-1.5", "circle-start", "line-4")
CONTROLLERS = ("backstepping", "bioinspired")
SPEED_SHARE = 0.5
"""The share of a robot's published maximum speed a scaled reference runs at (the rest is the
controller's room to correct an error)."""
START = 0.5
"""s: the window at the start in which the demand of the speed jump is read."""
SCALING = "curvature"
"""How the plants hold a wheel-speed target beyond the limit: both wheels scaled together, so the path's
curvature is kept (clipping each wheel alone loses the turn, and a slow robot then leaves the path)."""
LIFTED = 1e9
"""N m: the torque limit of the demand's runs (none that binds)."""


@dataclass(frozen=True)
class Robot:
    """A robot of the study: a preset (or None: the thesis's geometry) with extra robot/plant keys."""

    key: str
    name: str
    preset: str = None
    keys: tuple = ()  # ((dotted key, value), ...)
    note: str = ""

    def limit(self, name):
        """The robot's plant limit ``name`` (its keys', else its preset's; None: not known)."""
        keys = dict(self.keys)
        if f"plant.{name}" in keys:
            return keys[f"plant.{name}"]
        return PRESETS[self.preset]["plant"].get(name) if self.preset else None

    def overrides(self, plant_type):
        """Its keys for a plant of ``plant_type``: a plant key only where that plant uses it (as a preset's)."""
        keys = {k: v for k, v in self.keys if not k.startswith("plant.") or k[len("plant."):] in KEYS[plant_type]}
        return {**({"robot.preset": self.preset} if self.preset else {}), **keys}


ROBOTS = (
    Robot("thesis", "thesis robot, 2 N m motors", None, (("plant.torque_max", 2.0), ("plant.wheel_speed_max", 40.0)),
          "the thesis's geometry (R = 0.05 m, D_w = 0.3 m) on biotrack's default 4 kg body, with assumed motors of 2 N m "
          "and 40 rad/s (2 m/s): the thesis gives neither"),
    Robot("burger", "TurtleBot3 Burger", "turtlebot3_burger"),
    Robot("waffle_pi", "TurtleBot3 Waffle Pi", "turtlebot3_waffle_pi"),
    Robot("jackal", "Clearpath Jackal", "jackal", note="no torque limit is published: its torque is measured, not held"),
)


def reference_speed(sc):
    """The reference's peak speed over the scenario's horizon (m/s)."""
    time = np.arange(sc.steps + 1) * sc.dt
    return float(np.max(np.abs(sc.reference.sample(time).v_d)))


def speed_scale(sc):
    """The factor the reference's speed is scaled by for the scenario's robot: SPEED_SHARE of its maximum
    speed over the reference's, at most 1 (a robot as fast as the thesis's keeps its references)."""
    if sc.robot.max_speed is None:
        return 1.0
    return min(1.0, SPEED_SHARE * sc.robot.max_speed / reference_speed(sc))


def time_scaling(sc, scale):
    """The overrides that slow the scenario's reference in time by ``scale`` (<= 1): the same path at scale
    times the speed, over T / scale (a whole number of steps)."""
    if scale == 1.0:
        return {}
    kind = sc.reference.type
    if kind not in ("line", "circle"):
        raise ValueError(f"time_scaling: a {kind} reference cannot be slowed here (lines and circles can)")
    key = "speed" if kind == "line" else "rate"
    return {f"reference.{key}": getattr(sc.reference, key) * scale, "T": math.ceil(sc.T / scale / sc.dt - 1e-9) * sc.dt}


def scale_of(scenario, robot):
    """The speed scale of the shipped scenario on ``robot`` (``speed_scale``)."""
    return speed_scale(load_scenario(scenario, robot.overrides("kinematic")))


def overrides(scenario, robot, plant_type, controller):
    """The overrides that put the shipped scenario on ``robot`` with the plant of ``plant_type`` under
    ``controller``, its reference scaled to the robot's speed (``speed_scale``); the limited plant gets
    the wheel acceleration its motors' torque gives (``limited_keys``), every plant curvature scaling."""
    keys = {**robot.overrides(plant_type), "plant.type": plant_type, "controller.type": controller}
    if plant_type != "kinematic":
        keys["plant.scaling"] = SCALING
    sc = load_scenario(scenario, keys)
    if plant_type == "limited":
        keys.update(limited_keys(sc, robot))
    return {**keys, **time_scaling(sc, speed_scale(sc))}


def limited_keys(sc, robot):
    """The limited plant's acceleration limit for ``robot`` in ``sc``: the wheel acceleration its motors'
    torque gives the inertia one wheel moves (``drivetrain.Body.reflected_inertia``), when a torque is known."""
    torque = robot.limit("torque_max")
    if torque is None:
        return {}
    return {"plant.wheel_accel_max": torque / sc.robot.body.reflected_inertia(sc.robot.wheel_radius, sc.robot.track_width)}


def loss_against_ideal(result, ideal):
    """Per run, the largest distance (m) between the true path and the same run's on the ideal plant."""
    return np.hypot(*(result.true_pose[..., :2] - ideal.true_pose[..., :2]).transpose(2, 0, 1)).max(axis=1)


def _start_steps(sc, window):
    return max(1, int(round(window / sc.dt)))


def demanded_wheel_speed(result, sc, window=START):
    """Per run, the largest |wheel speed| the commands ask for in the first ``window`` seconds (rad/s,
    the nominal geometry 2.51-2.52)."""
    steps = _start_steps(sc, window)
    left, right = sc.robot.drive.wheel_speeds(result.v[:, :steps], result.w[:, :steps])
    return np.maximum(np.abs(left), np.abs(right)).max(axis=1)


def demanded_torque(result, sc, window=START):
    """Per run, the largest |torque| in the first ``window`` seconds of a dynamic run (N m)."""
    return result.plant_signals["peak_torque"][:, : _start_steps(sc, window)].max(axis=1)
