"""The message contract: topic names, frame ids, QoS, and the Odometry / TwistStamped codecs."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from record_oracle import BAD_EXCHANGE_VALUES, GOOD_EXCHANGE, decode_outcome, forged_layouts
from std_msgs.msg import Float64MultiArray

from fishuav_dynamics import QuadrotorParams, VehicleBatch
from fishuav_dynamics.core import frames
from fishuav_msgs_py import codecs, names, qos, records


def test_names_follow_the_uav_namespace_convention():
    assert names.uav_namespace(7) == "uav_7"
    assert names.odom_topic(7) == "/uav_7/odom"
    assert names.cmd_vel_topic(0) == "/uav_0/cmd_vel"
    assert names.diffusion_topic(12) == "/uav_12/diffusion"
    assert names.rejected_commands_topic(3) == "/uav_3/rejected_commands"
    assert names.base_link(26) == "uav_26/base_link"
    assert names.ATTACKER_ODOM == "/attacker/odom"
    assert names.CLOCK == "/clock"
    assert names.WORLD_FRAME == "world"
    assert names.agent_from_namespace("/uav_26") == 26
    assert names.agent_from_namespace("attacker") is None


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_names_reject_non_integer_agent_ids(bad):
    with pytest.raises(ValueError):
        names.odom_topic(bad)


def test_qos_state_is_reliable_volatile_depth_10():
    assert qos.STATE_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.STATE_QOS.durability == DurabilityPolicy.VOLATILE
    assert qos.STATE_QOS.depth == 10
    assert qos.COUNTER_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.CLOCK_QOS.depth == 1


def _random_states(rng, n):
    position = rng.uniform(-100, 100, (n, 3))
    velocity = rng.uniform(-3, 3, (n, 3))
    euler = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-1.4, 1.4, n), rng.uniform(-math.pi, math.pi, n)])
    rates = rng.uniform(-5, 5, (n, 3))
    stamps = rng.uniform(0, 1000, n)
    return position, velocity, euler, rates, stamps


def test_odometry_round_trip_recovers_world_state_for_200_random_states():
    rng = np.random.default_rng(5)
    for p, v, e, w, t in zip(*_random_states(rng, 200), strict=True):
        msg = codecs.odometry_from_state(p, v, e, w, t, names.base_link(4))
        assert msg.header.frame_id == "world" and msg.child_frame_id == "uav_4/base_link"
        q = msg.pose.pose.orientation
        assert math.isclose(math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2), 1.0, abs_tol=1e-12)
        state = codecs.state_from_odometry(msg)
        np.testing.assert_allclose(state.position, p, atol=1e-12)
        np.testing.assert_allclose(state.velocity, v, atol=1e-12)
        np.testing.assert_allclose(state.euler, e, atol=1e-9)
        np.testing.assert_allclose(state.body_rates, w, atol=0)
        assert abs(state.stamp - t) < 1e-9


@pytest.mark.parametrize(("euler", "v_world", "v_body"), [
    ((0.0, 0.0, math.pi / 2), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),  # facing north, flying north: forward
    ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0)),  # facing east, flying north: to the left
    ((0.0, 0.0, math.pi), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),  # facing west, flying north: to the right
    ((0.0, math.pi / 2, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0)),  # nose straight down (FLU pitch +), sinking
    ((math.pi / 2, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),  # rolled right 90 deg, climbing: left
])
def test_odometry_twist_is_in_the_child_body_frame(euler, v_world, v_body):
    msg = codecs.odometry_from_state(np.zeros(3), v_world, euler, (0.1, 0.2, 0.3), 0.0, names.base_link(0))
    lin = msg.twist.twist.linear
    np.testing.assert_allclose([lin.x, lin.y, lin.z], v_body, atol=1e-12)
    ang = msg.twist.twist.angular
    assert (ang.x, ang.y, ang.z) == (0.1, 0.2, 0.3)


def test_odometry_of_a_flown_vehicle_matches_its_world_state():
    vehicle = VehicleBatch.hover(QuadrotorParams(), np.array([[1.0, 2.0, 3.0]]))
    vehicle.hold(np.array([[1.0, -0.5, 0.3]]), 1.0)  # mid-manoeuvre: tilted, turning
    world = vehicle.world()
    msg = codecs.odometry_from_state(world["position"][0], world["velocity"][0], world["euler"][0],
                                     world["body_rates"][0], 1.0, names.base_link(0))
    state = codecs.state_from_odometry(msg)
    np.testing.assert_allclose(state.velocity, world["velocity"][0], atol=1e-12)
    speed_body = math.hypot(msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z)
    assert math.isclose(speed_body, np.linalg.norm(world["velocity"][0]), rel_tol=1e-12)


def test_quaternions_are_unit_and_invert_to_the_same_euler():
    rng = np.random.default_rng(11)
    euler = np.column_stack([rng.uniform(-3, 3, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-3, 3, 500)])
    quats = frames.quaternion_from_euler(euler)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(codecs.euler_from_quaternion(quats), euler, atol=1e-9)
    # a non-normalised quaternion is normalised, a zero one rejected
    np.testing.assert_allclose(codecs.euler_from_quaternion(3.0 * quats[0]), euler[0], atol=1e-9)
    with pytest.raises(codecs.CodecError):
        codecs.euler_from_quaternion(np.zeros(4))


def test_state_from_odometry_rejects_wrong_frame_and_non_finite_fields():
    msg = codecs.odometry_from_state(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, "uav_0/base_link")
    msg.header.frame_id = "map"
    with pytest.raises(codecs.CodecError):
        codecs.state_from_odometry(msg)
    msg.header.frame_id = "world"
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(codecs.CodecError):
        codecs.state_from_odometry(msg)
    with pytest.raises(codecs.CodecError):
        codecs.state_from_odometry(Odometry())  # empty frame id, zero quaternion


def test_stamps_keep_nanoseconds():
    stamp = codecs.stamp_from_seconds(1.25)
    assert (stamp.sec, stamp.nanosec) == (1, 250_000_000)
    stamp = codecs.stamp_from_seconds(299.8)
    assert (stamp.sec, stamp.nanosec) == (299, 800_000_000)
    assert codecs.seconds_from_stamp(stamp) == pytest.approx(299.8, abs=1e-9)
    with pytest.raises(ValueError):
        codecs.stamp_from_seconds(-0.1)


def test_twist_stamped_is_in_world_with_zero_angular():
    msg = codecs.twist_stamped(np.array([1.0, 0.0, 0.5]), 0.4)
    assert msg.header.frame_id == "world"
    assert (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z) == (1.0, 0.0, 0.5)
    assert (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) == (0.0, 0.0, 0.0)
    assert codecs.seconds_from_stamp(msg.header.stamp) == pytest.approx(0.4)


def test_decode_cmd_vel_accepts_a_command_inside_the_envelope():
    v, reason = codecs.decode_cmd_vel(codecs.twist_stamped([1.0, 0.0, 0.5], 0.0), max_speed=2.0)
    assert reason == "ok"
    np.testing.assert_array_equal(v, [1.0, 0.0, 0.5])


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_decode_cmd_vel_rejects_non_finite_components(bad, axis):
    v = [0.5, 0.5, 0.5]
    v[axis] = bad
    assert codecs.decode_cmd_vel(codecs.twist_stamped(v, 0.0), 2.0) == (None, "non_finite")


@pytest.mark.parametrize("frame", ["", "map", "odom", "uav_0/base_link", "World", "/world"])
def test_decode_cmd_vel_rejects_frames_other_than_world(frame):
    msg = codecs.twist_stamped([0.5, 0.0, 0.0], 0.0, frame_id=frame)
    assert codecs.decode_cmd_vel(msg, 2.0) == (None, "wrong_frame")


def test_decode_cmd_vel_clips_over_speed_keeping_direction():
    v, reason = codecs.decode_cmd_vel(codecs.twist_stamped([3.0, 4.0, 0.0], 0.0), max_speed=2.0)
    assert reason == "clipped"
    np.testing.assert_allclose(v, [1.2, 1.6, 0.0], atol=1e-15)
    # at the envelope (to rounding) is not over-speed: a swarm that clips to v_max itself is left alone
    edge = np.array([1.0, 1.0, 1.0]) * 2.0 / math.sqrt(3.0)
    v, reason = codecs.decode_cmd_vel(codecs.twist_stamped(edge, 0.0), max_speed=2.0)
    assert reason == "ok" and np.array_equal(v, edge)


def test_clip_speed_leaves_slow_vectors_alone():
    v, clipped = codecs.clip_speed(np.array([0.1, -0.2, 0.3]), 2.0)
    assert not clipped
    np.testing.assert_array_equal(v, [0.1, -0.2, 0.3])


def _odometry_fields(msg) -> list[float]:
    pose, twist = msg.pose.pose, msg.twist.twist
    return [pose.position.x, pose.position.y, pose.position.z, pose.orientation.x, pose.orientation.y,
            pose.orientation.z, pose.orientation.w, twist.linear.x, twist.linear.y, twist.linear.z,
            twist.angular.x, twist.angular.y, twist.angular.z]


def test_odometry_fast_paths_are_bit_identical_to_the_numpy_oracles():
    """The float fast paths of odometry_from_state / state_from_odometry against the array-helper oracles."""
    rng = np.random.default_rng(11)
    for trial in range(3000):
        scale = (1e-6, 1e-3, 1.0)[trial % 3]
        p, v, w = rng.normal(size=3) * 50, rng.normal(size=3) * 3, rng.normal(size=3)
        e = rng.uniform(-np.pi, np.pi, 3) * scale
        if trial % 7 == 0:
            e[1] = np.pi / 2 * (1 - 1e-12)  # near gimbal lock
        fast = codecs.odometry_from_state(p, v, e, w, 0.2 * trial, "uav_0/base_link")
        oracle = codecs.odometry_from_state_numpy(p, v, e, w, 0.2 * trial, "uav_0/base_link")
        assert _odometry_fields(fast) == _odometry_fields(oracle)
        assert fast.header == oracle.header and fast.child_frame_id == oracle.child_frame_id
        q = rng.normal(size=4) * (1.0 if trial % 2 else 3.0)
        fast.pose.pose.orientation.x, fast.pose.pose.orientation.y = float(q[0]), float(q[1])
        fast.pose.pose.orientation.z, fast.pose.pose.orientation.w = float(q[2]), float(q[3])
        for msg in (fast, oracle):
            a, b = codecs.state_from_odometry(msg), codecs.state_from_odometry_numpy(msg)
            for field in ("position", "velocity", "euler", "body_rates"):
                assert np.array_equal(getattr(a, field), getattr(b, field)), (trial, field)
            assert (a.stamp, a.frame_id, a.child_frame_id) == (b.stamp, b.frame_id, b.child_frame_id)


def test_odometry_fast_decoder_rejects_what_the_oracle_rejects():
    base = codecs.odometry_from_state(np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3), 0.0, "uav_0/base_link")
    for path, value in (("pose.pose.position.x", np.nan), ("pose.pose.position.y", 2e6),
                        ("twist.twist.linear.z", np.inf), ("twist.twist.angular.x", -2e3),
                        ("pose.pose.orientation.w", 0.0)):
        msg = copy.deepcopy(base)
        if path.endswith("orientation.w"):
            msg.pose.pose.orientation.x = msg.pose.pose.orientation.y = msg.pose.pose.orientation.z = 0.0
        *parents, leaf = path.split(".")
        obj = msg
        for name in parents:
            obj = getattr(obj, name)
        setattr(obj, leaf, float(value))
        for decode in (codecs.state_from_odometry, codecs.state_from_odometry_numpy):
            with pytest.raises(codecs.CodecError):
                decode(msg)


def test_record_decode_with_cached_layouts_agrees_with_the_checked_oracle():
    """Valid, hostile and repeated layouts: the cached decoder gives what decode_checked gives (twice, warm)."""
    rng = np.random.default_rng(3)
    good = GOOD_EXCHANGE
    messages = [records.encode(records.EXCHANGE, good)]
    for label, value in BAD_EXCHANGE_VALUES:
        messages.append(records.encode(records.EXCHANGE, dict(good, **{label: value})))
    messages += forged_layouts(records.EXCHANGE, good)
    as_list = Float64MultiArray(layout=records.encode(records.EXCHANGE, good).layout, data=list(range(17)))
    messages += [as_list, Float64MultiArray(data=list(rng.normal(size=17)))]
    for m in range(4):
        messages.append(records.encode(records.SENSING, {
            "step": 1, "agent": 0, "food_direction": [1, 0, 0], "food_distance": [2], "degree": 1,
            "neighbors": list(range(1, m + 1)), "sensed_ids": list(range(m)),
            "sensed_positions": rng.normal(size=3 * m), "sensed_velocities": rng.normal(size=3 * m)}))
    for _ in range(2):
        for msg in messages:
            schema = records.SENSING if msg.layout.dim and msg.layout.dim[1].label == "agent" else records.EXCHANGE
            assert decode_outcome(records.decode, schema, msg) == decode_outcome(records.decode_checked, schema,
                                                                                   msg)
    assert decode_outcome(records.decode, records.EXCHANGE, messages[0])["psi_food"] == [1.0, 2.0, 3.0]


def test_editing_one_encoded_record_never_changes_the_next_one():
    """Layouts are cached per shape, but every message owns its dims: forging a label on one message (as a
    hostile test does) must not turn the next genuine message of the same layout into a rejected one."""
    values = {"step": 3, "alive": [0, 1, 2], "done": 0}
    forged = records.encode(records.STATUS, values)
    forged.layout.dim[-1].label = "bogus"
    with pytest.raises(records.RecordError):
        records.decode(records.STATUS, forged)
    genuine = records.encode(records.STATUS, values)
    assert records.decode(records.STATUS, genuine)["step"][0] == 3
