"""rosbag2-compatible MCAP recording: live in-process publishers -> Recorder -> BagWriter -> readers.

Bags are read back with ``rosbags`` (AnyReader checks each embedded definition against the RIHS01 hash)
and with ``mcap_ros2`` (which decodes from the ``ros2msg`` schema text alone).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from fishuav_msgs_py import names, qos
from fishuav_msgs_py.recording import (
    DEFINITION_SEPARATOR,
    BagWriter,
    Recorder,
    message_definition,
    type_description_hash,
)

with warnings.catch_warnings():  # mcap-ros2-support 0.6 marks this module deprecated (still supported)
    warnings.simplefilter("ignore", DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

N = 25  # messages per streaming topic
T0_NS = 1_000_000_000  # simulated start: 1 s
DT_NS = 200_000_000  # 0.2 s network step
LABELS = (("step", 1), ("position", 3), ("velocity", 3))
ROOT = Path(__file__).resolve().parents[1]


def _spin_until(executor, done, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, "timed out waiting on the graph"
        executor.spin_once(timeout_sec=0.02)


def _odometry(i: int) -> Odometry:
    msg = Odometry()
    t = T0_NS + i * DT_NS
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
    msg.header.frame_id = names.WORLD_FRAME
    msg.child_frame_id = names.base_link(0)
    msg.pose.pose.position.x = float(i)
    msg.pose.pose.position.z = 10.0 + 0.5 * i
    msg.pose.pose.orientation.w = 1.0
    msg.pose.covariance[0] = 0.01 * i
    msg.twist.twist.linear.y = -float(i)
    return msg


def _record(i: int) -> Float64MultiArray:
    msg = Float64MultiArray()
    stride = 0
    for label, size in LABELS:
        msg.layout.dim.append(MultiArrayDimension(label=label, size=size, stride=stride))
        stride += size
    msg.data = [float(i), 1.0 * i, 2.0 * i, 3.0 * i, 0.5, -0.5, 0.25 * i]
    return msg


def _clock(i: int) -> Clock:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(T0_NS + i * DT_NS, 1_000_000_000)
    return msg


def _read_rosbags(bag: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([bag]) as reader:  # no default typestore: the embedded definitions must suffice
        for conn, timestamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((timestamp, reader.deserialize(raw, conn.msgtype)))
    return out


def _metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_message_definitions_follow_rosbag2_convention():
    for type_name, deps in [
        ("nav_msgs/msg/Odometry", ["geometry_msgs/PoseWithCovariance", "std_msgs/Header", "builtin_interfaces/Time"]),
        ("std_msgs/msg/Float64MultiArray", ["std_msgs/MultiArrayLayout", "std_msgs/MultiArrayDimension"]),
        ("rosgraph_msgs/msg/Clock", ["builtin_interfaces/Time"]),
    ]:
        text = message_definition(type_name)
        pkg, _, name = type_name.split("/")
        own = (Path(sys.prefix) / "share" / pkg / "msg" / f"{name}.msg").read_text()
        assert text.startswith(own + "\n" + DEFINITION_SEPARATOR + "MSG: ")
        headers = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
        assert len(headers) == len(set(headers)) and set(deps) <= set(headers)
        # the text alone defines the type: its RIHS01 hash is the generated one
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(text, type_name))
        assert type_description_hash(type_name).startswith("RIHS01_")
        assert store.hash_rihs01(type_name) == type_description_hash(type_name)


def test_recorder_roundtrip_from_live_publishers(ros_context, tmp_path):
    pub_node = rclpy.create_node("bag_publisher", context=ros_context)
    rec_node = rclpy.create_node(
        "bag_recorder", context=ros_context, parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    odom_topic, estimate_topic = names.odom_topic(0), names.estimate_topic(0)
    odom_pub = pub_node.create_publisher(Odometry, odom_topic, qos.STATE_QOS)
    estimate_pub = pub_node.create_publisher(Float64MultiArray, estimate_topic, qos.STATE_QOS)
    clock_pub = pub_node.create_publisher(Clock, names.CLOCK, qos.CLOCK_QOS)
    status_pub = pub_node.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS)
    status_pub.publish(_record(-1))  # before the recorder exists: only transient local delivers it

    bag = tmp_path / "run"
    writer = BagWriter(bag)
    recorder = Recorder(
        rec_node,
        writer,
        [
            (odom_topic, Odometry, qos.STATE_QOS),
            (estimate_topic, Float64MultiArray, qos.STATE_QOS),
            (names.CLOCK, Clock, qos.CLOCK_QOS),
            (names.STATUS, Float64MultiArray, qos.STATUS_QOS),
        ],
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(pub_node)
    executor.add_node(rec_node)
    _spin_until(executor, lambda: recorder.received[names.STATUS] == 1
                and all(p.get_subscription_count() > 0 for p in (odom_pub, estimate_pub, clock_pub)))

    for i in range(N):  # lockstep, like the simulation: a tick is recorded before the next one goes out
        clock_pub.publish(_clock(i))
        odom_pub.publish(_odometry(i))
        estimate_pub.publish(_record(i))
        _spin_until(executor, lambda n=i + 1: all(recorder.received[t] == n for t in (odom_topic, estimate_topic)))
    status_pub.publish(_record(N))
    expected = {odom_topic: N, estimate_topic: N, names.CLOCK: N, names.STATUS: 2}
    _spin_until(executor, lambda: recorder.received == expected)
    type_hashes = {t: str(rec_node.get_publishers_info_by_topic(t)[0].topic_type_hash) for t in expected}
    recorder.destroy()
    writer.close()
    writer.close()  # idempotent
    assert writer.closed and writer.counts == expected and writer.dropped == {}
    assert not writer.write(odom_topic, "nav_msgs/msg/Odometry", serialize_message(_odometry(0)), 0)

    # -- rosbags: AnyReader (definitions checked against the RIHS01 digests) ---------------------
    read = _read_rosbags(bag)
    assert {topic: len(msgs) for topic, msgs in read.items()} == expected
    stamps = [T0_NS + i * DT_NS for i in range(N)]
    assert [t for t, _ in read[odom_topic]] == stamps  # log time = header stamp
    assert [t for t, _ in read[names.CLOCK]] == stamps  # log time = the /clock value
    for i, (_, msg) in enumerate(read[odom_topic]):
        ref = _odometry(i)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
        assert msg.header.frame_id == names.WORLD_FRAME and msg.child_frame_id == names.base_link(0)
        assert msg.pose.pose.position.x == i and msg.pose.pose.position.z == ref.pose.pose.position.z
        assert msg.pose.covariance[0] == ref.pose.covariance[0] and msg.twist.twist.linear.y == -i
    for i, (_, msg) in enumerate(read[estimate_topic]):
        assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [("step", 1, 0), ("position", 3, 1),
                                                                          ("velocity", 3, 4)]
        assert list(msg.data) == list(_record(i).data)
    # no header: the recorder node's simulated clock, fed by /clock (0 before the first tick)
    estimate_times = [t for t, _ in read[estimate_topic]]
    assert set(estimate_times) <= {0, *stamps} and estimate_times == sorted(estimate_times)
    assert [list(m.data)[0] for _, m in read[names.STATUS]] == [-1.0, float(N)]

    with Rosbag2Reader(bag) as reader:
        assert reader.message_count == sum(expected.values())
        by_topic = {c.topic: c for c in reader.connections}
        latched = by_topic[names.STATUS].ext.offered_qos_profiles[0]
        assert latched.durability.name == "TRANSIENT_LOCAL" and latched.reliability.name == "RELIABLE"
        assert by_topic[odom_topic].digest == type_hashes[odom_topic]

    # -- mcap_ros2: decodes from the schema text alone ---------------------------------------------
    mcap_path = bag / "run_0.mcap"
    decoded: dict[str, list] = {}
    for m in read_ros2_messages(str(mcap_path)):
        decoded.setdefault(m.channel.topic, []).append(m)
    assert {topic: len(msgs) for topic, msgs in decoded.items()} == expected
    for i, m in enumerate(decoded[odom_topic]):
        assert m.log_time_ns == stamps[i] and m.ros_msg.pose.pose.position.x == i
        assert m.ros_msg.header.stamp.sec == _odometry(i).header.stamp.sec
        assert m.ros_msg.child_frame_id == names.base_link(0)
    for i, m in enumerate(decoded[estimate_topic]):
        assert [d.label for d in m.ros_msg.layout.dim] == [label for label, _ in LABELS]
        assert list(m.ros_msg.data) == list(_record(i).data)
    assert [m.ros_msg.clock.nanosec for m in decoded[names.CLOCK]] == [_clock(i).clock.nanosec for i in range(N)]

    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {"nav_msgs/msg/Odometry", "std_msgs/msg/Float64MultiArray", "rosgraph_msgs/msg/Clock"}
        for s in schemas.values():
            assert s.encoding == "ros2msg" and s.data.decode() == message_definition(s.name)
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, profile in [(odom_topic, qos.STATE_QOS), (names.STATUS, qos.STATUS_QOS)]:
            c = channels[topic]
            assert c.message_encoding == "cdr" and c.metadata["topic_type_hash"] == type_hashes[topic]
            offered = yaml.safe_load(c.metadata["offered_qos_profiles"])
            assert offered[0]["durability"] == profile.durability.name.lower()
            assert offered[0]["reliability"] == "reliable" and offered[0]["depth"] == profile.depth
        raw_odom = [m.data for _, ch, m in reader.iter_messages(topics=[odom_topic])]
        assert raw_odom == [serialize_message(_odometry(i)) for i in range(N)]  # bytes kept as published
        assert any(md.name == "rosbag2" for md in reader.iter_metadata())

    # -- metadata.yaml (rosbag2 version 9) ---------------------------------------------------------
    meta = _metadata(bag)
    all_times = [t for msgs in read.values() for t, _ in msgs]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["message_count"] == sum(expected.values())
    assert meta["starting_time"]["nanoseconds_since_epoch"] == min(all_times)
    assert meta["duration"]["nanoseconds"] == max(all_times) - min(all_times)
    assert meta["relative_file_paths"] == ["run_0.mcap"]
    assert meta["files"][0]["path"] == "run_0.mcap" and meta["files"][0]["message_count"] == meta["message_count"]
    assert meta["compression_format"] == "" and meta["compression_mode"] == ""
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == expected
    for name, t in topics.items():
        assert t["topic_metadata"]["serialization_format"] == "cdr"
        assert t["topic_metadata"]["type_description_hash"] == type_hashes[name]
    assert topics[names.CLOCK]["topic_metadata"]["type"] == "rosgraph_msgs/msg/Clock"
    assert topics[names.STATUS]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert topics[odom_topic]["topic_metadata"]["offered_qos_profiles"][0]["history"] == "keep_last"


def test_discovery_records_all_topics_with_adapted_qos(ros_context, tmp_path):
    pub_node = rclpy.create_node("latched_publisher", context=ros_context)
    rec_node = rclpy.create_node("discovering_recorder", context=ros_context)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = pub_node.create_publisher(String, "/mission/name", latched)
    pub.publish(String(data="fish school"))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(pub_node)
    executor.add_node(rec_node)
    _spin_until(executor, lambda: rec_node.get_publishers_info_by_topic("/mission/name"))

    bag = tmp_path / "discovered"
    before = rec_node.get_clock().now().nanoseconds
    with BagWriter(bag) as writer:
        recorder = Recorder(rec_node, writer, None)
        assert "/mission/name" in recorder.topics and "/rosout" not in recorder.topics
        _spin_until(executor, lambda: recorder.received["/mission/name"] == 1)  # latched sample arrives late
        recorder.destroy()
    after = rec_node.get_clock().now().nanoseconds

    read = _read_rosbags(bag)
    [(stamp, msg)] = read["/mission/name"]
    assert msg.data == "fish school" and before <= stamp <= after  # no header: the node clock (wall here)
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in _metadata(bag)["topics_with_message_count"]}
    offered = topics["/mission/name"]["offered_qos_profiles"]
    assert [(p["reliability"], p["durability"]) for p in offered] == [("reliable", "transient_local")]
    assert topics["/mission/name"]["type_description_hash"] == type_description_hash("std_msgs/msg/String")


def test_full_queue_counts_drops_and_never_blocks(tmp_path):
    bag = tmp_path / "overflow"
    writer = BagWriter(bag, queue_size=8, flush_interval_s=None)
    gate, entered = threading.Event(), threading.Event()
    real_add = writer._mcap.add_message

    def slow_disk(*args, **kwargs):  # the writer thread stalls on its first message until released
        entered.set()
        gate.wait(10.0)
        return real_add(*args, **kwargs)

    writer._mcap.add_message = slow_disk
    data = serialize_message(_odometry(1))
    assert writer.write("/odom", "nav_msgs/Odometry", data, 5)
    assert entered.wait(5.0)
    accepted, worst = 1, 0.0
    for i in range(2000):
        start = time.perf_counter()
        accepted += writer.write("/odom", "nav_msgs/Odometry", data, 10 + i)
        worst = max(worst, time.perf_counter() - start)
    assert worst < 0.05, f"write blocked for {worst:.3f} s"
    dropped = 2001 - accepted
    assert 0 < accepted <= 9 and writer.dropped == {"/odom": dropped} and writer.dropped_total == dropped
    gate.set()
    writer.close()
    assert writer.counts == {"/odom": accepted}
    meta = _metadata(bag)
    assert meta["message_count"] == accepted and meta["custom_data"]["dropped_messages"] == str(dropped)
    assert len(_read_rosbags(bag)["/odom"]) == accepted


CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from fishuav_msgs_py.qos import STATE_QOS
    from fishuav_msgs_py.recording import BagWriter

    mode, bag = sys.argv[1], sys.argv[2]
    writer = BagWriter(bag)
    if mode == "sigterm":
        writer.close_on_signals()
    msg = Odometry()
    for i in range(10**9):
        msg.header.stamp.sec = i
        writer.write("/uav_0/odom", "nav_msgs/msg/Odometry", serialize_message(msg), i * 10**9, qos=STATE_QOS)
        if i == 49:
            print("ready", flush=True)
            if mode == "exit":
                sys.exit(0)  # never closed: atexit finalises
            if mode == "sigint":
                os.kill(os.getpid(), signal.SIGINT)  # KeyboardInterrupt unwinds, atexit finalises
        if i >= 49:
            time.sleep(0.001)
    """
)


CHILD_RCLPY = textwrap.dedent(
    """
    import sys
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from fishuav_msgs_py.qos import CLOCK_QOS
    from fishuav_msgs_py.recording import BagWriter, Recorder

    writer = BagWriter(sys.argv[2])
    rclpy.init()  # rclpy's own SIGINT/SIGTERM handlers: shut the context down, spin_once raises
    node = rclpy.create_node("cut_short_recorder")
    pub = node.create_publisher(Clock, "/clock", CLOCK_QOS)
    recorder = Recorder(node, writer, [("/clock", Clock, CLOCK_QOS)])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    i = 0
    while True:
        msg = Clock()
        msg.clock.sec = i
        pub.publish(msg)
        executor.spin_once(timeout_sec=0.01)
        i += 1
        if recorder.received["/clock"] == 50:
            print("ready", flush=True)
    """
)


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))


def _run_child(code: str, mode: str, bag: Path, signum: int | None = None, delay: float = 0.0) -> subprocess.Popen:
    """Run ``python -c code mode bag`` until it prints "ready", send it ``signum`` (if any, ``delay`` s later) and
    wait for it to end (killed after 20 s); returns the finished process, stderr unread."""
    proc = subprocess.Popen([sys.executable, "-c", code, mode, str(bag)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stdout.readline().strip() == "ready"
        if signum is not None:
            if delay:
                time.sleep(delay)
            proc.send_signal(signum)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc


@pytest.mark.parametrize("mode", ["exit", "sigint", "sigterm"])
def test_unclosed_or_interrupted_bag_is_finalised(tmp_path, mode):
    """Never closed (atexit), KeyboardInterrupt (atexit), SIGTERM (close_on_signals): a readable bag."""
    bag = tmp_path / f"cut_{mode}"
    proc = _run_child(CHILD, mode, bag, signal.SIGTERM if mode == "sigterm" else None, delay=0.2)
    stderr = proc.stderr.read()
    assert proc.returncode == {"exit": 0, "sigint": -signal.SIGINT, "sigterm": -signal.SIGTERM}[mode], stderr
    if mode == "sigint":
        assert "KeyboardInterrupt" in stderr

    meta = _metadata(bag)
    read = _read_rosbags(bag)["/uav_0/odom"]
    assert len(read) >= 50 and meta["message_count"] == len(read)
    assert [t for t, _ in read] == [i * 10**9 for i in range(len(read))]
    assert [m.header.stamp.sec for _, m in read] == list(range(len(read)))
    assert sum(1 for _ in read_ros2_messages(str(bag / f"{bag.name}_0.mcap"))) == len(read)


def test_rclpy_run_stopped_by_sigterm_leaves_a_readable_bag(tmp_path):
    """A recording node killed with SIGTERM: rclpy shuts down, the spin loop raises, atexit finalises."""
    bag = tmp_path / "stopped"
    proc = _run_child(CHILD_RCLPY, "rclpy", bag, signal.SIGTERM)
    assert proc.returncode == 1, proc.stderr.read()  # the loop died on the shut-down context
    read = _read_rosbags(bag)["/clock"]
    assert len(read) >= 50 and _metadata(bag)["message_count"] == len(read)
    assert all(t == m.clock.sec * 10**9 for t, m in read)


# ----------------------------------------------------------------------------------------------
# the bulk paths: BulkMcapWriter.add_messages, BagWriter.write_many, dump_bag_information (each with its oracle)


def _random_batches(seed: int, channels: int = 7, batches: int = 60):
    """(channel ids, log time, payloads) batches of random sizes, some empty payloads, times not monotonic."""
    import random

    rng = random.Random(seed)
    out = []
    for b in range(batches):
        n = rng.choice([0, 1, 2, 5, 17, 40])
        ids = [rng.randrange(1, channels + 1) for _ in range(n)]
        payloads = [bytes(rng.randrange(256) for _ in range(rng.choice([0, 3, 8, 100, 700]))) for _ in range(n)]
        out.append((ids, 1_000 * b + rng.randrange(-3000, 3000) + 10_000, payloads))
    return out


@pytest.mark.parametrize("chunk_size", [1, 1000, 4096, 1024 * 1024])
@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
@pytest.mark.parametrize("data_crcs", [False, True])
@pytest.mark.parametrize("bulk_call", ["add_messages", "add_packed"])
def test_bulk_mcap_writer_writes_the_bytes_of_add_message(tmp_path, chunk_size, compression, data_crcs, bulk_call):
    import io

    from mcap.writer import Writer as McapWriter

    from fishuav_msgs_py.recording import _COMPRESSION, BulkMcapWriter

    files = []
    for bulk in (False, True):
        stream = io.BytesIO()
        writer_class = BulkMcapWriter if bulk else McapWriter  # the oracle: mcap's own writer, message by message
        writer = writer_class(stream, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                              enable_data_crcs=data_crcs)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        for c in range(1, 8):
            assert writer.register_channel(f"/t{c}", "cdr", schema, {"k": str(c)}) == c
        sequence = 0
        for i, (ids, log_time, payloads) in enumerate(_random_batches(chunk_size)):
            sequences = list(range(sequence, sequence + len(ids)))
            sequence += len(ids)
            if i % 9 == 4:  # a single message in between, through add_message on both sides
                writer.add_message(3, log_time, b"single", log_time + 1, sequence=99)
            if bulk and bulk_call == "add_packed":
                lengths = np.array([len(p) for p in payloads], dtype=np.int64)
                writer.add_packed(np.array(ids, dtype=np.int64), log_time, b"".join(payloads), lengths,
                                  np.array(sequences, dtype=np.int64), log_time + 5)
            elif bulk:
                writer.add_messages(ids, log_time, payloads, sequences, log_time + 5)
            else:
                for c, d, s in zip(ids, payloads, sequences, strict=True):
                    writer.add_message(c, log_time, d, log_time + 5, sequence=s)
            if i == 30:
                writer.flush()
        writer.finish()
        files.append(stream.getvalue())
    assert files[0] == files[1]
    assert len(files[0]) > 10_000
    with pytest.raises(ValueError):
        BulkMcapWriter(io.BytesIO()).add_messages([1, 2], 0, [b""], [0, 1])
    with pytest.raises(ValueError, match="same length"):
        BulkMcapWriter(io.BytesIO()).add_packed(np.array([1, 2]), 0, b"ab", np.array([1, 1]), np.array([0]))
    with pytest.raises(ValueError, match="lengths add up"):
        BulkMcapWriter(io.BytesIO()).add_packed(np.array([1, 2]), 0, b"abc", np.array([1, 1]), np.array([0, 1]))


@pytest.mark.parametrize("use_chunking", [True, False])
def test_add_packed_of_fleets_gives_the_bytes_of_add_message(use_chunking):
    """A fleet's batches (lengths in runs, random lengths, empty messages, channels twice in a batch, channels
    first seen in the middle of the run), chunks ending inside batches: the file of mcap's own writer."""
    import io

    from mcap.writer import Writer as McapWriter

    from fishuav_msgs_py.recording import BulkMcapWriter

    rng = np.random.default_rng(7)
    batches = []
    for step in range(40):
        n = int(rng.choice([0, 1, 3, 64, 257]))
        kind = step % 4
        if kind == 0:  # runs of equal lengths, as the bulk encoders make them
            lengths = np.sort(rng.choice([0, 76, 724, 732], n))
        elif kind == 1:  # every length different: the scatter path
            lengths = rng.integers(0, 90, n)
        elif kind == 2:
            lengths = np.zeros(n, dtype=np.int64)
        else:
            lengths = rng.integers(0, 3, n) * 40
        channels = rng.integers(1, 12 + step, n)  # new channels appear as the run goes on
        if kind == 3 and n > 1:
            channels[-1] = channels[0]  # a channel twice in the batch
        batches.append((channels, 10_000 + 1000 * step - int(rng.integers(0, 3000)), lengths.astype(np.int64)))
    for chunk_size in (1, 500, 20_000, 1 << 20):
        files = []
        for packed in (False, True):
            stream = io.BytesIO()
            writer = (BulkMcapWriter if packed else McapWriter)(stream, chunk_size=chunk_size,
                                                                use_chunking=use_chunking)
            writer.start(profile="ros2", library="test")
            schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
            registered = 0
            sequence = 0
            for step, (channels, log_time, lengths) in enumerate(batches):
                while registered < int(channels.max(initial=0)):
                    registered += 1
                    writer.register_channel(f"/t{registered}", "cdr", schema, {})
                blob = np.random.default_rng(step).integers(0, 256, int(lengths.sum()), dtype=np.uint8).tobytes()
                sequences = np.arange(sequence, sequence + len(channels))
                sequence += len(channels)
                if packed:
                    writer.add_packed(channels, log_time, blob, lengths, sequences, log_time + 7)
                else:
                    at = 0
                    for c, length, s in zip(channels.tolist(), lengths.tolist(), sequences.tolist(), strict=True):
                        writer.add_message(c, log_time, blob[at:at + length], log_time + 7, sequence=s)
                        at += length
                if step == 17:
                    writer.flush()
            writer.finish()
            files.append(stream.getvalue())
        assert files[0] == files[1], chunk_size


def test_message_records_and_indexes_match_their_oracles():
    import io

    from fishuav_msgs_py.recording import (
        _MESSAGE_HEADER,
        _message_indexes,
        _message_indexes_general,
        _message_records,
        _message_records_oracle,
        _write_records,
    )

    rng = np.random.default_rng(3)
    cases = [np.zeros(0, dtype=np.int64), np.array([0]), np.array([5]), np.zeros(9, dtype=np.int64),
             np.full(33, 724), np.repeat([724, 732, 76], [9, 90, 1]), rng.integers(0, 50, 301),
             rng.integers(0, 2, 64) * 13, np.repeat(np.arange(40), 3)]
    for lengths in cases:
        lengths = lengths.astype(np.int64)
        headers = rng.integers(0, 256, (len(lengths), _MESSAGE_HEADER.itemsize), dtype=np.uint8)
        body = rng.integers(0, 256, int(lengths.sum()), dtype=np.uint8)
        expected = _message_records_oracle(headers, body, lengths)
        assert _message_records(headers, body, lengths).tobytes() == expected
        for stale in (0, 3, len(expected) + 100):  # a kept buffer: old bytes past its position
            buffer = io.BytesIO(b"\xee" * stale)
            buffer.seek(min(stale, 3))
            _write_records(buffer, headers, body, lengths)
            assert buffer.tell() == min(stale, 3) + len(expected)
            assert buffer.getvalue()[min(stale, 3):buffer.tell()] == expected
    with pytest.raises(ValueError, match="out has"):
        _message_records(headers, body, lengths, out=np.empty(3, dtype=np.uint8))

    def parts_of(channel_lists):
        at, parts = 0, []
        for k, channels in enumerate(channel_lists):
            channels = np.asarray(channels, dtype=np.int64)
            offsets = at + np.cumsum(rng.integers(31, 900, len(channels)))
            at = int(offsets[-1]) if len(channels) else at
            parts.append((channels, 1000 * k + int(rng.integers(0, 99)), offsets))
        return parts

    fleets = [[[1]], [[3, 1, 2]], [rng.permutation(np.arange(1, 2001))[:1500], [2500, 2501]], [[], [4, 5]],
              [[1, 2, 3], [1, 2, 3]], [[7, 7]], [rng.integers(1, 30, 200)], [[5, 6], [], [6, 1]]]
    for channel_lists in fleets:
        parts = parts_of(channel_lists)
        fast, general = _message_indexes(parts), _message_indexes_general(parts)
        assert fast[0] == general[0]
        assert np.array_equal(fast[1], general[1]) and np.array_equal(fast[2], general[2])


def _bag_messages(bag: Path) -> list[tuple]:
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        channels = {c.topic: (c.message_encoding, dict(c.metadata), reader.get_summary().schemas[c.schema_id].name)
                    for c in reader.get_summary().channels.values()}
        messages = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
    return [channels, messages]


def test_write_many_gives_the_bag_of_write_one_by_one(tmp_path):
    topics = [f"/uav_{k}/odom" for k in range(40)]
    bags = {}
    for mode in ("one", "many", "many_held", "packed"):
        path = tmp_path / mode / "bag"
        writer = BagWriter(path, chunk_size=8192, hold_items=5 if mode == "many_held" else 1)
        for step in range(12):
            t_ns = T0_NS + step * DT_NS
            ids = topics[: 40 - 2 * step]  # a shrinking fleet
            data = [serialize_message(_odometry(step + k)) for k in range(len(ids))]
            writer.write("/clock", "rosgraph_msgs/Clock", serialize_message(_clock(step)), t_ns, qos.CLOCK_QOS)
            if mode == "one":
                for topic, message in zip(ids, data, strict=True):
                    writer.write(topic, "nav_msgs/Odometry", message, t_ns, qos.ODOM_QOS)
            elif mode == "packed":
                lengths = np.array([len(d) for d in data], dtype=np.int64)
                assert writer.write_packed(ids, "nav_msgs/Odometry", b"".join(data), lengths, t_ns, qos.ODOM_QOS)
            else:
                assert writer.write_many(ids, "nav_msgs/Odometry", data, t_ns, qos.ODOM_QOS)
        assert writer.write_many([], "nav_msgs/msg/Odometry", [], T0_NS)
        with pytest.raises(ValueError):
            writer.write_many(topics[:2], "nav_msgs/msg/Odometry", [b""], T0_NS)
        with pytest.raises(ValueError, match="lengths add up"):
            writer.write_packed(topics[:2], "nav_msgs/msg/Odometry", b"abc", np.array([1, 1]), T0_NS)
        with pytest.raises(ValueError, match="2 topics for 1"):
            writer.write_packed(topics[:2], "nav_msgs/msg/Odometry", b"a", np.array([1]), T0_NS)
        writer.close()
        assert writer.message_count == sum(writer.counts.values()) == 12 + sum(40 - 2 * s for s in range(12))
        assert not writer.write_many(topics[:1], "nav_msgs/msg/Odometry", [b"x"], T0_NS)  # closed
        bags[mode] = path
    for mode in ("many", "many_held", "packed"):
        assert _bag_messages(bags["one"]) == _bag_messages(bags[mode])
        assert (bags["one"] / "metadata.yaml").read_text() == (bags[mode] / "metadata.yaml").read_text()
        _read_rosbags(bags[mode])  # readable
    with pytest.raises(ValueError):
        BagWriter(tmp_path / "bad", hold_items=0)


def _fleet_steps(seed: int, steps: int = 30):
    """(time, topics, messages) of a fleet's odometry step by step: the fleet shrinks, grows back with new
    topics in the middle of the run, a step names one topic twice, messages of random sizes (some empty)."""
    rng = np.random.default_rng(seed)
    out = []
    for step in range(steps):
        size = [0, 1, 7, 40, 40, 33, 60][step % 7]
        ids = list(range(step // 5, step // 5 + size))  # a window sliding over the ids: topics come and go
        topics = [f"/uav_{k}/odom" for k in ids]
        if step == 11 and topics:
            topics.append(topics[0])
        lengths = rng.choice([0, 3, 724, 732, int(rng.integers(1, 100))], len(topics))
        if step % 3 == 0:
            lengths = np.sort(lengths)
        out.append((T0_NS + step * DT_NS, topics, [rng.integers(0, 256, n, dtype=np.uint8).tobytes()
                                                     for n in lengths]))
    return out


@pytest.mark.parametrize("hold_items", [1, 3])
@pytest.mark.parametrize("chunk_size", [1, 700, 9000, 1 << 20])
def test_write_packed_gives_the_bag_of_its_oracle(tmp_path, hold_items, chunk_size):
    bags, writers = {}, {}
    for mode in ("one", "oracle", "packed"):
        path = tmp_path / mode / "bag"
        writer = BagWriter(path, chunk_size=chunk_size, hold_items=hold_items, flush_interval_s=None)
        for t_ns, topics, data in _fleet_steps(5):
            writer.write("/clock", "rosgraph_msgs/Clock", serialize_message(_clock(t_ns // DT_NS)), t_ns,
                         qos.CLOCK_QOS)
            lengths = np.array([len(d) for d in data], dtype=np.int64)
            if mode == "one":
                for topic, message in zip(topics, data, strict=True):
                    writer.write(topic, "nav_msgs/Odometry", message, t_ns, qos.ODOM_QOS, publish_time_ns=t_ns + 1)
            else:
                write = writer.write_packed if mode == "packed" else writer._write_packed_oracle
                blob = bytearray(b"".join(data))  # not bytes: the writer keeps its own copy
                assert write(topics, "nav_msgs/Odometry", blob, lengths, t_ns, qos.ODOM_QOS, publish_time_ns=t_ns + 1)
                blob[:] = bytes(len(blob))
                lengths[:] = 0  # the caller's arrays are the caller's again
        writer.close()
        bags[mode], writers[mode] = path, writer
    total = sum(len(topics) + 1 for _, topics, _ in _fleet_steps(5))
    for mode in ("oracle", "packed"):
        assert writers[mode].message_count == sum(writers[mode].counts.values()) == total
        assert writers[mode].counts == writers["one"].counts
        assert _bag_messages(bags[mode]) == _bag_messages(bags["one"])  # sequences included
        assert (bags[mode] / "metadata.yaml").read_text() == (bags["one"] / "metadata.yaml").read_text()
    assert (bags["packed"] / "bag_0.mcap").read_bytes() == (bags["oracle"] / "bag_0.mcap").read_bytes()


def test_write_packed_drops_are_counted(tmp_path):
    topics = [f"/uav_{k}/odom" for k in range(5)]
    blob, lengths = b"abcde", np.ones(5, dtype=np.int64)
    failing = BagWriter(tmp_path / "failing", flush_interval_s=None)

    def broken_disk(*args, **kwargs):
        raise OSError("disk full")

    failing._mcap.add_packed = broken_disk
    assert failing.write_packed(topics, "std_msgs/String", blob, lengths, T0_NS)  # queued; the thread fails on it
    failing.close()
    assert isinstance(failing.error, OSError)
    assert failing.dropped == dict.fromkeys(topics, 1) and failing.message_count == 0
    failed = BagWriter(tmp_path / "failed", flush_interval_s=None)
    failed._fail(RuntimeError("earlier failure"))
    assert not failed.write_packed(topics[:2], "std_msgs/String", b"ab", np.ones(2), T0_NS)  # dropped at once
    assert failed.dropped == dict.fromkeys(topics[:2], 1)
    failed.close()
    closed = BagWriter(tmp_path / "closed")
    assert closed.write_packed([], "std_msgs/String", b"", np.zeros(0), T0_NS)  # nothing to write: done
    closed.close()
    assert not closed.write_packed(topics, "std_msgs/String", blob, lengths, T0_NS)  # closed: not counted
    assert closed.dropped == {} and closed.message_count == 0


def test_bag_information_yaml_is_pyyamls_of_the_whole_document(tmp_path):
    from fishuav_msgs_py.recording import _dump_yaml, _qos_list, dump_bag_information

    writer = BagWriter(tmp_path / "bag", custom_data={"run": "x"})
    for k in range(30):
        writer.write(f"/uav_{k}/odom", "nav_msgs/Odometry", serialize_message(_odometry(k)), T0_NS + k, qos.ODOM_QOS)
    writer.write("/clock", "rosgraph_msgs/Clock", serialize_message(_clock(0)), T0_NS, qos.CLOCK_QOS)
    writer.add_topic("/no_messages", "std_msgs/String", [qos.STATE_QOS, qos.COMMAND_QOS])
    writer.add_topic("/no_qos", "std_msgs/String", None)
    writer.close()
    info = writer._bag_information()
    info["topics_with_message_count"].append(  # a name PyYAML quotes, and a hash-less odd entry
        {"topic_metadata": {"name": "/a: b", "type": "std_msgs/msg/String", "serialization_format": "cdr",
                            "offered_qos_profiles": _qos_list(qos.STATE_QOS), "type_description_hash": ""},
         "message_count": 3})
    for key in (None, "rosbag2_bagfile_information"):
        document = info if key is None else {key: info}
        assert dump_bag_information(info, key) == _dump_yaml(document)
    empty = dict(info, topics_with_message_count=[])
    assert dump_bag_information(empty) == _dump_yaml(empty)
    text = (tmp_path / "bag" / "metadata.yaml").read_text()
    assert yaml.safe_load(text)["rosbag2_bagfile_information"]["message_count"] == 31
