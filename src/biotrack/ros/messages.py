"""Poses and stamps in and out of ROS 2 messages (REP-103: x forward, y left, yaw about z, counter-clockwise).

Stamps are handled as integer nanoseconds, so that differences of stamps are exact.
"""

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, PoseWithCovarianceStamped, TransformStamped, Twist, TwistStamped
from geometry_msgs.msg import Pose as PoseMessage
from nav_msgs.msg import Odometry

NS = 1_000_000_000
POSE_AXES = (0, 1, 5)
"""Rows (and columns) of x, y and yaw in the 6 x 6 covariances of geometry_msgs (x, y, z, roll, pitch, yaw)."""


def stamp_ns(stamp):
    """A builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NS + stamp.nanosec


def stamp_msg(ns):
    return Time(sec=ns // NS, nanosec=ns % NS)


def yaw_of(q):
    """The yaw of a quaternion (any norm), or NaN when it is not finite or has no length."""
    norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w
    if not (math.isfinite(norm) and norm > 1e-12):
        return math.nan
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), q.w * q.w + q.x * q.x - q.y * q.y - q.z * q.z)


def set_yaw(q, yaw):
    """The rotation by yaw about z; a yaw that is not finite (a missing measurement) gives a NaN quaternion."""
    if not math.isfinite(yaw):
        q.x = q.y = q.z = q.w = math.nan
        return
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def pose_of(odom):
    """(x, y, yaw) of a nav_msgs/Odometry."""
    p = odom.pose.pose
    return p.position.x, p.position.y, yaw_of(p.orientation)


def odometry(ns, frame_id, child_frame_id, pose, covariance=None, v=0.0, w=0.0):
    """A nav_msgs/Odometry of a planar pose (x, y, yaw) with its 3 x 3 covariance, moving at (v, w)."""
    msg = Odometry()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id, msg.child_frame_id = frame_id, child_frame_id
    p = msg.pose.pose
    p.position.x, p.position.y = float(pose[0]), float(pose[1])
    set_yaw(p.orientation, float(pose[2]))
    if covariance is not None:
        cov = [0.0] * 36
        for i, row in enumerate(POSE_AXES):
            for j, col in enumerate(POSE_AXES):
                cov[6 * row + col] = float(covariance[i][j])
        msg.pose.covariance = cov
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v), float(w)
    return msg


def planar_covariance(covariance):
    """The 3 x 3 covariance of (x, y, yaw) in a 6 x 6 row-major geometry_msgs covariance."""
    return np.asarray(covariance, dtype=float).reshape(6, 6)[np.ix_(POSE_AXES, POSE_AXES)]


def localized(msg):
    """(x, y, yaw) and its 3 x 3 covariance of a geometry_msgs/PoseWithCovarianceStamped (a localizer's)."""
    p = msg.pose.pose
    return (p.position.x, p.position.y, yaw_of(p.orientation)), planar_covariance(msg.pose.covariance)


def pose_with_covariance(ns, frame_id, pose, covariance):
    """A geometry_msgs/PoseWithCovarianceStamped of a planar pose with its 3 x 3 covariance."""
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id = frame_id
    p = msg.pose.pose
    p.position.x, p.position.y = float(pose[0]), float(pose[1])
    set_yaw(p.orientation, float(pose[2]))
    cov = np.zeros((6, 6))
    cov[np.ix_(POSE_AXES, POSE_AXES)] = covariance
    msg.pose.covariance = [float(c) for c in cov.ravel()]
    return msg


def point_stamped(ns, frame_id, xy):
    """A geometry_msgs/PointStamped of a position (x, y): a position sensor's fix."""
    msg = PointStamped()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y = float(xy[0]), float(xy[1])
    return msg


def landmark_readings(ns, frame_id, readings):
    """A geometry_msgs/PoseArray of a landmark sensor's sample: one pose per landmark of the map, in its order,
    at the landmark's position in the robot's frame ``frame_id`` (x ahead, y left), from its range and bearing;
    NaN where it was not seen. ``readings`` (landmarks, 2): range (m), bearing (rad), NaN where not seen."""
    msg = PoseArray()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id = frame_id
    for rho, bearing in readings:
        pose = PoseMessage()
        pose.position.x, pose.position.y = float(rho * math.cos(bearing)), float(rho * math.sin(bearing))
        msg.poses.append(pose)
    return msg


def range_bearing(msg):
    """The (landmarks, 2) ranges and bearings of a ``landmark_readings`` message (NaN where not seen)."""
    xy = np.array([(p.position.x, p.position.y) for p in msg.poses], dtype=float).reshape(-1, 2)
    return np.column_stack([np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])])


def transform(ns, frame_id, child_frame_id, pose):
    """A geometry_msgs/TransformStamped placing child_frame_id at the planar pose (x, y, yaw) in frame_id."""
    msg = TransformStamped()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id, msg.child_frame_id = frame_id, child_frame_id
    msg.transform.translation.x, msg.transform.translation.y = float(pose[0]), float(pose[1])
    set_yaw(msg.transform.rotation, float(pose[2]))
    return msg


def compose(a, b):
    """The planar pose b given in the frame at pose a, in a's frame (a ⊕ b)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], math.remainder(a[2] + b[2], math.tau))


def relative(a, b):
    """The pose b seen from the frame at pose a (a⁻¹ ⊕ b), both in one frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return (c * dx + s * dy, -s * dx + c * dy, math.remainder(b[2] - a[2], math.tau))


def pose_stamped(ns, frame_id, pose):
    msg = PoseStamped()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = float(pose[0]), float(pose[1])
    set_yaw(msg.pose.orientation, float(pose[2]))
    return msg


def command(v, w, stamped, ns=0, frame_id="base_link"):
    """cmd_vel: a TwistStamped (stamp ns, in frame_id) or a Twist, forward speed v and turn rate w."""
    twist = Twist()
    twist.linear.x, twist.angular.z = float(v), float(w)
    if not stamped:
        return twist
    msg = TwistStamped()
    msg.header.stamp = stamp_msg(ns)
    msg.header.frame_id = frame_id
    msg.twist = twist
    return msg


def twist_of(msg):
    """(v, w, stamp in ns or None) of a Twist or TwistStamped."""
    if isinstance(msg, TwistStamped):
        return msg.twist.linear.x, msg.twist.angular.z, stamp_ns(msg.header.stamp)
    return msg.linear.x, msg.angular.z, None


TF_INSTALL = "python -m biotrack.ros.interfaces"
"""How to build tf2_msgs where no ROS distribution provides it (PyPI has no wheel of it)."""


def tf_message():
    """The type tf2_msgs/TFMessage of ``/tf``, or None where the package tf2_msgs is not installed."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


TF_QOS_DEPTH = 100
"""The depth of a ``/tf`` publisher (tf2_ros's TransformBroadcaster's)."""


class TfBroadcaster:
    """Planar transforms sent on ``/tf`` by a node (tf2_msgs/TFMessage), as tf2_ros's TransformBroadcaster."""

    def __init__(self, node, message):
        self.publisher = node.create_publisher(message, "/tf", TF_QOS_DEPTH)
        self._message = message

    def send(self, ns, frame_id, child_frame_id, pose):
        """child_frame_id at the planar pose (x, y, yaw) in frame_id, stamped ns."""
        self.publisher.publish(self._message(transforms=[transform(ns, frame_id, child_frame_id, pose)]))


def tf_broadcaster(node, wanted, required=False):
    """The node's ``TfBroadcaster`` where ``wanted`` (its parameter publish_tf), else None. Where tf2_msgs
    is not installed: None, said on the node's log, or with ``required`` a ValueError naming publish_tf."""
    if not wanted:
        return None
    message = tf_message()
    if message is None:
        missing = f"the message package tf2_msgs is not installed (a ROS distribution has it; else {TF_INSTALL})"
        if required:
            raise ValueError(f"parameter publish_tf: {missing}")
        node.get_logger().warning(f"no /tf: {missing}")
        return None
    return TfBroadcaster(node, message)


def map_to_odom(map_pose, odom_pose):
    """The transform map -> odom (REP-105) of a robot at ``map_pose`` in map and ``odom_pose`` in odom at the
    same time: the map pose composed with the inverse of the odometry's."""
    return compose(map_pose, relative(odom_pose, (0.0, 0.0, 0.0)))
