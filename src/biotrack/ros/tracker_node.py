"""The node ``biotrack_tracker``: odometry in, velocity commands out, through ``biotrack.Tracker``.

Each nav_msgs/Odometry on ``odom`` (sensor-data QoS) is one ``Tracker.step(t, z)``: z = (x, y, yaw)
of its pose, yaw from the quaternion, t = its stamp minus the first stamp, so the node runs on the
clock of the odometry (a simulator's ``/clock`` with ``use_sim_time`` as well). The answer goes out on
``cmd_vel``: a geometry_msgs/TwistStamped in ``base_frame_id`` stamped with the odometry's stamp (what
diff_drive_controller takes since Jazzy), or a Twist with ``enable_stamped_cmd_vel:=false``. With it:
``~/estimate`` (Odometry in ``odom_frame_id``: the filter's estimate, its P at the x, y, yaw entries of
the 6 x 6 covariance, the command as the twist), ``~/reference`` (PoseStamped P_d(t)) and ``~/path``
(nav_msgs/Path of the reference over the scenario's horizon, at most 2000 poses, transient-local).

Safety:
- a stamp that does not increase is dropped (throttled warning);
- no odometry for ``odom_timeout`` s (steady clock, so a stopped ``/clock`` counts too): a zero
  command and a warning; when odometry resumes the tracker starts afresh, as at start-up (its first
  stamp is t = 0 again);
- NaN or Inf components are left out of the filter's update as ``Tracker.step`` does, the command is
  (0, 0) until the first whole pose, and a command that is not finite is never sent;
- odometry the filter's gate refuses ``Tracker.reacquire_after`` times in a row (the robot is not where
  the model has it: pushed, slipping, stalled) restarts the filter from the odometry, with a warning
  (``Tracker.reacquired``);
- SIGINT / SIGTERM: a zero command is published (and acknowledged) before the node exits.

``control_rate`` > 0 (Hz) steps on a timer instead, with the latest odometry; a tick without new
odometry sends the last command again.
"""

import math

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from .. import Tracker
from . import messages
from .node import Setting, configure

SETTINGS = {
    "enable_stamped_cmd_vel": Setting(True, "bool"),
    "odom_timeout": Setting(0.5, "positive"),
    "control_rate": Setting(0.0, "nonnegative"),
    "odom_frame_id": Setting("odom", "name"),
    "base_frame_id": Setting("base_link", "name"),
}
PATH_POSES = 2000
"""The most poses ``~/path`` holds (spread evenly over the horizon)."""
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class TrackerNode(Node):
    """``biotrack_tracker`` for a scenario (a shipped name or a file) with ``--set`` overrides."""

    def __init__(self, scenario, overrides=None, context=None):
        super().__init__("biotrack_tracker", context=context, automatically_declare_parameters_from_overrides=True)
        self.scenario, settings = configure(self, scenario, overrides or {}, SETTINGS)
        self.tracker = Tracker.from_scenario(self.scenario)
        warm = Tracker.from_scenario(self.scenario)  # load the compiled step now, not at the first odometry
        warm.step(0.0, self.scenario.start)
        warm.step(self.scenario.dt, (math.nan, math.nan, math.nan))
        self._stamped = settings["enable_stamped_cmd_vel"]
        self._odom_frame, self._base_frame = settings["odom_frame_id"], settings["base_frame_id"]
        self._timeout = settings["odom_timeout"]
        self._cmd = self.create_publisher(TwistStamped if self._stamped else Twist, "cmd_vel", 10)
        self._estimate = self.create_publisher(Odometry, "~/estimate", 10)
        self._reference = self.create_publisher(PoseStamped, "~/reference", 10)
        self._path = self.create_publisher(Path, "~/path", LATCHED)
        self.create_subscription(Odometry, "odom", self._on_odom, qos_profile_sensor_data)
        self._watchdog = self.create_timer(self._timeout, self._on_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))
        rate = settings["control_rate"]
        self._ticks = self.create_timer(1.0 / rate, self._on_tick) if rate else None
        self._origin = None  # the stamp (ns) of t = 0: the first odometry since start-up or since odometry resumed
        self._last = None  # the stamp of the last odometry taken
        self._latest = None  # (stamp, z) not stepped yet (control_rate > 0)
        self._sent = (0.0, 0.0, 0)  # the last command and its stamp
        self._lost = False  # odometry stopped for odom_timeout
        self.done = False
        mode = f"on a {rate:g} Hz timer" if rate else "on each odometry message"
        self.get_logger().info(f"scenario {self.scenario.name}: {self.scenario.controller.type} control, filter {self.scenario.filter.type}; "
                               f"stepping {mode}; cmd_vel as {'TwistStamped' if self._stamped else 'Twist'}")

    # ---- odometry in ----------------------------------------------------------------------------

    def _on_odom(self, msg):
        ns = messages.stamp_ns(msg.header.stamp)
        if self._origin is None:
            self._origin = ns
            self._publish_path(ns)
            if self._lost:
                self.get_logger().info("odometry resumed: the tracker starts afresh (t = 0 at this stamp)")
                self._lost = False
        elif ns <= self._last:
            self.get_logger().warning(f"odometry stamp {ns / messages.NS:.9f} s does not increase (last {self._last / messages.NS:.9f} s): dropped",
                                   throttle_duration_sec=1.0)
            return
        self._last = ns
        self._watchdog.reset()
        z = messages.pose_of(msg)
        if self._ticks is None:
            self._step(ns, z)
        else:
            self._latest = (ns, z)

    def _on_tick(self):
        if self._latest is not None:
            (ns, z), self._latest = self._latest, None
            self._step(ns, z)
        elif self._origin is not None:
            self._send(*self._sent)

    def _on_timeout(self):
        if self._origin is None:
            if self._lost:
                self.get_logger().warning("still no odometry: the robot is held stopped", throttle_duration_sec=5.0)
            return
        self._origin = self._latest = None
        self._lost = True
        self.tracker.reset()
        self._send(0.0, 0.0, self.get_clock().now().nanoseconds)
        self.get_logger().warning(f"no odometry for {self._timeout:g} s: zero command sent", throttle_duration_sec=1.0)

    # ---- one control step -----------------------------------------------------------------------

    def _step(self, ns, z):
        t = (ns - self._origin) / messages.NS
        try:
            v, w = self.tracker.step(t, z)
        except ValueError as exc:  # e.g. a covariance beyond repair with filter.on_bad_covariance = "raise"
            self.get_logger().error(f"tracker step at t = {t:.3f} s failed ({exc}): stop, the filter starts afresh", throttle_duration_sec=1.0)
            self.tracker.reset()
            v = w = 0.0
        if not (math.isfinite(v) and math.isfinite(w)):  # never: the Tracker stops on a bad estimate
            v = w = 0.0
        if self.tracker.reacquired:
            self.get_logger().warning(f"the filter's gate refused {self.tracker.reacquire_after} odometry poses in a row: the filter started afresh "
                                      f"from the odometry at t = {t:.3f} s ({self.tracker.reacquisitions} time(s) so far); the robot is not "
                                      "where the model has it", throttle_duration_sec=1.0)
        self._send(v, w, ns)
        estimate = self.tracker.estimate
        if estimate is not None:
            self._estimate.publish(messages.odometry(ns, self._odom_frame, self._base_frame, estimate, self.tracker.covariance, v, w))
        self._reference.publish(messages.pose_stamped(ns, self._odom_frame, self.scenario.reference.sample(np.array([t])).pose[0]))

    def _send(self, v, w, ns):
        self._sent = (v, w, ns)
        self._cmd.publish(messages.command(v, w, self._stamped, ns, self._base_frame))

    def _publish_path(self, origin):
        sc = self.scenario
        time = np.linspace(0.0, sc.T, min(sc.steps, PATH_POSES) + 1)
        msg = Path()
        msg.header.stamp = messages.stamp_msg(origin)
        msg.header.frame_id = self._odom_frame
        msg.poses = [messages.pose_stamped(origin + round(t * messages.NS), self._odom_frame, p) for t, p in zip(time, sc.reference.sample(time).pose)]
        self._path.publish(msg)

    def close(self):
        """Stop the robot: a zero command, waited for until the subscribers have it (1 s at most)."""
        self._send(0.0, 0.0, self.get_clock().now().nanoseconds)
        self._cmd.wait_for_all_acked(Duration(seconds=1.0))
        self.get_logger().info("stopped: zero command sent")
        return 0
