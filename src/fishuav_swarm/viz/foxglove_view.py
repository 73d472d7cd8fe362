"""Live Foxglove view of the swarm: a foxglove-sdk WebSocket server on 127.0.0.1 only.

Open it in Foxglove with *Open connection* → ``ws://127.0.0.1:<port>`` (subprotocol ``foxglove.sdk.v1``,
which foxglove-sdk 0.30 speaks; it is the ``foxglove.websocket.v1`` protocol under a new name). Channels:

* ``/swarm/scene`` (:data:`SCENE_CHANNEL`), ``foxglove.SceneUpdate``: the scene of
  :mod:`fishuav_msgs_py.markers` as scene entities: ``uav/<k>`` (a sphere coloured by zone),
  ``attacker`` (a cube and the translucent spheres of radius r_p and 2 r_p), ``target`` (a green ×),
  ``edges`` (one line list), ``estimates/food`` and ``estimates/attacker`` (small spheres, one per UAV
  estimate; with K attackers ``attacker`` and ``estimates/attacker`` are attacker 0's, ``attacker_<j>`` and
  ``estimates/attacker_<j>`` attacker j's, each in its colours (``fishuav_msgs_py.markers.attacker_colors``)),
  ``obstacles/<row>`` (SPEC §8.2: a translucent grey cylinder, sphere or cube of the obstacle's
  real size, when ``obstacles`` are given) and ``target_path`` (SPEC §8.1: a thin green line strip through
  the moving target's past positions, when a path is given). Entities no longer drawn are deleted by id.
* ``/swarm/poses`` (:data:`POSES_CHANNEL`), ``foxglove.PosesInFrame``: the UAV positions in ``world``, in
  the order of ``uav_ids`` (orientation identity: the view is given positions only).

Every message is stamped with the simulated time (entity timestamps and the log time), so the Foxglove
timeline shows simulated seconds.

It never blocks the caller: ``publish`` builds the messages and hands them to the SDK, whose server runs
on its own threads (a tokio runtime) and keeps a bounded queue per client that drops the oldest data
message when a client is slow; with no subscribed client ``publish`` returns without building anything.
The server binds 127.0.0.1 only (the host is not a parameter).

foxglove-sdk is an optional dependency: ``pip install foxglove-sdk==0.30.3``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

try:
    import foxglove
    from foxglove.channels import PosesInFrameChannel, SceneUpdateChannel
    from foxglove.messages import (
        Color,
        CubePrimitive,
        CylinderPrimitive,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        Pose,
        PosesInFrame,
        Quaternion,
        SceneEntity,
        SceneEntityDeletion,
        SceneEntityDeletionType,
        SceneUpdate,
        SpherePrimitive,
        Timestamp,
        Vector3,
    )
except ImportError as exc:  # pragma: no cover - exercised only without the optional dependency
    raise ImportError(
        "fishuav_swarm.viz.foxglove_view needs the optional foxglove-sdk package; install it into this "
        "environment with `pip install foxglove-sdk==0.30.3`") from exc

from fishuav_msgs_py import markers
from fishuav_msgs_py.names import WORLD_FRAME

HOST = "127.0.0.1"  # the only address the view binds
DEFAULT_PORT = 8765  # Foxglove's usual WebSocket port
SCENE_CHANNEL = "/swarm/scene"
POSES_CHANNEL = "/swarm/poses"
SERVER_NAME = "fishuav"

UAV_ENTITY_PREFIX = "uav/"
ATTACKER_ENTITY = "attacker"
TARGET_ENTITY = "target"
EDGES_ENTITY = "edges"
FOOD_ESTIMATES_ENTITY = "estimates/food"
ATTACKER_ESTIMATES_ENTITY = "estimates/attacker"
OBSTACLE_ENTITY_PREFIX = "obstacles/"
TARGET_PATH_ENTITY = "target_path"


class FoxgloveView:
    """A Foxglove WebSocket server on 127.0.0.1:``port`` showing the swarm scene (``port=0``: a free port)."""

    def __init__(self, port: int = DEFAULT_PORT) -> None:
        self._context = foxglove.Context()  # private: channels of two views (or other SDK users) never mix
        # RuntimeError (FoxgloveError) when the port is taken
        self._server = foxglove.start_server(name=SERVER_NAME, host=HOST, port=port, context=self._context)
        self._scene = SceneUpdateChannel(SCENE_CHANNEL, context=self._context)
        self._poses = PosesInFrameChannel(POSES_CHANNEL, context=self._context)
        self._shown: frozenset[str] = frozenset()  # entity ids of the last SceneUpdate sent
        self.host = HOST
        self.port: int = self._server.port  # the bound port (the free one picked when port=0)
        self._closed = False

    @property
    def url(self) -> str:
        """The WebSocket address to open in Foxglove."""
        return f"ws://{self.host}:{self.port}"

    def publish(self, stamp_s: float, uav_ids: Sequence[int], uav_positions: np.ndarray, zones: np.ndarray,
                target: np.ndarray, attacker_position: np.ndarray | None, attacker_radius: float,
                edges: Iterable[tuple[int, int]], food_estimates: np.ndarray | None = None,
                attacker_estimates: np.ndarray | None = None, *, obstacles: object = None,
                target_path: np.ndarray | None = None) -> None:
        """Log the scene at simulated time ``stamp_s`` (arguments as :func:`fishuav_msgs_py.markers.scene_markers`).

        Inputs are validated as there (ValueError). Does nothing after :meth:`close`, and builds nothing
        while no client subscribes to a channel.
        """
        s = markers.scene(stamp_s, uav_ids, uav_positions, zones, target, attacker_position, attacker_radius,
                          edges, food_estimates, attacker_estimates, obstacles=obstacles, target_path=target_path)
        if self._closed:
            return
        log_time = int(round(s.stamp_s * 1e9))
        stamp = Timestamp(log_time // 1_000_000_000, log_time % 1_000_000_000)
        if self._scene.has_sinks():
            update = scene_update(s, stamp, self._shown)
            self._scene.log(update, log_time=log_time)
            self._shown = frozenset(entity_ids(s))
        if self._poses.has_sinks():
            poses = PosesInFrame(timestamp=stamp, frame_id=WORLD_FRAME, poses=[_pose(p) for p in s.uav_positions])
            self._poses.log(poses, log_time=log_time)

    def close(self) -> None:
        """Stop the server and close the channels (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._server.stop()
        self._scene.close()
        self._poses.close()

    def __enter__(self) -> FoxgloveView:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def attacker_entity(j: int) -> str:
    """The entity id of attacker ``j``: ``attacker`` for attacker 0 (as with one attacker), ``attacker_<j>``."""
    return ATTACKER_ENTITY if j == 0 else f"{ATTACKER_ENTITY}_{j}"


def attacker_estimates_entity(j: int) -> str:
    """The entity id of the estimates of attacker ``j``: ``estimates/attacker``, ``estimates/attacker_<j>``."""
    return ATTACKER_ESTIMATES_ENTITY if j == 0 else f"{ATTACKER_ESTIMATES_ENTITY}_{j}"


def entity_ids(s: markers.Scene) -> list[str]:
    """The ids of the scene entities :func:`scene_update` draws for scene ``s``."""
    ids = [f"{UAV_ENTITY_PREFIX}{k}" for k in s.uav_ids]
    ids += [attacker_entity(j) for j in range(len(s.attacker_positions))]
    ids += [TARGET_ENTITY, EDGES_ENTITY]
    if s.food_estimates is not None:
        ids.append(FOOD_ESTIMATES_ENTITY)
    if s.attacker_estimates is not None:
        ids += [attacker_estimates_entity(j) for j in range(s.attacker_estimates.shape[1])]
    if s.obstacles is not None:
        ids += [f"{OBSTACLE_ENTITY_PREFIX}{row}" for row in range(len(s.obstacles.kind))]
    if s.target_path is not None:
        ids.append(TARGET_PATH_ENTITY)
    return ids


def scene_update(s: markers.Scene, stamp: Timestamp, previous: Iterable[str] = ()) -> SceneUpdate:
    """The SceneUpdate of scene ``s``: its entities, plus deletions of the ``previous`` ids not drawn now."""

    def entity(entity_id: str, **primitives: list) -> SceneEntity:
        return SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id=entity_id, frame_locked=False, **primitives)

    entities = [entity(f"{UAV_ENTITY_PREFIX}{k}",
                       spheres=[_sphere(p, markers.UAV_DIAMETER, markers.ZONE_COLORS[int(z)])])
                for k, p, z in zip(s.uav_ids, s.uav_positions, s.zones, strict=True)]
    r = s.attacker_radius
    for j, a in enumerate(s.attacker_positions):
        colors = markers.attacker_colors(j)
        body = CubePrimitive(pose=_pose(a), size=_size(markers.ATTACKER_SIZE), color=_color(colors.body))
        entities.append(entity(
            attacker_entity(j), cubes=[body],
            spheres=[_sphere(a, 2.0 * r, colors.danger), _sphere(a, 4.0 * r, colors.warning)]))
    entities.append(entity(TARGET_ENTITY, lines=[_line_list(markers.target_cross(s.target), markers.TARGET_LINE_WIDTH,
                                                            markers.TARGET_COLOR)]))
    entities.append(entity(EDGES_ENTITY, lines=[_line_list(s.uav_positions[s.edges.reshape(-1)],
                                                           markers.EDGE_LINE_WIDTH, markers.EDGE_COLOR)]))
    estimate_sets = []  # (entity id, (N, 3) estimates, colour)
    if s.food_estimates is not None:
        estimate_sets.append((FOOD_ESTIMATES_ENTITY, s.food_estimates, markers.FOOD_ESTIMATE_COLOR))
    if s.attacker_estimates is not None:
        estimate_sets += [(attacker_estimates_entity(j), s.attacker_estimates[:, j],
                           markers.attacker_colors(j).estimate) for j in range(s.attacker_estimates.shape[1])]
    for entity_id, estimates, color in estimate_sets:
        finite = estimates[np.all(np.isfinite(estimates), axis=1)]
        entities.append(entity(entity_id, spheres=[_sphere(p, markers.ESTIMATE_POINT_SIZE, color) for p in finite]))
    if s.obstacles is not None:
        centers, sizes = s.obstacles.poses_and_sizes()
        obstacle_color = _color(markers.OBSTACLE_COLOR)
        for row, (kind, center, size) in enumerate(zip(s.obstacles.kind, centers, sizes, strict=True)):
            extent = Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2]))
            if kind == markers.OBSTACLE_CYLINDER:  # foxglove cylinders stand along z, as RViz's
                shape = {"cylinders": [CylinderPrimitive(pose=_pose(center), size=extent, bottom_scale=1.0,
                                                         top_scale=1.0, color=obstacle_color)]}
            elif kind == markers.OBSTACLE_SPHERE:
                shape = {"spheres": [SpherePrimitive(pose=_pose(center), size=extent, color=obstacle_color)]}
            else:
                shape = {"cubes": [CubePrimitive(pose=_pose(center), size=extent, color=obstacle_color)]}
            entities.append(entity(f"{OBSTACLE_ENTITY_PREFIX}{row}", **shape))
    if s.target_path is not None:
        entities.append(entity(TARGET_PATH_ENTITY, lines=[_line_list(s.target_path, markers.TARGET_PATH_WIDTH,
                                                                     markers.TARGET_PATH_COLOR,
                                                                     LinePrimitiveLineType.LineStrip)]))
    shown = set(entity_ids(s))
    deletions = [SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.MatchingId, id=entity_id)
                 for entity_id in sorted(set(previous) - shown)]
    return SceneUpdate(deletions=deletions, entities=entities)


# ----------------------------------------------------------------------------------------------
# helpers

def _color(rgba: markers.RGBA) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(p: np.ndarray) -> Pose:
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _size(edge: float) -> Vector3:
    return Vector3(x=float(edge), y=float(edge), z=float(edge))


def _sphere(p: np.ndarray, diameter: float, rgba: markers.RGBA) -> SpherePrimitive:
    return SpherePrimitive(pose=_pose(p), size=_size(diameter), color=_color(rgba))


def _line_list(points: np.ndarray, width: float, rgba: markers.RGBA,
               line_type: LinePrimitiveLineType = LinePrimitiveLineType.LineList) -> LinePrimitive:
    return LinePrimitive(type=line_type, pose=_pose(np.zeros(3)), thickness=float(width),
                         scale_invariant=False, points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                                        for p in points], color=_color(rgba))
