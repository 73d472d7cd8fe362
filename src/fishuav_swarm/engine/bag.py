"""The reference engine's rosbag2 MCAP bag: the topics a ROS run would carry, with the codecs' field values.

Per step i (stamped t_i): ``/clock``, ``/uav_<k>/odom`` (the state at t_i), ``/uav_<k>/cmd_vel`` (the command
decided at step i), every attacker's ``/attacker/odom`` (``/attacker_<j>/odom``, SPEC §8.3) and
``/swarm/markers``; the final state closes the bag. Exchange, sensing and estimate records exist only in the
ROS graph (the engine passes them in memory).

The messages are CDR-encoded in bulk from the engine's arrays (:mod:`fishuav_msgs_py.cdr`): odometry, commands
and clock byte for byte what ``serialize_message`` makes of :func:`~fishuav_msgs_py.codecs.odometry_from_state`,
:func:`~fishuav_msgs_py.codecs.twist_stamped` and ``Clock`` (except that padding is zero, where rclpy leaves it
uninitialised), and the scene the MarkerArray :meth:`fishuav_msgs_py.markers.SceneMarkers.update` builds,
marker for marker (:func:`scene_marker_array`). Building rclpy message objects per agent per step cost three times
the engine's step; ``encoder="rclpy"`` still does that (the oracle, and a way back if the two ever disagree).
The first scene of every new kind (namespaces drawn, deletions or not) is checked against ``SceneMarkers``: on
a mismatch (``markers.py`` grew a marker this encoder does not know) the bag logs a warning and builds the
markers with ``SceneMarkers`` from then on.

The engine waits for the bag rather than lose messages: ``BagWriter.write`` never blocks and drops what finds
its queue full, and with N = 1000 a step is ~2000 messages that the MCAP writer thread takes longer to write
than the engine to make. So before each batch the bag waits while more than ``max_pending`` messages are still
queued (the writer's queue is made large enough for that plus the topic declarations).

``marker_every`` k writes ``/swarm/markers`` at every k-th step only (steps 0, k, 2k, ...; default 1, every
step): the scenes of the steps in between are not in the bag (odometry, commands and clock still are, every
step), so a viewer shows each scene for k Δt; ``marker_every=1`` writes them all. The target path is tracked at
every step all the same, and each array written deletes what the previous one *written* showed.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from fishuav_dynamics.core.vehicle import WorldRows, world_from_rows
from fishuav_msgs_py import cdr, codecs, markers, names, qos
from fishuav_msgs_py.markers import MarkerKey, Scene
from fishuav_msgs_py.recording import BagWriter
from fishuav_swarm.engine.bag_process import MAX_PENDING, check_options

LOG = logging.getLogger(__name__)

ODOMETRY = cdr.ODOMETRY
TWIST = cdr.TWIST_STAMPED
QUEUE_SIZE = 1_000_000  # the BagWriter's bound (queue items); never reached while the bag waits at MAX_PENDING
HOLD_ITEMS = 16  # BagWriter items (4 a step: clock, odometry, commands, scene) handed to its thread at once


class EngineBag:
    """Writes one reference-engine step at a time to ``bag_dir`` through a background writer.

    ``marker_every``: write ``/swarm/markers`` every k-th :meth:`write_decisions` (1: every step, the default).
    ``encoder``: ``"cdr"`` (bulk CDR from the arrays, the default) or ``"rclpy"`` (a message object per
    message through ``serialize_message``, as before; the same contents, slower).
    ``max_pending``: messages queued for the writer thread beyond which a step waits (see the module docstring).
    ``batch``: hand the writer a step's odometry and commands as one ``write_many`` each, and the writer thread
    its items ``HOLD_ITEMS`` at a time (the default), rather than one ``write`` per message, each handed over
    at once (the oracle; the same bag, byte for byte).
    """

    def __init__(self, bag_dir: str | Path, attacker_radius: float, target: np.ndarray, obstacles=None, *,
                 marker_every: int = 1, encoder: str = "cdr", max_pending: int = MAX_PENDING,
                 batch: bool = True) -> None:
        check_options(marker_every=marker_every, encoder=encoder, max_pending=max_pending)
        # the queue bound is a last resort: _wait_for_room keeps the backlog near max_pending messages (plus one
        # step's batch and the one-off topic declarations, which take queue slots too)
        self.writer = BagWriter(bag_dir, queue_size=QUEUE_SIZE, hold_items=HOLD_ITEMS if batch else 1)
        self.max_pending = int(max_pending)
        self.batch = bool(batch)
        self._submitted = self._done = 0  # messages given to the writer / known to be written (or dropped)
        self.scene = markers.SceneMarkers(track_target=True)  # draws a moving target's path (SPEC §8.1)
        self.obstacles = obstacles  # SPEC §8.2, drawn in every scene (None: none)
        self.attacker_radius, self.target = attacker_radius, np.asarray(target, dtype=float)
        self.marker_every, self.encoder = int(marker_every), encoder
        self.fast_markers = encoder == "cdr"  # False after a failed check (see the module docstring)
        self._decisions = 0
        self._checked: set[tuple] = set()
        self._odom_topics: dict[int, tuple[str, str]] = {}
        self._cmd_topics: dict[int, str] = {}
        self._last_odometry_names: tuple[tuple[bytes, int], tuple[list[str], list[str]]] | None = None
        self._last_command_topics: tuple[bytes, list[str]] | None = None

    def _wait_for_room(self, count: int) -> None:
        """Block until the writer thread has at most ``max_pending`` of our messages left (then queue ``count``)."""
        writer = self.writer
        if self._submitted - self._done > self.max_pending:
            writer.hand_over()  # what it holds counts as pending: the thread must have it to catch up
        while self._submitted - self._done > self.max_pending:  # _done only grows: no need to ask before
            self._done = writer.message_count + writer.dropped_total  # a sum over the topics
            pending = self._submitted - self._done
            if pending <= self.max_pending or writer.closed or writer.error is not None:
                break
            time.sleep(min(0.05, max(0.001, (pending - self.max_pending) * 20e-6)))  # ~20 µs per message
        self._submitted += count

    def _odometry_names(self, ids: np.ndarray, attackers: int) -> tuple[list[str], list[str]]:
        """The odometry topics and child frames of the UAVs ``ids`` then of ``attackers`` attackers (the lists of
        the last call again while the fleet is the same)."""
        key = (np.asarray(ids, dtype=np.int64).tobytes(), attackers)
        if self._last_odometry_names is not None and self._last_odometry_names[0] == key:
            return self._last_odometry_names[1]
        uavs = [self._uav(int(k)) for k in ids]
        topics = [topic for topic, _ in uavs] + [names.attacker_odom_topic(j) for j in range(attackers)]
        frames = [frame for _, frame in uavs] + [names.attacker_base_link(j) for j in range(attackers)]
        self._last_odometry_names = (key, (topics, frames))
        return topics, frames

    def _command_topics(self, ids: np.ndarray) -> list[str]:
        """The command topics of the UAVs ``ids`` (the last call's list again while the fleet is the same)."""
        key = np.asarray(ids, dtype=np.int64).tobytes()
        if self._last_command_topics is not None and self._last_command_topics[0] == key:
            return self._last_command_topics[1]
        topics = [self._cmd_topic(int(k)) for k in ids]
        self._last_command_topics = (key, topics)
        return topics

    def _uav(self, k: int) -> tuple[str, str]:
        entry = self._odom_topics.get(k)
        if entry is None:
            entry = self._odom_topics[k] = (names.odom_topic(k), names.base_link(k))
        return entry

    def write_state(self, t: float, ids: np.ndarray, state: dict[str, np.ndarray],
                    attacker: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Odometry of every alive UAV (``state`` from ``vehicles.world()`` rows = ids) and of each attacker
        (``attacker``: positions and velocities (K, 3))."""
        t_ns = _stamp_ns(t)
        put = self.writer.write
        k = 0 if attacker is None else np.asarray(attacker[0]).reshape(-1, 3).shape[0]
        topics, frames = self._odometry_names(ids, k)
        n = len(topics) - k
        self._wait_for_room(1 + len(topics))
        put(names.CLOCK, cdr.CLOCK, cdr.clock(t), t_ns, qos.CLOCK_QOS)
        columns = [state[key][:n] for key in ("position", "velocity", "euler", "body_rates")]
        if attacker is not None:  # the attackers' rows after the UAVs' (no attitude, no body rates)
            positions, velocities = (np.asarray(a, dtype=float).reshape(-1, 3) for a in attacker)
            attacker_rows = (positions, velocities, np.zeros((k, 3)), np.zeros((k, 3)))
            columns = [np.concatenate([c, a]) for c, a in zip(columns, attacker_rows, strict=True)]
        if not topics:
            return
        if self.encoder == "rclpy":
            data = [serialize_message(codecs.odometry_from_state(*(c[row] for c in columns), t, frames[row]))
                    for row in range(len(topics))]
        elif self.batch:  # the messages end to end, as one blob
            self.writer.write_packed(topics, ODOMETRY, *cdr.odometry_packed(*columns, t, frames), t_ns,
                                     qos.ODOM_QOS)
            return
        else:
            data = cdr.odometry(*columns, t, frames)
        self._put_many(topics, ODOMETRY, data, t_ns, qos.ODOM_QOS)

    def write_vehicles(self, t: float, ids: np.ndarray, vehicles: WorldRows,
                       attacker: tuple[np.ndarray, np.ndarray] | None) -> None:
        """:meth:`write_state` of the vehicles' raw rows (``vehicles.world_rows(ids)``, the alive UAVs'): their
        ``world()`` is computed here (:func:`~fishuav_dynamics.core.vehicle.world_from_rows`)."""
        self.write_state(t, ids, world_from_rows(vehicles), attacker)

    def write_decisions(self, t: float, ids: np.ndarray, commands: np.ndarray, positions: np.ndarray,
                        zone: np.ndarray, adjacency: np.ndarray | None, w_food: np.ndarray,
                        w_attacker: np.ndarray | None, attacker_position: np.ndarray | None,
                        wind: np.ndarray | None = None, target: np.ndarray | None = None,
                        edges: np.ndarray | None = None) -> None:
        """The commands of step i and (every ``marker_every``-th step) the scene markers, as the world node
        publishes them. ``edges``: the graph's links (E, 2), a < b, row-major (:func:`_edges` of ``adjacency``,
        e.g. ``WorldView.pairs.links`` stacked), which then stands in for ``adjacency`` (None: from it)."""
        t_ns = _stamp_ns(t)
        put = self.writer.write
        topics = self._command_topics(ids)
        due = self._decisions % self.marker_every == 0
        self._decisions += 1
        self._wait_for_room(len(topics) + due)
        if self.encoder == "rclpy":
            data = [serialize_message(codecs.twist_stamped(commands[row], t)) for row in range(len(topics))]
            self._put_many(topics, TWIST, data, t_ns, qos.COMMAND_QOS)
        elif self.batch and topics:
            self.writer.write_packed(topics, TWIST, *cdr.twist_stamped_packed(commands[:len(topics)], t), t_ns,
                                     qos.COMMAND_QOS)
        else:
            data = cdr.twist_stamped(commands[:len(topics)], t) if topics else []
            self._put_many(topics, TWIST, data, t_ns, qos.COMMAND_QOS)
        target = self.target if target is None else target
        edges = _edges(adjacency, len(topics)) if edges is None else _checked_edges(edges, len(topics))
        args = (t, ids, positions, zone, target, attacker_position, self.attacker_radius, edges, w_food,
                w_attacker, wind)
        if not self.fast_markers:
            if due:
                scene = self.scene.update(*args, obstacles=self.obstacles)
                put(names.MARKERS, cdr.MARKER_ARRAY, serialize_message(scene), t_ns, qos.STATE_QOS)
            elif self.scene.path is not None:
                self.scene.path.add(np.asarray(target, dtype=float))
            return
        # markers.scene validates everything; the edges (from the adjacency: rows in 0..N-1 by construction)
        # go in afterwards, as turning thousands of pairs into its list of tuples costs more than the encoding
        s = markers.scene(t, np.asarray(ids), *args[2:7], None, *args[8:], obstacles=self.obstacles)
        s = dataclasses.replace(s, edges=edges)
        if self.scene.path is not None:
            self.scene.path.add(s.target)
        if not due:
            return
        previous = self.scene.shown
        data, shown, kind = scene_marker_array(s, self.scene.target_path, previous, self.scene.frame_id)
        if kind not in self._checked:
            data = self._check(args, previous, data, kind)
        if self.fast_markers:
            self.scene.shown = shown
        put(names.MARKERS, cdr.MARKER_ARRAY, data, t_ns, qos.STATE_QOS)

    def _put_many(self, topics: list[str], type_name: str, data: list[bytes], t_ns: int, profile) -> None:
        """One step's messages of one type: one ``write_many`` (``batch=False``: ``write`` each, the oracle)."""
        if self.batch:
            self.writer.write_many(topics, type_name, data, t_ns, profile)
            return
        for topic, message in zip(topics, data, strict=True):
            self.writer.write(topic, type_name, message, t_ns, profile)

    def _cmd_topic(self, k: int) -> str:
        topic = self._cmd_topics.get(k)
        if topic is None:
            topic = self._cmd_topics[k] = names.cmd_vel_topic(k)
        return topic

    def _check(self, args: tuple, previous: frozenset[MarkerKey], data: bytes, kind: tuple) -> bytes:
        """Compare the CDR scene with what ``SceneMarkers`` builds; on a mismatch switch to ``SceneMarkers``."""
        reference = markers.SceneMarkers(self.scene.frame_id)
        reference.shown = previous
        built = reference.update(*args, obstacles=self.obstacles, target_path=self.scene.target_path)
        if deserialize_message(data, MarkerArray) == built:
            self._checked.add(kind)
            return data
        LOG.warning("bag %s: the CDR scene markers differ from SceneMarkers' (markers.py changed?); "
                    "building them with SceneMarkers from now on", self.writer.path)
        self.fast_markers = False
        self.scene.shown = reference.shown
        return serialize_message(built)

    def close(self) -> dict[str, int]:
        self.writer.close()
        return dict(self.writer.counts)


EDGE_WORDS_FROM = 128  # UAVs from which _edges scans the adjacency by 8-byte words


def _edges(adjacency: np.ndarray, n: int) -> np.ndarray:
    """(E, 2) the pairs (a < b) of the (N, N) ``adjacency``, row-major: :func:`_edges_oracle`'s, found by words.

    ``np.nonzero`` of a million booleans costs milliseconds; the graph is sparse, so the matrix is scanned as
    8-byte words (``flatnonzero`` of 125 000 words) and only the nonzero words are looked into. Below
    :data:`EDGE_WORDS_FROM` UAVs the oracle's ``np.nonzero`` is the quicker (N = 27: 16 µs against 57 µs).
    """
    return (_edges_oracle if n < EDGE_WORDS_FROM else _edges_by_words)(adjacency, n)


def _checked_edges(edges: np.ndarray, n: int) -> np.ndarray:
    """``edges`` as :func:`_edges` returns them, (E, 2) int64, after checking they could be its output for ``n``
    UAVs (a < b, both in 0..n-1, strictly row-major); ``ValueError`` if not."""
    edges = np.asarray(edges)
    if edges.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if edges.ndim != 2 or edges.shape[1] != 2 or edges.dtype.kind not in "iu":
        raise ValueError(f"edges must be (E, 2) integers, got {edges.shape} {edges.dtype}")
    edges = edges.astype(np.int64, copy=False)
    a, b = edges[:, 0], edges[:, 1]
    key = a * n + b
    if not (a.min() >= 0 and b.max() < n and np.all(a < b) and np.all(key[1:] > key[:-1])):
        raise ValueError(f"edges must be pairs a < b of 0..{n - 1} in row-major order")
    return edges


def _edges_by_words(adjacency: np.ndarray, n: int) -> np.ndarray:
    """:func:`_edges` by 8-byte words (any ``n``; the same pairs as :func:`_edges_oracle`)."""
    adjacency = np.asarray(adjacency)
    if adjacency.shape != (n, n):
        raise ValueError(f"adjacency must be ({n}, {n}), got {adjacency.shape}")
    flat = np.ascontiguousarray(adjacency, dtype=bool).reshape(-1).view(np.uint8)
    whole = flat.size // 8 * 8
    words = np.flatnonzero(flat[:whole].view(np.uint64))
    word, byte = np.nonzero(flat[:whole].reshape(-1, 8)[words])
    index = np.concatenate([words[word] * 8 + byte, np.flatnonzero(flat[whole:]) + whole])
    a, b = np.divmod(index, n) if n else (index, index)
    upper = a < b
    return np.stack([a[upper], b[upper]], axis=1).astype(np.int64)


def _edges_oracle(adjacency: np.ndarray, n: int) -> np.ndarray:
    """(E, 2) the pairs (a < b) of the (N, N) ``adjacency``, row-major: ``np.nonzero(np.triu(adjacency, 1))``."""
    adjacency = np.asarray(adjacency)
    if adjacency.shape != (n, n):
        raise ValueError(f"adjacency must be ({n}, {n}), got {adjacency.shape}")
    a, b = np.nonzero(adjacency)
    upper = a < b
    return np.stack([a[upper], b[upper]], axis=1).astype(np.int64)


def _stamp_ns(t: float) -> int:
    sec, nanosec = cdr.stamp_parts(t)
    return sec * 1_000_000_000 + nanosec


# ----------------------------------------------------------------------------------------------
# the scene as CDR


def scene_marker_array(s: Scene, target_path: np.ndarray | None, previous_ids: frozenset[MarkerKey],
                       frame_id: str = names.WORLD_FRAME) -> tuple[bytes, frozenset[MarkerKey], tuple]:
    """The MarkerArray :func:`fishuav_msgs_py.markers.scene_markers` draws for the validated scene ``s`` (with
    ``target_path`` (P, 3), None: no path, and the keys ``previous_ids`` shown before), CDR-encoded.

    Returns the bytes, the keys left on screen (:func:`~fishuav_msgs_py.markers.shown_ids` of the array) and
    the scene's kind: the namespaces drawn and whether there are deletions (what :class:`EngineBag` checks
    once against ``SceneMarkers``).
    """
    m = markers
    stamp = cdr.stamp_bytes(s.stamp_s)
    k = len(s.attacker_positions)
    r = s.attacker_radius
    draw_wind = s.wind is not None and len(s.uav_ids) > 0
    keys, shown, namespaces = _scene_keys(
        s.uav_ids, k, s.food_estimates is not None,
        -1 if s.attacker_estimates is None else s.attacker_estimates.shape[1], draw_wind,
        -1 if s.obstacles is None else len(s.obstacles.kind), target_path is not None)
    gone = sorted(previous_ids - shown) if previous_ids and previous_ids != shown else []

    out = cdr.CdrBuffer()
    out.u32(len(gone) + len(keys))
    for ns, marker_id in gone:
        out.marker(stamp, frame_id, ns, marker_id, Marker.ARROW, Marker.DELETE)
    if s.uav_ids:
        out.marker_block(stamp, frame_id, m.NS_UAV, _uav_ids(s.uav_ids), Marker.SPHERE, Marker.ADD,
                         s.uav_positions, (m.UAV_DIAMETER,) * 3, _zone_colors()[s.zones])
    if k:  # body, danger sphere (radius r_p) and warning sphere (2 r_p) of each attacker, as one block
        ids, types, scales, colors = _attacker_block(k, r)
        out.marker_block(stamp, frame_id, m.NS_ATTACKER, ids, types, Marker.ADD,
                         np.repeat(s.attacker_positions, 3, axis=0), scales, colors)
    out.marker(stamp, frame_id, m.NS_TARGET, m.SINGLE_ID, Marker.LINE_LIST, Marker.ADD,
               scale=(m.TARGET_LINE_WIDTH, 0.0, 0.0), color=_f32(m.TARGET_COLOR), points=m.target_cross(s.target))
    out.marker(stamp, frame_id, m.NS_EDGES, m.SINGLE_ID, Marker.LINE_LIST, Marker.ADD,
               scale=(m.EDGE_LINE_WIDTH, 0.0, 0.0), color=_f32(m.EDGE_COLOR),
               points=s.uav_positions[s.edges.reshape(-1)])
    point_scale = (m.ESTIMATE_POINT_SIZE, m.ESTIMATE_POINT_SIZE, 0.0)
    if s.food_estimates is not None:
        out.marker(stamp, frame_id, m.NS_FOOD_ESTIMATES, m.SINGLE_ID, Marker.POINTS, Marker.ADD, scale=point_scale,
                   color=_f32(m.FOOD_ESTIMATE_COLOR), points=_finite_rows(s.food_estimates))
    if s.attacker_estimates is not None:
        for j in range(s.attacker_estimates.shape[1]):
            out.marker(stamp, frame_id, m.NS_ATTACKER_ESTIMATES, j, Marker.POINTS, Marker.ADD, scale=point_scale,
                       color=_f32(m.attacker_colors(j).estimate), points=_finite_rows(s.attacker_estimates[:, j]))
    if draw_wind:
        head = (m.WIND_ARROW_SHAFT, 2 * m.WIND_ARROW_SHAFT, 3 * m.WIND_ARROW_SHAFT)
        out.marker(stamp, frame_id, m.NS_WIND, m.SINGLE_ID, Marker.ARROW, Marker.ADD, scale=head,
                   color=_f32(m.WIND_COLOR), points=m.wind_arrow(s.uav_positions, s.wind))
    if s.obstacles is not None:
        centers, sizes = s.obstacles.poses_and_sizes()
        types = np.array([_OBSTACLE_TYPES[int(kind)] for kind in s.obstacles.kind])
        out.marker_block(stamp, frame_id, m.NS_OBSTACLES, np.arange(len(types)), types, Marker.ADD, centers, sizes,
                         _f32(m.OBSTACLE_COLOR))
    if target_path is not None:
        out.marker(stamp, frame_id, m.NS_TARGET_PATH, m.SINGLE_ID, Marker.LINE_STRIP, Marker.ADD,
                   scale=(m.TARGET_PATH_WIDTH, 0.0, 0.0), color=_f32(m.TARGET_PATH_COLOR), points=target_path)
    return out.getvalue(), shown, (namespaces, bool(gone))


@lru_cache(maxsize=16)
def _scene_keys(uav_ids: tuple[int, ...], attackers: int, food: bool, attacker_estimates: int, wind: bool,
                obstacles: int, path: bool) -> tuple[tuple[MarkerKey, ...], frozenset[MarkerKey], tuple[str, ...]]:
    """The (namespace, id) keys a scene of this make-up draws, in order, as a set, and its sorted namespaces
    (``attacker_estimates`` / ``obstacles``: how many, -1 for none); the same while the fleet is."""
    m = markers
    keys: list[MarkerKey] = [(m.NS_UAV, k) for k in uav_ids]
    for j in range(attackers):
        keys += [(m.NS_ATTACKER, i) for i in m.attacker_marker_ids(j)]
    keys += [(m.NS_TARGET, m.SINGLE_ID), (m.NS_EDGES, m.SINGLE_ID)]
    if food:
        keys.append((m.NS_FOOD_ESTIMATES, m.SINGLE_ID))
    keys += [(m.NS_ATTACKER_ESTIMATES, j) for j in range(attacker_estimates)]
    if wind:
        keys.append((m.NS_WIND, m.SINGLE_ID))
    keys += [(m.NS_OBSTACLES, row) for row in range(obstacles)]
    if path:
        keys.append((m.NS_TARGET_PATH, m.SINGLE_ID))
    return tuple(keys), frozenset(keys), tuple(sorted({ns for ns, _ in keys}))


@lru_cache(maxsize=16)
def _uav_ids(uav_ids: tuple[int, ...]) -> np.ndarray:
    ids = np.array(uav_ids, dtype=np.int64)
    ids.flags.writeable = False
    return ids


@lru_cache(maxsize=1)
def _zone_colors() -> np.ndarray:
    """(5, 4) float32: row z = the colour of zone z (markers.ZONE_COLORS; unused rows zero)."""
    colors = np.zeros((max(markers.ZONE_COLORS) + 1, 4), dtype=np.float32)
    for zone, color in markers.ZONE_COLORS.items():
        colors[zone] = color
    colors.flags.writeable = False
    return colors


@lru_cache(maxsize=16)
def _attacker_block(k: int, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ids, types, scales and colours of the 3 K attacker markers (body, r_p sphere, 2 r_p sphere each)."""
    m = markers
    palette = [m.attacker_colors(j) for j in range(k)]
    arrays = (np.array([m.attacker_marker_ids(j) for j in range(k)]),
              np.tile([Marker.CUBE, Marker.SPHERE, Marker.SPHERE], k),
              np.repeat(np.tile([[m.ATTACKER_SIZE], [2.0 * r], [4.0 * r]], (k, 1)), 3, axis=1),
              np.array([_f32(c) for p in palette for c in (p.body, p.danger, p.warning)]))
    for array in arrays:
        array.flags.writeable = False
    return arrays


_OBSTACLE_TYPES = {markers.OBSTACLE_SPHERE: Marker.SPHERE, markers.OBSTACLE_CYLINDER: Marker.CYLINDER,
                   markers.OBSTACLE_BOX: Marker.CUBE}


@lru_cache(maxsize=256)
def _f32(rgba: markers.RGBA) -> tuple[float, float, float, float]:
    return tuple(float(np.float32(c)) for c in rgba)


def _finite_rows(points: np.ndarray) -> np.ndarray:
    return points[np.all(np.isfinite(points), axis=1)]
