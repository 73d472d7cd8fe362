"""The reference engine's rosbag2 MCAP bag: the topics a ROS run would carry, encoded by the same codecs.

Per step i (stamped t_i): ``/clock``, ``/uav_<k>/odom`` (the state at t_i), ``/uav_<k>/cmd_vel`` (the command
decided at step i), every attacker's ``/attacker/odom`` (``/attacker_<j>/odom``, SPEC §8.3) and
``/swarm/markers``; the final state closes the bag. Exchange, sensing and estimate records exist only in the
ROS graph (the engine passes them in memory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from fishuav_msgs_py import codecs, markers, names, qos
from fishuav_msgs_py.recording import BagWriter

ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/TwistStamped"


class EngineBag:
    """Writes one reference-engine step at a time to ``bag_dir`` through a background writer."""

    def __init__(self, bag_dir: str | Path, attacker_radius: float, target: np.ndarray, obstacles=None) -> None:
        self.writer = BagWriter(bag_dir)
        self.scene = markers.SceneMarkers(track_target=True)  # draws a moving target's path (SPEC §8.1)
        self.obstacles = obstacles  # SPEC §8.2, drawn in every scene (None: none)
        self.attacker_radius, self.target = attacker_radius, np.asarray(target, dtype=float)

    def _put(self, topic: str, type_name: str, msg, t: float, profile) -> None:
        self.writer.write(topic, type_name, serialize_message(msg), round(t * 1e9), profile)

    def write_state(self, t: float, ids: np.ndarray, state: dict[str, np.ndarray],
                    attacker: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Odometry of every alive UAV (``state`` from ``vehicles.world()`` rows = ids) and of each attacker
        (``attacker``: positions and velocities (K, 3))."""
        self._put(names.CLOCK, "rosgraph_msgs/msg/Clock", Clock(clock=codecs.stamp_from_seconds(t)), t,
                  qos.CLOCK_QOS)
        for row, k in enumerate(ids):
            msg = codecs.odometry_from_state(state["position"][row], state["velocity"][row], state["euler"][row],
                                             state["body_rates"][row], t, names.base_link(int(k)))
            self._put(names.odom_topic(int(k)), ODOMETRY, msg, t, qos.ODOM_QOS)
        if attacker is not None:
            positions, velocities = (np.asarray(a, dtype=float).reshape(-1, 3) for a in attacker)
            for j in range(positions.shape[0]):
                msg = codecs.odometry_from_state(positions[j], velocities[j], np.zeros(3), np.zeros(3), t,
                                                 names.attacker_base_link(j))
                self._put(names.attacker_odom_topic(j), ODOMETRY, msg, t, qos.ODOM_QOS)

    def write_decisions(self, t: float, ids: np.ndarray, commands: np.ndarray, positions: np.ndarray,
                        zone: np.ndarray, adjacency: np.ndarray, w_food: np.ndarray, w_attacker: np.ndarray | None,
                        attacker_position: np.ndarray | None, wind: np.ndarray | None = None,
                        target: np.ndarray | None = None) -> None:
        """The commands of step i and the scene markers, as the world node publishes them."""
        for row, k in enumerate(ids):
            self._put(names.cmd_vel_topic(int(k)), TWIST, codecs.twist_stamped(commands[row], t), t, qos.COMMAND_QOS)
        edges = [(int(a), int(b)) for a, b in zip(*np.nonzero(np.triu(adjacency, k=1)), strict=True)]
        target = self.target if target is None else target
        scene = self.scene.update(t, ids, positions, zone, target, attacker_position, self.attacker_radius,
                                  edges, w_food, w_attacker, wind, obstacles=self.obstacles)
        self._put(names.MARKERS, "visualization_msgs/msg/MarkerArray", scene, t, qos.STATE_QOS)

    def close(self) -> dict[str, int]:
        self.writer.close()
        return dict(self.writer.counts)
