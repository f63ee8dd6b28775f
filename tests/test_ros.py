"""The ROS 2 nodes in separate processes (``python -m biotrack ros ...``) against a real rclpy peer here.

Every test runs on loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a ROS domain of its
own, waits for matching with a cap, and stops its processes (their process groups) itself: no test
takes more than 20 s once the kernels are compiled (``offline``). Without the ROS 2 wheels the
tests skip, and fail under CI.
"""

import math
import os
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import biotrack

BOUND = 20.0  # s: the most a test waits in all


class Heard(list):
    """(arrival time, message) pairs as they come, and the subscription that hears them."""


class Peer:
    """A node of this process, spun in a thread, that records what it hears (with time.monotonic())."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("biotrack_test_peer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shut down under our feet: done
                return

    def listen(self, kind, topic):
        """A list that fills with (arrival time, message) from topic (reliable, deep enough for a whole run)."""
        from rclpy.qos import QoSProfile

        heard = Heard()
        heard.subscription = self.node.create_subscription(kind, topic, lambda msg: heard.append((time.monotonic(), msg)), QoSProfile(depth=5000))
        return heard

    def close(self):
        self.context.try_shutdown()
        self.thread.join(2.0)


class World:
    """The processes of one test and the peer, in one ROS domain on loopback."""

    def __init__(self, tmp_path):
        self.domain = random.SystemRandom().randint(1, 100)
        self.tmp = tmp_path
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(self.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                    "ROS_LOG_DIR": str(tmp_path / "ros-log"), "PYTHONUNBUFFERED": "1"}
        self.processes = []
        self.start_time = time.monotonic()
        self.peer = Peer(self.domain)

    def start(self, *args):
        log = open(self.tmp / f"{len(self.processes)}-{args[0]}.log", "w")
        p = subprocess.Popen([sys.executable, "-m", "biotrack", "ros", *args], env=self.env, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        p.log = log.name
        self.processes.append(p)
        return p

    def left(self):
        return max(0.1, BOUND - (time.monotonic() - self.start_time))

    def wait_for(self, condition, what, timeout=None):
        end = time.monotonic() + min(self.left(), timeout or BOUND)
        while not condition():
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {what}\n{self.logs()}")
            time.sleep(0.01)

    def signal(self, p, sig):
        os.killpg(p.pid, sig)

    def logs(self):
        return "\n".join(f"--- {p.args[3:]}\n{open(p.log).read()[-3000:]}" for p in self.processes)

    def close(self):
        for p in self.processes:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
        self.peer.close()


@pytest.fixture(scope="module")
def offline(require):
    """The offline runs the ROS runs must equal; compiling them also fills the kernel cache the nodes load."""
    require("rclpy")
    from biotrack.ros import SimulatedRobot

    SimulatedRobot("circle-1").step(0.0, 0.0)
    for name in ("circle-1", "circle-noise"):
        tracker = biotrack.Tracker.from_scenario(name)
        tracker.step(0.0, (0.0, -0.8, 0.0))
        tracker.step(0.01, (math.nan, 0.0, 0.0))
    return {"circle-1": biotrack.simulate("circle-1"), "circle-noise": biotrack.simulate("circle-noise")}


@pytest.fixture
def world(offline, tmp_path):
    w = World(tmp_path)
    yield w
    w.close()


def _msgs():
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry

    return Twist, TwistStamped, Odometry


def _pose(msg):
    from biotrack.ros.messages import pose_of

    return np.array(pose_of(msg))


def _stamp(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _ground_truth(heard):
    """The true poses by step: messages deduplicated by stamp (odometry sent again repeats one)."""
    by_stamp = {_stamp(m): _pose(m) for _, m in heard}
    stamps = sorted(by_stamp)
    return np.array(stamps), np.array([by_stamp[s] for s in stamps])


def _drive(world, flag, lockstep):
    """circle-1 through the tracker and the simulated robot; returns the ground truth by step."""
    _, _, Odometry = _msgs()
    truth = world.peer.listen(Odometry, "/biotrack_sim/ground_truth")
    sim = world.start("sim", "circle-1", *(["--lockstep"] if lockstep else []), "--ros-args", "-p", flag)
    world.wait_for(lambda: truth.subscription.get_publisher_count() > 0, "the simulated robot")  # then we hear its run whole
    world.start("track", "circle-1", "--ros-args", "-p", flag)  # the run starts when the tracker is up
    world.wait_for(lambda: sim.poll() is not None, "the end of the simulated run")
    assert sim.returncode == 0, world.logs()
    world.wait_for(lambda: truth and _stamp(truth[-1][1]) - _stamp(truth[0][1]) >= 1000 * 10_000_000, "the last ground truth", 2.0)
    return _ground_truth(truth)


@pytest.mark.parametrize("stamped", [True, False], ids=["TwistStamped", "Twist"])
def test_a_lockstep_run_through_ros_is_the_offline_run(world, offline, stamped):
    stamps, poses = _drive(world, f"enable_stamped_cmd_vel:={'true' if stamped else 'false'}", lockstep=True)
    expected = offline["circle-1"].true_pose[0]
    assert np.array_equal(stamps - stamps[0], np.arange(1001) * 10_000_000)  # every step heard, 10 ms apart
    error = np.abs(poses - expected).max()
    print(f"lockstep ({'stamped' if stamped else 'Twist'}): final pose error {np.abs(poses[-1] - expected[-1]).max():.3g}, worst over the run {error:.3g}")
    assert error < 1e-9, world.logs()


def test_a_free_running_robot_at_100_hz_follows_the_offline_run(world, offline):
    stamps, poses = _drive(world, "enable_stamped_cmd_vel:=true", lockstep=False)
    expected = offline["circle-1"].true_pose[0]
    final = np.hypot(*(poses[-1, :2] - expected[-1, :2]))
    print(f"free-running: final position error {final * 1000:.3f} mm; {open(world.processes[0].log).read().splitlines()[-1]}")
    assert stamps[-1] - stamps[0] == 1000 * 10_000_000
    assert final < 5e-3, world.logs()


def test_the_tracker_stops_the_robot_when_its_odometry_stops(world):
    _, TwistStamped, _ = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    sim = world.start("sim", "circle-1")
    tracker = world.start("track", "circle-1")
    world.wait_for(lambda: len(cmds) >= 100, "a second of commands")
    assert all(m.twist.linear.x != 0.0 for _, m in cmds[5:100])
    killed = time.monotonic()
    world.signal(sim, signal.SIGKILL)
    world.wait_for(lambda: any(t > killed and m.twist.linear.x == 0.0 and m.twist.angular.z == 0.0 for t, m in cmds), "a zero command", 2.0)
    stop = next(t for t, m in cmds if t > killed and m.twist.linear.x == 0.0 and m.twist.angular.z == 0.0)
    print(f"stop latency after SIGKILL of the robot: {stop - killed:.3f} s")
    assert stop - killed < 0.6
    time.sleep(0.2)
    assert all(m.twist.linear.x == 0.0 and m.twist.angular.z == 0.0 for t, m in cmds if t >= stop)
    assert tracker.poll() is None, world.logs()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_to_the_tracker_leaves_a_zero_command_last(world, sig):
    _, TwistStamped, _ = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    world.start("sim", "circle-1")
    tracker = world.start("track", "circle-1")
    world.wait_for(lambda: len(cmds) >= 50, "half a second of commands")
    world.signal(tracker, sig)
    world.wait_for(lambda: tracker.poll() is not None, "the tracker's exit", 5.0)
    assert tracker.returncode == 0, world.logs()
    time.sleep(0.2)
    assert cmds[-2][1].twist.linear.x != 0.0
    assert (cmds[-1][1].twist.linear.x, cmds[-1][1].twist.angular.z) == (0.0, 0.0)


def test_yaw_goes_through_the_quaternion_and_back(require):
    require("rclpy")
    from geometry_msgs.msg import Quaternion

    from biotrack.ros.messages import set_yaw, yaw_of

    q = Quaternion()
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 101):
        set_yaw(q, yaw)
        assert yaw_of(q) == pytest.approx(yaw, abs=1e-12)
        q.x, q.y, q.z, q.w = 2 * q.x, 2 * q.y, 2 * q.z, 2 * q.w  # any norm
        assert yaw_of(q) == pytest.approx(yaw, abs=1e-12)
    q.x = q.y = q.z = q.w = 0.0
    assert math.isnan(yaw_of(q))  # no rotation at all: the yaw is unknown, not 0
    set_yaw(q, math.inf)
    assert math.isnan(yaw_of(q))


def _odometry(k, pose, start_ns=0):
    from biotrack.ros.messages import odometry

    return odometry(start_ns + k * 10_000_000, "odom", "base_link", pose)


def _exchange(world, odom_pub, heard, msg):
    """Send the odometry msg, again every 0.1 s, until the tracker has answered it (best-effort odometry
    may be lost on a loaded machine; the copies after the one it took it drops: their stamp does not increase)."""
    count = len(heard)
    sent = [0.0]

    def answered():
        if len(heard) > count:
            return True
        if time.monotonic() - sent[0] > 0.1:
            odom_pub.publish(msg)
            sent[0] = time.monotonic()
        return False

    world.wait_for(answered, "the answer to an odometry message", 5.0)


def _connect(world, odom_pub, heard, first):
    """Match with the tracker, then send the odometry ``first`` until it is answered."""
    world.wait_for(lambda: odom_pub.get_subscription_count() > 0 and heard.subscription.get_publisher_count() > 0, "the tracker's topics")
    _exchange(world, odom_pub, heard, first)


@pytest.mark.parametrize("name", ["circle-1", "circle-noise"])
def test_nan_and_inf_odometry_never_give_a_command_that_is_not_finite(world, offline, name):
    _, TwistStamped, Odometry = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    estimates = world.peer.listen(Odometry, "/biotrack_tracker/estimate")
    odom = world.peer.node.create_publisher(Odometry, "odom", 10)
    world.start("track", name)
    _connect(world, odom, cmds, _odometry(0, (math.nan,) * 3))
    z = offline[name].measurement[0]
    sent = [0]
    for k in range(1, 300):
        pose = z[k].copy()
        if k < 10 or k % 7 == 0:
            pose[:] = math.nan  # all-NaN: before the first whole pose, and now and then
        elif k % 3 == 0:
            pose[(k // 3) % 3] = (math.nan, math.inf, -math.inf)[(k // 9) % 3]  # one component: x, y or yaw
        msg = _odometry(k, pose)
        if k % 11 == 5:
            msg.pose.pose.orientation.x = math.nan  # a quaternion that is not finite: yaw unknown
        _exchange(world, odom, cmds, msg)  # one at a time: every message is answered
        sent.append(k)
    v = np.array([[m.twist.linear.x, m.twist.angular.z] for _, m in cmds])
    assert len(v) == len(sent)
    assert np.all(np.isfinite(v))
    assert np.all(v[:10] == 0.0)  # no whole pose yet
    assert np.abs(v[10:]).max() > 0.1  # and then it drives
    assert estimates and all(np.all(np.isfinite(_pose(m))) for _, m in estimates)
    cov = np.array(estimates[-1][1].pose.covariance).reshape(6, 6)
    planar = np.ix_([0, 1, 5], [0, 1, 5])
    assert np.all(np.delete(cov.ravel(), np.ravel_multi_index(planar, (6, 6)).ravel()) == 0.0)  # z, roll, pitch: nothing
    if name == "circle-noise":  # the UKF's P, symmetric positive definite, at x, y, yaw
        assert np.array_equal(cov[planar], cov[planar].T) and np.all(np.linalg.eigvalsh(cov[planar]) > 0)


def test_odometry_the_gate_keeps_refusing_restarts_the_filter_with_a_warning(world, offline):
    """A robot that does not move while the tracker drives it (circle-noise's UKF, gated): the node's
    commands are a local Tracker's, restarts included, and its log says so."""
    _, TwistStamped, Odometry = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    odom = world.peer.node.create_publisher(Odometry, "odom", 10)
    tracker = world.start("track", "circle-noise")
    z = offline["circle-noise"].measurement[0, 0]
    _connect(world, odom, cmds, _odometry(0, z))
    for k in range(1, 60):
        _exchange(world, odom, cmds, _odometry(k, z))
    local = biotrack.Tracker.from_scenario("circle-noise")
    with pytest.warns(biotrack.online.ReacquiredWarning):
        expected = [local.step(k * 0.01, z) for k in range(60)]
    assert local.reacquisitions >= 1
    got = [(m.twist.linear.x, m.twist.angular.z) for _, m in cmds[:60]]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    world.wait_for(lambda: "the filter started afresh from the odometry" in open(tracker.log).read(), "the node's warning", 2.0)
    assert tracker.poll() is None, world.logs()


def test_after_an_odometry_gap_the_tracker_starts_afresh_and_drops_stale_stamps(world, offline):
    _, TwistStamped, Odometry = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    odom = world.peer.node.create_publisher(Odometry, "odom", 10)
    tracker = world.start("track", "circle-1")
    z = offline["circle-1"].measurement[0]
    _connect(world, odom, cmds, _odometry(0, z[0]))
    for k in range(1, 30):
        _exchange(world, odom, cmds, _odometry(k, z[k]))
    odom.publish(_odometry(29, z[29]))  # a repeated stamp: dropped, no answer
    world.wait_for(lambda: len(cmds) >= 31, "the zero command of the timeout", 3.0)
    assert len(cmds) == 31 and (cmds[30][1].twist.linear.x, cmds[30][1].twist.angular.z) == (0.0, 0.0)
    for k in range(300, 305):  # odometry resumes: t = 0 at its first stamp
        _exchange(world, odom, cmds, _odometry(k, z[k]))
    fresh = biotrack.Tracker.from_scenario("circle-1")
    expected = [fresh.step((k - 300) * 0.01, z[k]) for k in range(300, 305)]
    got = [(m.twist.linear.x, m.twist.angular.z) for _, m in cmds[31:36]]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    assert tracker.poll() is None, world.logs()


def test_ros_parameters_override_the_scenario(world):
    _, TwistStamped, Odometry = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    odom = world.peer.node.create_publisher(Odometry, "odom", 10)
    world.start("track", "circle-1", "--ros-args", "-p", "controller.type:=backstepping", "-p", "controller.C1:=2")
    _connect(world, odom, cmds, _odometry(0, (0.0, -0.8, 0.0)))
    v = cmds[0][1].twist.linear.x
    assert v == pytest.approx(2.0, abs=1e-12)  # backstepping's v(0) = C1 e_X(0), e_X(0) = 1 on circle-1

    from nav_msgs.msg import Path
    from rclpy.qos import DurabilityPolicy, QoSProfile

    path = Heard()  # subscribed late: transient-local keeps it for us
    path.subscription = world.peer.node.create_subscription(Path, "/biotrack_tracker/path", lambda m: path.append((0, m)),
                                                            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    world.wait_for(lambda: path, "the reference path", 5.0)
    from biotrack.ros.messages import yaw_of

    poses = np.array([(p.pose.position.x, p.pose.position.y, yaw_of(p.pose.orientation)) for p in path[0][1].poses])
    assert path[0][1].header.frame_id == "odom" and len(poses) == 1001
    np.testing.assert_allclose(poses, biotrack.load_scenario("circle-1").reference.sample(np.arange(1001) * 0.01).pose, atol=1e-12)

    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(world.peer.node, "biotrack_tracker")
    world.wait_for(lambda: client.services_are_ready(), "the tracker's parameter services", 5.0)
    got = client.get_parameters(["controller.C1", "controller.C3", "odom_timeout"])
    world.wait_for(got.done, "the parameters", 5.0)
    assert [p.double_value or p.integer_value for p in got.result().values] == [2, 4.0, 0.5]  # given, the scenario's, the default
    for name, value, reason in (("controller.C3", 1.0, "read-only"), ("controller.C1", 3, "read at start-up")):  # the node's, given
        refused = client.set_parameters([Parameter(name, value=value)])
        world.wait_for(refused.done, "the answer to a parameter change", 5.0)
        result = refused.result().results[0]
        assert not result.successful and reason in result.reason


def test_on_a_timer_the_tracker_steps_at_its_rate_on_the_latest_odometry(world, offline):
    _, TwistStamped, Odometry = _msgs()
    cmds = world.peer.listen(TwistStamped, "cmd_vel")
    odom = world.peer.node.create_publisher(Odometry, "odom", 10)
    world.start("track", "circle-1", "--ros-args", "-p", "control_rate:=20.0")
    z = offline["circle-1"].measurement[0]
    _connect(world, odom, cmds, _odometry(0, z[0]))
    start = time.monotonic()
    for k in range(1, 101):  # 1 s of odometry at 100 Hz
        odom.publish(_odometry(k, z[k]))
        time.sleep(0.01)
    seconds = time.monotonic() - start
    ticks = [m for t, m in cmds[1:] if t <= start + seconds]
    assert 0.6 * 20 * seconds <= len(ticks) <= 1.4 * 20 * seconds
    stamps = [_stamp(m) for m in ticks]
    assert all(s % 10_000_000 == 0 and 0 <= s <= 100 * 10_000_000 for s in stamps)  # each answers an odometry sent
    assert stamps == sorted(stamps)


@pytest.mark.parametrize(("args", "message"), [
    (["-p", "controller.C1:=-1.0"], "controller.C1 must be a finite number > 0"),
    (["-p", "controller.C11:=1.0"], "parameter controller.C11 is neither a setting"),
    (["-p", "odom_timeout:=0.0"], "odom_timeout must be a finite number > 0"),
])
def test_bad_parameters_end_the_node_with_exit_code_2(require, args, message):
    require("rclpy")
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "101"}
    out = subprocess.run([sys.executable, "-m", "biotrack", "ros", "track", "circle-1", "--ros-args", *args], env=env,
                         capture_output=True, text=True, timeout=BOUND)
    assert out.returncode == 2 and message in out.stderr, out.stderr


def test_without_the_ros_wheels_the_command_names_the_extra():
    code = "import sys; sys.modules['rclpy'] = None; from biotrack.cli import main; main(['ros', 'track', 'circle-1'])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=BOUND)
    assert out.returncode == 2
    assert "pip install 'biotrack[ros]'" in out.stderr


LAUNCH = os.path.join(os.path.dirname(__file__), "..", "examples", "ros", "biotrack_launch.py")


def test_the_launch_example_compiles():
    import py_compile

    py_compile.compile(LAUNCH, doraise=True)


def test_the_launch_example_builds_with_ros2_launch():
    """Only where ros2 launch is installed (a ROS distribution: PyPI has no launch wheels, so the ros
    extra cannot provide it and this test skips under CI too)."""
    import importlib.util

    pytest.importorskip("launch")
    path = LAUNCH
    spec = importlib.util.spec_from_file_location("biotrack_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert len(module.generate_launch_description().entities) == 10
