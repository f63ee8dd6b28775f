"""ROS 2: the round trip odometry -> cmd_vel through ``biotrack ros track``, and the stop after a robot dies.

Round trip: this process publishes nav_msgs/Odometry at ``--rate`` Hz (the measured poses of an offline
run of the scenario, so the filter and the controller do their real work) and times, per message, the
TwistStamped that answers it (same stamp) on time.monotonic(). Side by side in the same run, the same
is timed against an echo node: a minimal rclpy node in its own process that answers each odometry with
a zero TwistStamped, the floor set by ROS 2 (Fast DDS on loopback, rclpy's executor, Python) alone.

Stop: ``--kills`` times, a free-running ``biotrack ros sim`` drives the tracker for a second and is
killed with SIGKILL; the time from the kill to the tracker's zero command (odom_timeout 0.5 s).

Every process runs in one ROS domain on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).

    pip install -e '.[ros]' && python benchmarks/ros_latency.py
    python benchmarks/ros_latency.py --messages 2000 --scenario circle-1
"""

import argparse
import os
import platform
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np


def echo():
    """The echo node: each odometry answered by a zero TwistStamped with its stamp."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data

    rclpy.init()
    node = rclpy.create_node("echo")
    pub = node.create_publisher(TwistStamped, "cmd_vel", 10)

    def answer(msg):
        out = TwistStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = "base_link"
        pub.publish(out)

    node.create_subscription(Odometry, "odom", answer, qos_profile_sensor_data)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


class Peer:
    def __init__(self):
        import rclpy
        from geometry_msgs.msg import TwistStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile

        rclpy.init()
        self.node = rclpy.create_node("biotrack_latency_peer")
        self.odom = self.node.create_publisher(Odometry, "odom", 10)
        self.answers = {}  # stamp (ns) -> arrival time
        self.zeros = []  # arrival times of zero commands
        self.sub = self.node.create_subscription(TwistStamped, "cmd_vel", self._on_cmd, QoSProfile(depth=5000))
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        import rclpy

        while rclpy.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                return

    def _on_cmd(self, msg):
        now = time.monotonic()
        self.answers.setdefault(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, now)
        if msg.twist.linear.x == 0.0 and msg.twist.angular.z == 0.0:
            self.zeros.append(now)

    def close(self):
        import rclpy

        rclpy.shutdown()
        self.thread.join(2)

    def wait(self, condition, timeout):
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                raise RuntimeError("timed out")
            time.sleep(0.005)


def start(args, env, log):
    return subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def stop(p):
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def round_trips(peer, z, rate, first_ns):
    """Round-trip times (s) of len(z) odometry messages at ``rate`` Hz, and how many went unanswered."""
    from biotrack.ros.messages import odometry

    peer.answers.clear()
    dt_ns = 10_000_000
    sent = {}
    peer.wait(lambda: peer.odom.get_subscription_count() > 0 and peer.sub.get_publisher_count() > 0, 20)
    first = odometry(first_ns, "odom", "base_link", z[0])
    end = time.monotonic() + 20
    while not peer.answers and time.monotonic() < end:  # until matched both ways: the first odometry every 50 ms
        peer.odom.publish(first)
        time.sleep(0.05)
    period, next_time = 1.0 / rate, time.monotonic()
    for k in range(1, len(z)):
        ns = first_ns + k * dt_ns
        msg = odometry(ns, "odom", "base_link", z[k])
        next_time += period
        time.sleep(max(0.0, next_time - time.monotonic()))
        sent[ns] = time.monotonic()
        peer.odom.publish(msg)
    time.sleep(0.5)
    rtt = [peer.answers[ns] - t for ns, t in sent.items() if ns in peer.answers]
    return np.array(rtt), len(sent) - len(rtt)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="circle-noise")
    ap.add_argument("--messages", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.echo:
        return echo()
    os.environ.update(ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 100)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp())
    import biotrack

    sc = biotrack.load_scenario(a.scenario, {"T": a.messages * 0.01})
    z = biotrack.simulate(sc).measurement[0][: a.messages]
    biotrack.Tracker.from_scenario(sc).step(0.0, tuple(z[0]))  # compile (or load) the kernels the node uses
    peer = Peer()
    env = dict(os.environ)
    log = open(os.devnull, "w")
    print(f"{platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
          f"{a.messages} odometry messages at {a.rate:g} Hz, scenario {a.scenario} ({sc.controller.type}, filter {sc.filter.type})")
    print(f"{'round trip odometry -> cmd_vel':34s} {'median ms':>9s} {'p99 ms':>7s} {'max ms':>7s} {'lost':>5s}")
    rows = {}
    for label, cmd in (("echo node (rclpy, no biotrack)", [sys.executable, __file__, "--echo"]),
                       ("biotrack ros track", [sys.executable, "-m", "biotrack", "ros", "track", a.scenario, "--set", f"T={sc.T}"])):
        p = start(cmd, env, log)
        try:
            rtt, lost = round_trips(peer, z, a.rate, 1_000_000_000 * (len(rows) + 1) * 1000)
        finally:
            stop(p)
        rows[label] = rtt
        print(f"{label:34s} {np.median(rtt) * 1e3:9.3f} {np.percentile(rtt, 99) * 1e3:7.3f} {rtt.max() * 1e3:7.3f} {lost:5d}")
    echo_median = np.median(rows["echo node (rclpy, no biotrack)"])
    print(f"biotrack adds {(np.median(rows['biotrack ros track']) - echo_median) * 1e3:.3f} ms to the median round trip")

    latencies = []
    for _ in range(a.kills):
        tracker = start([sys.executable, "-m", "biotrack", "ros", "track", "circle-1"], env, log)
        sim = start([sys.executable, "-m", "biotrack", "ros", "sim", "circle-1"], env, log)
        try:
            peer.answers.clear()
            peer.wait(lambda: len(peer.answers) >= 100, 30)
            peer.zeros.clear()
            killed = time.monotonic()
            os.killpg(sim.pid, signal.SIGKILL)
            peer.wait(lambda: peer.zeros, 5)
            latencies.append(peer.zeros[0] - killed)
        finally:
            if sim.poll() is None:
                os.killpg(sim.pid, signal.SIGKILL)
            sim.wait()
            stop(tracker)
    print(f"stop after SIGKILL of the robot ({a.kills} kills, odom_timeout 0.5 s): median {statistics.median(latencies):.3f} s, "
          f"max {max(latencies):.3f} s")
    peer.close()


if __name__ == "__main__":
    main()
