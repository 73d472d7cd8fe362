"""The ROS 2 node graph of a run: which nodes exist, their parameters, and the in-process (``single``) layout.

Nodes per run: one ``UavNode`` and one ``DiffusionNode`` per agent, one ``AttackerNode`` per attacker (SPEC
§8.3; none without) and the ``WorldNode``. Every node gets its parameters as overrides built from the resolved
:class:`RunConfig` (the same values the reference engine uses), through the descriptors it declares.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import rclpy
import rclpy.logging
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from fishuav_attacker.nodes.attacker_node import AttackerNode
from fishuav_dynamics.nodes.uav_node import UavNode
from fishuav_msgs_py.interrupt import DeferredSignals
from fishuav_msgs_py.parameters import coerce
from fishuav_swarm.config import BLOCKS, RunConfig
from fishuav_swarm.core import lattice
from fishuav_swarm.nodes.common import attacker_entry_specs, block_specs
from fishuav_swarm.nodes.diffusion_node import DiffusionNode
from fishuav_swarm.nodes.world_node import WorldNode

LOG_LEVELS = ("debug", "info", "warn", "error")
LOG_LEVEL_ENV = "FISHUAV_LOG_LEVEL"  # the runner's --log-level, inherited by every worker process
_MIDDLEWARE_LOGGERS = ("rcl", "rmw_fastrtps_cpp", "rmw_fastrtps_shared_cpp", "rclpy")


def apply_log_level(level: str | None = None) -> str:
    """Set this process's default ROS log level: ``level``, else ``$FISHUAV_LOG_LEVEL``, else ``info``.

    At ``debug`` the nodes' own detail shows (e.g. each UAV's hover line); rcl's and the RMW's debug chatter
    (dozens of lines per node) stays at info. Returns the level applied.
    """
    level = (level or os.environ.get(LOG_LEVEL_ENV) or "info").lower()
    if level not in LOG_LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LOG_LEVELS)}, got {level!r}")
    severity = {"debug": rclpy.logging.LoggingSeverity.DEBUG, "info": rclpy.logging.LoggingSeverity.INFO,
                "warn": rclpy.logging.LoggingSeverity.WARN, "error": rclpy.logging.LoggingSeverity.ERROR}[level]
    rclpy.logging.set_logger_level("", severity)
    for name in _MIDDLEWARE_LOGGERS:
        rclpy.logging.set_logger_level(name, max(severity, rclpy.logging.LoggingSeverity.INFO))
    return level


def config_overrides(config: RunConfig) -> list[Parameter]:
    """Every ``block.key`` of the configuration as a typed parameter override."""
    kinds = {s.name: s.descriptor.type for s in block_specs(*BLOCKS)}
    kinds.update({s.name: s.descriptor.type for name in config.attackers.names for s in attacker_entry_specs(name)})
    # world.obstacles.* (named entries) carry their own types: strings, string arrays, doubles, double arrays
    return [Parameter(name, value=coerce(value, kinds[name]) if name in kinds else _obstacle_value(value))
            for name, value in config.flat_items()]


def _obstacle_value(value: Any) -> Any:
    """An obstacle parameter's value with ints as doubles (a YAML ``radius: 2`` is a double parameter)."""
    if isinstance(value, list):
        return [float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v for v in value]
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: kind ('uav', 'diffusion', 'attacker', 'world') and agent id (an attacker's: its
    index j; the thesis's single attacker: -1, label ``attacker``)."""

    kind: str
    agent: int = -1

    def label(self) -> str:
        return f"{self.kind}:{self.agent}" if self.agent >= 0 else self.kind

    @classmethod
    def parse(cls, text: str) -> NodeSpec:
        kind, _, agent = text.partition(":")
        return cls(kind, int(agent) if agent else -1)


def agent_specs(config: RunConfig) -> list[NodeSpec]:
    """All nodes but the world, agent by agent (UAV then diffusion), then the attackers (SPEC §8.3)."""
    specs = [NodeSpec(kind, k) for k in range(config.swarm.n) for kind in ("uav", "diffusion")]
    k = len(config.team)
    specs += [NodeSpec("attacker")] if k == 1 else [NodeSpec("attacker", j) for j in range(k)]
    return specs


NEIGHBOR_TIMEOUT_SHARE = 0.4  # a diffusion node gives up on a silent neighbour well before the world's barrier


TYPE_DESCRIPTION_SERVICE = "start_type_description_service"  # rclpy's parameter for ~/get_type_description


def make_node(spec: NodeSpec, config: RunConfig, vehicle: str, context: Context | None,
              world_options: dict[str, Any] | None = None, barrier_timeout: float = 10.0,
              services: bool = True) -> Node:
    """Create one node of the graph with its parameters from ``config``.

    A diffusion node waits ``NEIGHBOR_TIMEOUT_SHARE * barrier_timeout`` for a silent neighbour, so the
    neighbours of a dead agent still answer the world's barrier in time (no cascade of lost agents).
    ``services=False``: no ``~/get_type_description`` service and no parameter services on the UAV node (the
    other nodes never start them); topics, messages and parameter values stay the same. Every service is two
    DDS endpoints that each participant's discovery matches: see ``launcher.services_default``.
    """
    overrides = config_overrides(config)
    if not services:
        overrides.append(Parameter(TYPE_DESCRIPTION_SERVICE, value=False))
    if spec.kind == "uav":
        start = lattice.initial_positions(config.swarm.n, config.swarm.ideal_distance, config.swarm.lattice_jitter,
                                          config.mission.seed)[spec.agent]
        return UavNode(spec.agent, initial_position=[float(v) for v in start], hold_interval=config.swarm.dt,
                       v_max=config.swarm.v_max, lockstep=True, vehicle_kind=vehicle,
                       parameter_overrides=overrides, context=context, parameter_services=services)
    if spec.kind == "diffusion":
        return DiffusionNode(spec.agent, parameter_overrides=overrides, context=context,
                             neighbor_timeout=NEIGHBOR_TIMEOUT_SHARE * barrier_timeout)
    if spec.kind == "attacker":
        return AttackerNode(max(0, spec.agent), parameter_overrides=overrides, context=context)
    if spec.kind == "world":
        return WorldNode(parameter_overrides=overrides, context=context, vehicle=vehicle, **(world_options or {}))
    raise ValueError(f"unknown node kind {spec.kind!r}")


def recorded_topics(config: RunConfig) -> list[tuple[str, type, object]]:
    """Every swarm topic of a run with its type and publisher QoS (what the bag records)."""
    from geometry_msgs.msg import TwistStamped  # noqa: PLC0415
    from nav_msgs.msg import Odometry  # noqa: PLC0415
    from rosgraph_msgs.msg import Clock  # noqa: PLC0415
    from std_msgs.msg import Float64MultiArray, UInt64  # noqa: PLC0415
    from visualization_msgs.msg import MarkerArray  # noqa: PLC0415

    from fishuav_msgs_py import names, qos  # noqa: PLC0415

    topics: list[tuple[str, type, object]] = []
    for k in range(config.swarm.n):
        topics += [(names.odom_topic(k), Odometry, qos.ODOM_QOS),
                   (names.cmd_vel_topic(k), TwistStamped, qos.COMMAND_QOS),
                   (names.diffusion_topic(k), Float64MultiArray, qos.EXCHANGE_READER_QOS),
                   (names.sensing_topic(k), Float64MultiArray, qos.STATE_QOS),
                   (names.estimate_topic(k), Float64MultiArray, qos.STATE_QOS),
                   (names.rejected_commands_topic(k), UInt64, qos.COUNTER_QOS)]
    topics += [(names.attacker_odom_topic(j), Odometry, qos.ODOM_QOS) for j in range(len(config.team))]
    topics += [(names.STATUS, Float64MultiArray, qos.STATUS_QOS), (names.MARKERS, MarkerArray, qos.STATE_QOS),
               (names.CLOCK, Clock, qos.CLOCK_QOS)]
    return topics


class BagRecording:
    """A recorder node + rosbag2 MCAP writer for ``<out>/bag`` (written from a background thread)."""

    def __init__(self, config: RunConfig, context: Context, bag_dir, services: bool = True) -> None:
        from fishuav_msgs_py.recording import BagWriter, Recorder  # noqa: PLC0415
        from fishuav_swarm.nodes.common import USE_SIM_TIME  # noqa: PLC0415

        self.writer = BagWriter(bag_dir)
        overrides = [USE_SIM_TIME] + ([] if services else [Parameter(TYPE_DESCRIPTION_SERVICE, value=False)])
        self.node = Node("recorder", context=context, parameter_overrides=overrides,
                         start_parameter_services=False, enable_rosout=False)
        self.recorder = Recorder(self.node, self.writer, recorded_topics(config))

    def close(self, destroy_node: bool = True) -> dict[str, int]:
        """Finalise the bag (idempotent); returns the message count per topic. ``destroy_node=False``: the bag's
        file only, the recorder's subscriptions and node are left to :meth:`destroy_node` (a DDS call, which the
        runner bounds: ``launcher._teardown``)."""
        if destroy_node:
            self.recorder.destroy()
        self.writer.close()
        if destroy_node:
            self.destroy_node()
        return dict(self.writer.counts)

    def destroy_node(self) -> None:
        """Destroy the recorder's subscriptions and node (idempotent)."""
        self.recorder.destroy()
        self.node.destroy_node()


def make_world(config: RunConfig, vehicle: str, context: Context, *, duration: float | None, out_dir,
               barrier_timeout: float, rtf: float, show_progress: bool, foxglove_port: int | None,
               record: bool, services: bool = True) -> tuple[WorldNode, BagRecording | None]:
    """The world node of a run and, when recording into ``out_dir``, the bag recorder beside it."""
    recording = BagRecording(config, context, Path(out_dir) / "bag", services) if record and out_dir else None
    world = make_node(NodeSpec("world"), config, vehicle, context,
                      {"duration": duration, "out_dir": out_dir, "barrier_timeout": barrier_timeout, "rtf": rtf,
                       "show_progress": show_progress, "foxglove_port": foxglove_port,
                       "recorder_subscribes": recording is not None}, services=services)
    return world, recording


def spin_until(executor: EventsExecutor, done, timeout_sec: float = 0.05, future: Future | None = None) -> None:
    """Spin until ``done()`` (EventsExecutor.spin() starves timers in these wheels): with ``spin_once``, one
    callback per check; with a ``future`` that completes when ``done()`` turns true, every callback of up to
    ``timeout_sec`` per call (``spin_until_future_complete``) and ``done()`` checked between calls."""
    with DeferredSignals() as signals:  # Ctrl-C between callbacks, never inside one
        while not done():
            if future is None:
                signals.spin_once(executor, timeout_sec=timeout_sec)
            else:
                signals.spin_until_complete(executor, future, timeout_sec=timeout_sec)


def spin_count(executor: EventsExecutor, count: int, timeout_sec: float) -> None:
    """``count`` spins (at most ``timeout_sec`` each), e.g. to let a final status reach every node."""
    with DeferredSignals() as signals:
        for _ in range(count):
            signals.spin_once(executor, timeout_sec=timeout_sec)


def run_single(config: RunConfig, *, vehicle: str = "dynamic", duration: float | None = None, out_dir=None,
               show_progress: bool = False, rtf: float = 0.0, barrier_timeout: float = 10.0,
               context: Context | None = None, foxglove_port: int | None = None,
               record: bool = True) -> tuple[dict, WorldNode, list[Node]]:
    """Every node in this process on one EventsExecutor (the ``single`` layout, what in-process tests use).

    Returns (summary, world node, other nodes); the nodes are destroyed, their state stays readable.
    """
    own_context = context is None
    if own_context:
        context = Context()
        rclpy.init(context=context)
        apply_log_level()
    nodes: list[Node] = []
    world = None
    recording = None
    try:
        world, recording = make_world(config, vehicle, context, duration=duration, out_dir=out_dir,
                                      barrier_timeout=barrier_timeout, rtf=rtf, show_progress=show_progress,
                                      foxglove_port=foxglove_port, record=record)
        nodes = [make_node(spec, config, vehicle, context, barrier_timeout=barrier_timeout)
                 for spec in agent_specs(config)]
        executor = EventsExecutor(context=context)
        for node in [world, *nodes] + ([recording.node] if recording else []):
            executor.add_node(node)
        try:
            spin_until(executor, lambda: world.done, future=world.finished)
        except (KeyboardInterrupt, ExternalShutdownException):
            world.finish(interrupted=True)
        spin_count(executor, 20, timeout_sec=0.01)  # the done status and the last markers reach the recorder
        executor.shutdown()
        return world.summary, world, nodes
    finally:
        if recording is not None:
            recording.close()
        for node in nodes + ([world] if world is not None else []):
            node.destroy_node()
        if own_context:
            rclpy.try_shutdown(context=context)
