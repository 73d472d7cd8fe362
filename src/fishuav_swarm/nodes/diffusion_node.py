"""One agent's mind as a ROS 2 node: ATC diffusion with its radio neighbours and the motion rules.

Per lockstep step i it needs its own odometry ``/uav_<k>/odom`` (stamped t_i), its sensor readings and
radio neighbourhood ``/uav_<k>/sensing`` from the world, and the exchange ``/uav_<l>/diffusion`` of every
current neighbour l. It subscribes only to its neighbours' exchange topics, re-subscribing as the graph
changes; the subscriptions of the last ``neighbor_cache`` former neighbours are kept (so a neighbour that
comes back costs no rediscovery), but only current neighbours' messages are ever used (``consumed``
records every (step, sender) combined, for tests). Then: adapt -> publish ψ -> combine -> motion rules
(one call each into ``fishuav_swarm.core.agent``), publish ``/uav_<k>/cmd_vel`` stamped t_i and
``/uav_<k>/estimate``.

A neighbour that has not answered ``neighbor_timeout`` wall seconds after this agent's own exchange is
left out of this step's combine (counted in ``missing_neighbors``). Malformed, stale or foreign messages are
rejected, logged (throttled) and counted in ``rejected.by_reason``; they never stop the node.
"""

from __future__ import annotations

import collections
import time

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from fishuav_msgs_py import codecs, names, qos, records
from fishuav_msgs_py.parameters import ParameterSpec
from fishuav_swarm.core import agent
from fishuav_swarm.nodes.common import (
    RejectionCounter,
    agent_id_spec,
    declare,
    declare_attackers,
    declare_obstacles,
    decode_odometry,
)

NODE_NAME = "diffusion"
STARTUP_GRACE = 2.0  # the first step's neighbour wait, in neighbour timeouts
TIMEOUT_CHECKS = 20  # wall checks per neighbour timeout (a 4 s timeout: every 0.2 s, not 80 wake-ups)
MIN_CHECK_PERIOD = 0.05  # s: the check period of short timeouts (tests)


def timeout_check_period(neighbor_timeout: float) -> float:
    """Wall seconds between two neighbour-timeout checks: a twentieth of the timeout, at least 0.05 s (a
    silent neighbour is left out at most 5 % of the timeout late)."""
    return max(MIN_CHECK_PERIOD, float(neighbor_timeout) / TIMEOUT_CHECKS)


def node_specs(agent_id: int, neighbor_cache: int = 4, neighbor_timeout: float = 5.0) -> list[ParameterSpec]:
    return [agent_id_spec(agent_id),
            ParameterSpec("neighbor_cache", int(neighbor_cache), ParameterDescriptor(
                type=ParameterType.PARAMETER_INTEGER, read_only=True,
                description="subscriptions of former neighbours kept open [1]")),
            ParameterSpec("neighbor_timeout", float(neighbor_timeout), ParameterDescriptor(
                type=ParameterType.PARAMETER_DOUBLE, read_only=True,
                description="wall time to wait for a neighbour's exchange before combining without it [s]"))]


def neighbors_valid(neighbors: list[int], agent_id: int) -> bool:
    """A sensing's neighbour ids (ints) are strictly ascending and exclude the agent itself (Python ints: the
    verdict of :func:`neighbors_valid_numpy`, its oracle, without np.diff / np.any)."""
    return agent_id not in neighbors and all(a < b for a, b in zip(neighbors, neighbors[1:], strict=False))


def neighbors_valid_numpy(neighbors: np.ndarray, agent_id: int) -> bool:
    """:func:`neighbors_valid` on the int64 array (the node's old check, its oracle)."""
    return not (agent_id in neighbors or np.any(np.diff(neighbors) <= 0))


class DiffusionNode(Node):
    """Agent k's estimation and decision (SPEC §3–§4.5b) over ROS topics; the math is in the cores."""

    def __init__(self, agent_id: int, *, parameter_overrides=None, context=None, cli_args=None,
                 neighbor_cache: int = 4, neighbor_timeout: float = 5.0) -> None:
        super().__init__(NODE_NAME, namespace=names.uav_namespace(agent_id), context=context, cli_args=cli_args,
                         parameter_overrides=list(parameter_overrides or []),  # steps, not /clock: no sim time
                         automatically_declare_parameters_from_overrides=False, enable_rosout=False,
                         start_parameter_services=False)
        params, extra = declare(self, ("swarm", "attacker", "mission", "world"),
                                node_specs(agent_id, neighbor_cache, neighbor_timeout))
        self.swarm, self.attacker_params, self.world = params["swarm"], params["attacker"], params["world"]
        self.attackers = len(declare_attackers(self, self.attacker_params).resolve(self.attacker_params)[1])  # K
        self.slots = max(1, self.attackers)  # attacker slots of the records (SPEC §8.3)
        obstacles = declare_obstacles(self)  # the map (SPEC §8.2): each agent computes its own clearances
        self.obstacles = obstacles if len(obstacles) else None
        self.agent_id = int(extra["agent_id"])
        self.neighbor_cache = int(extra["neighbor_cache"])
        self.neighbor_timeout = float(extra["neighbor_timeout"])
        self.dt = self.swarm.dt
        self.memory = agent.AgentMemory.initial(1, self.slots)
        self.step = 0  # the step being worked on
        self.alive = True
        self.odom: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.sensing: dict[int, dict[str, np.ndarray]] = {}
        self._expected: dict[int, list[int]] = {}  # step -> the sensing's neighbour ids (ints), for _progress
        self.inbox: dict[int, dict[int, dict[str, np.ndarray]]] = collections.defaultdict(dict)
        self.payload: agent.ExchangePayload | None = None
        self._observed: tuple[int, agent.Observation] | None = None  # (step, observation of that step)
        self._payload_time = 0.0
        self.consumed: list[tuple[int, int]] = []  # (step, sender) of every exchange used in a combine
        self.missing_neighbors = 0
        self.late_exchanges = 0  # exchanges of finished steps (durable history replayed to new subscriptions)
        self.rejected = RejectionCounter(self, "message")
        self._exchange_subs: collections.OrderedDict[int, object] = collections.OrderedDict()

        self._exchange_pub = self.create_publisher(Float64MultiArray, names.diffusion_topic(self.agent_id),
                                                   qos.EXCHANGE_QOS)
        self._cmd_pub = self.create_publisher(TwistStamped, names.cmd_vel_topic(self.agent_id), qos.COMMAND_QOS)
        self._estimate_pub = self.create_publisher(Float64MultiArray, names.estimate_topic(self.agent_id),
                                                   qos.STATE_QOS)
        # raw=True: the callbacks decode the CDR bytes themselves (codecs, records), no message objects
        self.create_subscription(Odometry, names.odom_topic(self.agent_id), self.on_odom, qos.ODOM_READER_QOS,
                                 raw=True)
        self.create_subscription(Float64MultiArray, names.sensing_topic(self.agent_id), self.on_sensing,
                                 qos.READER_QOS, raw=True)
        self.create_subscription(Float64MultiArray, names.STATUS, self.on_status, qos.STATUS_READER_QOS, raw=True)
        self.create_timer(timeout_check_period(self.neighbor_timeout), self._check_timeout,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------------ inputs
    def _acceptable_step(self, step: int | None, what: str) -> bool:
        if step is None:
            self.rejected.reject("off_grid", f"{what} stamp not on the {self.dt} s grid")
            return False
        if step < self.step:
            self.rejected.reject("stale", f"{what} for step {step}, working on {self.step}")
            return False
        if step > self.step + 1:
            self.rejected.reject("future", f"{what} for step {step}, working on {self.step}")
            return False
        return True

    def _first(self, store: dict, key: int, what: str) -> bool:
        """The first message for a step wins; a second, different one is rejected (a second writer)."""
        if key in store:
            self.rejected.reject("duplicate", f"a second {what} for {key} at step {self.step}")
            return False
        return True

    def on_odom(self, msg: Odometry | bytes) -> None:
        decoded = decode_odometry(msg, self.dt, self.rejected, names.base_link(self.agent_id))
        if decoded is None:
            return
        state, step = decoded
        if step is not None and step < self.step:
            self.late_exchanges += 1  # the start-up state repeated after tick 0: already used
            return
        if step in self.odom and np.array_equal(self.odom[step][0], state.position):
            return  # the same state again (start-up repeat)
        if self._acceptable_step(step, "odometry") and self._first(self.odom, step, "odometry"):
            self.odom[step] = (state.position, state.velocity)
            self._progress()

    def on_sensing(self, msg: Float64MultiArray | bytes) -> None:
        try:
            fields = records.decode(records.SENSING, msg)
            step = records.integer(fields["step"], "step")
            if records.integer(fields["agent"], "agent") != self.agent_id:
                raise records.RecordError("wrong_agent", f"sensing for agent {fields['agent'][0]}")
            fields["neighbors"] = records.integers(fields["neighbors"], "neighbors")
            fields["sensed_ids"] = records.integers(fields["sensed_ids"], "sensed_ids")
            neighbors = fields["neighbors"].tolist()
            if not neighbors_valid(neighbors, self.agent_id):
                raise records.RecordError("bad_value", "neighbours must be ascending and exclude the agent")
            if ("attacker_direction" in fields) != (self.attackers > 0):
                raise records.RecordError("wrong_labels", "attacker reading present/absent against the scenario")
            if self.attackers and (fields["attacker_direction"].size != 3 * self.attackers
                                   or fields["attacker_distance"].size != self.attackers):
                raise records.RecordError("wrong_length", f"attacker readings for {fields['attacker_distance'].size} "
                                          f"attackers, the run has {self.attackers}")
            occlusion = self.world.occlusion and self.obstacles is not None
            if ("food_visible" in fields) != occlusion or (
                    ("attacker_visible" in fields) != (occlusion and self.attackers > 0)):
                raise records.RecordError("wrong_labels", "line-of-sight flags present/absent against world.occlusion")
            if "attacker_visible" in fields and fields["attacker_visible"].size != self.attackers:
                raise records.RecordError("wrong_length", "one attacker_visible flag per attacker")
            for flag in ("food_visible", "attacker_visible"):
                if flag in fields and not np.all((fields[flag] == 0.0) | (fields[flag] == 1.0)):
                    raise records.RecordError("bad_value", f"{flag} must be 0 or 1, got {fields[flag]!r}")
        except records.RecordError as exc:
            self.rejected.reject(exc.reason, str(exc))
            return
        if self._acceptable_step(step, "sensing") and self._first(self.sensing, step, "sensing"):
            self.sensing[step] = fields
            self._expected[step] = neighbors
            self._subscribe_neighbors(neighbors)
            self._progress()

    def on_exchange(self, sender: int, msg: Float64MultiArray | bytes) -> None:
        try:
            fields = records.decode(records.EXCHANGE, msg)
            step = records.integer(fields["step"], "step")
            if records.integer(fields["sender"], "sender") != sender:
                raise records.RecordError("wrong_sender", f"sender {fields['sender'][0]} on /uav_{sender}")
            records.integer(fields["degree"], "degree", low=1)
            if fields["psi_attacker"].size != 3 * self.slots:
                raise records.RecordError("wrong_length", f"psi_attacker of {fields['psi_attacker'].size} values, "
                                          f"expected {3 * self.slots} ({self.slots} attacker slots)")
            if ("psi_food_velocity" in fields) != (self.swarm.target_estimator == "constant_velocity"):
                raise records.RecordError("wrong_labels", "psi_food_velocity present/absent against "
                                          "swarm.target_estimator")
            if "psi_food_velocity" in fields and fields["psi_food_velocity"].size != 3:
                raise records.RecordError("wrong_length", "psi_food_velocity present but empty")
        except records.RecordError as exc:
            self.rejected.reject(exc.reason, str(exc))
            return
        if step < self.step:
            self.late_exchanges += 1  # a replay of the durable history to a new subscription: normal
            return
        if self._acceptable_step(step, f"exchange from {sender}") and self._first(self.inbox[step], sender, "exchange"):
            self.inbox[step][sender] = fields
            self._progress()

    def on_status(self, msg: Float64MultiArray | bytes) -> None:
        try:
            fields = records.decode(records.STATUS, msg)
            step = records.integer(fields["step"], "step")
            alive = records.integers(fields["alive"], "alive", high=self.swarm.n)
        except records.RecordError as exc:
            self.rejected.reject(exc.reason, str(exc))
            return
        done = fields["done"][0] > 0
        if self.agent_id not in alive and not done and step >= self.step:
            self._skip_to(step + 1)  # ticked without us (lost or captured): wait to be re-admitted
            return
        if step != self.step:  # the world announces tick i only once this agent has finished step i-1
            self.rejected.reject("off_step", f"status for step {step}, working on {self.step}")
            return
        if self.alive and done:
            self.alive = False
            for sub in self._exchange_subs.values():
                self.destroy_subscription(sub)
            self._exchange_subs.clear()

    def _skip_to(self, step: int) -> None:
        """The world went on without this agent (it was cut off and declared lost, or captured): drop the
        unfinished steps and wait at ``step`` with the estimates it has; if the world re-admits it (a healed
        link), that step's sensing arrives and it carries on."""
        if self.step < step - 1:
            self.get_logger().warning(f"the world is at step {step - 1} without this agent (working on {self.step}):"
                                      f" skipping to step {step}")
        self.step, self.payload, self._observed = step, None, None
        for store in (self.sensing, self._expected, self.odom, self.inbox):
            for old in [i for i in store if i < step]:
                del store[old]

    def _subscribe_neighbors(self, neighbors: list[int]) -> None:
        """Subscribe to every current neighbour's exchange; keep a few former ones (LRU), drop the rest."""
        for sender in neighbors:
            if sender in self._exchange_subs:
                self._exchange_subs.move_to_end(sender)
                continue
            self._exchange_subs[sender] = self.create_subscription(
                Float64MultiArray, names.diffusion_topic(sender),
                lambda msg, sender=sender: self.on_exchange(sender, msg), qos.EXCHANGE_READER_QOS, raw=True)
        current = set(neighbors)
        former = [s for s in self._exchange_subs if s not in current]
        for sender in former[:max(0, len(former) - self.neighbor_cache)]:
            self.destroy_subscription(self._exchange_subs.pop(sender))

    @property
    def subscribed_senders(self) -> set[int]:
        return set(self._exchange_subs)

    # ------------------------------------------------------------------ the step
    def _observation(self, fields: dict[str, np.ndarray], position: np.ndarray,
                     velocity: np.ndarray) -> agent.Observation:
        has_attacker = "attacker_direction" in fields
        return agent.Observation(
            position=position[None, :], velocity=velocity[None, :],
            food_direction=fields["food_direction"][None, :], food_distance=fields["food_distance"].copy(),
            degree=np.array([records.integer(fields["degree"], "degree", low=1)], dtype=np.int64),
            attacker_direction=fields["attacker_direction"].reshape(1, -1, 3) if has_attacker else None,
            attacker_distance=fields["attacker_distance"].reshape(1, -1).copy() if has_attacker else None,
            food_visible=fields["food_visible"] > 0.5 if "food_visible" in fields else None,
            attacker_visible=(fields["attacker_visible"].reshape(1, -1) > 0.5 if "attacker_visible" in fields
                              else None))

    def _progress(self, timed_out: bool = False) -> None:
        while self.alive:
            i = self.step
            if i not in self.sensing or i not in self.odom:
                return
            sensing = self.sensing[i]
            if self._observed is None or self._observed[0] != i:  # built once per step, not per message
                self._observed = (i, self._observation(sensing, *self.odom[i]))
            observation = self._observed[1]
            if self.payload is None:
                self.payload = agent.adapt_phase(self.memory, observation, self.swarm)
                self._publish_exchange(i, agent.broadcast_payload(self.payload, np.array([self.agent_id]),
                                                                  self.swarm))
                self._payload_time = time.monotonic()
            expected = self._expected[i]  # the sensing's neighbour ids, as ints (on_sensing)
            inbox = self.inbox.get(i, {})
            present = [s for s in expected if s in inbox]
            if len(present) < len(expected):
                if not timed_out:
                    return
                self.missing_neighbors += len(expected) - len(present)
                self.get_logger().warning(f"step {i}: no exchange from {sorted(set(expected) - set(present))} "
                                          f"within {self.neighbor_timeout} s; combining without them")
            self._decide(i, observation, sensing, present)
            timed_out = False

    def _decide(self, i: int, observation: agent.Observation, sensing: dict[str, np.ndarray],
                present: list[int]) -> None:
        inbox = self.inbox.get(i, {})
        width = max(1, len(present))
        neighbor_rows = [inbox[s] for s in present]

        def stack(label: str, size: int) -> np.ndarray:
            """(1, width, size): the neighbours' ``label`` rows (their sizes were checked on arrival)."""
            if not neighbor_rows:
                return np.zeros((1, width, size))
            return np.array([row[label] for row in neighbor_rows], dtype=float).reshape(1, width, size)

        degrees = (np.array([[int(row["degree"][0]) for row in neighbor_rows]], dtype=np.int64) if neighbor_rows
                   else np.ones((1, width), dtype=np.int64))
        tracking = self.swarm.target_estimator == "constant_velocity"
        neighbors = agent.ExchangePayload(
            psi_food=stack("psi_food", 3),
            psi_attacker=stack("psi_attacker", 3 * self.slots).reshape(1, width, self.slots, 3),
            psi_velocity=stack("psi_velocity", 3), position=stack("position", 3), velocity=stack("velocity", 3),
            degree=degrees, psi_food_velocity=stack("psi_food_velocity", 3) if tracking else None)
        mask = np.zeros((1, width), dtype=bool)
        mask[0, :len(present)] = True
        ids = sensing["sensed_ids"]
        sensed = agent.SensedUAVs(ids=ids[None, :], positions=sensing["sensed_positions"].reshape(1, -1, 3),
                                  velocities=sensing["sensed_velocities"].reshape(1, -1, 3),
                                  mask=np.ones((1, ids.size), dtype=bool))
        self.memory, command = agent.decide_phase(self.memory, observation, self.payload, neighbors, mask, sensed,
                                                  self.swarm, self.obstacles, self.world)
        self.consumed.extend((i, s) for s in present)
        stamp = i * self.dt
        self._estimate_pub.publish(records.encode_cdr(records.ESTIMATE, {
            "step": i, "agent": self.agent_id, "zone": self.memory.zone[0], "w_food": self.memory.w_food[0],
            "w_attacker": self.memory.w_attacker[0].reshape(-1), "w_food_noncoop": self.memory.w_food_noncoop[0],
            "w_attacker_noncoop": self.memory.w_attacker_noncoop[0].reshape(-1), "command": command[0]}))
        self._cmd_pub.publish(codecs.twist_stamped_cdr(command[0], stamp))
        self.sensing.pop(i, None)
        self._expected.pop(i, None)
        self.odom.pop(i, None)
        self.inbox.pop(i, None)
        self.payload = None
        self.step = i + 1

    def _publish_exchange(self, i: int, payload: agent.ExchangePayload) -> None:
        self._exchange_pub.publish(records.encode_cdr(records.EXCHANGE, {
            "step": i, "sender": self.agent_id, "degree": payload.degree[0], "position": payload.position[0],
            "velocity": payload.velocity[0], "psi_food": payload.psi_food[0],
            "psi_attacker": payload.psi_attacker[0].reshape(-1), "psi_velocity": payload.psi_velocity[0],
            **({} if payload.psi_food_velocity is None else {"psi_food_velocity": payload.psi_food_velocity[0]})}))

    def _check_timeout(self) -> None:
        # step 0: the exchange subscriptions were just created, so endpoint matching across processes may take a
        # while; the first step gets STARTUP_GRACE times the wait (the world's first barrier gets the same)
        limit = self.neighbor_timeout * (STARTUP_GRACE if self.step == 0 else 1.0)
        if self.payload is not None and time.monotonic() - self._payload_time > limit:
            self._progress(timed_out=True)
