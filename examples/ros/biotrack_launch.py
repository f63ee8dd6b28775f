"""``ros2 launch`` file for biotrack's tracker and, optionally, its simulated robot.

    ros2 launch examples/ros/biotrack_launch.py scenario:=circle-1
    ros2 launch examples/ros/biotrack_launch.py scenario:=line-noise sim:=false \
        odom:=/diff_drive_controller/odom cmd_vel:=/diff_drive_controller/cmd_vel

biotrack is a pip package, not a ROS package, so the nodes are started as processes (``biotrack ros
...``) rather than found through the ament index: install biotrack into a Python environment that sees
your distribution's rclpy (there, without the ``ros`` extra: the distribution provides the wheels'
packages) or pass ``biotrack:=/path/to/venv/bin/biotrack``. Without a ROS distribution, run the two
commands of the README instead: they need no launch.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression

ARGUMENTS = {
    "scenario": ("circle-1", "a shipped scenario (biotrack list) or a scenario file"),
    "sim": ("true", "also start the simulated robot (biotrack ros sim)"),
    "lockstep": ("false", "the simulated robot steps only when the tracker has answered"),
    "stamped": ("true", "cmd_vel as TwistStamped (diff_drive_controller since Jazzy) or Twist"),
    "odom": ("odom", "the odometry topic"),
    "cmd_vel": ("cmd_vel", "the velocity command topic"),
    "biotrack": ("biotrack", "the biotrack executable"),
}


def generate_launch_description():
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}
    ros_args = ["--ros-args", "-p", ["enable_stamped_cmd_vel:=", arg["stamped"]],
                "-r", ["odom:=", arg["odom"]], "-r", ["cmd_vel:=", arg["cmd_vel"]]]

    def sim(lockstep):
        wanted = PythonExpression(["'", arg["sim"], "' == 'true' and '", arg["lockstep"], "' == '", lockstep, "'"])
        flags = ["--lockstep"] if lockstep == "true" else []
        return ExecuteProcess(cmd=[arg["biotrack"], "ros", "sim", arg["scenario"], *flags, *ros_args], name="biotrack_sim",
                              output="screen", condition=IfCondition(wanted))

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text) for name, (default, text) in ARGUMENTS.items()),
        ExecuteProcess(cmd=[arg["biotrack"], "ros", "track", arg["scenario"], *ros_args], name="biotrack_tracker", output="screen",
                       sigterm_timeout="2"),  # SIGINT from ros2 launch: the tracker sends its zero command, then exits
        sim("true"),
        sim("false"),
    ])
