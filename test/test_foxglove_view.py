"""fishuav_swarm.viz.foxglove_view: a live Foxglove WebSocket server on 127.0.0.1, read by a real client.

The client speaks the Foxglove WebSocket protocol (subprotocol ``foxglove.sdk.v1``, the one foxglove-sdk
0.30 accepts): JSON ``serverInfo`` / ``advertise`` from the server, a JSON ``subscribe`` from us, then
binary message frames ``0x01 | subscription id u32 LE | log time u64 LE | protobuf payload``. The payload
is decoded with the few lines of protobuf wire format in ``foxglove_protobuf`` (no protobuf package needed).
Skipped when foxglove-sdk or websockets is not installed.
"""

from __future__ import annotations

import importlib
import json
import math
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_protobuf import (
    ENTITY_CUBES,
    ENTITY_FRAME_ID,
    ENTITY_LINES,
    ENTITY_SPHERES,
    LINE_POINTS,
    PRIMITIVE_COLOR,
    PRIMITIVE_SIZE,
    color,
    decode_scene,
    fields,
    vector,
)

SUBPROTOCOL = "foxglove.sdk.v1"
TIMEOUT_S = 5.0  # bound of every wait in this file
STAMP = 42.5
IDS = [0, 3, 7, 8, 11]
POSITIONS = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0], [10.0, 2.0, 11.0], [0.0, 6.0, 9.0], [4.0, 4.0, 10.0]])
ZONES = np.array([1, 2, 3, 4, 1])
TARGET = np.array([100.0, 50.0, 10.0])
ATTACKER = np.array([20.0, 20.0, 10.0])
R_P = 10.0
EDGES = [(0, 1), (1, 2), (0, 3), (3, 4)]
FOOD = POSITIONS + np.array([90.0, 45.0, 0.0])
ATTACKER_EST = np.tile(ATTACKER, (5, 1))
SCENE = (IDS, POSITIONS, ZONES, TARGET, ATTACKER, R_P, EDGES, FOOD, ATTACKER_EST)

@pytest.fixture
def fox():
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install foxglove-sdk==0.30.3)")
    return importlib.import_module("fishuav_swarm.viz.foxglove_view")


@pytest.fixture
def client_lib():
    return pytest.importorskip("websockets.sync.client", reason="websockets is not installed (pip install websockets)")


@pytest.fixture
def view(fox):
    v = fox.FoxgloveView(port=0)  # a free port
    try:
        yield v
    finally:
        v.close()


def test_field_numbers_match_the_sdk_encoder(fox):
    m = sys.modules["foxglove.messages"]
    probe = m.SceneUpdate(deletions=[m.SceneEntityDeletion(id="gone")],
                          entities=[m.SceneEntity(frame_id="world", id="e", spheres=[m.SpherePrimitive(
                              size=m.Vector3(x=1.0, y=2.0, z=3.0), color=m.Color(r=0.5, a=1.0))])])
    entities, deleted = decode_scene(probe.encode())
    assert deleted == ["gone"]
    assert entities["e"][ENTITY_FRAME_ID] == [b"world"]
    sphere = fields(entities["e"][ENTITY_SPHERES][0])
    assert vector(sphere[PRIMITIVE_SIZE][0]) == (1.0, 2.0, 3.0)
    assert color(sphere[PRIMITIVE_COLOR][0]) == (0.5, 0.0, 0.0, 1.0)


# ----------------------------------------------------------------------------------------------
# a client

class Client:
    def __init__(self, ws) -> None:
        self.ws = ws  # a websockets.sync.client.ClientConnection
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel

    def handshake(self, topics: set[str]) -> None:
        """Read JSON until serverInfo and the advertisement of every topic in ``topics`` arrived."""
        deadline = time.monotonic() + TIMEOUT_S
        while self.server_info is None or not topics <= set(self.channels):
            message = self.ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
            assert isinstance(message, str), "binary frame before subscribing"
            op = json.loads(message)
            if op["op"] == "serverInfo":
                self.server_info = op
            elif op["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in op["channels"]})

    def subscribe(self, subscription_id: int, topic: str) -> None:
        channel_id = self.channels[topic]["id"]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": subscription_id,
                                                                       "channelId": channel_id}]}))

    def next_binary(self, publish, subscription_id: int) -> tuple[int, bytes]:
        """Call ``publish()`` until a message frame of ``subscription_id`` arrives; (log time, payload)."""
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline:
            publish()  # the subscription may reach the server after the first publish: repeat
            try:
                message = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(message, bytes) and message[0] == 0x01:
                opcode, sub, log_time = struct.unpack_from("<BIQ", message)
                if sub == subscription_id:
                    return log_time, message[13:]
        raise AssertionError(f"no message for subscription {subscription_id} within {TIMEOUT_S} s")


@pytest.fixture
def client(view, client_lib):
    with client_lib.connect(view.url, subprotocols=[SUBPROTOCOL], open_timeout=TIMEOUT_S, close_timeout=0.5,
                            max_size=None) as ws:
        yield Client(ws)


# ----------------------------------------------------------------------------------------------

def test_binds_loopback_only(view, fox):
    assert view.host == fox.HOST == "127.0.0.1"
    assert view.url == f"ws://127.0.0.1:{view.port}" and view.port > 0
    proc = Path("/proc/net/tcp")
    if not proc.exists():
        pytest.skip("no /proc/net/tcp to read the listening address from")
    listening = [line.split()[1] for line in proc.read_text().splitlines()[1:]
                 if line.split()[3] == "0A" and int(line.split()[1].split(":")[1], 16) == view.port]
    assert listening == [f"0100007F:{view.port:04X}"]  # 127.0.0.1 (little-endian hex), no 0.0.0.0 socket
    tcp6 = Path("/proc/net/tcp6")
    if tcp6.exists():
        assert not [line for line in tcp6.read_text().splitlines()[1:]
                    if line.split()[3] == "0A" and int(line.split()[1].split(":")[1], 16) == view.port]


def test_client_receives_the_scene(view, client, fox):
    client.handshake({fox.SCENE_CHANNEL, fox.POSES_CHANNEL})
    assert client.ws.subprotocol == SUBPROTOCOL
    assert "foxglove-sdk" in client.server_info["metadata"]["fg-library"]
    scene_channel = client.channels[fox.SCENE_CHANNEL]
    assert scene_channel["schemaName"] == "foxglove.SceneUpdate"
    assert scene_channel["encoding"] == "protobuf"
    assert client.channels[fox.POSES_CHANNEL]["schemaName"] == "foxglove.PosesInFrame"

    client.subscribe(1, fox.SCENE_CHANNEL)
    log_time, payload = client.next_binary(lambda: view.publish(STAMP, *SCENE), 1)
    assert log_time == int(STAMP * 1e9)  # simulated time
    entities, deleted = decode_scene(payload)
    assert deleted == []
    assert set(entities) == {*(f"uav/{k}" for k in IDS), "attacker", "target", "edges", "estimates/food",
                             "estimates/attacker"}
    assert all(e[ENTITY_FRAME_ID] == [b"world"] for e in entities.values())
    markers = sys.modules["fishuav_msgs_py.markers"]
    for k, zone in zip(IDS, ZONES, strict=True):
        (sphere,) = [fields(s) for s in entities[f"uav/{k}"][ENTITY_SPHERES]]
        assert vector(sphere[PRIMITIVE_SIZE][0]) == pytest.approx((0.6, 0.6, 0.6))
        assert color(sphere[PRIMITIVE_COLOR][0]) == pytest.approx(markers.ZONE_COLORS[int(zone)])
    attacker = entities["attacker"]
    assert len(attacker[ENTITY_CUBES]) == 1
    sizes = sorted(vector(fields(s)[PRIMITIVE_SIZE][0])[0] for s in attacker[ENTITY_SPHERES])
    assert sizes == pytest.approx([2 * R_P, 4 * R_P])  # diameters of the r_p and 2 r_p spheres
    (edges,) = [fields(line) for line in entities["edges"][ENTITY_LINES]]
    assert len(edges[LINE_POINTS]) == 2 * len(EDGES)
    assert len(entities["estimates/food"][ENTITY_SPHERES]) == len(IDS)

    # UAV 7 (row 2) vanishes, so does the attacker: both are deleted by id
    keep = [0, 1, 3, 4]
    log_time, payload = client.next_binary(
        lambda: view.publish(STAMP + 0.5, [IDS[r] for r in keep], POSITIONS[keep], ZONES[keep], TARGET, None, R_P,
                             [(0, 1)], FOOD[keep], ATTACKER_EST[keep]), 1)
    entities, deleted = decode_scene(payload)
    assert log_time == int((STAMP + 0.5) * 1e9)
    assert deleted == ["attacker", "uav/7"]
    assert "uav/7" not in entities and "attacker" not in entities and "uav/8" in entities


def test_client_receives_the_poses(view, client, fox):
    client.handshake({fox.POSES_CHANNEL})
    client.subscribe(5, fox.POSES_CHANNEL)
    log_time, payload = client.next_binary(lambda: view.publish(STAMP, *SCENE), 5)
    poses = fields(payload)  # PosesInFrame: timestamp 1, frame_id 2, poses 3; Pose: position 1
    assert poses[2] == [b"world"]
    positions = [vector(fields(p)[1][0]) for p in poses[3]]
    assert np.array(positions) == pytest.approx(POSITIONS)


def test_publish_never_blocks_on_a_stalled_client(view, client, fox):
    client.handshake({fox.SCENE_CHANNEL})
    client.subscribe(1, fox.SCENE_CHANNEL)
    client.next_binary(lambda: view.publish(0.0, *SCENE), 1)
    # the client now stops reading; the SDK queues (bounded, dropping the oldest) instead of blocking us
    n = 2000
    start = time.monotonic()
    for step in range(n):
        view.publish(step * 0.01, *SCENE)
    elapsed = time.monotonic() - start
    assert elapsed < TIMEOUT_S, f"{n} publishes took {elapsed:.2f} s"


def test_publish_without_clients_and_after_close(fox):
    v = fox.FoxgloveView(port=0)
    try:
        start = time.monotonic()
        for step in range(200):
            v.publish(step * 0.1, *SCENE)
        assert time.monotonic() - start < TIMEOUT_S
    finally:
        v.close()
    v.close()  # idempotent
    v.publish(1.0, *SCENE)  # a no-op after close
    with pytest.raises(ValueError):
        v.publish(math.nan, *SCENE)


def test_port_in_use_raises(view, fox):
    with pytest.raises(RuntimeError, match="bind"):  # the SDK's FoxgloveError
        fox.FoxgloveView(port=view.port)


def test_missing_sdk_gives_an_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # makes `import foxglove` fail
    monkeypatch.delitem(sys.modules, "fishuav_swarm.viz.foxglove_view", raising=False)
    with pytest.raises(ImportError, match=r"pip install foxglove-sdk==0\.30\.3"):
        importlib.import_module("fishuav_swarm.viz.foxglove_view")


ENTITY_CYLINDERS = 10
CYLINDER_BOTTOM_SCALE, CYLINDER_TOP_SCALE, CYLINDER_COLOR = 3, 4, 5
LINE_TYPE = 1  # LinePrimitive.type: LINE_STRIP = 0 (the default, not on the wire), LINE_LIST = 2


def test_obstacles_and_the_target_path_are_drawn_and_deleted(view, client, fox):
    from fishuav_swarm.core import obstacles as obs

    o = obs.combine(obs.cylinder("p1", (25.0, 25.0), 2.0, -100.0, 100.0), obs.sphere("ball", (35.0, 30.0, 30.0), 3.0),
                    obs.box("slab", (30.0, 40.0, -50.0), (45.0, 41.0, 100.0)))
    path = np.array([[100.0, 40.0, 10.0], [100.0, 45.0, 10.0], [100.0, 50.0, 10.0]])
    client.handshake({fox.SCENE_CHANNEL})
    client.subscribe(1, fox.SCENE_CHANNEL)
    _, payload = client.next_binary(lambda: view.publish(STAMP, *SCENE, obstacles=o, target_path=path), 1)
    entities, deleted = decode_scene(payload)
    assert {"obstacles/0", "obstacles/1", "obstacles/2", "target_path"} <= set(entities) and not deleted
    markers = sys.modules["fishuav_msgs_py.markers"]
    (cylinder,) = [fields(c) for c in entities["obstacles/0"][ENTITY_CYLINDERS]]
    assert vector(cylinder[PRIMITIVE_SIZE][0]) == pytest.approx((4.0, 4.0, 200.0))
    assert cylinder[CYLINDER_BOTTOM_SCALE] == cylinder[CYLINDER_TOP_SCALE] == [1.0]  # a cylinder, not a cone
    assert color(cylinder[CYLINDER_COLOR][0]) == pytest.approx(markers.OBSTACLE_COLOR)
    (ball,) = [fields(c) for c in entities["obstacles/1"][ENTITY_SPHERES]]
    assert vector(ball[PRIMITIVE_SIZE][0]) == pytest.approx((6.0, 6.0, 6.0))
    (slab,) = [fields(c) for c in entities["obstacles/2"][ENTITY_CUBES]]
    assert vector(slab[PRIMITIVE_SIZE][0]) == pytest.approx((15.0, 1.0, 150.0))
    slab_position = vector(fields(slab[1][0])[1][0])  # pose 1 -> position 1
    assert slab_position == pytest.approx((37.5, 40.5, 25.0))
    (line,) = [fields(raw) for raw in entities["target_path"][ENTITY_LINES]]
    assert line.get(LINE_TYPE, [0]) == [0] and len(line[LINE_POINTS]) == 3  # a line strip through the path

    _, payload = client.next_binary(lambda: view.publish(STAMP + 0.5, *SCENE), 1)
    entities, deleted = decode_scene(payload)
    assert deleted == ["obstacles/0", "obstacles/1", "obstacles/2", "target_path"]
    assert not [e for e in entities if e.startswith("obstacles/") or e == "target_path"]
