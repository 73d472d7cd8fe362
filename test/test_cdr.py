"""Bulk CDR encoding (fishuav_msgs_py.cdr) and the reference engine's bag built with it (engine/bag.py).

The oracle is ``rclpy.serialization.serialize_message`` of the messages the codecs (and ``SceneMarkers``)
build. rclpy's serializer leaves the alignment padding uninitialised (the bytes there vary from message to
message, e.g. ``00 ab 00 81`` after a TwistStamped's frame id), so its output is compared with the padding
masked: :func:`reference_cdr`, a small generic CDR writer walking the message's fields, gives the bytes with zero
padding and the mask of the padding bytes. Our encoder must equal that writer exactly (zero padding,
deterministic) and rclpy's bytes everywhere but the padding; ``deserialize_message`` of ours must give back a
message equal to the codec's.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from fishuav_msgs_py import cdr, codecs, markers, names
from fishuav_msgs_py.markers import ObstacleShapes, SceneMarkers
from fishuav_swarm.config import load_config
from fishuav_swarm.engine import bag as engine_bag
from fishuav_swarm.engine.bag import EngineBag, scene_marker_array
from fishuav_swarm.engine.reference import run_reference

# ----------------------------------------------------------------------------------------------
# the oracle's padding mask: a generic CDR writer over the message's fields

_PRIMITIVES = {"boolean": "?", "octet": "B", "uint8": "B", "int8": "b", "char": "B", "int16": "h", "uint16": "H",
               "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q", "float": "f", "double": "d"}


class _Cdr:
    def __init__(self) -> None:
        self.data = bytearray()
        self.padding: list[int] = []

    def align(self, n: int) -> None:
        while len(self.data) % n:
            self.padding.append(len(self.data))
            self.data.append(0)

    def primitive(self, kind: str, value) -> None:
        code = _PRIMITIVES[kind]
        self.align(struct.calcsize(code))
        self.data += struct.pack("<" + code, value)

    def string(self, value: str) -> None:
        raw = value.encode()
        self.primitive("uint32", len(raw) + 1)
        self.data += raw + b"\x00"

    def field(self, kind: str, value) -> None:
        if kind in _PRIMITIVES:
            self.primitive(kind, value)
        elif kind == "string":
            self.string(value)
        elif kind.startswith("sequence<"):
            inner = kind[len("sequence<"):-1]
            self.primitive("uint32", len(value))
            for item in value:
                self.field(inner, item)
        elif (fixed := re.fullmatch(r"(\w+)\[(\d+)\]", kind)) is not None:
            assert len(value) == int(fixed.group(2))
            for item in value:
                self.field(fixed.group(1), item)
        else:  # a nested message
            self.message(value)

    def message(self, msg) -> None:
        for name, kind in msg.get_fields_and_field_types().items():
            self.field(kind, getattr(msg, name))


def reference_cdr(msg) -> tuple[bytes, np.ndarray]:
    """(CDR with zero padding, boolean mask of the padding bytes), both including the 4-byte header."""
    writer = _Cdr()
    writer.message(msg)
    mask = np.zeros(4 + len(writer.data), dtype=bool)
    mask[4 + np.array(writer.padding, dtype=int)] = True
    return cdr.ENCAPSULATION + bytes(writer.data), mask


def assert_encodes(ours: bytes, msg) -> None:
    """``ours`` is ``msg`` in CDR: equal to the zero-padded reference, to rclpy's bytes outside the padding, and
    it deserialises to ``msg``."""
    expected, padding = reference_cdr(msg)
    assert ours == expected
    theirs = np.frombuffer(serialize_message(msg), dtype=np.uint8)
    assert len(theirs) == len(ours)
    assert np.array_equal(theirs[~padding], np.frombuffer(ours, dtype=np.uint8)[~padding])
    assert deserialize_message(ours, type(msg)) == msg


def test_reference_writer_is_rclpy_outside_the_padding():
    """The mask is honest: rclpy's serializer agrees with the generic writer wherever it is not padding."""
    msg = codecs.odometry_from_state(np.ones(3), np.ones(3), np.full(3, 0.1), np.zeros(3), 1.5, "a")
    expected, padding = reference_cdr(msg)
    theirs = np.frombuffer(serialize_message(msg), dtype=np.uint8)
    assert np.array_equal(theirs[~padding], np.frombuffer(expected, dtype=np.uint8)[~padding])
    assert padding.sum() > 0 and not np.frombuffer(expected, dtype=np.uint8)[padding].any()


# ----------------------------------------------------------------------------------------------
# Odometry, TwistStamped, Clock

FRAMES = ["", "a", "ab", "abc", "abcd", "uav_0/base_link", "uav_12/base_link", "uav_123/base_link",
          "attacker/base_link", "attacker_3/base_link", "x" * 31, "ünïcode/frame"]


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    position = rng.normal(0.0, 200.0, (n, 3))
    velocity = rng.normal(0.0, 8.0, (n, 3))
    euler = rng.uniform(-np.pi, np.pi, (n, 3)) * np.array([1.0, 0.5, 1.0])
    rates = rng.normal(0.0, 2.0, (n, 3))
    special = min(n, 4)  # exact zeros, a level vehicle, huge and tiny values
    velocity[:special] = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1e-300, -1e300, 5e-324],
                                   [-0.0, 0.0, -0.0]])[:special]
    euler[:special] = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi], [np.pi, -np.pi / 2, -np.pi],
                                [-0.0, 0.0, 1e-17]])[:special]
    return position, velocity, euler, rates


@pytest.mark.parametrize("seed", range(4))
def test_odometry_is_what_serialize_message_makes_of_the_codecs_message(seed):
    rng = np.random.default_rng(seed)
    n = 300
    position, velocity, euler, rates = random_states(rng, n)
    stamps = rng.uniform(0.0, 4000.0, n).round(rng.integers(0, 10))
    stamps[:3] = [0.0, 0.2, 2**31 - 1.0]
    children = [FRAMES[i % len(FRAMES)] if i % 3 else f"uav_{rng.integers(0, 10**6)}/base_link" for i in range(n)]
    frame = FRAMES[seed * 3 % len(FRAMES)] if seed else names.WORLD_FRAME
    ours = cdr.odometry(position, velocity, euler, rates, stamps, children, frame_id=frame)
    assert len(ours) == n
    for i in range(n):
        msg = codecs.odometry_from_state(position[i], velocity[i], euler[i], rates[i], stamps[i], children[i], frame)
        assert_encodes(ours[i], msg)
    # one stamp for all, one child frame for all
    shared = cdr.odometry(position[:5], velocity[:5], euler[:5], rates[:5], 12.345, "uav_7/base_link")
    for i in range(5):
        assert_encodes(shared[i], codecs.odometry_from_state(position[i], velocity[i], euler[i], rates[i], 12.345,
                                                             "uav_7/base_link"))


def test_odometry_takes_a_time_stamp_and_rejects_bad_input():
    stamp = codecs.stamp_from_seconds(3.25)
    (ours,) = cdr.odometry(np.ones((1, 3)), np.ones((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), stamp, "f")
    assert_encodes(ours, codecs.odometry_from_state(np.ones(3), np.ones(3), np.zeros(3), np.zeros(3), stamp, "f"))
    assert cdr.odometry(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), 1.0, []) == []
    with pytest.raises(ValueError):
        cdr.odometry(np.ones((2, 3)), np.ones((3, 3)), np.zeros((2, 3)), np.zeros((2, 3)), 1.0, "f")
    with pytest.raises(ValueError):
        cdr.odometry(np.ones((2, 3)), np.ones((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), 1.0, ["f"])
    with pytest.raises(ValueError):
        cdr.odometry(np.ones((1, 3)), np.ones((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), -1.0, "f")
    with pytest.raises(ValueError):
        cdr.odometry(np.ones((1, 3)), np.ones((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), 1.0, "a\x00b")


def test_odometry_fields_match_the_numpy_oracle_of_the_codecs():
    """The columns are the one-vector path's doubles, which test_msgs_codecs holds to the array oracle."""
    rng = np.random.default_rng(11)
    position, velocity, euler, rates = random_states(rng, 200)
    fields = cdr.odometry_fields(position, velocity, euler, rates)
    for i in range(0, 200, 7):
        msg = codecs.odometry_from_state_numpy(position[i], velocity[i], euler[i], rates[i], 1.0, "c")
        o, lin = msg.pose.pose.orientation, msg.twist.twist.linear
        assert fields[i, 3:7].tolist() == [o.x, o.y, o.z, o.w]
        assert fields[i, 43:46].tolist() == [lin.x, lin.y, lin.z]
    assert not fields[:, 7:43].any() and not fields[:, 49:].any()  # covariances


@pytest.mark.parametrize("seed", range(3))
def test_twist_stamped_and_clock_are_what_serialize_message_makes(seed):
    rng = np.random.default_rng(100 + seed)
    n = 200
    v = rng.normal(0.0, 10.0, (n, 3))
    v[0] = [0.0, -0.0, 5e-324]
    stamps = rng.uniform(0.0, 1e5, n)
    for frame in (names.WORLD_FRAME, *FRAMES[:6]):
        ours = cdr.twist_stamped(v, stamps, frame)
        for i in range(0, n, 5):
            assert_encodes(ours[i], codecs.twist_stamped(v[i], stamps[i], frame))
    shared = cdr.twist_stamped(v[:3], 7.0)
    assert [deserialize_message(b, TwistStamped) for b in shared] == [codecs.twist_stamped(x, 7.0) for x in v[:3]]
    for t in [0.0, 0.2, 96.2, 1e-9, 0.5e-9, 1.5e-9, *stamps[:50]]:
        assert_encodes(cdr.clock(t), Clock(clock=codecs.stamp_from_seconds(t)))
    assert cdr.clocks([1.0, 2.0]) == [cdr.clock(1.0), cdr.clock(2.0)]


def test_encoding_is_deterministic_and_padding_is_zero():
    rng = np.random.default_rng(5)
    position, velocity, euler, rates = random_states(rng, 50)
    first = cdr.odometry(position, velocity, euler, rates, 3.0, [f"uav_{k}/base_link" for k in range(50)])
    _ = [np.zeros(10**6) for _ in range(5)]  # memory churn between the two
    again = cdr.odometry(position.copy(), velocity.copy(), euler.copy(), rates.copy(), 3.0,
                         [f"uav_{k}/base_link" for k in range(50)])
    assert first == again
    for data, k in zip(first, range(50), strict=True):
        msg = deserialize_message(data, Odometry)
        _, padding = reference_cdr(msg)
        assert not np.frombuffer(data, dtype=np.uint8)[padding].any(), k


# ----------------------------------------------------------------------------------------------
# the scene: scene_marker_array vs SceneMarkers.update


class Shapes:
    """Duck-typed obstacles: a sphere, a cylinder and a box."""

    kind = np.array([0, 1, 2])
    center = np.array([[10.0, 10.0, 10.0], [20.0, 5.0, 0.0], [0.0, 0.0, 0.0]])
    radius = np.array([1.5, 2.0, 0.0])
    lo = np.array([[8.5, 8.5, 8.5], [18.0, 3.0, -5.0], [-1.0, -2.0, -3.0]])
    hi = np.array([[11.5, 11.5, 11.5], [22.0, 7.0, 15.0], [1.0, 2.0, 3.0]])


def scene_args(rng: np.random.Generator, ids: list[int], k: int, *, wind: bool, estimates: bool, step: int):
    n = len(ids)
    positions = rng.normal(0.0, 30.0, (n, 3))
    zones = rng.integers(1, 5, n)
    adjacency = rng.random((n, n)) < 0.3
    adjacency = adjacency | adjacency.T
    np.fill_diagonal(adjacency, False)
    edges = [(int(a), int(b)) for a, b in zip(*np.nonzero(np.triu(adjacency, k=1)), strict=True)]
    target = np.array([50.0 + 0.7 * step, 50.0, 50.0 - 0.3 * step])
    attackers = None if k == 0 else rng.normal(0.0, 40.0, (k, 3))
    food = attacker_estimates = None
    if estimates:
        food = rng.normal(50.0, 5.0, (n, 3))
        food[rng.random(n) < 0.2] = np.nan
        attacker_estimates = rng.normal(0.0, 40.0, (n, max(k, 1), 3))
        attacker_estimates[rng.random((n, max(k, 1))) < 0.2] = np.nan
        if k == 1 and step % 2:
            attacker_estimates = attacker_estimates[:, 0]  # (N, 3): one attacker's
    return (step * 0.2, ids, positions, zones, target, attackers, 4.5, edges, food, attacker_estimates,
            rng.normal(0.0, 3.0, 3) if wind else None)


@pytest.mark.parametrize(("k", "wind", "obstacles", "estimates"),
                         [(0, False, False, False), (1, True, False, True), (3, False, True, True),
                          (4, True, True, True), (1, False, True, False)])
def test_scene_markers_are_what_serialize_message_makes_of_scene_markers_update(k, wind, obstacles, estimates):
    rng = np.random.default_rng(k * 10 + wind + 2 * obstacles)
    built = SceneMarkers(track_target=True)
    ours = SceneMarkers(track_target=True)
    ids = list(range(0, 23, 1)) + [100, 1234, 2**31 - 1]
    for step in range(12):
        if step == 4:
            ids = [i for i in ids if i % 5]  # some UAVs vanish: DELETE markers
        if step == 7:
            ids = ids[:1]
        if step == 9:
            ids = []  # nobody left: no UAV spheres, no wind arrow
        kk = k if step < 10 else 0  # the attackers go: their three keys are deleted
        args = scene_args(rng, ids, kk, wind=wind, estimates=estimates and step != 8, step=step)
        extra = {"obstacles": Shapes() if obstacles else None}
        msg = built.update(*args, **extra)
        s = markers.scene(*args, **extra)
        ours.path.add(s.target)
        data, shown, _ = scene_marker_array(s, ours.target_path, ours.shown)
        ours.shown = shown
        assert shown == built.shown
        assert_encodes(data, msg)


def test_scene_markers_block_alignment_for_every_start_residue():
    """A block of point-less markers starting at each offset modulo 8 (the frame id's length moves it)."""
    for frame in FRAMES[:9]:
        for ns in ("u", "uav", "obstacles"):
            s = markers.scene(1.0, [3, 1, 2], np.arange(9.0).reshape(3, 3), np.array([1, 2, 4]), np.zeros(3),
                              None, 1.0, [])
            data, _, _ = scene_marker_array(s, None, frozenset({(ns, 5), ("zz", 1)}), frame)
            msg = markers.scene_markers(1.0, [3, 1, 2], np.arange(9.0).reshape(3, 3), np.array([1, 2, 4]),
                                        np.zeros(3), None, 1.0, [], frame_id=frame,
                                        previous_ids={(ns, 5), ("zz", 1)})
            assert_encodes(data, msg)


def test_marker_block_is_markers_one_by_one_from_every_offset():
    """The block writer (templates per start residue, repeated cycles) against :meth:`CdrBuffer.marker`."""
    rng = np.random.default_rng(3)
    m = 7
    ids = rng.integers(-(2**31), 2**31 - 1, m)
    positions, scales = rng.normal(size=(m, 3)), rng.uniform(0.1, 5.0, (m, 3))
    colors = rng.uniform(0.0, 1.0, (m, 4)).astype(np.float32)
    types = rng.integers(0, 12, m)
    stamp = cdr.stamp_bytes(12.5)
    periods = set()
    for frame_length in range(9):
        for ns_length in range(9):
            for lead in range(8):
                block, single = cdr.CdrBuffer(), cdr.CdrBuffer()
                for buffer in (block, single):
                    buffer.raw(bytes(lead))
                frame, ns = "f" * frame_length, "n" * ns_length
                block.marker_block(stamp, frame, ns, ids, types, 3, positions, scales, colors)
                for i in range(m):
                    single.marker(stamp, frame, ns, int(ids[i]), int(types[i]), 3, positions[i], scales[i],
                                  colors[i].tolist())
                assert block.getvalue() == single.getvalue(), (frame_length, ns_length, lead)
                probe = cdr.CdrBuffer()
                probe.raw(bytes(lead))
                periods.add(len(probe._residue_cycle(stamp, frame, ns)[0]))
    assert periods >= {0, 1}  # markers that settle after one, and blocks periodic from the start


@pytest.mark.parametrize("m", [1, 2, 3, 30])
def test_marker_templates_are_the_field_by_field_writers_from_every_offset(m):
    """:meth:`CdrBuffer.marker` (cached header, one join) against :meth:`~CdrBuffer.marker_by_fields`, and
    :meth:`~CdrBuffer.marker_block` (two templates, columns written in) against
    :meth:`~CdrBuffer.marker_block_by_cycles`: the same bytes and offset from every start residue, for every
    frame id / namespace length modulo 8, with points, signed zeros, one colour / scale for all or one each."""
    rng = np.random.default_rng(m)
    ids = rng.integers(-(2**31), 2**31 - 1, m)
    positions, scales = rng.normal(size=(m, 3)), rng.uniform(0.1, 5.0, (m, 3))
    positions[0, 1] = -0.0
    colors = rng.uniform(0.0, 1.0, (m, 4)).astype(np.float32)
    types = rng.integers(0, 12, m)
    for step, (frame_length, ns_length, lead) in enumerate(
            (f, n, lead) for f in range(9) for n in range(9) for lead in range(8)):
        frame, ns = "f" * frame_length, "n" * ns_length
        stamp = cdr.stamp_bytes(0.2 * step)  # a new stamp each time, as each step of a run
        one_each = step % 2 == 0
        args = (stamp, frame, ns, ids, types if one_each else 2, 3, positions, scales if one_each else scales[0],
                colors if one_each else colors[0])
        fast, slow = cdr.CdrBuffer(), cdr.CdrBuffer()
        for buffer in (fast, slow):
            buffer.raw(bytes(lead))
        fast.marker_block(*args)
        slow.marker_block_by_cycles(*args)
        assert fast.getvalue() == slow.getvalue() and fast.offset == slow.offset, (frame_length, ns_length, lead)
        points = None if step % 3 == 0 else rng.normal(size=(step % 4, 3))
        marker_args = (stamp, frame, ns, int(ids[0]), int(types[0]), 0, tuple(positions[0]), tuple(scales[0]),
                       tuple(colors[0].tolist()), points)
        fast.marker(*marker_args)
        slow.marker_by_fields(*marker_args)
        assert fast.getvalue() == slow.getvalue() and fast.offset == slow.offset, (frame_length, ns_length, lead)
    for step in range(4):  # the same block again (a cached template): new stamps, positions and colours each time
        stamp, moved = cdr.stamp_bytes(1.5 + step), rng.normal(size=(m, 3))
        recolored = rng.uniform(0.0, 1.0, (m, 4)).astype(np.float32)
        fast, slow = cdr.CdrBuffer(), cdr.CdrBuffer()
        fast.marker_block(stamp, "world", "uav", ids, 2, 0, moved, (0.6,) * 3, recolored)
        slow.marker_block_by_cycles(stamp, "world", "uav", ids, 2, 0, moved, (0.6,) * 3, recolored)
        assert fast.getvalue() == slow.getvalue()
    with pytest.raises(ValueError, match="int32"):
        cdr.CdrBuffer().marker_block(cdr.stamp_bytes(1.0), "world", "uav", [2**31], 2, 0, np.zeros((1, 3)),
                                     (1.0,) * 3, (1.0,) * 4)


def test_zones_by_range_are_the_isin_oracle():
    rng = np.random.default_rng(8)
    for dtype in (np.int64, np.int32, np.uint8, np.float64, bool):
        for _ in range(50):
            zone = rng.integers(-1, 7, rng.integers(0, 6)).astype(dtype)
            assert markers.zones_valid(zone) == markers.zones_valid_oracle(zone), zone
    assert markers.zones_valid(np.array([1, 2, 3, 4])) and not markers.zones_valid(np.array([1, 5]))
    assert not markers.zones_valid(np.array([1.5])) and markers.zones_valid(np.array([2.0]))


def test_obstacle_shapes_as_arrays():
    shapes = ObstacleShapes(Shapes.kind, Shapes.center, Shapes.radius, Shapes.lo, Shapes.hi)
    s = markers.scene(2.0, [0], np.zeros((1, 3)), np.array([1]), np.ones(3), np.ones(3), 2.0, [],
                      obstacles=shapes, wind=np.array([1.0, 0.0, 0.0]))
    data, _, kind = scene_marker_array(s, np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]), frozenset())
    msg = markers.scene_markers(2.0, [0], np.zeros((1, 3)), np.array([1]), np.ones(3), np.ones(3), 2.0, [],
                                obstacles=shapes, wind=np.array([1.0, 0.0, 0.0]),
                                target_path=np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]))
    assert_encodes(data, msg)
    assert "obstacles" in kind[0] and "target_path" in kind[0] and kind[1] is False


# ----------------------------------------------------------------------------------------------
# EngineBag (in this process: these tests patch it and read its log; test_output_processes.py shows that the
# forked bag process writes the same bag)


@pytest.fixture(autouse=True)
def bag_in_this_process(monkeypatch):
    monkeypatch.setenv("FISHUAV_BAG_PROCESS", "0")


def read_mcap(bag: Path) -> list[tuple[str, str, int, bytes]]:
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        return [(c.topic, s.name, m.log_time, m.data) for s, c, m in make_reader(f).iter_messages()]


def fly(tmp_path: Path, name: str, scenario: str, overrides: dict, vehicle: str, duration: float, **bag_options):
    config = load_config(scenario, overrides=overrides)
    original = engine_bag.EngineBag.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **{**kwargs, **bag_options})

    engine_bag.EngineBag.__init__ = init
    try:
        run_reference(config, vehicle=vehicle, duration=duration, out_dir=tmp_path / name, show_progress=False)
    finally:
        engine_bag.EngineBag.__init__ = original
    return config, tmp_path / name / "bag"


CASES = {
    "evade_dynamic": ("evade", {"swarm": {"n": 5}, "mission": {"seed": 2}}, "dynamic", 3.0),
    "pack_k3_kinematic": ("pack", {"swarm": {"n": 6}, "mission": {"seed": 4}, "attackers": {"count": 3}},
                          "kinematic", 3.0),
    "moving_target_wind": ("moving_target", {"swarm": {"n": 4}, "mission": {"seed": 5}, "vehicle": {"linear_drag": 0.1},
                                             "world": {"wind": {"mean": [1.0, -0.5, 0.0]}}}, "dynamic", 5.0),
    "forest": ("forest", {"swarm": {"n": 5}, "mission": {"seed": 6}}, "kinematic", 2.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_engine_bag_cdr_equals_the_message_objects_bag(tmp_path, case):
    """Same topics, order, stamps and messages as the bag of rclpy message objects (padding aside)."""
    scenario, overrides, vehicle, duration = CASES[case]
    _, fast = fly(tmp_path, "cdr", scenario, overrides, vehicle, duration)
    _, slow = fly(tmp_path, "rclpy", scenario, overrides, vehicle, duration, encoder="rclpy")
    ours, theirs = read_mcap(fast), read_mcap(slow)
    assert [m[:3] for m in ours] == [m[:3] for m in theirs]
    topics = {m[0] for m in ours}
    assert {"/clock", "/swarm/markers", "/uav_0/odom", "/uav_0/cmd_vel"} <= topics
    if case in ("evade_dynamic", "pack_k3_kinematic"):
        assert "/attacker/odom" in topics
    if case.startswith("pack"):
        assert {"/attacker_1/odom", "/attacker_2/odom"} <= topics
    last_scene = next(deserialize_message(d, MarkerArray) for t, _, _, d in reversed(ours) if t == names.MARKERS)
    drawn = {m.ns for m in last_scene.markers}
    assert {"forest": {"obstacles"}, "moving_target_wind": {"target_path", "wind"}}.get(case, set()) <= drawn
    from fishuav_msgs_py.recording import import_message_class

    for (topic, type_name, _, a), (_, _, _, b) in zip(ours, theirs, strict=True):
        msg = deserialize_message(b, import_message_class(type_name))
        assert_encodes(a, msg)
        if topic.endswith("/odom") and topic.startswith("/attacker"):
            j = 0 if topic == "/attacker/odom" else int(topic.split("/")[1].split("_")[1])
            assert msg.child_frame_id == names.attacker_base_link(j)


def test_engine_bag_is_read_by_rosbags_and_mcap_ros2(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    config, bag = fly(tmp_path, "run", "pack", {"swarm": {"n": 4}, "mission": {"seed": 1},
                                                "attackers": {"count": 2}}, "kinematic", 2.0)
    steps = round(2.0 / config.swarm.dt)
    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:  # no default typestore: the embedded definitions must suffice
        for connection, timestamp, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/clock":
                assert msg.clock.sec * 10**9 + msg.clock.nanosec == timestamp
            elif connection.topic == "/swarm/markers":
                assert all(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == timestamp for m in msg.markers)
            else:
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == timestamp
                assert msg.header.frame_id == names.WORLD_FRAME
            if connection.topic == "/attacker_1/odom":
                assert msg.child_frame_id == "attacker_1/base_link"
    assert counts["/clock"] == counts["/uav_0/odom"] == counts["/attacker_1/odom"] == steps + 1
    assert counts["/uav_3/cmd_vel"] == counts["/swarm/markers"] == steps
    decoded = {}
    for m in read_ros2_messages(str(next(bag.glob("*.mcap")))):
        decoded[m.channel.topic] = decoded.get(m.channel.topic, 0) + 1
        if m.channel.topic == "/uav_1/odom":
            assert m.ros_msg.child_frame_id == "uav_1/base_link"
    assert decoded == counts


def test_marker_every_writes_every_kth_scene_and_deletes_against_the_last_written(tmp_path):
    config, bag = fly(tmp_path, "every3", "evade", {"swarm": {"n": 4}, "mission": {"seed": 3}}, "kinematic", 2.0,
                      marker_every=3)
    steps = round(2.0 / config.swarm.dt)
    scenes = [(t, deserialize_message(d, MarkerArray)) for topic, _, t, d in read_mcap(bag) if topic == names.MARKERS]
    dt_ns = round(config.swarm.dt * 1e9)
    assert [t for t, _ in scenes] == [i * dt_ns for i in range(0, steps, 3)]
    assert counts_of(read_mcap(bag))["/uav_0/cmd_vel"] == steps
    with pytest.raises(ValueError):
        EngineBag(tmp_path / "bad", 1.0, np.zeros(3), marker_every=0)
    with pytest.raises(ValueError):
        EngineBag(tmp_path / "bad2", 1.0, np.zeros(3), encoder="fast")


def counts_of(messages) -> dict[str, int]:
    counts: dict[str, int] = {}
    for topic, *_ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def test_marker_every_keeps_deletions_against_the_last_written_array(tmp_path):
    bag = EngineBag(tmp_path / "bag", 4.0, np.array([50.0, 50.0, 50.0]), marker_every=2)
    rng = np.random.default_rng(0)
    written = []
    for step, ids in enumerate([[0, 1, 2], [0, 1], [0], [0]]):
        ids = np.array(ids)
        n = len(ids)
        bag.write_decisions(0.2 * step, ids, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), np.ones(n, int),
                            np.zeros((n, n), bool), rng.normal(size=(n, 3)), None, None)
        if step % 2 == 0:
            written.append(step)
    bag.close()
    scenes = [deserialize_message(d, MarkerArray) for topic, _, _, d in read_mcap(tmp_path / "bag")
              if topic == names.MARKERS]
    assert len(scenes) == 2
    deleted = [(m.ns, m.id) for m in scenes[1].markers if m.action == m.DELETE]
    assert deleted == [("uav", 1), ("uav", 2)]  # gone since the first array written (step 1 was never written)


def test_a_scene_the_encoder_gets_wrong_falls_back_to_scene_markers(tmp_path, monkeypatch, caplog):
    real = engine_bag.scene_marker_array

    def wrong(s, *args, **kwargs):
        data, shown, kind = real(dataclasses.replace(s, uav_positions=s.uav_positions + 1.0), *args, **kwargs)
        return data, shown, kind

    monkeypatch.setattr(engine_bag, "scene_marker_array", wrong)
    with caplog.at_level(logging.WARNING, logger=engine_bag.__name__):
        _, bag = fly(tmp_path, "wrong", "evade", {"swarm": {"n": 3}, "mission": {"seed": 1}}, "kinematic", 1.0)
    monkeypatch.setattr(engine_bag, "scene_marker_array", real)
    _, good = fly(tmp_path, "good", "evade", {"swarm": {"n": 3}, "mission": {"seed": 1}}, "kinematic", 1.0)
    assert "SceneMarkers" in caplog.text
    fallback = [deserialize_message(d, MarkerArray) for t, _, _, d in read_mcap(bag) if t == names.MARKERS]
    right = [deserialize_message(d, MarkerArray) for t, _, _, d in read_mcap(good) if t == names.MARKERS]
    assert fallback == right and len(right) == 5


def test_the_bag_waits_for_a_slow_writer_instead_of_dropping(tmp_path, monkeypatch):
    """A writer thread slower than the engine: with a queue of 200 and 62 messages a step, BagWriter alone would
    drop; EngineBag holds the backlog at max_pending and the bag is complete."""
    import time

    monkeypatch.setattr(engine_bag, "QUEUE_SIZE", 200)  # the 64 topic declarations take slots too
    bag = EngineBag(tmp_path / "bag", 4.0, np.array([50.0, 50.0, 50.0]), max_pending=40)
    add_message, add_messages = bag.writer._mcap.add_message, bag.writer._mcap.add_messages

    def slow(*args, **kwargs):
        time.sleep(0.0005)
        return add_message(*args, **kwargs)

    def slow_batch(channel_ids, *args, **kwargs):
        time.sleep(0.0005 * len(channel_ids))
        return add_messages(channel_ids, *args, **kwargs)

    bag.writer._mcap.add_message = slow
    bag.writer._mcap.add_messages = slow_batch
    n, steps = 30, 12
    ids = np.arange(n)
    state = {key: np.zeros((n, 3)) for key in ("position", "velocity", "euler", "body_rates")}
    most = 0
    for step in range(steps):
        bag.write_state(0.2 * step, ids, state, (np.ones((1, 3)), np.zeros((1, 3))))
        most = max(most, bag._submitted - bag.writer.message_count)
        bag.write_decisions(0.2 * step, ids, np.zeros((n, 3)), state["position"] + np.arange(n)[:, None],
                            np.ones(n, int), np.zeros((n, n), bool), state["position"], None, None)
        most = max(most, bag._submitted - bag.writer.message_count)
    counts = bag.close()
    assert bag.writer.dropped_total == 0
    assert counts["/uav_29/odom"] == counts["/uav_29/cmd_vel"] == counts["/attacker/odom"] == steps
    assert counts[names.MARKERS] == steps
    assert most <= 40 + n + 2


def bag_records(bag: Path) -> tuple[dict, list[tuple]]:
    """Every channel (topic -> encoding, metadata, schema) and message (topic, times, sequence, bytes) of a bag."""
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: (c.message_encoding, dict(c.metadata), summary.schemas[c.schema_id].name,
                              summary.schemas[c.schema_id].data) for c in summary.channels.values()}
        messages = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
    return channels, messages


@pytest.mark.parametrize("case", ["evade_dynamic", "pack_k3_kinematic"])
def test_engine_bag_batches_hold_the_messages_of_one_write_per_message(tmp_path, case):
    """write_many per step (the default) and write per message (batch=False, the oracle): the same channels,
    messages (topic, log / publish time, sequence, CDR bytes) in the same order, and the same metadata.yaml."""
    scenario, overrides, vehicle, duration = CASES[case]
    _, batched = fly(tmp_path / "batched", "run", scenario, overrides, vehicle, duration)
    _, single = fly(tmp_path / "single", "run", scenario, overrides, vehicle, duration, batch=False)
    ours, theirs = bag_records(batched), bag_records(single)
    assert ours == theirs
    assert len(ours[1]) > 100
    assert (batched / "metadata.yaml").read_text() == (single / "metadata.yaml").read_text()


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 8, 27, 100, 1001])
def test_edges_by_words_are_the_nonzero_pairs(n):
    rng = np.random.default_rng(n)
    for density in (0.0, 0.05, 0.5, 1.0):
        adjacency = rng.random((n, n)) < density
        adjacency |= adjacency.T
        for matrix in (adjacency, np.asfortranarray(adjacency), adjacency.astype(np.int8)):
            oracle = engine_bag._edges_oracle(matrix, n)
            for ours in (engine_bag._edges(matrix, n), engine_bag._edges_by_words(matrix, n)):
                assert ours.dtype == oracle.dtype and np.array_equal(ours, oracle)
    for edges in (engine_bag._edges, engine_bag._edges_by_words):
        with pytest.raises(ValueError):
            edges(np.zeros((3, 4), bool), 3)


# ----------------------------------------------------------------------------------------------
# packed encoders (the messages end to end) and the compiled Odometry pass, against the list encoders / oracles

def split_blob(blob: bytes, lengths: np.ndarray) -> list[bytes]:
    assert lengths.dtype == np.int64 and int(lengths.sum()) == len(blob) and (lengths > 0).all()
    ends = np.cumsum(lengths).tolist()
    return [blob[a:b] for a, b in zip([0, *ends][:len(ends)], ends, strict=True)]


def fleet_frames(rng: np.random.Generator, n: int, attackers: int = 0) -> list[str]:
    """Child frames of a fleet with ids of every width (in order, then shuffled half the time), then attackers'."""
    ids = np.sort(rng.choice(20_000, n, replace=False)) if n else np.zeros(0, dtype=int)
    if rng.random() < 0.5:
        rng.shuffle(ids)
    return ([names.base_link(int(k)) for k in ids]
            + [names.attacker_base_link(j) for j in range(attackers)])


@pytest.mark.parametrize("n", [0, 1, 2, 27, 1000])
@pytest.mark.parametrize("seed", range(2))
def test_odometry_packed_is_the_list_encoder_and_serialize_message(n, seed):
    """Split by its lengths, the blob is cdr.odometry's messages (mixed id widths, attackers' frames, one stamp or
    one per row, one child frame for all), and each is serialize_message of the codecs' message."""
    rng = np.random.default_rng(1000 * seed + n)
    position, velocity, euler, rates = random_states(rng, n)
    if seed:  # a kinematic fleet: no attitude, no body rates
        euler[:], rates[:] = 0.0, 0.0
    attackers = min(n, 3)
    children = fleet_frames(rng, n - attackers, attackers)
    stamps = rng.uniform(0.0, 4000.0, n).round(rng.integers(0, 10))
    for stamp in (96.2, stamps, codecs.stamp_from_seconds(12.5)):
        for frames in (children, "uav_7/base_link"):
            for frame in (names.WORLD_FRAME, "ab"):
                blob, lengths = cdr.odometry_packed(position, velocity, euler, rates, stamp, frames, frame)
                assert len(lengths) == n
                ours = split_blob(blob, lengths)
                assert ours == cdr.odometry(position, velocity, euler, rates, stamp, frames, frame)
    blob, lengths = cdr.odometry_packed(position, velocity, euler, rates, stamps, children)
    for i, message in enumerate(split_blob(blob, lengths)):
        if n < 100 or i % 37 == 0 or i >= n - attackers:
            assert_encodes(message, codecs.odometry_from_state(position[i], velocity[i], euler[i], rates[i],
                                                               stamps[i], children[i]))


def test_odometry_packed_copies_runs_or_masks_and_rejects_bad_input():
    """Few runs of equal-length headers are copied run by run, many (alternating widths) through the mask:
    both the list encoder's bytes. Bad input raises as cdr.odometry does."""
    rng = np.random.default_rng(3)
    n = 500
    position, velocity, euler, rates = random_states(rng, n)
    ordered = [names.base_link(k) for k in range(n)]
    alternating = [names.base_link(7 if k % 2 else 1234) for k in range(n)]
    for frames, masked in ((ordered, False), (alternating, True), (FRAMES * 3, False)):
        rows = len(frames)
        args = (position[:rows], velocity[:rows], euler[:rows], rates[:rows], 1.25, frames)
        layout = cdr._odometry_layout(names.WORLD_FRAME, tuple(frames), rows)
        assert (layout.runs is None) == masked
        assert split_blob(*cdr.odometry_packed(*args)) == cdr.odometry(*args)
    ones, zeros = np.ones((2, 3)), np.zeros((2, 3))
    for bad in ((ones, np.ones((3, 3)), zeros, zeros, 1.0, "f"), (ones, ones, zeros, zeros, 1.0, ["f"]),
                (ones, ones, zeros, zeros, -1.0, "f"), (ones, ones, zeros, zeros, [1.0], "f"),
                (ones, ones, zeros, zeros, 1.0, "a\x00b"), (ones, ones, zeros, zeros, float("nan"), "f")):
        for encoder in (cdr.odometry, cdr.odometry_packed):
            with pytest.raises(ValueError):
                encoder(*bad)


@pytest.mark.parametrize("n", [0, 1, 27, 1000])
def test_twist_stamped_packed_is_the_list_encoder_and_serialize_message(n):
    rng = np.random.default_rng(200 + n)
    v = rng.normal(0.0, 10.0, (n, 3))
    v[:2] = np.array([[0.0, -0.0, 5e-324], [np.nan, np.inf, -1e308]])[:min(n, 2)]
    stamps = rng.uniform(0.0, 1e5, n)
    for stamp in (7.0, stamps, codecs.stamp_from_seconds(3.5)):
        for frame in (names.WORLD_FRAME, *FRAMES[:6]):
            blob, lengths = cdr.twist_stamped_packed(v, stamp, frame)
            assert len(lengths) == n
            assert split_blob(blob, lengths) == cdr.twist_stamped(v, stamp, frame)
    for i, message in enumerate(split_blob(*cdr.twist_stamped_packed(v, stamps))):
        if i >= 2 and (n < 100 or i % 37 == 0):
            assert_encodes(message, codecs.twist_stamped(v[i], stamps[i]))
    with pytest.raises(ValueError):
        cdr.twist_stamped_packed(v, np.ones(n + 1))


def test_stamp_rows_are_the_per_row_stamps():
    """The vectorised stamps are stamp_bytes of each (floats, ints, NumPy scalars, Times, rounding ties) and
    refuse what it refuses."""
    rng = np.random.default_rng(9)
    floats = np.concatenate([rng.uniform(0.0, 2**31 - 1, 500), rng.uniform(0.0, 10.0, 500).round(9),
                             [0.0, -0.0, 0.5e-9, 1.5e-9, 2.5e-9, 1e-9, 0.2, 96.2, 2**31 - 1.0, 2**31 - 1e-6,
                              5e-324, 4.9999999995]])
    cases = [floats, floats.tolist(), floats[500:1000].astype(np.float32), rng.integers(0, 2**31, 50),
             [int(x) for x in rng.integers(0, 2**31, 50)], [np.float32(1.1), 2, np.int64(3)],
             [codecs.stamp_from_seconds(x) for x in floats[:20]], [True, False]]
    for stamps in cases:
        ours = cdr._stamp_rows(stamps, len(stamps))
        assert ours.shape == (len(stamps), 8)
        assert ours.tobytes() == b"".join(cdr._row_stamps(stamps, len(stamps)))
    for one in (3.25, 7, np.float64(1.5), codecs.stamp_from_seconds(2.0)):
        assert cdr._stamp_rows(one, 4).tobytes() == cdr.stamp_bytes(one)
    assert cdr._stamp_rows([], 0).shape == (0, 8)
    for bad in ([1.0, -1e-12], [np.nan], [np.inf], [2.0**31], [2**31 - 0.4e-9], [1e300], [2**40]):
        with pytest.raises(ValueError):
            cdr._stamp_rows(bad, len(bad))
        with pytest.raises((ValueError, OverflowError)):  # stamp_parts: int(round(inf)) for 1e300 s
            cdr._row_stamps(bad, len(bad))
    with pytest.raises(ValueError):
        cdr._stamp_rows([1.0, 2.0], 3)


def extreme_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """States with angles of every size (±0, multiples of π, huge, subnormal) and velocities up to 1e300."""
    position, velocity, euler, rates = random_states(rng, n)
    pick = rng.integers(0, 6, (n, 3))
    choices = [rng.uniform(-1e3, 1e3, (n, 3)), rng.choice([0.0, -0.0], (n, 3)),
               rng.integers(-8, 9, (n, 3)) * np.pi / 2, rng.uniform(-1e17, 1e17, (n, 3)),
               rng.choice([5e-324, -5e-324, 1e-310, 2.2e-308], (n, 3)), euler]
    euler = np.choose(pick, choices)
    with np.errstate(over="ignore", invalid="ignore"):  # some rows overflow to inf (and inf * 0 = NaN)
        velocity = velocity * 10.0 ** rng.integers(-300, 300, (n, 1)) * (rng.random((n, 3)) < 0.9)
    return position, velocity, euler, rates


@pytest.mark.parametrize("n", [0, 1, 2, 27, 1000])
def test_odometry_fields_is_its_oracle_bit_for_bit(n, monkeypatch):
    """The compiled pass gives the oracle's doubles (bit patterns, so signs of zero too) on random and extreme
    states, kinematic zeros, zero columns, strided inputs; with a non-finite value it gives the oracle's too."""
    monkeypatch.setattr(cdr, "COMPILED_ODOMETRY_MIN_ROWS", 1)  # the compiled pass for every size
    rng = np.random.default_rng(n)
    for round_ in range(6):
        position, velocity, euler, rates = (random_states if round_ < 2 else extreme_states)(rng, n)
        if round_ == 1:
            euler[:] = rng.choice([0.0, -0.0], (n, 3))
        if round_ == 3:
            euler[:, :2] = 0.0
        if round_ == 4:  # strided columns of a wider state
            wide = rng.normal(0.0, 3.0, (n, 12))
            position, velocity, euler, rates = wide[:, 0:3], wide[:, 3:6], wide[:, 6:9], wide[:, 9:12]
        if round_ == 5 and n:  # non-finite values: the oracle's NaN patterns
            for column in (position, velocity, euler, rates):
                column[rng.random((n, 3)) < 0.05] = rng.choice([np.nan, np.inf, -np.inf])
        ours = cdr.odometry_fields(position, velocity, euler, rates)
        oracle = cdr.odometry_fields_oracle(position, velocity, euler, rates)
        assert ours.shape == oracle.shape == (n, cdr.ODOMETRY_DOUBLES)
        assert ours.tobytes() == oracle.tobytes()  # the bit patterns: signs of zero and NaN payloads too
        assert np.array_equal(ours, oracle, equal_nan=True)
        blob, lengths = cdr.odometry_packed(position, velocity, euler, rates, 1.0, "c")
        assert split_blob(blob, lengths) == cdr.odometry(position, velocity, euler, rates, 1.0, "c")


def test_odometry_fields_takes_the_compiled_pass_unless_something_is_not_finite(monkeypatch):
    """From COMPILED_ODOMETRY_MIN_ROWS rows the compiled pass (the oracle only for a non-finite value); below it
    the oracle."""
    rng = np.random.default_rng(4)
    n = cdr.COMPILED_ODOMETRY_MIN_ROWS
    state = random_states(rng, n)
    expected = cdr.odometry_fields_oracle(*state)
    calls = []
    oracle = cdr.odometry_fields_oracle
    monkeypatch.setattr(cdr, "odometry_fields_oracle", lambda *a: calls.append(len(a[0])) or oracle(*a))
    assert cdr.odometry_fields(*state).tobytes() == expected.tobytes() and not calls
    state[1][7, 2] = np.nan
    assert cdr.odometry_fields(*state).tobytes() == oracle(*state).tobytes() and calls == [n]
    small = [column[:n - 1] for column in state]
    assert cdr.odometry_fields(*small).tobytes() == oracle(*small).tobytes() and calls == [n, n - 1]


def test_trigonometry_skips_only_exact_zeros():
    """NumPy's cos(±0) = 1 and sin(±0) = ±0 (what _cos_sin relies on), and _cos_sin is np.cos / np.sin bit for bit
    with any columns zero, subnormal or NaN."""
    zeros = np.array([0.0, -0.0])
    assert np.cos(zeros).tolist() == [1.0, 1.0] and np.signbit(np.sin(zeros)).tolist() == [False, True]
    rng = np.random.default_rng(8)
    for n in (0, 1, 5, 1000):
        for mask in range(64):
            angles = rng.uniform(-10.0, 10.0, (n, 6))
            for j in range(6):
                if mask >> j & 1:
                    angles[:, j] = rng.choice([0.0, -0.0, 5e-324, np.nan], n, p=[0.5, 0.47, 0.02, 0.01]) \
                        if j % 2 else rng.choice([0.0, -0.0], n)
            cos, sin = cdr._cos_sin(angles)
            assert cos.tobytes() == np.cos(angles).tobytes() and sin.tobytes() == np.sin(angles).tobytes()


def test_engine_bag_batches_write_packed_blobs(tmp_path, monkeypatch):
    """With batch (the default) the odometry and commands go to write_packed, one blob a step each; the bag is
    the per-message one's (batch=False), record for record."""
    from fishuav_msgs_py.recording import BagWriter

    packed = []
    original = BagWriter.write_packed
    monkeypatch.setattr(BagWriter, "write_packed",
                        lambda self, topics, type_name, *a, **k: packed.append(type_name)
                        or original(self, topics, type_name, *a, **k))
    ids = np.array([0, 5, 12, 130, 7])
    n = len(ids)
    bags = {}
    for batch in (True, False):
        rng = np.random.default_rng(12)
        bag = EngineBag(tmp_path / f"bag_{batch}", 10.0, np.zeros(3), batch=batch)
        for step in range(3):
            t = 0.1 * step
            state = dict(zip(("position", "velocity", "euler", "body_rates"), random_states(rng, n), strict=True))
            attacker = (rng.normal(0.0, 9.0, (2, 3)), rng.normal(0.0, 1.0, (2, 3)))
            bag.write_state(t, ids, state, attacker)
            adjacency = rng.random((n, n)) < 0.5
            bag.write_decisions(t, ids, rng.normal(0.0, 3.0, (n, 3)), state["position"], np.ones(n, dtype=int),
                                adjacency | adjacency.T, state["position"] + 1.0, None, attacker[0])
        bag.close()
        bags[batch] = bag_records(tmp_path / f"bag_{batch}")
        if batch:
            assert packed == [cdr.ODOMETRY, cdr.TWIST_STAMPED] * 3
            packed.clear()
    assert not packed
    assert bags[True] == bags[False] and len(bags[True][1]) == 3 * (1 + 7 + 5 + 1)


def test_cdr_imports_numba_only_where_odometry_is_encoded():
    """The compiled pass is imported at the first Odometry, not with the module (which adds no numba import of
    its own to what imports it)."""
    import subprocess
    import sys

    code = ("import sys; import fishuav_msgs_py.cdr as cdr; "
            "assert 'numba' not in sys.modules, 'numba imported'; "
            "import numpy as np; cdr.odometry_fields(*[np.ones((cdr.COMPILED_ODOMETRY_MIN_ROWS - 1, 3))] * 4); "
            "assert 'numba' not in sys.modules, 'numba imported for a small fleet'; "
            "cdr.odometry_fields(*[np.ones((cdr.COMPILED_ODOMETRY_MIN_ROWS, 3))] * 4); "
            "assert 'numba' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
