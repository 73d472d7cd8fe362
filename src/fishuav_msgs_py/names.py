"""Every topic name and frame id of the fishuav graph, in one place (REP-103 / REP-105 / REP-147).

No other module types a topic string: nodes and tests call these functions. UAV ``k`` lives in
the namespace ``uav_<k>``; its topics are absolute (``/uav_<k>/odom``) so a node's namespace or a
launch remap cannot silently split the graph. ``k`` is a non-negative integer agent id.
"""

from __future__ import annotations

import numbers

WORLD_FRAME = "world"  # the mission frame W of SPEC §1, ENU, z up
ATTACKER_NAMESPACE = "attacker"  # attacker 0 (the thesis's one); attacker j >= 1: attacker_<j> (SPEC §8.3)
ATTACKER_ODOM = "/attacker/odom"  # nav_msgs/Odometry of attacker 0 (SPEC §4.6)
ATTACKER_BASE_LINK = "attacker/base_link"  # child frame of attacker 0's odometry
CLOCK = "/clock"  # rosgraph_msgs/Clock, simulated time
MARKERS = "/swarm/markers"  # visualization_msgs/MarkerArray: the scene for RViz / Foxglove (markers.py)
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray: every node's rejection counts (diagnostics.py)
STATUS = "/swarm/status"  # std_msgs/Float64MultiArray record: the world's tick (step, alive ids, done)

# leaf names inside a UAV namespace (what the absolute names below are built from)
ODOM = "odom"
CMD_VEL = "cmd_vel"
DIFFUSION = "diffusion"
REJECTED_COMMANDS = "rejected_commands"
SENSING = "sensing"
ESTIMATE = "estimate"
BASE_LINK = "base_link"

UAV_PREFIX = "uav_"
UAV_NODE_NAME = "uav"  # node name of the vehicle node inside its namespace


def _agent(k: int) -> int:
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
        raise ValueError(f"agent id must be a non-negative integer, got {k!r}")
    return int(k)


def uav_namespace(k: int) -> str:
    """Namespace of UAV ``k`` without a leading slash: ``uav_<k>``."""
    return f"{UAV_PREFIX}{_agent(k)}"


def odom_topic(k: int) -> str:
    """nav_msgs/Odometry of UAV ``k`` (pose in ``world``, twist in ``uav_<k>/base_link``)."""
    return f"/{uav_namespace(k)}/{ODOM}"


def cmd_vel_topic(k: int) -> str:
    """geometry_msgs/TwistStamped velocity command of UAV ``k``, ``world`` ENU, m/s."""
    return f"/{uav_namespace(k)}/{CMD_VEL}"


def diffusion_topic(k: int) -> str:
    """UAV ``k``'s diffusion estimates (w^f, w^p, v^g) exchanged with its neighbours (SPEC §3)."""
    return f"/{uav_namespace(k)}/{DIFFUSION}"


def rejected_commands_topic(k: int) -> str:
    """std_msgs/UInt64: how many cmd_vel messages UAV ``k`` has rejected so far."""
    return f"/{uav_namespace(k)}/{REJECTED_COMMANDS}"


def base_link(k: int) -> str:
    """Body frame id (FLU) of UAV ``k``: ``uav_<k>/base_link``."""
    return f"{uav_namespace(k)}/{BASE_LINK}"


def agent_from_namespace(namespace: str) -> int | None:
    """Inverse of :func:`uav_namespace` (a leading slash is allowed); None if it is not a UAV's."""
    name = namespace.strip("/")
    if not name.startswith(UAV_PREFIX) or not name[len(UAV_PREFIX):].isdigit():
        return None
    return int(name[len(UAV_PREFIX):])


def sensing_topic(k: int) -> str:
    """The world's sensor readings and radio neighbourhood for agent ``k`` (records.SENSING)."""
    return f"/{uav_namespace(k)}/{SENSING}"


def estimate_topic(k: int) -> str:
    """Agent ``k``'s estimates and zone after each step (records.ESTIMATE), for metrics and recording."""
    return f"/{uav_namespace(k)}/{ESTIMATE}"


def attacker_namespace(j: int) -> str:
    """Namespace of attacker ``j`` (0-based, SPEC §8.3): ``attacker`` for j = 0 (so K = 1 keeps the thesis's
    names), ``attacker_<j>`` after."""
    j = _agent(j)
    return ATTACKER_NAMESPACE if j == 0 else f"{ATTACKER_NAMESPACE}_{j}"


def attacker_odom_topic(j: int) -> str:
    """nav_msgs/Odometry of attacker ``j``: ``/attacker/odom``, ``/attacker_1/odom``, ..."""
    return f"/{attacker_namespace(j)}/{ODOM}"


def attacker_base_link(j: int) -> str:
    """Child frame of attacker ``j``'s odometry: ``attacker/base_link``, ``attacker_1/base_link``, ..."""
    return f"{attacker_namespace(j)}/{BASE_LINK}"
