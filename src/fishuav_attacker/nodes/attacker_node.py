"""An attacker (SPEC §4.6, §8.3) as a ROS 2 node: one node per attacker j of the run's team.

Subscribes every ``/uav_<k>/odom`` and ``/swarm/status`` (and, with the ``split`` tactic, the other split
attackers' odometry: the greedy assignment needs their positions); at tick i (status) it waits for the
odometry stamped t_i of every alive UAV (and of those attackers), chooses its UAV
(:func:`fishuav_attacker.core.chase.assign_targets`), takes one :func:`~fishuav_attacker.core.chase.attacker_step`
(its own noisy measurement, ν-filter, chase at c·v_max) and publishes ``/attacker/odom`` (attacker j ≥ 1:
``/attacker_<j>/odom``) stamped t_{i+1}. Before the first tick it repeats its initial odometry so the world's
start-up barrier sees it.
"""

from __future__ import annotations

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from fishuav_attacker.core import chase
from fishuav_msgs_py import codecs, names, qos, records
from fishuav_swarm.core import rng
from fishuav_swarm.nodes import common

NODE_NAME = "attacker"
ANNOUNCE_PERIOD = 0.2  # s (wall)


class AttackerNode(Node):
    """Thin wrapper around the chase core; one instance per attacker (``index`` j of the team)."""

    def __init__(self, index: int = 0, *, parameter_overrides=None, context=None, cli_args=None) -> None:
        super().__init__(NODE_NAME, namespace=names.attacker_namespace(index), context=context, cli_args=cli_args,
                         parameter_overrides=[common.USE_SIM_TIME, *(parameter_overrides or [])],
                         automatically_declare_parameters_from_overrides=False, enable_rosout=False,
                         start_parameter_services=False)
        params, _ = common.declare(self, ("swarm", "attacker", "mission", "world"))
        self.swarm, base, mission = params["swarm"], params["attacker"], params["mission"]
        self.world = params["world"]
        self.team = common.declare_attackers(self, base).resolve(base)[1]  # SPEC §8.3
        if not 0 <= index < len(self.team):
            raise ValueError(f"attacker index {index} is not in this run's team (K = {len(self.team)})")
        self.index, self.params = index, self.team[index]
        obstacles = common.declare_obstacles(self)  # the attacker obeys the UAVs' avoidance rule (SPEC §8.2)
        self.obstacles = obstacles if len(obstacles) else None
        self.dt, self.n = self.swarm.dt, self.swarm.n
        self.state = chase.AttackerState.initial(np.asarray(self.params.start, dtype=float))
        self.generator = rng.agent_generator(mission.seed, rng.attacker_stream_id(index), rng.SENSOR)
        # the split assignment needs the other split attackers' positions at step i
        self.peers = ([j for j, m in enumerate(self.team) if m.tactic == "split" and j != index]
                      if self.params.tactic == "split" else [])
        self.peer_inbox: dict[int, dict[int, np.ndarray]] = {}
        self.step = 0
        self.done = False
        self.status: dict[int, np.ndarray] = {}
        self.inbox: dict[int, dict[int, np.ndarray]] = {}
        self.rejected = common.RejectionCounter(self, "message")
        self._odom_pub = self.create_publisher(Odometry, names.attacker_odom_topic(index), qos.ODOM_QOS)
        for k in range(self.n):
            self.create_subscription(Odometry, names.odom_topic(k), lambda m, k=k: self.on_uav_odom(k, m),
                                     qos.ODOM_READER_QOS, raw=True)
        for j in self.peers:
            self.create_subscription(Odometry, names.attacker_odom_topic(j), lambda m, j=j: self.on_peer_odom(j, m),
                                     qos.ODOM_READER_QOS, raw=True)
        self.create_subscription(Float64MultiArray, names.STATUS, self.on_status, qos.STATUS_READER_QOS, raw=True)
        self._announce = self.create_timer(ANNOUNCE_PERIOD, self._announce_initial_state,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _publish(self, step: int) -> None:
        self._odom_pub.publish(codecs.odometry_cdr(self.state.position, self.state.velocity, np.zeros(3),
                                                          np.zeros(3), step * self.dt,
                                                          names.attacker_base_link(self.index)))

    def _announce_initial_state(self) -> None:
        if self.status or self.step > 0:
            self._announce.cancel()
            return
        self._publish(0)

    def on_status(self, msg: Float64MultiArray | bytes) -> None:
        try:
            fields = records.decode(records.STATUS, msg)
            step = records.integer(fields["step"], "step")
            alive = records.integers(fields["alive"], "alive", high=self.n)
        except records.RecordError as exc:
            self.rejected.reject(exc.reason, str(exc))
            return
        if step != self.step:  # tick i comes only after this node published its state at t_i
            self.rejected.reject("off_step", f"status for step {step}, attacker at {self.step}")
            return
        if fields["done"][0] > 0:
            self.done = True
            return
        self.status[step] = alive
        self._progress()

    def on_uav_odom(self, k: int, msg: Odometry | bytes) -> None:
        self._file_odometry(self.inbox, k, f"{k}", msg, None)

    def on_peer_odom(self, j: int, msg: Odometry | bytes) -> None:
        self._file_odometry(self.peer_inbox, j, f"attacker {j}", msg, names.attacker_base_link(j))

    def _file_odometry(self, store: dict[int, dict[int, np.ndarray]], key: int, what: str, msg: Odometry | bytes,
                       child_frame_id: str | None) -> None:
        """Keep the position of ``key``'s odometry for its step (a UAV's or a split peer's); reject the rest."""
        decoded = common.decode_odometry(msg, self.dt, self.rejected, child_frame_id)
        if decoded is None:
            return
        state, step = decoded
        if step is not None and step < self.step:
            return  # the start-up state repeated after tick 0: already used
        if step is None or step > self.step + 1:
            self.rejected.reject("off_step", f"odometry of {what} for step {step}, attacker at {self.step}")
            return
        inbox = store.setdefault(step, {})
        if key in inbox:
            if not np.array_equal(inbox[key], state.position):
                self.rejected.reject("duplicate", f"a second, different odometry of {what} for step {step}")
            return
        inbox[key] = state.position
        self._progress()

    def _progress(self) -> None:
        while not self.done and self.step in self.status:
            i = self.step
            alive = self.status[i]
            seen = self.inbox.get(i, {})
            if len(seen) < len(alive) or any(int(k) not in seen for k in alive):  # O(1) first: called per odometry
                return
            peers = self.peer_inbox.get(i, {})
            if any(j not in peers for j in self.peers):
                return
            positions = np.array([seen[int(k)] for k in alive]).reshape(-1, 3)
            # attackers this one's choice does not depend on stand at its own position (SPEC §8.3: only the split
            # attackers' positions enter the split assignment)
            attackers = np.array([peers.get(j, self.state.position) if j != self.index else self.state.position
                                  for j in range(len(self.team))])
            row = chase.assign_targets(attackers, tuple(m.tactic for m in self.team), positions, alive)[self.index]
            noise = rng.draw_bearing_noise(self.generator) if len(alive) else np.zeros(rng.BEARING_SIZE)
            self.state = chase.attacker_step(self.state, positions, alive, noise, self.params, self.swarm,
                                             self.obstacles, self.world, int(row))
            self._publish(i + 1)
            self.status.pop(i)
            self.inbox.pop(i, None)
            self.peer_inbox.pop(i, None)
            self.step = i + 1
