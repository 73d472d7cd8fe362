"""Plumbing shared by the swarm's nodes: parameter blocks, node options, rejection counters."""

from __future__ import annotations

import collections
from typing import Any

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from fishuav_attacker.core import team as attacker_team
from fishuav_attacker.core.team import AttackerTeam
from fishuav_msgs_py import codecs
from fishuav_msgs_py.diagnostics import RejectionDiagnostics
from fishuav_msgs_py.parameters import ParameterSpec, dataclass_parameter_specs, declare_blocks, declare_specs
from fishuav_swarm.config import BLOCKS
from fishuav_swarm.core import obstacles as obstacle_rules
from fishuav_swarm.core.obstacles import Obstacles

BLOCK_CLASSES = BLOCKS  # every parameter block of a run, by its dotted path (fishuav_swarm.config)
USE_SIM_TIME = Parameter("use_sim_time", value=True)


def block_specs(*blocks: str) -> list[ParameterSpec]:
    return [spec for block in blocks for spec in dataclass_parameter_specs(BLOCK_CLASSES[block], block)]


def agent_id_spec(agent_id: int) -> ParameterSpec:
    return ParameterSpec("agent_id", int(agent_id), ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, description="agent index k (topics /uav_<k>/...) [1]", read_only=True,
        integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)]))


def declare(node: Node, blocks: tuple[str, ...], extra: list[ParameterSpec] = ()) -> tuple[dict[str, Any], dict]:
    """Declare the blocks and the extra specs; returns ({block: dataclass}, {extra name: value})."""
    params = declare_blocks(node, {b: BLOCK_CLASSES[b] for b in blocks})
    return params, declare_specs(node, list(extra))


def declare_obstacles(node: Node) -> Obstacles:
    """Declare ``world.obstacles.names`` and every listed entry's ``world.obstacles.<name>.<key>`` (read-only,
    typed), and build the validated :class:`Obstacles` (SPEC §8.2; none when ``names`` is not given)."""
    prefix = obstacle_rules.CONFIG_PREFIX
    described = {"read_only": True}
    names = node.declare_parameter(f"{prefix}.names", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING_ARRAY, description="obstacle entries, SPEC §8.2 [names]",
        **described)).value
    if not names:
        return Obstacles.empty()
    tree: dict[str, Any] = {"names": list(names)}
    for name in names:
        shape = node.declare_parameter(f"{prefix}.{name}.shape", Parameter.Type.STRING, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, description="sphere | cylinder | box", **described)).value
        entry: dict[str, Any] = {"shape": shape}
        for key in obstacle_rules.SHAPE_KEYS.get(shape, ()):
            vector = (shape, key) in obstacle_rules.SHAPE_VECTOR_LENGTH
            kind = Parameter.Type.DOUBLE_ARRAY if vector else Parameter.Type.DOUBLE
            entry[key] = node.declare_parameter(f"{prefix}.{name}.{key}", kind, ParameterDescriptor(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY if vector else ParameterType.PARAMETER_DOUBLE,
                description=f"{shape} {key} [m]", **described)).value
            if vector and entry[key] is not None:
                entry[key] = list(entry[key])
        tree[name] = entry
    return obstacle_rules.obstacles_from_config(tree, prefix)


def attacker_entry_specs(name: str) -> list[ParameterSpec]:
    """The typed, read-only ``attackers.<name>.<key>`` specs of one attacker entry (SPEC §8.3)."""
    prefix = f"{attacker_team.CONFIG_PREFIX}.{name}"
    return [spec for spec in dataclass_parameter_specs(BLOCK_CLASSES["attacker"], prefix)
            if spec.name[len(prefix) + 1:] in attacker_team.ENTRY_KEYS]


def declare_attackers(node: Node, base) -> AttackerTeam:
    """Declare ``attackers.names`` and every listed entry's keys, and build the validated team over the
    ``attacker:`` block ``base`` (SPEC §8.3; no team when ``names`` is not given: K = 1 from ``base``)."""
    prefix = attacker_team.CONFIG_PREFIX
    names = node.declare_parameter(f"{prefix}.names", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING_ARRAY, description="attacker entries, SPEC §8.3 [names]",
        read_only=True)).value
    if not names:
        return AttackerTeam()
    tree: dict[str, Any] = {"names": list(names)}
    for name in names:
        values = declare_specs(node, attacker_entry_specs(name))
        tree[name] = {key[len(prefix) + len(name) + 2:]: (v if isinstance(v, (str, bool, int, float)) else tuple(v))
                      for key, v in values.items()}
    return attacker_team.team_from_config(tree, base, prefix)


STEP_TOLERANCE = 1e-6  # a stamp must be within this many steps of a whole step


def step_of(stamp_s: float, dt: float) -> int | None:
    """The lockstep index of a stamp, or None if the stamp is not on the Δt grid."""
    step = round(stamp_s / dt)
    return step if abs(stamp_s / dt - step) < STEP_TOLERANCE and step >= 0 else None


def decode_odometry(msg: Odometry | bytes, dt: float, rejected: RejectionCounter,
                    child_frame_id: str | None = None) -> tuple[codecs.OdometryState, int | None] | None:
    """Odometry (a message or its CDR bytes) -> (state, lockstep step or None off the grid); malformed ones are
    rejected (None)."""
    try:
        state = codecs.state_from_odometry(msg)
    except codecs.CodecError as exc:
        rejected.reject("bad_odometry", str(exc))
        return None
    if child_frame_id is not None and state.child_frame_id != child_frame_id:
        rejected.reject("wrong_frame", f"odometry child frame {state.child_frame_id!r}")
        return None
    return state, step_of(state.stamp, dt)


class RejectionCounter:
    """Counts rejected messages by reason, publishes the counts on /diagnostics and logs the first of each
    burst (then throttled)."""

    def __init__(self, node: Node, what: str) -> None:
        self.node, self.what = node, what
        self.by_reason: collections.Counter[str] = collections.Counter()
        self.diagnostics = RejectionDiagnostics(node)  # the counts on /diagnostics

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def reject(self, reason: str, detail: str) -> None:
        first = self.by_reason[reason] == 0
        self.by_reason[reason] += 1
        self.diagnostics.update(self.by_reason)
        message = f"rejected {self.what} ({reason}): {detail} [{self.by_reason[reason]} so far]"
        if first:
            self.node.get_logger().warning(message)
        else:
            self.node.get_logger().warning(message, throttle_duration_sec=5.0)
