"""``python -m fishuav_msgs_py.topic`` (list / info / echo / hz) against a live publisher node in this process.

The publisher spins its own context in a background thread: nav_msgs/Odometry at 20 Hz on a test topic (reliable,
volatile, depth 10) and a 200-value std_msgs/Float64MultiArray (reliable, transient local, depth 1). The
inspector runs either in process (its functions, on the ``ros_context`` fixture) or as the CLI in a subprocess
with the same DDS environment (conftest's private ROS_DOMAIN_ID, localhost discovery).
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest
import yaml
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from shape_msgs.msg import SolidPrimitive
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from fishuav_msgs_py import qos
from fishuav_msgs_py import topic as inspector

ODOM_TOPIC = "/insp_test/odom"
LONG_TOPIC = "/insp_test/long"
RATE_HZ = 20.0
LONG_N = 200
TALKER = "insp_talker"


class LivePublisher:
    """A node in its own context, published on by a 20 Hz timer, spun by a background thread."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(TALKER, context=self.context, start_parameter_services=False, enable_rosout=False)
        self.odom_pub = self.node.create_publisher(Odometry, ODOM_TOPIC, qos.STATE_QOS)
        self.long_pub = self.node.create_publisher(Float64MultiArray, LONG_TOPIC, qos.EXCHANGE_QOS)
        self.count = 0
        self.node.create_timer(1.0 / RATE_HZ, self._tick)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="insp-talker", daemon=True)
        self._thread.start()

    def _tick(self):
        self.count += 1
        odom = Odometry()
        odom.header.frame_id = "world"
        odom.header.stamp.sec = self.count
        odom.child_frame_id = "insp/base_link"
        odom.pose.pose.position.x = 1.5
        odom.pose.pose.position.y = -2.25
        odom.pose.pose.position.z = float(self.count)
        self.odom_pub.publish(odom)
        long = Float64MultiArray(data=[float(i) for i in range(LONG_N)])
        long.layout.dim = [MultiArrayDimension(label="values", size=LONG_N, stride=1)]
        self.long_pub.publish(long)

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        import rclpy

        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope="module")
def live():
    talker = LivePublisher()
    try:
        yield talker
    finally:
        talker.close()


@pytest.fixture
def node(ros_context, live):
    """The inspector's node (hidden name, no parameter services / rosout) with the talker discovered."""
    n = inspector.make_node(ros_context)
    try:
        inspector.wait_for_publishers(n, ODOM_TOPIC, timeout=5.0)
        inspector.wait_for_publishers(n, LONG_TOPIC, timeout=5.0)
        yield n
    finally:
        n.destroy_node()


def cli(*args, timeout=30):
    """The CLI in a subprocess with this test run's DDS environment."""
    return subprocess.run([sys.executable, "-m", "fishuav_msgs_py.topic", *args], capture_output=True, text=True,
                          env=os.environ.copy(), timeout=timeout)


# ---------------------------------------------------------------------------------------------------------------
# pure pieces


def test_message_to_yaml_is_nested_block_yaml_like_ros2cli():
    msg = Odometry()
    msg.header.frame_id = "world"
    msg.header.stamp.sec = 3
    msg.pose.pose.position.x = 1.5
    text = inspector.message_to_yaml(msg)
    assert text.startswith("header:\n  stamp:\n    sec: 3\n    nanosec: 0\n  frame_id: world\nchild_frame_id: ''\n"
                           "pose:\n  pose:\n    position:\n      x: 1.5\n      y: 0.0\n      z: 0.0\n")
    assert "  covariance:\n  - 0.0\n" in text
    assert yaml.safe_load(text)["pose"]["covariance"] == [0.0] * 36
    short = inspector.message_to_yaml(msg, no_arr=True)
    assert "  covariance: '<array type: double[36]>'\n" in short
    assert "frame_id: world" in short  # --no-arr keeps everything else


def test_message_to_yaml_truncates_arrays_strings_and_bytes_after_the_limit():
    msg = Float64MultiArray(data=[float(i) for i in range(LONG_N)])
    msg.layout.dim = [MultiArrayDimension(label="values", size=LONG_N, stride=1)]
    cut = yaml.safe_load(inspector.message_to_yaml(msg, truncate_length=128))
    assert cut["data"] == [float(i) for i in range(128)] + ["..."]
    assert cut["layout"]["dim"] == [{"label": "values", "size": LONG_N, "stride": 1}]
    assert yaml.safe_load(inspector.message_to_yaml(msg))["data"] == [float(i) for i in range(LONG_N)]
    assert yaml.safe_load(inspector.message_to_yaml(msg, no_arr=True)) == {
        "layout": {"dim": "<sequence type: std_msgs/msg/MultiArrayDimension, length: 1>", "data_offset": 0},
        "data": "<sequence type: double, length: 200>"}
    assert yaml.safe_load(inspector.message_to_yaml(String(data="x" * 130), truncate_length=128)) == {
        "data": "x" * 128 + "..."}
    image = yaml.safe_load(inspector.message_to_yaml(Image(data=bytes(range(3))), truncate_length=2))
    assert image["data"] == [0, 1, "..."]
    bounded = inspector.message_to_yaml(SolidPrimitive(dimensions=[1.0, 2.0]), no_arr=True)
    assert "dimensions: '<sequence type: double[3], length: 2>'" in bounded


def _endpoint(reliability, durability):
    return SimpleNamespace(qos_profile=QoSProfile(reliability=reliability, durability=durability, depth=1,
                                                  history=HistoryPolicy.KEEP_LAST))


def test_subscription_qos_matches_every_publisher():
    rel, be = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    tl, vol = DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE
    q = inspector.qos_for_publishers([_endpoint(rel, tl), _endpoint(rel, tl)])
    assert (q.reliability, q.durability, q.history, q.depth) == (rel, tl, HistoryPolicy.KEEP_LAST, 10)
    q = inspector.qos_for_publishers([_endpoint(rel, tl), _endpoint(be, vol)])
    assert (q.reliability, q.durability) == (be, vol)
    q = inspector.qos_for_publishers([_endpoint(rel, tl), _endpoint(rel, vol)])
    assert (q.reliability, q.durability) == (rel, vol)
    q = inspector.qos_for_publishers([_endpoint(rel, tl)], allow_transient_local=False)
    assert q.durability == vol


def test_rate_meter_reports_like_ros2_topic_hz():
    meter = inspector.RateMeter(window=5)
    assert meter.stats() is None
    t = 0
    for _ in range(10):
        meter.tick(t)
        t += 50_000_000  # 20 Hz
    stats = meter.stats()
    assert stats.window == 5 and stats.rate == pytest.approx(20.0) and stats.std_s == pytest.approx(0.0)
    assert stats.format() == "average rate: 20.000\n\tmin: 0.050s max: 0.050s std dev: 0.00000s window: 5"
    assert meter.report() is None  # the first call only starts the once-a-second clock
    meter.tick(t)
    assert meter.report() is None  # < 1 s later
    for _ in range(20):
        t += 50_000_000
        meter.tick(t)
    assert meter.report().rate == pytest.approx(20.0)


def test_topic_names_and_message_types_resolve():
    assert inspector.resolve_topic_name("uav_0/odom") == "/uav_0/odom"
    assert inspector.resolve_topic_name("/clock") == "/clock"
    for bad in ("bad name", "/a//b", "", "~/x"):
        with pytest.raises(ValueError):
            inspector.resolve_topic_name(bad)
    assert inspector.get_message_class("nav_msgs/msg/Odometry") is Odometry
    assert inspector.get_message_class("nav_msgs/Odometry") is Odometry
    with pytest.raises(inspector.TopicError, match="cannot load"):
        inspector.get_message_class("no_such_msgs/msg/Thing")
    with pytest.raises(inspector.TopicError):
        inspector.get_message_class("std_srvs/srv/Empty")


@pytest.mark.parametrize("argv", [[], ["frobnicate"], ["echo"], ["echo", "bad name"], ["info", "/a//b"],
                                  ["hz", "/x", "--window", "0"], ["echo", "/x", "--timeout", "-1"],
                                  ["hz", "/x", "--duration", "nan"], ["list", "--spin-time", "x"]])
def test_bad_arguments_exit_2(argv, capsys):
    assert inspector.main(argv) == 2
    assert "error" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------------------------
# against the live publisher


def test_list_shows_the_live_topics_sorted_with_their_types(node):
    topics = inspector.list_topics(node, spin_time=0.5)
    assert [name for name, _ in topics] == sorted(name for name, _ in topics)
    assert (ODOM_TOPIC, ["nav_msgs/msg/Odometry"]) in topics
    text = inspector.format_topic_list(topics, show_types=True)
    assert f"{ODOM_TOPIC} [nav_msgs/msg/Odometry]" in text.splitlines()
    assert f"{LONG_TOPIC} [std_msgs/msg/Float64MultiArray]" in text.splitlines()
    assert ODOM_TOPIC in inspector.format_topic_list(topics).splitlines()


def test_list_cli(live):
    result = cli("list", "-t")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert f"{ODOM_TOPIC} [nav_msgs/msg/Odometry]" in lines
    assert lines == sorted(lines)


def test_info_counts_endpoints_and_verbose_shows_node_and_qos(node):
    text = inspector.topic_info(node, ODOM_TOPIC)
    assert text.splitlines() == ["Type: nav_msgs/msg/Odometry", "Publisher count: 1", "Subscription count: 0"]
    verbose = inspector.topic_info(node, ODOM_TOPIC, verbose=True)
    assert "Publisher count: 1\n\nNode name: insp_talker\nNode namespace: /\n" in verbose
    assert "Endpoint type: PUBLISHER" in verbose and "Reliability: RELIABLE" in verbose
    assert "Durability: VOLATILE" in verbose and "History (Depth):" in verbose
    assert "Durability: TRANSIENT_LOCAL" in inspector.topic_info(node, LONG_TOPIC, verbose=True)
    with pytest.raises(inspector.TopicError, match="Unknown topic '/insp_test/nope'"):
        inspector.topic_info(node, "/insp_test/nope")


def test_info_cli(live):
    result = cli("info", ODOM_TOPIC)
    assert result.returncode == 0, result.stderr
    assert "Type: nav_msgs/msg/Odometry" in result.stdout
    assert "Publisher count: 1" in result.stdout and "Subscription count: 0" in result.stdout


def test_echo_once_cli_prints_one_yaml_message_and_the_separator(live):
    result = cli("echo", ODOM_TOPIC, "--once")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.endswith("---\n") and out.count("---\n") == 1
    assert "header:\n" in out and "  frame_id: world\n" in out and "    position:\n" in out
    msg = yaml.safe_load(out.split("---\n")[0])
    assert msg["child_frame_id"] == "insp/base_link"
    position = msg["pose"]["pose"]["position"]
    assert position["x"] == 1.5 and position["y"] == -2.25 and position["z"] >= 1.0
    assert msg["pose"]["covariance"] == [0.0] * 36  # 36 < 128: not truncated


def test_echo_truncates_the_long_array_by_default_and_prints_it_whole_with_full_length(node):
    out = io.StringIO()
    assert inspector.echo(node, LONG_TOPIC, once=True, out=out) == 1
    text = out.getvalue()
    assert "'...'" in text and text.endswith("---\n")
    assert yaml.safe_load(text.split("---\n")[0])["data"] == [float(i) for i in range(128)] + ["..."]
    out = io.StringIO()
    inspector.echo(node, LONG_TOPIC, once=True, full_length=True, out=out)
    assert "..." not in out.getvalue()
    assert yaml.safe_load(out.getvalue().split("---\n")[0])["data"] == [float(i) for i in range(LONG_N)]
    out = io.StringIO()
    inspector.echo(node, LONG_TOPIC, once=True, no_arr=True, out=out)
    assert "data: '<sequence type: double, length: 200>'\n" in out.getvalue()


def test_echo_streams_messages_until_stopped(node):
    out = io.StringIO()
    count = inspector.echo(node, ODOM_TOPIC, duration=1.0, out=out)
    assert count >= 5 and out.getvalue().count("---\n") == count
    stamps = [m["header"]["stamp"]["sec"] for m in yaml.safe_load_all(out.getvalue())
              if m is not None]
    assert stamps == sorted(stamps) and len(set(stamps)) == count


def test_hz_reports_the_publishing_rate(node):
    out = io.StringIO()
    reports = inspector.hz(node, ODOM_TOPIC, duration=3.0, out=out)
    assert 1 <= len(reports) <= 3
    assert reports[-1].rate == pytest.approx(RATE_HZ, rel=0.3)
    assert reports[-1].window >= 20
    assert re.fullmatch(r"(average rate: \d+\.\d{3}\n\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s "
                        r"window: \d+\n)+", out.getvalue())


def test_hz_cli_with_a_window(live):
    result = cli("hz", ODOM_TOPIC, "--duration", "2.5", "--window", "10")
    assert result.returncode == 0, result.stderr
    rates = [float(r) for r in re.findall(r"^average rate: (\d+\.\d{3})$", result.stdout, re.M)]
    windows = [int(w) for w in re.findall(r"window: (\d+)$", result.stdout, re.M)]
    assert rates and rates[-1] == pytest.approx(RATE_HZ, rel=0.3)
    assert windows and max(windows) <= 10


@pytest.mark.parametrize("argv", [["echo", "/insp_test/nope", "--timeout", "1"],
                                  ["echo", "/insp_test/nope", "--once", "--timeout", "1"],
                                  ["hz", "/insp_test/nope", "--timeout", "1", "--duration", "1"],
                                  ["info", "/insp_test/nope", "--spin-time", "0.5"]])
def test_unknown_topic_exits_1_with_a_message(live, argv):
    result = cli(*argv)
    assert result.returncode == 1
    assert "/insp_test/nope" in result.stderr and "Traceback" not in result.stderr
    assert result.stdout == ""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_echo_exits_cleanly(live, sig):
    proc = subprocess.Popen([sys.executable, "-m", "fishuav_msgs_py.topic", "echo", ODOM_TOPIC],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert proc.stdout.readline().startswith("header:")  # streaming
        time.sleep(0.3)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "frame_id: world" in out
