"""Real robots as scenario presets: ``robot.preset = "turtlebot3_burger"`` fills the robot and its limits.

A preset gives the ``robot`` section's geometry and body and the ``plant`` section's limits from the
makers' published specifications; every number below cites its source, and one that could not be
confirmed says so. Keys given in the scenario win over the preset's. A plant key is filled only for a
plant that uses it (``plants.config.KEYS``).
"""

from ..plants.config import KEYS

_TB3 = "https://github.com/ROBOTIS-GIT/turtlebot3 (tag 2.3.6)"
_TB3_SPEC = "https://emanual.robotis.com/docs/en/platform/turtlebot3/features/ (specification table)"
_OPENCR = "https://github.com/ROBOTIS-GIT/OpenCR (tag 1.5.3), libraries/turtlebot3_ros2/src/turtlebot3/turtlebot3.cpp"
_DXL = "https://emanual.robotis.com/docs/en/dxl/x/{}/ (stall torque at the 11.1 V battery's voltage)"
_JACKAL = "https://github.com/jackal/jackal (noetic-devel), jackal_description/urdf/jackal.urdf.xacro"
_JACKAL_CONTROL = "https://github.com/jackal/jackal (noetic-devel), jackal_control/config/control.yaml"
_JACKAL_MANUAL = "https://docs.clearpathrobotics.com/docs/robots/outdoor_robots/jackal/user_manual_jackal (specifications)"

PRESETS = {
    "turtlebot3_burger": {
        "robot": {"wheel_radius": 0.033, "track_width": 0.160, "mass": 1.0, "yaw_inertia": 2.5e-3, "com_offset": -0.004,
                  "wheel_inertia": 2.07e-5, "max_speed": 0.22},
        "plant": {"wheel_speed_max": 6.388, "torque_max": 1.4},
        "sources": {
            "wheel_radius": f"{_TB3}, turtlebot3_node/param/burger.yaml: radius 0.033",
            "track_width": f"{_TB3}, turtlebot3_node/param/burger.yaml: separation 0.160",
            "mass": f"{_TB3_SPEC}: weight (+ SBC + battery + sensors) 1 kg",
            "yaw_inertia": f"derived from {_TB3}, turtlebot3_description/urdf/turtlebot3_burger.urdf: base_link izz 2.006e-3 plus the "
                           "wheels, lidar and caster as point masses about the axle's midpoint (the URDF's placeholder inertias left out)",
            "com_offset": "derived from the same URDF: the centre of mass of all its links, 4 mm behind the wheel axle",
            "wheel_inertia": "the same URDF: a wheel's spin inertia 2.07e-5 kg m^2; the servo's rotor through its 258.5:1 gearbox "
                             "is not published (UNCONFIRMED, left out)",
            "max_speed": f"{_TB3_SPEC}: maximum translational velocity 0.22 m/s",
            "wheel_speed_max": f"{_OPENCR}: max_linear_velocity = wheel_radius * 2 pi * model_motor_rpm / 60 with model_motor_rpm = 61, "
                               "i.e. 61 rpm = 6.388 rad/s at the wheel (0.211 m/s, below the published 0.22)",
            "torque_max": f"{_DXL.format('xl430-w250')}: XL430-W250-T stall torque 1.4 N m at 11.1 V, the wheel on the servo's horn",
        },
    },
    "turtlebot3_waffle_pi": {
        "robot": {"wheel_radius": 0.033, "track_width": 0.287, "mass": 1.8, "yaw_inertia": 1.66e-2, "com_offset": -0.006,
                  "wheel_inertia": 2.07e-5, "max_speed": 0.26},
        "plant": {"wheel_speed_max": 8.063, "torque_max": 2.7},
        "sources": {
            "wheel_radius": f"{_TB3}, turtlebot3_node/param/waffle_pi.yaml: radius 0.033",
            "track_width": f"{_TB3}, turtlebot3_node/param/waffle_pi.yaml: separation 0.287 (the URDF's wheel joints are 0.288 apart)",
            "mass": f"{_TB3_SPEC}: weight (+ SBC + battery + sensors) 1.8 kg (the URDF's links sum to 1.55 kg)",
            "yaw_inertia": f"derived from {_TB3}, turtlebot3_description/urdf/turtlebot3_waffle_pi.urdf: base_link izz 1.461e-2 plus the "
                           "wheels, lidar and casters as point masses about the axle's midpoint (placeholder inertias left out)",
            "com_offset": "derived from the same URDF: the centre of mass of all its links, 6 mm behind the wheel axle",
            "wheel_inertia": "the same URDF: a wheel's spin inertia 2.07e-5 kg m^2; the servo's rotor through its 212.6:1 gearbox "
                             "is not published (UNCONFIRMED, left out)",
            "max_speed": f"{_TB3_SPEC}: maximum translational velocity 0.26 m/s",
            "wheel_speed_max": f"{_OPENCR}: model_motor_rpm = 77, i.e. 8.063 rad/s at the wheel (0.266 m/s)",
            "torque_max": f"{_DXL.format('xm430-w210')}: XM430-W210-T stall torque 2.7 N m at 11.1 V, the wheel on the servo's horn",
        },
    },
    "jackal": {
        "robot": {"wheel_radius": 0.098, "track_width": 0.5634, "mass": 18.43, "yaw_inertia": 0.556, "com_offset": 0.011,
                  "wheel_inertia": 4.8e-3, "max_speed": 2.0},
        "plant": {"wheel_speed_max": 20.41},
        "sources": {
            "wheel_radius": f"{_JACKAL}: wheel_radius 0.098",
            "track_width": f"{_JACKAL_CONTROL}: the Jackal is skid-steered (four wheels, one motor a side); its diff-drive controller "
                           "takes the URDF's track 0.37559 m times wheel_separation_multiplier 1.5 = 0.5634 m, the track a unicycle "
                           "model of it turns with",
            "mass": f"{_JACKAL}: the chassis's 16.523 kg and four wheels of 0.477 kg (the maker's specification table gives no "
                    "weight: UNCONFIRMED beyond the URDF)",
            "yaw_inertia": f"derived from {_JACKAL}: the chassis's izz 0.4485 plus the wheels about the centre",
            "com_offset": f"derived from {_JACKAL}: the chassis's centre of mass 12 mm ahead of the axles' midpoint",
            "wheel_inertia": f"{_JACKAL}: a wheel's spin inertia 0.0024 kg m^2, two wheels a side on one motor",
            "max_speed": f"{_JACKAL_MANUAL}: speed, maximum 2.0 m/s (and {_JACKAL_CONTROL}: max_velocity 2.0)",
            "wheel_speed_max": "derived: the maximum speed 2.0 m/s over the wheel radius 0.098 m",
            "torque_max": "not published (no motor model, torque or gear ratio in the maker's documentation or packages): "
                          "UNCONFIRMED, so the preset sets no torque limit",
        },
    },
}
"""name -> {"robot": {key: value}, "plant": {key: value}, "sources": {key: where the number comes from}}."""

ROBOT_ALWAYS = ("wheel_radius", "track_width", "integrator")
"""The robot keys a scenario file always shows; the body's are shown when they differ from the defaults."""


def fill(robot, plant):
    """The ``robot`` and ``plant`` tables with the preset's numbers under the keys given (tables unchanged
    without a preset; their own checks come after)."""
    if not (isinstance(robot, dict) and isinstance(plant, dict)):
        return robot, plant
    name = robot.get("preset")
    if name is None:
        return robot, plant
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"robot.preset must be one of {', '.join(PRESETS)}, got {name!r}")
    preset = PRESETS[name]
    uses = KEYS.get(plant.get("type", "kinematic"), ())
    return {**preset["robot"], **robot}, {**{k: v for k, v in preset["plant"].items() if k in uses}, **plant}


def unfill(robot, plant, defaults, always=ROBOT_ALWAYS):
    """The inverse of ``fill`` for writing a scenario: the keys the preset gives dropped where equal to it
    (so that a preset changed later fills them anew), and the keys at their ``defaults`` (the robot
    section's, {key: value}) dropped, but for those ``always`` shown."""
    name = robot.get("preset")
    preset = PRESETS.get(name, {"robot": {}, "plant": {}})
    robot = {k: v for k, v in robot.items()
             if k == "preset" or (k in always and k not in preset["robot"]) or (v != preset["robot"].get(k, defaults.get(k)))}
    plant = {k: v for k, v in plant.items() if k == "type" or v != preset["plant"].get(k, object())}
    return robot, plant
