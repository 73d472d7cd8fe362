"""The simulated environment and lockstep clock as a ROS 2 node (SPEC §3.5, §4.7 steps 1, 2, 8).

It owns ground truth from every ``/uav_<k>/odom`` and every attacker's ``/attacker/odom`` (attacker j ≥ 1:
``/attacker_<j>/odom``, SPEC §8.3); simulates each agent's sensors (noisy bearings of the target and of every
attacker, UAVs within R_s) and the radio (the degree-bounded graph)
and sends them on ``/uav_<k>/sensing``; detects captures and the end of the mission; and writes the run's
outputs through the same functions as the reference engine (``fishuav_swarm.core.world``).

Lockstep: tick i publishes ``/clock`` = t_i, ``/swarm/status`` (step i, the alive ids) and the sensing of
step i. The barrier of tick i+1 is complete when every alive UAV's odometry stamped t_{i+1}, every attacker's
odometry stamped t_{i+1} and every agent's estimate of step i have arrived. An agent whose part has not
arrived ``barrier_timeout`` wall seconds after the tick is declared lost (reported in ``lost_agents``) and
the run goes on without it; a silent attacker is lost the same way and stays where it was last seen (its
bearings keep their place in the records).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from fishuav_attacker.core import chase
from fishuav_dynamics.core.wind import WindModel
from fishuav_msgs_py import cdr, markers, names, qos, records
from fishuav_msgs_py.interrupt import call_within
from fishuav_msgs_py.parameters import ParameterSpec
from fishuav_swarm.config import BLOCKS, RunConfig, block_attribute
from fishuav_swarm.core import agent, lattice, target, world
from fishuav_swarm.engine import bag as engine_bag
from fishuav_swarm.engine.reference import capture_counts, summarize
from fishuav_swarm.nodes.common import (
    USE_SIM_TIME,
    RejectionCounter,
    declare,
    declare_attackers,
    declare_obstacles,
    decode_odometry,
)
from fishuav_swarm.outputs import RunWriter
from fishuav_swarm.viz.progress import Progress

NODE_NAME = "world"
STARTUP_GRACE = 2.0  # the first barrier after tick 0 waits this many barrier timeouts (endpoint matching)
# s (wall): how long finish waits for the done status to be handed to DDS. A Fast DDS writer can block for good
# once a peer was killed while it was creating its shared-memory port (the event thread spins in boost's
# open_or_create on the half-made segment while holding the locks a publish needs): the run's outputs must not
# wait for it.
DONE_STATUS_TIMEOUT_S = 5.0


def node_specs(vehicle: str, barrier_timeout: float, rtf: float) -> list[ParameterSpec]:
    return [
        ParameterSpec("vehicle_kind", vehicle, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True, description="dynamic or kinematic",
            additional_constraints="one of: dynamic, kinematic")),
        ParameterSpec("barrier_timeout", float(barrier_timeout), ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, read_only=True,
            description="wall time after a tick before a silent agent is declared lost [s]")),
        ParameterSpec("rtf", float(rtf), ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, read_only=True,
            description="pace the clock to at most this many times real time, 0 = as fast as it goes [1]")),
    ]



def stack_estimates(estimates: list[dict[str, np.ndarray]], label: str, width: int) -> np.ndarray:
    """(len(estimates), width) floats of one field of the agents' estimate records; (0, width) when no agent
    reported for the step (every one timed out or was lost), which a width inferred from the rows cannot give."""
    return np.array([e[label] for e in estimates], dtype=float).reshape(len(estimates), width)

class WorldNode(Node):
    """Ground truth, sensors, radio, captures, metrics and the lockstep barrier."""

    check_every_scene = False  # tests: compare every CDR scene with SceneMarkers' message, not one per kind

    def __init__(self, *, parameter_overrides=None, context=None, vehicle: str = "dynamic",
                 duration: float | None = None, out_dir: str | Path | None = None, barrier_timeout: float = 10.0,
                 rtf: float = 0.0, show_progress: bool = False, foxglove_port: int | None = None,
                 recorder_subscribes: bool = False) -> None:
        super().__init__(NODE_NAME, context=context, parameter_overrides=[USE_SIM_TIME, *(parameter_overrides or [])],
                         automatically_declare_parameters_from_overrides=False, enable_rosout=False,
                         start_parameter_services=False)
        params, extra = declare(self, tuple(BLOCKS), node_specs(vehicle, barrier_timeout, rtf))
        self.config = RunConfig(**{block_attribute(block): value for block, value in params.items()},
                                obstacles=declare_obstacles(self),
                                attackers=declare_attackers(self, params["attacker"]))
        self.obstacles = self.config.obstacles if len(self.config.obstacles) else None  # SPEC §8.2
        self.collisions: list[dict[str, float]] = []  # UAV-steps inside an obstacle (agent, t)
        self.occluders = self.obstacles if self.config.world.occlusion else None  # line of sight (SPEC §8.2)
        swarm, mission = self.config.swarm, self.config.mission
        self.vehicle_kind = extra["vehicle_kind"]
        self.barrier_timeout = float(extra["barrier_timeout"])
        self.rtf = float(extra["rtf"])
        self.n, self.dt = swarm.n, swarm.dt
        self.duration = mission.max_time if duration is None else min(duration, mission.max_time)
        self.last_step = int(math.ceil(self.duration / self.dt - 1e-9))
        # SPEC §8.1: the food's truth, step by step (static = mission.target, the thesis)
        self.target_motion = target.TargetMotion(self.config.target_motion, np.asarray(mission.target, dtype=float),
                                                 mission.seed, self.dt)
        self.team = self.config.team  # SPEC §8.3: the K attackers
        self.k = len(self.team)
        self.has_attacker = self.k > 0
        self.lost_attackers: set[int] = set()  # silent attackers, frozen where last seen
        self.attacker_last = {j: np.asarray(m.start, dtype=float) for j, m in enumerate(self.team)}
        self.capture_attackers: list[int] = []  # the attacker of each capture
        self.generators = world.sensor_generators(mission.seed, self.n)
        self.radio = world.radio_generators(mission.seed, self.n)
        self.initial_positions = lattice.initial_positions(self.n, swarm.ideal_distance, swarm.lattice_jitter,
                                                           mission.seed)
        self.alive = np.ones(self.n, dtype=bool)
        # the fleet-wide wind (SPEC §8.4) for the metrics; the UAV nodes fly the same field from the same stream
        self.wind = (WindModel(self.config.wind, mission.seed, self.config.vehicle.integrator_step, self.dt)
                     if self.config.wind.enabled else None)
        self._needed: tuple[int, int, int] | None = None  # (step, alive, estimates due): the barrier's counts
        self.step = 0  # the state index the barrier waits for
        self.odom_inbox: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
        self.estimate_inbox: dict[int, dict[int, dict[str, np.ndarray]]] = {}
        self.attacker_inbox: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]] = {}  # step -> attacker -> state
        self.previous: dict | None = None  # what tick i-1 sent, for the records and captures of step i-1
        self.captures: list[dict[str, float]] = []
        self.lost_agents: list[dict[str, object]] = []
        self.rejoined_agents: list[dict[str, object]] = []  # lost agents that came back (healed links)
        self._lost_ids: set[int] = set()  # lost (not captured) agents the world would re-admit
        self.metrics_rows: list[dict[str, float]] = []
        self.records: list[dict] = []  # per step: ids, positions, commands (for tests / equivalence)
        self.reach_time: float | None = None
        self.finished = Future()  # done once finish() ran (``done``): a spin until it returns at once
        self.interrupted = False
        self.summary: dict | None = None
        self.dds_stuck = False  # the done status did not get through DDS in time (see DONE_STATUS_TIMEOUT_S)
        self.rejected = RejectionCounter(self, "message")
        self.late_messages = 0  # messages of steps already closed (duplicates), dropped silently
        self._tick_wall = time.monotonic()
        self._start_wall: float | None = None
        self._graph_ready = False
        self._recorder = 1 if recorder_subscribes else 0  # a bag recorder also reads every topic
        self._created = time.monotonic()
        self.startup_s: float | None = None  # wall time from creation to the first tick (discovery)
        self.writer = RunWriter(Path(out_dir), attackers=self.k) if out_dir is not None else None
        if self.writer:
            self.writer.write_config(self.config.to_ros_params_yaml())
        self.show_progress = show_progress
        self.progress: Progress | None = None  # starts with the first tick

        self._sensing_pubs = [self.create_publisher(Float64MultiArray, names.sensing_topic(k), qos.STATE_QOS)
                              for k in range(self.n)]
        self._status_pub = self.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS)
        self._clock_pub = self.create_publisher(ClockMsg, names.CLOCK, qos.CLOCK_QOS)
        for k in range(self.n):
            self.create_subscription(Odometry, names.odom_topic(k), lambda m, k=k: self.on_uav_odom(k, m),
                                     qos.ODOM_READER_QOS, raw=True)
            self.create_subscription(Float64MultiArray, names.estimate_topic(k),
                                     lambda m, k=k: self.on_estimate(k, m), qos.READER_QOS, raw=True)
        for j in range(self.k):
            self.create_subscription(Odometry, names.attacker_odom_topic(j), lambda m, j=j: self.on_attacker_odom(j, m),
                                     qos.ODOM_READER_QOS, raw=True)
        self._markers_pub = self.create_publisher(MarkerArray, names.MARKERS, qos.STATE_QOS)
        self._scene = markers.SceneMarkers(track_target=True)  # draws a moving target's path (SPEC §8.1)
        self._fast_markers = True  # scenes encoded as CDR (the reference bag's encoder), see _scene_cdr
        self._scene_kinds_checked: set[tuple] = set()
        self.scene_mismatches = 0
        self.foxglove = None
        if foxglove_port is not None:
            from fishuav_swarm.viz.foxglove_view import FoxgloveView  # noqa: PLC0415 (optional dependency)

            self.foxglove = FoxgloveView(foxglove_port)
            self.get_logger().info(f"live Foxglove view on {self.foxglove.url}")
        self.create_timer(0.02, self._on_wall_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------------ inputs
    def _step_ok(self, step: int | None, what: str) -> bool:
        if step is not None and step < self.step:
            self.late_messages += 1  # e.g. the start-up state repeated after tick 0: already have it
            return False
        if step is None or step > self.step:
            self.rejected.reject("off_step", f"{what} for step {step}, barrier at {self.step}")
            return False
        return True

    def on_uav_odom(self, k: int, msg: Odometry | bytes) -> None:
        decoded = decode_odometry(msg, self.dt, self.rejected)
        if decoded is None:
            return
        state, step = decoded
        if not self._step_ok(step, f"odometry of {k}"):
            return
        if not self.alive[k] and k in self._lost_ids:
            self._readmit(k)  # a lost agent is back (a healed link), in step with the barrier
        if self.alive[k]:
            inbox = self.odom_inbox.setdefault(step, {})
            if k in inbox:
                if not np.array_equal(inbox[k][0], state.position):
                    self.rejected.reject("duplicate", f"a second, different odometry of {k} for step {step}")
                return
            inbox[k] = (state.position, state.velocity)
            self._try_advance()

    def _readmit(self, k: int) -> None:
        """A lost agent's odometry arrived for the step the barrier waits for: it flies on from there (its
        vehicle held its state while it was cut off; its estimates resume from where they were)."""
        self.alive[k] = True
        self._needed = None
        self._lost_ids.discard(k)
        t = self.step * self.dt
        self.rejoined_agents.append({"agent": k, "t": t})
        self.get_logger().warning(f"agent {k} is back at t={t:.1f} s: re-admitted")

    def on_attacker_odom(self, j: int, msg: Odometry | bytes) -> None:
        decoded = decode_odometry(msg, self.dt, self.rejected)
        if decoded is None:
            return
        state, step = decoded
        if j in self.lost_attackers:
            return
        if self._step_ok(step, f"odometry of attacker {j}"):
            inbox = self.attacker_inbox.setdefault(step, {})
            if j in inbox:
                if not np.array_equal(inbox[j][0], state.position):
                    self.rejected.reject("duplicate", f"a second, different odometry of attacker {j} for step {step}")
                return
            inbox[j] = (state.position, state.velocity)
            self._try_advance()

    def on_estimate(self, k: int, msg: Float64MultiArray | bytes) -> None:
        try:
            fields = records.decode(records.ESTIMATE, msg)
            step = records.integer(fields["step"], "step")
            slots = max(1, self.k)
            if fields["w_attacker"].size != 3 * slots or fields["w_attacker_noncoop"].size != 3 * slots:
                raise records.RecordError("wrong_length", f"attacker estimates of {fields['w_attacker'].size} values, "
                                          f"expected {3 * slots}")
            if records.integer(fields["agent"], "agent") != k:
                raise records.RecordError("wrong_sender", f"estimate of {fields['agent'][0]} on /uav_{k}")
        except records.RecordError as exc:
            self.rejected.reject(exc.reason, str(exc))
            return
        if step == self.step - 1 and self.alive[k]:
            inbox = self.estimate_inbox.setdefault(step, {})
            if k in inbox:
                self.rejected.reject("duplicate", f"a second estimate of {k} for step {step}")
                return
            inbox[k] = fields
            self._try_advance()
        else:
            self.rejected.reject("off_step", f"estimate of {k} for step {step}, barrier at {self.step}")

    # ------------------------------------------------------------------ barrier
    def _missing(self) -> tuple[list[int], list[int]]:
        """Alive agents whose part of the current barrier is missing, and the attackers whose odometry is."""
        i = self.step
        odoms = self.odom_inbox.get(i, {})
        estimates = self.estimate_inbox.get(i - 1, {})
        need_estimate = set(self.previous["ids"].tolist()) if self.previous else set()
        missing = [int(k) for k in np.flatnonzero(self.alive)
                   if k not in odoms or (k in need_estimate and k not in estimates)]
        attackers = self.attacker_inbox.get(i, {})
        attacker_missing = [j for j in range(self.k) if j not in attackers and j not in self.lost_attackers]
        return missing, attacker_missing

    def barrier_missing(self) -> tuple[list[int], list[int]]:
        """The agents and attackers whose part of the current barrier has not arrived (for a start-up report)."""
        return self._missing()

    def graph_ready(self) -> bool:
        """Start-up: every publisher sees its expected subscribers (discovery complete), SPEC-free plumbing."""
        if not self._graph_ready and not self.graph_gaps(limit=1):
            self._graph_ready = True
        return self._graph_ready

    def graph_gaps(self, limit: int | None = None) -> list[str]:
        """What discovery has not shown yet, at most ``limit`` entries (``"/uav_3/sensing: 0 of 1 subscribers"``);
        empty once every expected endpoint is seen."""
        gaps: list[str] = []

        def short(topic: str, seen: int, expected: int, kind: str) -> bool:
            if seen < expected:
                gaps.append(f"{topic}: {seen} of {expected} {kind}")
            return limit is not None and len(gaps) >= limit

        attacker, rec = self.k, self._recorder
        for k in range(self.n):
            for topic, expected_subscribers, expected_publishers in (
                    (names.odom_topic(k), 2 + attacker + rec, 0), (names.cmd_vel_topic(k), 1 + rec, 1),
                    (names.sensing_topic(k), 1 + rec, 0), (names.estimate_topic(k), 0, 1),
                    (names.diffusion_topic(k), rec, 0)):
                if ((expected_subscribers and short(topic, self.count_subscribers(topic), expected_subscribers,
                                                    "subscribers"))
                        or (expected_publishers and short(topic, self.count_publishers(topic), expected_publishers,
                                                          "publishers"))):
                    return gaps
        if short(names.STATUS, self.count_subscribers(names.STATUS), 2 * self.n + attacker + rec, "subscribers"):
            return gaps
        splitting = [j for j, m in enumerate(self.team) if m.tactic == "split"]
        for j in range(self.k):  # the world, a recorder and the other split attackers (their assignment) read it
            peers = len(splitting) - 1 if j in splitting else 0
            topic = names.attacker_odom_topic(j)
            if short(topic, self.count_subscribers(topic), 1 + rec + peers, "subscribers"):
                return gaps
        return gaps

    def _barrier_may_be_complete(self) -> bool:
        """O(1) pre-check before the O(N) :meth:`_missing` (called on every message): enough parts in?"""
        if self._needed is None or self._needed[0] != self.step:  # once per tick and after a loss
            prev = np.asarray(self.previous["ids"] if self.previous else [], dtype=int)
            self._needed = (self.step, int(np.count_nonzero(self.alive)), int(np.count_nonzero(self.alive[prev])))
        _, alive, estimates = self._needed
        return (len(self.odom_inbox.get(self.step, ())) >= alive
                and len(self.estimate_inbox.get(self.step - 1, ())) >= estimates)

    def _try_advance(self) -> None:
        while not self.done:
            if self.step == 0 and not self.graph_ready():
                return
            if not self._barrier_may_be_complete():
                return
            missing, attacker_missing = self._missing()
            if missing or attacker_missing:
                return
            if self.rtf > 0 and self._start_wall is not None:
                due = self._start_wall + self.step * self.dt / self.rtf
                if time.monotonic() < due:
                    return  # the wall timer comes back
            self._advance()

    def _on_wall_timer(self) -> None:
        if self.done:
            return
        self._try_advance()
        if self.done:
            return
        limit = self.barrier_timeout * (STARTUP_GRACE if self.step <= 1 else 1.0)  # first barrier: matching
        if time.monotonic() - self._tick_wall > limit and (self.previous or self.step == 0):
            missing, attacker_missing = self._missing()
            if self.step == 0:
                return  # start-up: the runner decides how long discovery may take
            t = self.step * self.dt
            for k in missing:
                self.alive[k] = False
                self._needed = None
                self._lost_ids.add(k)
                self.lost_agents.append({"agent": k, "t": t, "reason": "barrier timeout"})
                self.get_logger().error(f"agent {k} silent for {self.barrier_timeout} s at t={t:.1f} s: lost")
            for j in attacker_missing:
                self.lost_attackers.add(j)
                name = self.config.attacker_names[j]
                self.lost_agents.append({"agent": "attacker" if self.k == 1 else f"attacker {name}", "t": t,
                                         "reason": "barrier timeout"})
                self.get_logger().error(f"attacker {name} silent for {self.barrier_timeout} s: lost, frozen at its "
                                        "last position")
            self._try_advance()

    def _advance(self) -> None:
        """Barrier complete for state i: record step i-1 and its captures, end test, then tick i."""
        i, swarm = self.step, self.config.swarm
        if self._start_wall is None:
            self._start_wall = time.monotonic()
            self.startup_s = self._start_wall - self._created
            self.get_logger().info(f"{self.n} UAVs in hover ({self.vehicle_kind}, mode {self.config.vehicle.mode}), "
                                   f"{self.k} attacker{'s' if self.k != 1 else ''}: every node discovered after "
                                   f"{self.startup_s:.1f} s; flying")
            self.progress = Progress(self.duration) if self.show_progress else None
        odoms = self.odom_inbox.pop(i, {})
        attacker_now, attacker_velocity = self._attackers_at(self.attacker_inbox.pop(i, {}))
        previous = self.previous
        if previous is not None:
            ids = np.flatnonzero(self.alive)
            self._capture(i, previous, ids, np.array([odoms[k][0] for k in ids]).reshape(-1, 3), attacker_now)
        ids = np.flatnonzero(self.alive)
        positions = np.array([odoms[k][0] for k in ids]).reshape(-1, 3)
        velocities = np.array([odoms[k][1] for k in ids]).reshape(-1, 3)
        target_now, target_velocity = self.target_motion.state(i)
        reached = previous is not None and world.mission_reached(
            self.config.mission.end_test, positions, target_now, swarm.arrival_radius, swarm.attacker_radius)
        if reached or i >= self.last_step or len(ids) == 0:
            if previous is not None:
                self._record_previous(i, previous)
            if reached:
                self.reach_time = i * self.dt
            self.finish(sim_time=i * self.dt)
            return
        # tick i first, so the agents work on it while this process records step i-1 (metrics, CSV, markers)
        self._tick(i, ids, positions, velocities, attacker_now, attacker_velocity, target_now, target_velocity)
        if previous is not None:
            self._record_previous(i, previous)

    def _attackers_at(self, inbox: dict[int, tuple[np.ndarray, np.ndarray]]
                      ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(K, 3) positions and velocities of the attackers for this tick (a lost one: frozen, at rest)."""
        if not self.has_attacker:
            return None, None
        positions, velocities = np.zeros((self.k, 3)), np.zeros((self.k, 3))
        for j in range(self.k):
            if j in inbox:
                positions[j], velocities[j] = inbox[j]
                self.attacker_last[j] = positions[j].copy()
            else:
                positions[j] = self.attacker_last[j]
        return positions, velocities

    def _record_previous(self, i: int, prev: dict) -> None:
        """Metrics, CSV rows and the scene of step i-1 (``prev``, as the reference engine records them)."""
        estimates = self.estimate_inbox.pop(i - 1, {})
        present = np.array([k in estimates for k in prev["ids"]], dtype=bool)
        ids = prev["ids"][present]
        est = [estimates[k] for k in ids]

        slots = max(1, self.k)
        widths = {"zone": 1, "w_food": 3, "w_food_noncoop": 3, "command": 3, "w_attacker": 3 * slots,
                  "w_attacker_noncoop": 3 * slots}

        def column(label: str) -> np.ndarray:
            return stack_estimates(est, label, widths[label])

        zone = column("zone")[:, 0].astype(np.int64)
        w_food = column("w_food")
        w_attacker = column("w_attacker").reshape(len(ids), slots, 3)
        w_attacker_noncoop = column("w_attacker_noncoop").reshape(len(ids), slots, 3)
        adjacency = prev["adjacency"][np.ix_(present, present)]
        last = self.records[-1] if self.records and self.records[-1]["step"] == i - 2 else None
        flown = (world.commands_by_id(ids, last["ids"], last["commands"]) if last is not None
                 else np.full((len(ids), 3), np.nan))
        wind = None if self.wind is None else self.wind.fleet_interval(i - 1).mean(axis=0)
        row = world.step_metrics(prev["positions"][present], prev["velocities"][present], adjacency, zone, w_food,
                                 column("w_food_noncoop"), w_attacker if prev["attacker"] is not None else None,
                                 w_attacker_noncoop if prev["attacker"] is not None else None,
                                 prev["target"], prev["attacker"], commands_flown=flown, wind=wind,
                                 target_velocity=prev["target_velocity"] if self.config.target_motion.moving else None,
                                 obstacles=self.obstacles, body_radius=self.config.world.body_radius,
                                 capture_radius=self.config.attacker.capture_radius)
        self.collisions += [{"agent": k, "t": (i - 1) * self.dt} for k in world.colliding_ids(
            ids, prev["positions"][present], self.obstacles, self.config.world.body_radius)]
        self.metrics_rows.append(row)
        self.records.append({"step": i - 1, "ids": ids, "positions": prev["positions"][present],
                             "commands": column("command"), "graph_ids": prev["ids"],
                             "adjacency": prev["adjacency"]})
        if self.writer:
            attacker_row = None if prev["attacker"] is None else (prev["attacker"], prev["attacker_velocity"])
            self.writer.write_step((i - 1) * self.dt, ids, prev["positions"][present], prev["velocities"][present],
                                   zone, w_food, w_attacker, attacker_row,
                                   dict(row, **capture_counts(self.capture_attackers, self.k)))
        self._publish_scene((i - 1) * self.dt, ids, prev["positions"][present], zone, adjacency, w_food,
                            w_attacker if prev["attacker"] is not None else None, prev["attacker"], wind,
                            prev["target"])
        if self.progress:
            self.progress.update(i * self.dt, {z: int(row[f"zone_{z}"]) for z in (1, 2, 3, 4)}, len(self.captures),
                                 int(self.alive.sum()))

    def _capture(self, i: int, prev: dict, ids_now: np.ndarray, positions_now: np.ndarray,
                 attacker_now: np.ndarray | None) -> None:
        """SPEC §4.7 step 8 (§8.3: by any attacker): captures over the step i-1 -> i (``prev``: step i-1's state)."""
        if prev["attacker"] is not None and attacker_now is not None and len(ids_now):
            start = {int(k): p for k, p in zip(prev["ids"], prev["positions"], strict=True)}
            moved = np.array([k in start for k in ids_now])
            if moved.any():
                by = chase.capturing_attacker(np.array([start[k] for k in ids_now[moved]]), positions_now[moved],
                                              prev["attacker"], attacker_now, self.team)
                for k, j in zip(ids_now[moved][by >= 0], by[by >= 0], strict=True):
                    self.alive[k] = False
                    self._needed = None
                    self.captures.append({"agent": int(k), "t": i * self.dt})
                    self.capture_attackers.append(int(j))

    def _publish_scene(self, t: float, ids: np.ndarray, positions: np.ndarray, zone: np.ndarray,
                       adjacency: np.ndarray, w_food: np.ndarray, w_attacker: np.ndarray | None,
                       attacker: np.ndarray | None, wind: np.ndarray | None = None,
                       target_now: np.ndarray | None = None) -> None:
        """/swarm/markers (and the live Foxglove view): UAVs by zone, attacker, target, radio edges, estimates,
        the wind arrow, obstacles and the moving target's path."""
        edges = [(int(a), int(b)) for a, b in zip(*np.nonzero(np.triu(adjacency, k=1)), strict=True)]
        target_now = self.target_motion.start if target_now is None else target_now
        scene = (t, ids, positions, zone, target_now, attacker, self.config.swarm.attacker_radius, edges, w_food,
                 w_attacker)
        if self._recorder or self.foxglove is not None or self._markers_pub.get_subscription_count():
            self._markers_pub.publish(self._scene_cdr(scene, wind))
        elif self._scene.path is not None:  # nobody draws this scene: only the target's path goes on
            self._scene.path.add(target_now)
        if self.foxglove is not None:
            self.foxglove.publish(*scene, obstacles=self.obstacles, target_path=self._scene.target_path)

    def _scene_cdr(self, scene: tuple, wind: np.ndarray | None) -> bytes:
        """The MarkerArray ``self._scene.update`` builds, CDR-encoded without message objects
        (:func:`fishuav_swarm.engine.bag.scene_marker_array`, the reference bag's encoder). The first scene of
        every kind (namespaces drawn, deletions or not; every scene with :attr:`check_every_scene`) is compared
        with ``SceneMarkers``' message: on a mismatch the node logs it and builds them with ``SceneMarkers``."""
        if not self._fast_markers:
            return serialize_message(self._scene.update(*scene, wind=wind, obstacles=self.obstacles))
        t, ids, positions, zone, target_now, attacker, radius, edges, w_food, w_attacker = scene
        s = markers.scene(t, np.asarray(ids).tolist(), positions, zone, target_now, attacker, radius, edges, w_food,
                          w_attacker, wind, obstacles=self.obstacles)
        if self._scene.path is not None:
            self._scene.path.add(s.target)
        previous = self._scene.shown
        data, shown, kind = engine_bag.scene_marker_array(s, self._scene.target_path, previous, self._scene.frame_id)
        if self.check_every_scene or kind not in self._scene_kinds_checked:
            reference = markers.SceneMarkers(self._scene.frame_id)
            reference.shown = previous
            built = reference.update(*scene, wind=wind, obstacles=self.obstacles, target_path=self._scene.target_path)
            if deserialize_message(data, MarkerArray) != built:
                self.get_logger().warning("the CDR scene markers differ from SceneMarkers' (markers.py changed?): "
                                          "building them with SceneMarkers from now on")
                self._fast_markers, self._scene.shown = False, reference.shown
                self.scene_mismatches += 1
                return serialize_message(built)
            self._scene_kinds_checked.add(kind)
        self._scene.shown = shown
        return data

    def _tick(self, i: int, ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
              attacker_now: np.ndarray | None, attacker_velocity: np.ndarray | None, target_now: np.ndarray,
              target_velocity: np.ndarray) -> None:
        """SPEC §4.7 steps 1–2 for tick i: clock, status, and every alive agent's sensing."""
        swarm = self.config.swarm
        occluders = self.occluders
        view = world.drop_exchanges(world.perceive(ids, positions, swarm, occluders), self.radio, swarm.drop_rate)
        noise = world.draw_fleet_noise(self.generators, ids, self.k)
        attacker_seen = attacker_now if self.has_attacker else None
        observation = agent.make_observation(positions, velocities, view.degrees, target_now, attacker_seen, noise,
                                             swarm, world.line_of_sight(positions, target_now, occluders),
                                             world.lines_of_sight(positions, attacker_seen, occluders))
        t = i * self.dt
        self._clock_pub.publish(cdr.clock(t))
        self._status_pub.publish(records.encode_cdr(records.STATUS, {"step": i, "alive": ids, "done": 0}))
        for row, k in enumerate(ids):
            neighbors = ids[view.neighbor_rows[row][view.neighbor_mask[row]]]
            sensed_rows = view.sensed_rows[row][view.sensed_mask[row]]
            fields = {"step": i, "agent": k, "food_direction": observation.food_direction[row],
                      "food_distance": observation.food_distance[row:row + 1]}
            if observation.attacker_direction is not None:
                fields["attacker_direction"] = observation.attacker_direction[row].reshape(-1)
                fields["attacker_distance"] = observation.attacker_distance[row]
            if observation.food_visible is not None:
                fields["food_visible"] = float(observation.food_visible[row])
            if observation.attacker_visible is not None:
                fields["attacker_visible"] = observation.attacker_visible[row].astype(float)
            fields.update({"degree": view.degrees[row], "neighbors": neighbors, "sensed_ids": ids[sensed_rows],
                           "sensed_positions": positions[sensed_rows], "sensed_velocities": velocities[sensed_rows]})
            self._sensing_pubs[k].publish(records.encode_cdr(records.SENSING, fields))
        self.previous = {"ids": ids, "positions": positions, "velocities": velocities,
                         "adjacency": view.adjacency, "attacker": attacker_now,
                         "attacker_velocity": attacker_velocity, "target": target_now,
                         "target_velocity": target_velocity}
        self.step = i + 1
        self._tick_wall = time.monotonic()

    # ------------------------------------------------------------------ end
    @property
    def done(self) -> bool:
        """The run is over: :meth:`finish` ran."""
        return self.finished.done()

    def finish(self, interrupted: bool = False, sim_time: float | None = None) -> dict:
        """Stop the clock, tell every node the run is over, write summary.json; idempotent."""
        if self.summary is not None:
            return self.summary
        self.interrupted = interrupted
        self.finished.set_result(True)
        wall = time.monotonic() - (self._start_wall or time.monotonic())
        alive = np.flatnonzero(self.alive)
        self._publish_done_status(records.encode_cdr(records.STATUS, {"step": self.step, "alive": alive, "done": 1}))
        if self.progress:
            self.progress.close()
        steps = round(sim_time / self.dt) if sim_time is not None else max(0, self.step - 1)
        sim_time = steps * self.dt
        self.summary = summarize(self.config, engine_name="ros", vehicle=self.vehicle_kind,
                                 metrics_rows=self.metrics_rows, sim_time=sim_time, wall=wall,
                                 reach_time=self.reach_time, captures=self.captures, survivors=len(alive),
                                 steps=steps, interrupted=interrupted, saturation_fraction=None,
                                 lost_agents=self.lost_agents, collisions=self.collisions,
                                 capture_attackers=self.capture_attackers)
        self.summary["rejoined_agents"] = self.rejoined_agents
        if self.writer:
            self.writer.write_summary(self.summary)
            self.writer.close()
        if self.foxglove is not None:
            self.foxglove.close()
        return self.summary

    def _publish_done_status(self, data: bytes) -> None:
        """Publish the final status, waiting at most :data:`DONE_STATUS_TIMEOUT_S` for DDS to take it.

        The publish runs in a daemon thread; if it has not returned by then, :attr:`dds_stuck` is set, an error
        is logged and the run goes on to write its outputs (the thread is left behind: the process must then
        end without DDS teardown, see ``launcher.run_ros``). An error raised by the publish is raised here."""
        if not call_within(lambda: self._status_pub.publish(data), DONE_STATUS_TIMEOUT_S, "world-done-status"):
            self.dds_stuck = True
            self.get_logger().error(f"the done status was not taken by DDS within {DONE_STATUS_TIMEOUT_S} s (a "
                                    "DDS call is stuck, e.g. on a killed peer's shared memory); writing the "
                                    "outputs without it")
