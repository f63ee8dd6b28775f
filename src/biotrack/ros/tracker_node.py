"""The node ``biotrack_tracker``: odometry in, velocity commands out, through ``biotrack.Tracker``.

Each nav_msgs/Odometry on ``odom`` (sensor-data QoS) is one ``Tracker.step(t, z)``: z = (x, y, yaw)
of its pose, yaw from the quaternion, t = its stamp minus the first stamp, so the node runs on the
clock of the odometry (a simulator's ``/clock`` with ``use_sim_time`` as well). The answer goes out on
``cmd_vel``: a geometry_msgs/TwistStamped in ``base_frame_id`` stamped with the odometry's stamp (what
diff_drive_controller takes since Jazzy), or a Twist with ``enable_stamped_cmd_vel:=false``. With it:
``~/estimate`` (Odometry in ``odom_frame_id``: the filter's estimate, its P at the x, y, yaw entries of
the 6 x 6 covariance, the command as the twist; after each localizer pose too, in localizer mode), ``~/reference`` (PoseStamped P_d(t)) and ``~/path``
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

With ``localizer:=true`` the measurement is a localizer's instead (the real robot's way, REP-105): each
geometry_msgs/PoseWithCovarianceStamped on ``amcl_pose`` (in ``map_frame_id``) is one
``Tracker.update(t, z, R=...)``, R its covariance's x, y, yaw entries (all zero: the scenario's
``noise.R``); each nav_msgs/Odometry on ``odom`` is one ``Tracker.predict(t, (v, w))`` with its twist (the
wheel odometry's speeds over the time since the last one), then ``Tracker.command(t)`` goes out on
``cmd_vel``. The estimate, the reference and the path are then in ``map_frame_id``; t = 0 at the first
localizer pose (until then, zero commands). A localizer pose stamped before the last odometry (a
localizer's latency, up to ``history`` s) is fused at its own time: the tracker goes back to its estimate
then and runs the filter's part of the calls since again (``Tracker(history=...)``), as ``simulate`` fuses a
late sensor's readings; an older one is left out, with a warning.

The measurement is that of the scenario's sensor (``sensor.type``; the position and landmark sensors need
``localizer:=true``), one ``Tracker.update`` per message, each late one at its own time as above:

- ``pose`` (the default): geometry_msgs/PoseWithCovarianceStamped on ``amcl_pose``, as above;
- ``position`` (a GPS, a motion-capture marker): geometry_msgs/PointStamped on ``position``, the fix
  (x, y) in ``map_frame_id``, fused with ``sensor.R``;
- ``landmarks`` (a camera, a lidar's fiducials): geometry_msgs/PoseArray on ``landmarks``, one sample:
  a pose per landmark of ``sensor.landmarks``, in its order, at the landmark's position in the robot's
  frame (x ahead, y left: range and bearing are taken from it), NaN (any component) where it was not seen;
  fused with ``sensor.R``, a landmark after the other.

Neither reads a pose to start from: the filter starts at the scenario's start estimate (the robot's start
pose) at the first odometry, t = 0 there, and commands from then on, on the wheels until the first reading;
after an odometry gap (zero command meanwhile; a reading then is fused with the robot taken as at rest) it
goes on from where it was, the resumed odometry's twist predicting over the gap as every odometry's does.

``publish_tf:=true`` broadcasts the estimate on ``/tf`` (tf2_msgs/TFMessage): ``odom_frame_id`` ->
``base_frame_id`` (odometry mode), or ``map_frame_id`` -> ``odom_frame_id`` (localizer mode: the
correction a localizer publishes; run it so where the localizer publishes none).
"""

import math

import numpy as np
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from .. import Tracker
from ..online import LateReadingError
from . import messages
from .node import Setting, configure

SETTINGS = {
    "enable_stamped_cmd_vel": Setting(True, "bool", "cmd_vel as geometry_msgs/TwistStamped (false: Twist)"),
    "odom_timeout": Setting(0.5, "duration", "seconds without odometry after which a zero command goes out"),
    "control_rate": Setting(0.0, "rate", "Hz of a control timer (0: a step per odometry message)"),
    "localizer": Setting(False, "bool", "measure with the sensor's topic (amcl_pose, position or landmarks), predict with the odometry's twist"),
    "history": Setting(1.0, "duration", "seconds a reading may be older than the last odometry (localizer mode): fused at its own time"),
    "publish_tf": Setting(False, "bool", "broadcast the estimate on /tf"),
    "odom_frame_id": Setting("odom", "name", "the odometry's frame"),
    "base_frame_id": Setting("base_link", "name", "the robot's frame"),
    "map_frame_id": Setting("map", "name", "the localizer's frame (localizer mode)"),
}
PATH_POSES = 2000
"""The most poses ``~/path`` holds (spread evenly over the horizon)."""
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
POSES = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
"""amcl_pose: reliable and volatile, which takes amcl's (reliable, transient-local) and a volatile publisher's alike."""


MEASURED = {"pose": (PoseWithCovarianceStamped, "amcl_pose"), "position": (PointStamped, "position"), "landmarks": (PoseArray, "landmarks")}
"""The message and topic of each sensor's readings (localizer mode)."""


class TrackerNode(Node):
    """``biotrack_tracker`` for a scenario (a shipped name or a file) with ``--set`` overrides."""

    def __init__(self, scenario, overrides=None, context=None):
        super().__init__("biotrack_tracker", context=context, automatically_declare_parameters_from_overrides=True)
        self.scenario, settings = configure(self, scenario, overrides or {}, SETTINGS)
        self.localizer = settings["localizer"]
        self._sensor = self.scenario.sensor
        if self._sensor.type != "pose" and not self.localizer:
            raise ValueError(f"the scenario's {self._sensor.type} sensor measures on its own topic ({MEASURED[self._sensor.type][1]}), "
                             "predicted with the odometry's twist: run with localizer:=true")
        self._tf = messages.tf_broadcaster(self, settings["publish_tf"], required=True)
        self.tracker = Tracker.from_scenario(self.scenario, history=settings["history"] if self.localizer else 0.0)  # odometry is never late
        warm = Tracker.from_scenario(self.scenario)  # load the compiled step now, not at the first odometry
        if self._sensor.type == "pose":
            warm.step(0.0, self.scenario.start)
            warm.step(self.scenario.dt, (math.nan, math.nan, math.nan))
        if self.localizer:  # and the objects the asynchronous calls run through
            warm.predict(2 * self.scenario.dt, (0.1, 0.1))
            if self._sensor.type == "pose":
                warm.update(3 * self.scenario.dt, self.scenario.start, R=self.scenario.noise.R_matrix)
            else:
                warm.update(3 * self.scenario.dt, self._sensor.kind.expected(self._sensor, np.array([self.scenario.start]))[0])
            warm.command(3 * self.scenario.dt)
        self._stamped = settings["enable_stamped_cmd_vel"]
        self._odom_frame, self._base_frame, self._map_frame = settings["odom_frame_id"], settings["base_frame_id"], settings["map_frame_id"]
        self._frame = self._map_frame if self.localizer else self._odom_frame  # the frame of the estimate and the reference
        self._timeout = settings["odom_timeout"]
        self._cmd = self.create_publisher(TwistStamped if self._stamped else Twist, "cmd_vel", 10)
        self._estimate = self.create_publisher(Odometry, "~/estimate", 10)
        self._reference = self.create_publisher(PoseStamped, "~/reference", 10)
        self._path = self.create_publisher(Path, "~/path", LATCHED)
        self.create_subscription(Odometry, "odom", self._on_odom, qos_profile_sensor_data)
        if self.localizer:
            kind, topic = MEASURED[self._sensor.type]
            self.create_subscription(kind, topic, getattr(self, f"_on_{self._sensor.type}"), POSES)
        self._watchdog = self.create_timer(self._timeout, self._on_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))
        rate = settings["control_rate"]
        self._ticks = self.create_timer(1.0 / rate, self._on_tick) if rate else None
        self._origin = None  # the stamp (ns) of t = 0: the first odometry (localizer pose) since start-up or since odometry resumed
        self._last = None  # the stamp of the last odometry taken
        self._latest = None  # (stamp, z) not stepped yet (control_rate > 0)
        self._time = None  # localizer mode: the stamp the tracker has been advanced to
        self._twist = None  # localizer mode: the last odometry's (v, w)
        self._sent = (0.0, 0.0, 0)  # the last command and its stamp
        self._lost = False  # odometry stopped for odom_timeout
        self.done = False
        mode = f"on a {rate:g} Hz timer" if rate else "on each odometry message"
        source = f"{MEASURED[self._sensor.type][1]} ({self._sensor.type}) predicted with odom's twist" if self.localizer else "odom"
        self.get_logger().info(f"scenario {self.scenario.name}: {self.scenario.controller.type} control, filter {self.scenario.filter.type}; "
                               f"measuring {source}; commanding {mode}; cmd_vel as {'TwistStamped' if self._stamped else 'Twist'}")

    # ---- odometry in ----------------------------------------------------------------------------

    def _on_odom(self, msg):
        ns = messages.stamp_ns(msg.header.stamp)
        if self._last is not None and ns <= self._last:
            self.get_logger().warning(f"odometry stamp {ns / messages.NS:.9f} s does not increase (last {self._last / messages.NS:.9f} s): dropped",
                                      throttle_duration_sec=1.0)
            return
        self._last = ns
        self._watchdog.reset()
        if self._lost and self._origin is not None:  # a sensor that reads no pose: the estimate went on through the gap
            self.get_logger().info("odometry resumed: the estimate goes on from where the robot was held")
            self._lost = False
        if self.localizer:
            return self._on_wheel_odometry(ns, msg)
        if self._origin is None:
            self._begin(ns)
        z = messages.pose_of(msg)
        if self._ticks is None:
            self._step(ns, z)
        else:
            self._latest = (ns, z)

    def _begin(self, ns):
        """t = 0 at this stamp: at start-up, or afresh after odometry stopped."""
        self._origin = ns
        self._publish_path(ns)
        if self._lost:
            self.get_logger().info("odometry resumed: the tracker starts afresh (t = 0 at this stamp)")
            self._lost = False

    def _on_tick(self):
        if self.localizer:
            if self._time is not None and self._origin is not None:
                self._command(self._time)
            return
        if self._latest is not None:
            (ns, z), self._latest = self._latest, None
            self._step(ns, z)
        elif self._origin is not None:
            self._send(*self._sent)

    def _on_timeout(self):
        if self._origin is None and not (self.localizer and self._last is not None):
            if self._lost:
                self.get_logger().warning("still no odometry: the robot is held stopped", throttle_duration_sec=5.0)
            return
        if not self._sensor.reads_pose:  # nothing to start afresh from: the estimate goes on, the robot at rest meanwhile
            if not self._lost:
                self._lost, self._twist = True, (0.0, 0.0)
                self._send(0.0, 0.0, self.get_clock().now().nanoseconds)
            self.get_logger().warning(f"no odometry for {self._timeout:g} s: zero command sent", throttle_duration_sec=1.0)
            return
        self._origin = self._latest = self._time = self._last = None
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
            self._failed(t, exc)
            v = w = 0.0
        if self.tracker.reacquired:
            self.get_logger().warning(f"the filter's gate refused {self.tracker.reacquire_after} odometry poses in a row: the filter started afresh "
                                      f"from the odometry at t = {t:.3f} s ({self.tracker.reacquisitions} time(s) so far); the robot is not "
                                      "where the model has it", throttle_duration_sec=1.0)
        self._answer(ns, t, v, w)
        estimate = self.tracker.estimate
        if self._tf is not None and estimate is not None:
            self._tf.send(ns, self._odom_frame, self._base_frame, estimate)

    def _failed(self, t, exc):
        self.get_logger().error(f"tracker step at t = {t:.3f} s failed ({exc}): stop, the filter starts afresh", throttle_duration_sec=1.0)
        self.tracker.reset()

    def _answer(self, ns, t, v, w):
        """Send the command (v, w) at stamp ns, tracker time t, and publish the estimate and the reference."""
        if not (math.isfinite(v) and math.isfinite(w)):  # never: the Tracker stops on a bad estimate
            v = w = 0.0
        self._send(v, w, ns)
        estimate = self.tracker.estimate
        if estimate is not None:
            self._estimate.publish(messages.odometry(ns, self._frame, self._base_frame, estimate, self.tracker.covariance, v, w))
        self._reference.publish(messages.pose_stamped(ns, self._frame, self.scenario.reference.sample(np.array([t])).pose[0]))

    # ---- localizer mode: predict on the wheel odometry, correct with the localizer ---------------

    def _on_wheel_odometry(self, ns, msg):
        pose = messages.pose_of(msg)
        if self._origin is None:
            if self._sensor.reads_pose:  # no localizer pose yet: held stopped
                self._send(0.0, 0.0, ns)
                self.get_logger().info("waiting for the localizer's first pose on amcl_pose: zero command", throttle_duration_sec=5.0)
                return
            self._begin(ns)  # a sensor that reads no pose: the filter starts at the scenario's start estimate, here
            self._time = ns
            self.tracker.predict(0.0)
        v, w = msg.twist.twist.linear.x, msg.twist.twist.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self.get_logger().warning(f"odometry twist ({v}, {w}) is not finite: predicted with the last command", throttle_duration_sec=1.0)
            u = None
        else:
            u = (v, w)
        self._twist = u
        if ns > self._time:
            try:
                self.tracker.predict((ns - self._origin) / messages.NS, u)
            except ValueError as exc:
                return self._failed((ns - self._origin) / messages.NS, exc)
            self._time = ns
        self._publish_correction(ns, pose)
        if self._ticks is None:
            self._command(self._time)  # the odometry's stamp, unless a localizer pose came after it

    def _command(self, ns):
        t = (ns - self._origin) / messages.NS
        try:
            v, w = self.tracker.command(t)
        except ValueError as exc:
            self._failed(t, exc)
            v = w = 0.0
        self._answer(ns, t, v, w)

    def _on_pose(self, msg):
        ns = messages.stamp_ns(msg.header.stamp)
        z, R = messages.localized(msg)
        if not all(math.isfinite(c) for c in z):
            self.get_logger().warning(f"a localizer pose that is not finite, {z}: ignored", throttle_duration_sec=1.0)
            return
        R = self._covariance(R)
        if R is not None:
            self._fuse(ns, z, R=R)

    def _on_position(self, msg):
        z = (msg.point.x, msg.point.y)
        if not all(math.isfinite(c) for c in z):
            self.get_logger().warning(f"a position fix that is not finite, {z}: ignored", throttle_duration_sec=1.0)
            return
        self._fuse(messages.stamp_ns(msg.header.stamp), z)

    def _on_landmarks(self, msg):
        z = messages.range_bearing(msg)
        marks = len(self._sensor.landmarks)
        if len(z) != marks:
            self.get_logger().warning(f"a landmark sample of {len(z)} poses, the map has {marks} landmarks (a pose each, NaN where not seen): "
                                      "ignored", throttle_duration_sec=1.0)
            return
        z[~np.isfinite(z).all(axis=1)] = np.nan
        self._fuse(messages.stamp_ns(msg.header.stamp), z)

    def _fuse(self, ns, z, R=None):
        """Fuse the reading z stamped ns: at its own time when it is late (``history``), after a prediction
        with the last twist when it is ahead of the odometry."""
        if self._origin is None:
            self._begin(ns)
            self._time = ns
        t = (ns - self._origin) / messages.NS
        try:
            if ns > self._time:  # ahead of the odometry: predicted with its last twist, not the last command
                self.tracker.predict(t, self._twist)
            self.tracker.update(t, z, R=R)
        except LateReadingError as exc:
            self.get_logger().warning(f"a reading {(self._time - ns) / messages.NS:.3f} s older than the last odometry: ignored ({exc})",
                                      throttle_duration_sec=1.0)
            return
        except ValueError as exc:
            return self._failed(t, exc)
        self._time = max(self._time, ns)
        estimate = self.tracker.estimate
        if estimate is not None:  # the correction, at the time of the tracker's last call
            v, w, _ = self._sent
            self._estimate.publish(messages.odometry(self._time, self._frame, self._base_frame, estimate, self.tracker.covariance, v, w))

    def _covariance(self, R):
        """The localizer's R, the scenario's noise.R where it gives none (all zero), None (with a warning) where it is no covariance."""
        if not np.any(R):
            self.get_logger().warning("the localizer gives no covariance (all zero): noise.R taken", once=True)
            return self.scenario.noise.R_matrix
        if not (np.all(np.isfinite(R)) and np.allclose(R, R.T, rtol=1e-9, atol=0.0)) or np.linalg.eigvalsh(0.5 * (R + R.T))[0] <= 0:
            self.get_logger().warning(f"a localizer pose whose covariance (x, y, yaw) is not symmetric positive definite, {R.tolist()}: ignored",
                                      throttle_duration_sec=1.0)
            return None
        return 0.5 * (R + R.T)

    def _publish_correction(self, ns, odometry_pose):
        """map -> odom on /tf: the estimate (in map) composed with the inverse of the odometry's pose (in odom)."""
        estimate = self.tracker.estimate
        if self._tf is None or estimate is None or not all(math.isfinite(c) for c in odometry_pose):
            return
        correction = messages.map_to_odom(estimate, odometry_pose)
        self._tf.send(ns, self._map_frame, self._odom_frame, correction)

    # ---- out ------------------------------------------------------------------------------------

    def _send(self, v, w, ns):
        self._sent = (v, w, ns)
        self._cmd.publish(messages.command(v, w, self._stamped, ns, self._base_frame))

    def _publish_path(self, origin):
        sc = self.scenario
        time = np.linspace(0.0, sc.T, min(sc.steps, PATH_POSES) + 1)
        msg = Path()
        msg.header.stamp = messages.stamp_msg(origin)
        msg.header.frame_id = self._frame
        msg.poses = [messages.pose_stamped(origin + round(t * messages.NS), self._frame, p) for t, p in zip(time, sc.reference.sample(time).pose)]
        self._path.publish(msg)

    def close(self):
        """Stop the robot: a zero command, waited for until the subscribers have it (1 s at most)."""
        self._send(0.0, 0.0, self.get_clock().now().nanoseconds)
        self._cmd.wait_for_all_acked(Duration(seconds=1.0))
        self.get_logger().info("stopped: zero command sent")
        return 0
