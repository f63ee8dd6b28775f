"""The node ``biotrack_replay``: a logged dataset played through ROS 2 as a real robot's topics, on the
log's own clock, so that ``biotrack ros track --ros-args -p localizer:=true -p use_sim_time:=true``
runs on real data end to end (no bag: the log's files are read as they were published).

From one robot of a UTIAS MRCLAM log (``biotrack.data.mrclam``), in log time (the dataset's Unix
stamps), at ``rate`` times real time:

- ``/clock`` (rosgraph_msgs/Clock): the log's time, at each message's stamp before the message and every 10 ms
  (of wall time) between;
- ``odom`` (nav_msgs/Odometry, ``odom_frame_id`` -> ``base_frame_id``): one per logged command. The
  log's "odometry" is the velocity commands the robot was given (no wheel encoders), so the twist of
  the message at command k's stamp is command k - 1 (the speeds the robot was told to keep over the
  interval that ends there; 0 at the first) and its pose is those commands integrated (dead
  reckoning, in ``odom_frame_id``, from the origin);
- ``amcl_pose`` (geometry_msgs/PoseWithCovarianceStamped in ``map_frame_id``): the log has no
  localizer's output, so this is a stand-in for one: the Vicon ground truth, interpolated at
  ``pose_rate`` Hz, with Gaussian noise of standard deviations ``pose_std`` (x, y in m, yaw in rad;
  seeded by ``seed``) added, and that noise's covariance diag(pose_std²) as its covariance;
- ``landmarks`` (geometry_msgs/PoseArray in ``base_frame_id``, with ``camera``, the default): the log's own
  camera readings, those of one stamp in one sample: a pose per landmark of the map (the order of
  ``Landmark_Groundtruth.dat``, the order a scenario's ``sensor.landmarks`` from ``biotrack identify`` has),
  at the landmark's position in the robot's frame from the range and bearing read, NaN where it was not
  seen (the message ``biotrack ros track`` takes with a landmark sensor);
- ``~/ground_truth`` (nav_msgs/Odometry in ``map_frame_id``): the Vicon pose at each of its stamps;
- ``/tf``: ``odom_frame_id`` -> ``base_frame_id`` at each odometry (the robot's driver's) and
  ``map_frame_id`` -> ``odom_frame_id`` at each localizer pose (the correction a localizer publishes),
  with ``publish_tf`` (default true) and tf2_msgs installed.

The map frame is the dataset's (Vicon's, the landmarks' ``Landmark_Groundtruth.dat``). The replay starts
once ``odom`` has ``subscribers`` subscribers (1), plays ``duration`` s from ``start`` s after the log's first stamp, and exits.
"""

import math

import numpy as np
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMessage

from . import messages
from .node import Setting, configure_settings

SETTINGS = {
    "pose_rate": Setting(5.0, "rate", "Hz of the localizer stand-in's poses on amcl_pose (0: none)"),
    "pose_std": Setting([0.05, 0.05, 0.05], "std", "standard deviations (m, m, rad) of the stand-in's noise, and so its covariance"),
    "seed": Setting(0, "seed", "seed of the stand-in's noise"),
    "camera": Setting(True, "bool", "publish the log's camera readings on landmarks (geometry_msgs/PoseArray)"),
    "subscribers": Setting(1, "count", "the subscribers on odom to wait for before the replay starts"),
    "publish_tf": Setting(True, "bool", "broadcast odom -> base_link and map -> odom on /tf"),
    "odom_frame_id": Setting("odom", "name", "the odometry's frame"),
    "base_frame_id": Setting("base_link", "name", "the robot's frame"),
    "map_frame_id": Setting("map", "name", "the dataset's frame (Vicon's and the landmarks')"),
}
TICK = 0.01
"""Seconds (wall time) between two looks at what is due."""
ODOMETRY, LOCALIZER, CAMERA, TRUTH = 0, 1, 2, 3  # the kinds of message, in the order they go out at one stamp


def dead_reckoning(commands):
    """The poses (n, 3) of the commands (n, 3: t, v, w) integrated from the origin, each command held until
    the next (exact arcs of the unicycle); pose k at command k's time."""
    poses = np.zeros((len(commands), 3))
    for k in range(1, len(commands)):
        x, y, th = poses[k - 1]
        dt = commands[k, 0] - commands[k - 1, 0]
        v, w = commands[k - 1, 1], commands[k - 1, 2]
        if abs(w * dt) < 1e-9:
            x, y = x + v * dt * math.cos(th), y + v * dt * math.sin(th)
        else:
            x, y = x + v / w * (math.sin(th + w * dt) - math.sin(th)), y - v / w * (math.cos(th + w * dt) - math.cos(th))
        poses[k] = x, y, math.remainder(th + w * dt, math.tau)
    return poses


def schedule(log, start, duration, pose_rate, pose_std, seed, dataset=None):
    """The messages of one robot's log from ``start`` to ``start + duration`` (s of log time), in time order:
    a list of (t, kind, payload); payload the (pose, twist) of an odometry, the noisy pose of a localizer
    pose, the (landmarks, 2) ranges and bearings of a camera sample (with ``dataset``, the log's: the rows of
    its map, NaN where not seen), the true pose of a ground truth."""
    end = start + duration
    c = log.commands
    odom_pose = dead_reckoning(c)
    twist = np.vstack([[0.0, 0.0], c[:-1, 1:3]])
    events = [(c[k, 0], ODOMETRY, (odom_pose[k], twist[k])) for k in range(len(c)) if start <= c[k, 0] <= end]
    g = log.groundtruth
    events += [(g[k, 0], TRUTH, g[k, 1:4]) for k in range(len(g)) if start <= g[k, 0] <= end]
    if pose_rate > 0:  # 0: no stand-in
        lo, hi = max(start, g[0, 0]), min(end, g[-1, 0])
        times = np.arange(math.ceil(lo * pose_rate), math.floor(hi * pose_rate) + 1) / pose_rate
        truth = log.truth_at(times)
        noisy = truth + np.random.default_rng(seed).normal(0.0, pose_std, size=truth.shape)
        noisy[:, 2] = np.remainder(noisy[:, 2] + math.pi, math.tau) - math.pi
        events += [(t, LOCALIZER, z) for t, z in zip(times, noisy)]
    if dataset is not None:
        r = log.readings[(log.readings[:, 0] >= start) & (log.readings[:, 0] <= end)]
        rows = dataset.landmark_index(r[:, 1])
        for t in np.unique(r[:, 0]):
            sample = np.full((len(dataset.landmarks), 2), np.nan)
            at = r[:, 0] == t
            sample[rows[at]] = r[at, 2:4]  # two readings of one landmark at one stamp: the last
            events.append((t, CAMERA, sample))
    events.sort(key=lambda e: (e[0], e[1]))
    return events


class ReplayNode(Node):
    """``biotrack_replay`` of robot ``robot`` of the MRCLAM dataset in the folder ``dataset``."""

    def __init__(self, dataset, robot=1, start=0.0, duration=None, rate=1.0, context=None):
        super().__init__("biotrack_replay", context=context, automatically_declare_parameters_from_overrides=True)
        settings = configure_settings(self, SETTINGS)
        from ..data import mrclam

        data = mrclam.load(dataset, robots=[robot])
        log = data.robot(robot)
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and 0 < rate <= 1000):
            raise ValueError(f"--rate must be a number in (0, 1000] (times real time), got {rate!r}")
        last = max(log.commands[-1, 0], log.groundtruth[-1, 0])
        if not (math.isfinite(start) and 0 <= start < last):
            raise ValueError(f"--start must be in [0, {last:.3f}) s (the log's span), got {start!r}")
        duration = last - start if duration is None else duration
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"--duration must be a number of seconds > 0, got {duration!r}")
        self._origin_ns = round(data.start * messages.NS)  # the log's times count from its first stamp
        self._std, self._subscribers = settings["pose_std"], settings["subscribers"]
        self._R = np.diag(np.square(self._std))
        self._events = schedule(log, start, duration, settings["pose_rate"], self._std, settings["seed"], data if settings["camera"] else None)
        self._odom_frame, self._base_frame, self._map_frame = settings["odom_frame_id"], settings["base_frame_id"], settings["map_frame_id"]
        self._clock_out = self.create_publisher(ClockMessage, "/clock", 10)
        self._odom = self.create_publisher(Odometry, "odom", 100)
        self._pose = self.create_publisher(PoseWithCovarianceStamped, "amcl_pose", 10)
        self._truth = self.create_publisher(Odometry, "~/ground_truth", 1000)
        self._camera = self.create_publisher(PoseArray, "landmarks", 100)
        self._tf = messages.tf_broadcaster(self, settings["publish_tf"])
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._rate, self._start, self._end = rate, start, start + duration
        self._began = None  # steady time (ns) the replay began
        self._next = 0  # the next event
        self._odometry = None  # the last odometry pose published (for map -> odom)
        self._played = start
        self.done = not self._events
        self.create_timer(TICK, self._on_tick, clock=self._steady)
        counts = [sum(e[1] == kind for e in self._events) for kind in (ODOMETRY, LOCALIZER, CAMERA, TRUTH)]
        stand_in = (f"{counts[1]} localizer poses (the ground truth at {settings['pose_rate']:g} Hz with noise of std "
                    f"{', '.join(f'{s:g}' for s in self._std)})" if settings["pose_rate"] else "no localizer poses")
        self.get_logger().info(f"{data.path.name} robot {robot}: {duration:.3f} s from {start:g} s at {rate:g}x real time: {counts[0]} odometry, "
                               f"{stand_in}, {counts[2]} camera samples, {counts[3]} ground truth; waiting for {self._subscribers} subscriber(s) on odom")

    def _stamp(self, t):
        return self._origin_ns + round(t * messages.NS)

    def _on_tick(self):
        if self._began is None:
            if self._odom.get_subscription_count() < self._subscribers:
                return
            self._began = self._steady.now().nanoseconds
        now = self._start + (self._steady.now().nanoseconds - self._began) / messages.NS * self._rate
        while self._next < len(self._events) and self._events[self._next][0] <= now:
            t, kind, payload = self._events[self._next]
            self._next += 1
            self._publish(t, kind, payload)
        if self._played < min(now, self._end):
            self._played = min(now, self._end)
            self._clock_out.publish(ClockMessage(clock=messages.stamp_msg(self._stamp(self._played))))
        if self._next == len(self._events):
            self.done = True

    def _publish(self, t, kind, payload):
        ns = self._stamp(t)
        if t > self._played:  # the log's clock reaches a message's stamp before the message goes out
            self._played = t
            self._clock_out.publish(ClockMessage(clock=messages.stamp_msg(ns)))
        if kind == ODOMETRY:
            pose, (v, w) = payload
            self._odom.publish(messages.odometry(ns, self._odom_frame, self._base_frame, pose, None, v, w))
            self._odometry = pose
            if self._tf is not None:
                self._tf.send(ns, self._odom_frame, self._base_frame, pose)
        elif kind == LOCALIZER:
            self._pose.publish(messages.pose_with_covariance(ns, self._map_frame, payload, self._R))
            if self._tf is not None and self._odometry is not None:
                correction = messages.map_to_odom(payload, self._odometry)
                self._tf.send(ns, self._map_frame, self._odom_frame, correction)
        elif kind == CAMERA:
            self._camera.publish(messages.landmark_readings(ns, self._base_frame, payload))
        else:
            self._truth.publish(messages.odometry(ns, self._map_frame, self._base_frame, payload))

    def close(self):
        """Let the last messages reach their subscribers (1 s at most) and say what was played."""
        for publisher in (self._odom, self._pose, self._camera, self._truth, self._tf and self._tf.publisher):
            if publisher is not None:
                publisher.wait_for_all_acked(Duration(seconds=1.0))
        self.get_logger().info(f"played {self._next} of {len(self._events)} messages, to {self._played:.3f} s of the log")
        return 0
