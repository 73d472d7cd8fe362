"""The UAV node over DDS, in process: cmd_vel in, odom out, bad commands rejected or clipped."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import UInt64

from fishuav_dynamics import ConfigError, QuadrotorParams
from fishuav_dynamics.core.paramspec import describe
from fishuav_dynamics.nodes.uav_node import UavNode, format_position, parameter_overrides_from_yaml
from fishuav_msgs_py import codecs, names, qos

DEFAULTS_YAML = Path(__file__).resolve().parents[1] / "config" / "defaults.yaml"
AGENT = 4


class Harness:
    """A UAV node and a test node on one EventsExecutor in a private context."""

    def __init__(self, context, **uav_kwargs):
        self.uav = UavNode(AGENT, context=context, **uav_kwargs)
        self.probe = Node("probe", context=context)
        self.odometry: list[Odometry] = []
        self.rejected_counts: list[int] = []
        self.cmd_pub = self.probe.create_publisher(TwistStamped, names.cmd_vel_topic(AGENT), qos.COMMAND_QOS)
        self.probe.create_subscription(Odometry, names.odom_topic(AGENT), self.odometry.append, qos.STATE_QOS)
        self.probe.create_subscription(UInt64, names.rejected_commands_topic(AGENT),
                                       lambda m: self.rejected_counts.append(m.data), qos.COUNTER_QOS)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.uav)
        self.executor.add_node(self.probe)
        self.spin_until(lambda: self.cmd_pub.get_subscription_count() > 0 and self.rejected_counts)

    def spin_until(self, done, timeout=5.0):
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, "timed out waiting on the graph"
            self.executor.spin_once(timeout_sec=0.02)

    def send(self, v, frame_id=names.WORLD_FRAME):
        """Publish one command and spin until the UAV has handled it."""
        before = (self.uav.rejected_commands, self.uav.clipped_commands, self.uav.command_world.copy())
        self.cmd_pub.publish(codecs.twist_stamped(np.asarray(v, dtype=float), self.uav.sim_time, frame_id))
        self.spin_until(lambda: (self.uav.rejected_commands, self.uav.clipped_commands) != before[:2]
                        or not np.array_equal(self.uav.command_world, before[2]))

    def fly(self, ticks):
        """Tick the UAV like a lockstep clock would; return the odometry received for these ticks."""
        start = len(self.odometry)
        for i in range(ticks):  # wait for each sample, as a barrier does (odom QoS keeps the last 10)
            self.uav.tick()
            self.spin_until(lambda i=i: len(self.odometry) >= start + i + 1)
        return [codecs.state_from_odometry(m) for m in self.odometry[start:]]

    def close(self):
        self.executor.shutdown()
        self.probe.destroy_node()
        self.uav.destroy_node()


@pytest.fixture
def harness(ros_context):
    h = Harness(ros_context)
    try:
        yield h
    finally:
        h.close()


def test_cmd_vel_over_dds_converges_to_within_5_cm_per_s(harness):
    harness.send([1.0, 0.0, 0.5])
    states = harness.fly(40)  # 8 s of simulated time
    assert [round(s.stamp, 9) for s in states[:3]] == [0.2, 0.4, 0.6]
    assert all(s.child_frame_id == "uav_4/base_link" and s.frame_id == "world" for s in states)
    errors = [np.linalg.norm(s.velocity - [1.0, 0.0, 0.5]) for s in states]
    first = next(i for i, e in enumerate(errors) if e < 0.05)
    assert first * 0.2 < 6.0, f"took {first * 0.2} s to reach 5 cm/s"
    assert max(errors[-10:]) < 0.05
    assert errors[0] > 0.3  # it did start from hover
    np.testing.assert_allclose(states[-1].position[2], 0.5 * 8.0, atol=0.5)


def test_tick_returns_and_publishes_the_same_odometry(harness):
    msg = harness.uav.tick(1.0)
    harness.spin_until(lambda: harness.odometry)
    assert harness.odometry[-1] == msg
    assert codecs.seconds_from_stamp(msg.header.stamp) == 1.0
    with pytest.raises(ValueError):
        harness.uav.tick(0.8)  # simulated time never goes backwards


def test_nan_command_is_rejected_counted_and_last_good_command_kept(harness):
    harness.send([1.0, 0.0, 0.5])
    harness.fly(30)
    harness.send([float("nan"), 0.0, 0.0])
    harness.send([0.0, float("inf"), 0.0])
    assert harness.uav.rejected_commands == 2
    np.testing.assert_array_equal(harness.uav.command_world, [1.0, 0.0, 0.5])
    states = harness.fly(10)
    assert all(np.linalg.norm(s.velocity - [1.0, 0.0, 0.5]) < 0.05 for s in states)
    harness.spin_until(lambda: harness.rejected_counts[-1] == 2)
    assert harness.rejected_counts == [0, 1, 2]


@pytest.mark.parametrize("frame", ["map", "", "uav_4/base_link"])
def test_command_in_a_wrong_frame_is_rejected(harness, frame):
    harness.send([0.3, 0.3, 0.0])
    harness.send([-1.0, 0.0, 0.0], frame_id=frame)
    assert harness.uav.rejected_commands == 1
    np.testing.assert_array_equal(harness.uav.command_world, [0.3, 0.3, 0.0])


def test_over_speed_command_is_clipped_to_v_max_not_rejected(harness):
    harness.send([6.0, 0.0, 8.0])  # 10 m/s
    assert harness.uav.clipped_commands == 1 and harness.uav.rejected_commands == 0
    np.testing.assert_allclose(harness.uav.command_world, [1.2, 0.0, 1.6], atol=1e-12)
    states = harness.fly(40)
    speed = np.linalg.norm(states[-1].velocity)
    assert abs(speed - 2.0) < 0.05


def test_free_run_publishes_on_its_own_timer(ros_context):
    h = Harness(ros_context, free_run=True, hold_interval=0.05)
    try:
        h.send([0.0, 1.0, 0.0])
        h.spin_until(lambda: len(h.odometry) >= 6, timeout=3.0)
        stamps = [codecs.seconds_from_stamp(m.header.stamp) for m in h.odometry]
        np.testing.assert_allclose(np.diff(stamps), 0.05, atol=1e-9)
    finally:
        h.close()


def test_every_vehicle_parameter_is_declared_with_type_range_and_unit(ros_context):
    node = UavNode(0, context=ros_context)
    try:
        for field, meta in describe(QuadrotorParams).items():
            descriptor = node.describe_parameter(f"vehicle.{field}")
            assert meta["doc"] in descriptor.description
            if meta["unit"]:
                assert f"[{meta['unit']}]" in descriptor.description
            assert descriptor.read_only
            if descriptor.type == ParameterType.PARAMETER_DOUBLE:
                bounds = descriptor.floating_point_range[0]
                assert bounds.from_value == (meta["low"] if meta["low"] is not None else -math.inf)
        assert node.describe_parameter("vehicle.velocity_gain").type == ParameterType.PARAMETER_DOUBLE_ARRAY
        assert node.describe_parameter("agent_id").integer_range[0].from_value == 0
        assert node.get_parameter("hold_interval").value == 0.2
        assert node.get_parameter("v_max").value == 2.0
        assert node.get_parameter("free_run").value is False
    finally:
        node.destroy_node()


def test_parameters_load_from_defaults_yaml_via_params_file(ros_context):
    node = UavNode(2, context=ros_context, cli_args=[
        "--ros-args", "--params-file", str(DEFAULTS_YAML), "-p", "vehicle.mass:=0.6",
        "-p", "initial_position:=[1.0, 2.0, 30.0]"])
    try:
        assert node.params == QuadrotorParams(mass=0.6)
        np.testing.assert_allclose(node.vehicle.world()["position"][0], [1.0, 2.0, 30.0])
    finally:
        node.destroy_node()


def test_parameter_overrides_from_yaml_match_the_yaml_loader(ros_context):
    overrides = parameter_overrides_from_yaml(DEFAULTS_YAML)
    assert {p.name for p in overrides} >= {"vehicle.mass", "vehicle.velocity_gain", "vehicle.mode"}
    # of the swarm block the node declares only the fleet size (its status check), nothing else
    assert {p.name for p in overrides if p.name.startswith("swarm.")} == {"swarm.n"}
    node = UavNode(1, context=ros_context, parameter_overrides=overrides + [
        Parameter("initial_position", value=[0.0, 0.0, 10.0]), Parameter("agent_id", value=1)])
    try:
        assert node.params == QuadrotorParams.from_yaml(DEFAULTS_YAML)
        assert node.vehicle.world()["position"][0, 2] == pytest.approx(10.0)
    finally:
        node.destroy_node()


@pytest.mark.parametrize(("name", "value"), [
    ("vehicle.mass", -0.5),  # out of the descriptor range
    ("vehicle.mass", 0.0),  # open bound: the dataclass rejects it
    ("vehicle.mode", "hexacopter"),
    ("vehicle.velocity_gain", [5.0, 5.0]),
    ("hold_interval", 0.2005),  # not a whole number of 1 ms steps
    ("hold_interval", 0.0),
    ("v_max", 0.0),
    ("initial_position", [0.0, float("nan"), 0.0]),
])
def test_bad_parameters_fail_at_start_up_naming_the_field(ros_context, name, value):
    with pytest.raises(ConfigError) as err:
        UavNode(0, context=ros_context, parameter_overrides=[Parameter(name, value=value)])
    assert name.split(".")[-1] in str(err.value)


class _RecordingLogger:
    def __init__(self):
        self.calls = []

    def warning(self, message, **kwargs):
        self.calls.append(("warning", message, kwargs))

    def info(self, message, **kwargs):
        self.calls.append(("info", message, kwargs))


def test_a_burst_of_bad_commands_warns_once_and_reports_its_end(harness):
    assert harness.uav.get_fully_qualified_name() == "/uav_4/uav"
    logger = _RecordingLogger()
    harness.uav._logger = logger  # Node.get_logger() returns this attribute
    for _ in range(5):
        harness.send([float("nan"), 0.0, 0.0])
    harness.send([0.5, 0.0, 0.0])
    plain = [c for c in logger.calls if c[0] == "warning" and "throttle_duration_sec" not in c[2]]
    throttled = [c for c in logger.calls if "throttle_duration_sec" in c[2]]
    assert len(plain) == 1 and "non_finite" in plain[0][1]
    assert all(c[2].get("skip_first") for c in throttled)  # reminders only while the burst lasts
    assert [c[1] for c in logger.calls if c[0] == "info"] == ["cmd_vel burst over: 5 commands non_finite"]
    assert harness.uav.rejected_commands == 5


def test_the_hover_log_line_rounds_the_position():
    assert format_position(np.array([5.8234, 0.1561, 0.0789])) == "(5.82, 0.16, 0.08)"
    assert format_position([-1.0, 0.004, 12.345]) == "(-1.00, 0.00, 12.35)"
