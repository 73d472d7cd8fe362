"""The graph's CDR-bytes paths (issue 16): every node takes and publishes odometry, records and commands as bytes.

Each fast path is checked against its oracle: rclpy's own (de)serialisation of the message objects built by the
kept codecs, bit for bit (``np.array_equal``, equal messages, equal bytes where the padding is defined), and
hostile bytes are rejected with the codec's error, never another exception.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from record_oracle import BAD_EXCHANGE_VALUES, GOOD_EXCHANGE, decode_outcome, forged_layouts
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from fishuav_msgs_py import cdr, codecs, records

STATE_FIELDS = ("position", "velocity", "euler", "body_rates")


def _states_equal(a: codecs.OdometryState, b: codecs.OdometryState) -> bool:
    return (all(np.array_equal(getattr(a, f), getattr(b, f)) for f in STATE_FIELDS)
            and (a.stamp, a.frame_id, a.child_frame_id) == (b.stamp, b.frame_id, b.child_frame_id))


def _random_state(rng: np.random.Generator, trial: int) -> tuple[np.ndarray, ...]:
    scale = (1e-6, 1e-3, 1.0)[trial % 3]
    return (rng.normal(size=3) * 50, rng.normal(size=3) * 3, rng.uniform(-np.pi, np.pi, 3) * scale,
            rng.normal(size=3))


def test_odometry_bytes_are_the_messages_of_the_object_codec():
    rng = np.random.default_rng(5)
    for trial in range(500):
        p, v, e, w = _random_state(rng, trial)
        stamp = 0.2 * trial
        child = f"uav_{trial % 7}/base_link"
        raw = codecs.odometry_cdr(p, v, e, w, stamp, child)
        assert raw == cdr.odometry(p[None], v[None], e[None], w[None], stamp, child)[0]  # zeroed padding
        oracle = codecs.odometry_from_state_numpy(p, v, e, w, stamp, child)
        assert deserialize_message(raw, Odometry) == oracle
        for taken in (raw, serialize_message(oracle)):  # ours and rclpy's bytes (its padding is undefined)
            state = codecs.state_from_odometry(taken)
            assert _states_equal(state, codecs.state_from_odometry_numpy(oracle)), trial
            assert _states_equal(codecs.state_from_odometry(taken), state)  # remembered: the same again


def test_odometry_from_bytes_gives_fresh_arrays_each_time():
    raw = codecs.odometry_cdr(np.ones(3), np.ones(3), np.zeros(3), np.zeros(3), 0.4, "uav_1/base_link")
    first = codecs.state_from_odometry(raw)
    first.position[0] = 99.0  # a reader that edits its copy changes nobody else's
    assert codecs.state_from_odometry(raw).position[0] == 1.0


def test_odometry_bytes_are_rejected_where_the_message_is():
    base = codecs.odometry_from_state(np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3), 0.0, "uav_0/base_link")
    for path, value in (("pose.pose.position.x", np.nan), ("pose.pose.position.y", 2e6),
                        ("twist.twist.linear.z", np.inf), ("twist.twist.angular.x", -2e3),
                        ("header.frame_id", "map")):
        msg = copy.deepcopy(base)
        *parents, leaf = path.split(".")
        obj = msg
        for name in parents:
            obj = getattr(obj, name)
        setattr(obj, leaf, value if isinstance(value, str) else float(value))
        for taken in (msg, serialize_message(msg)):
            with pytest.raises(codecs.CodecError):
                codecs.state_from_odometry(taken)


def test_truncated_or_garbage_odometry_bytes_raise_the_codec_error():
    raw = codecs.odometry_cdr(np.ones(3), np.ones(3), np.zeros(3), np.zeros(3), 0.2, "uav_2/base_link")
    rng = np.random.default_rng(8)
    hostile = [raw[:cut] for cut in range(0, len(raw), 9)]
    hostile += [raw[:12] + b"\xff\xff\xff\x7f" + raw[16:],  # a frame_id longer than the message
                raw[:16] + b"wor\x01d" + raw[21:],  # an unterminated string
                b"\x00\x00\x00\x00" + raw[4:]]  # big-endian header: rclpy's deserialiser decides
    hostile += [bytes(rng.integers(0, 256, size=int(rng.integers(0, 900)), dtype=np.uint8)) for _ in range(200)]
    for taken in hostile:
        try:
            state = codecs.state_from_odometry(taken)
        except codecs.CodecError:
            continue
        assert all(np.all(np.isfinite(getattr(state, f))) for f in STATE_FIELDS)


def test_command_and_clock_bytes_are_the_messages_of_the_object_codec():
    rng = np.random.default_rng(2)
    for trial in range(200):
        v, stamp = rng.normal(size=3) * 3, 0.2 * trial
        raw = codecs.twist_stamped_cdr(v, stamp)
        assert raw == cdr.twist_stamped(v[None], stamp)[0]
        assert deserialize_message(raw, TwistStamped) == codecs.twist_stamped(v, stamp)
        assert deserialize_message(cdr.clock(stamp), Clock) == Clock(clock=codecs.stamp_from_seconds(stamp))


def _sensing(rng: np.random.Generator, m: int, k: int = 1) -> dict:
    return {"step": int(rng.integers(0, 1500)), "agent": 0, "food_direction": rng.normal(size=3),
            "food_distance": [abs(rng.normal())], "attacker_direction": rng.normal(size=3 * k),
            "attacker_distance": abs(rng.normal(size=k)), "degree": max(1, m),
            "neighbors": list(range(1, m + 1)), "sensed_ids": list(range(m)),
            "sensed_positions": rng.normal(size=3 * m), "sensed_velocities": rng.normal(size=3 * m)}


def test_record_bytes_encode_to_the_message_and_decode_like_it():
    rng = np.random.default_rng(4)
    values = [(records.SENSING, _sensing(rng, m, k)) for m in range(6) for k in (1, 2)]
    values += [(records.STATUS, {"step": s, "alive": list(range(s % 5)), "done": s % 2}) for s in range(6)]
    values += [(records.EXCHANGE, {"step": 3, "sender": 2, "degree": 5, "position": rng.normal(size=3),
                                   "velocity": rng.normal(size=3), "psi_food": rng.normal(size=3),
                                   "psi_attacker": rng.normal(size=3 * a), "psi_velocity": rng.normal(size=3)})
               for a in (1, 2, 3)]
    for _ in range(2):  # cold, then with the layouts (and the bytes) remembered
        for schema, fields in values:
            message = records.encode(schema, fields)
            raw = records.encode_cdr(schema, fields)
            assert deserialize_message(raw, Float64MultiArray) == message
            expected = decode_outcome(records.decode_checked, schema, message)
            assert isinstance(expected, dict)
            assert decode_outcome(records.decode, schema, raw) == expected
            assert decode_outcome(records.decode, schema, serialize_message(message)) == expected


def test_hostile_record_bytes_get_the_oracles_verdict():
    """Layouts forged on the message object, serialised by rclpy: decode(bytes) == decode_checked(message)."""
    good = GOOD_EXCHANGE
    messages = [records.encode(records.EXCHANGE, dict(good, **{label: value}))
                for label, value in (*BAD_EXCHANGE_VALUES, ("step", [4]))]
    messages += forged_layouts(records.EXCHANGE, good)
    relabelled = records.encode(records.EXCHANGE, good)
    relabelled.layout.dim[2].label = "degrees"
    messages += [relabelled, Float64MultiArray(data=list(range(17)))]
    for _ in range(2):
        for msg in messages:
            assert (decode_outcome(records.decode, records.EXCHANGE, serialize_message(msg))
                    == decode_outcome(records.decode_checked, records.EXCHANGE, msg))


def test_truncated_or_garbage_record_bytes_are_malformed_records():
    raw = records.encode_cdr(records.STATUS, {"step": 3, "alive": [0, 1, 2], "done": 0})
    rng = np.random.default_rng(6)
    hostile = [raw[:cut] for cut in range(len(raw))]
    hostile += [bytes(rng.integers(0, 256, size=int(rng.integers(0, 400)), dtype=np.uint8)) for _ in range(300)]
    hostile += [raw[:4] + b"\xff\xff\xff\xff" + raw[8:]]  # 2^32 - 1 dims
    for taken in hostile:
        with pytest.raises(records.RecordError):
            records.decode(records.STATUS, taken)
    assert records.decode(records.STATUS, raw)["step"].tolist() == [3.0]  # the genuine one after them


def test_remembered_records_are_new_dicts_of_read_only_views():
    raw = records.encode_cdr(records.STATUS, {"step": 5, "alive": [0, 2], "done": 0})
    first = records.decode(records.STATUS, raw)
    first["alive"] = np.array([7.0])  # a reader replaces a field in its dict (as the diffusion node does)
    again = records.decode(records.STATUS, raw)
    assert again is not first and again["alive"].tolist() == [0.0, 2.0]
    with pytest.raises(ValueError):
        again["step"][0] = 1.0


def test_integers_of_short_fields_agree_with_the_numpy_oracle():
    rng = np.random.default_rng(9)
    cases = [np.arange(n, dtype=float) for n in range(0, 70, 7)]
    cases += [np.array([0.0, 1.5]), np.array([np.nan]), np.array([np.inf]), np.array([-np.inf, 1.0]),
              np.array([-1.0, 2.0]), np.array([2.0**31]), np.array([3.0, 1e300]), np.array([-0.0])]
    cases += [rng.integers(-3, 40, size=int(rng.integers(0, 80))).astype(float) for _ in range(200)]
    for values in cases:
        for low, high in ((0, 2**31), (0, 27), (1, 10)):
            outcomes = []
            for check in (records.integers, records.integers_numpy):
                try:
                    outcomes.append(check(values, "ids", low, high).tolist())
                except records.RecordError as exc:
                    outcomes.append(exc.reason)
            assert outcomes[0] == outcomes[1], (values, low, high)


def _command_outcome(msg, max_speed: float = 2.0):
    v, reason = codecs.decode_cmd_vel(msg, max_speed)
    return None if v is None else v.tolist(), reason


def test_command_bytes_decode_like_the_message():
    rng = np.random.default_rng(12)
    for trial in range(300):
        v = rng.normal(size=3) * 3
        if trial % 5 == 0:
            v[trial % 3] = (np.nan, np.inf, -np.inf)[trial % 3]
        msg = codecs.twist_stamped(v, 0.2 * trial, frame_id="world" if trial % 7 else "map")
        msg.twist.angular.z = float(rng.normal())  # ignored
        expected = codecs.command_from_twist(msg)
        for taken in (serialize_message(msg), expected):
            command = codecs.command_from_twist(taken)
            assert (command.stamp_ns, command.frame_id) == (expected.stamp_ns, expected.frame_id)
            assert np.array_equal(command.linear, expected.linear, equal_nan=True)
            assert _command_outcome(taken) == _command_outcome(msg)
        assert codecs.command_from_twist(msg).stamp_ns == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_truncated_or_garbage_command_bytes_raise_the_codec_error():
    raw = codecs.twist_stamped_cdr([1.0, 0.0, 0.0], 0.2)
    rng = np.random.default_rng(13)
    hostile = [raw[:cut] for cut in range(len(raw))]
    hostile += [bytes(rng.integers(0, 256, size=int(rng.integers(0, 200)), dtype=np.uint8)) for _ in range(300)]
    for taken in hostile:
        try:
            codecs.command_from_twist(taken)
        except codecs.CodecError:
            continue


@pytest.mark.parametrize("scenario", ["evade", "forest_evade", "moving_target", "pack"])
def test_the_world_publishes_the_scene_markers_scene_markers_builds(tmp_path, ros_context, monkeypatch, scenario):
    """Every scene the world publishes as CDR (the reference bag's encoder) equals SceneMarkers' MarkerArray."""
    from fishuav_swarm.config import load_config
    from fishuav_swarm.launch.graph import run_single
    from fishuav_swarm.nodes.world_node import WorldNode

    monkeypatch.setattr(WorldNode, "check_every_scene", True)
    config = load_config(scenario, overrides={"swarm": {"n": 4}, "mission": {"seed": 3}})
    summary, world, _ = run_single(config, vehicle="kinematic", duration=3.0, context=ros_context, out_dir=tmp_path,
                                   barrier_timeout=20.0)
    assert world.scene_mismatches == 0 and world._fast_markers
    assert len(world._scene_kinds_checked) >= 1 and summary["sim_time_s"] > 0
