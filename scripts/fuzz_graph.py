"""Fuzz the live graph: hostile messages on every input topic during a paced run, then compare with the oracle.

``.venv/bin/python scripts/fuzz_graph.py [RATE] [DURATION_S]`` (from the repository root; defaults 40 volleys
per second, 32 s):
an evade run of 3 agents paced to real time gets at least 1000 malformed or hostile messages on each of the 8
input topics (sensing, exchange, estimate, status, cmd_vel, UAV and attacker odometry, clock). Checked: 0
crashes, every node's rejections counted and published on ``/diagnostics`` (the script reads them back and
compares them with the nodes' own counters), and the trajectories bit-identical to the reference engine. At
about 40 hostile messages per topic per second that holds. Unpaced (~300 per topic per second, measured) the
run stalls: every agent is lost at the first barrier, with the flood on /swarm/status, on an exchange topic or on
/clock alone. Most likely the one Python thread that runs every node falls more than a reader history (100
samples) behind and the step's genuine sample is displaced before it is taken: a hostile writer on a topic can
starve its readers (DDS-Security would be the cure; not in these wheels). A long run, so a documented script;
the CI test (``test_graph.py::test_hostile_messages_...``) sends ~1100 in 6 s.
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "test"))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_graph import assert_equal_to_reference  # noqa: E402

from fishuav_msgs_py import codecs, diagnostics, names, qos, records  # noqa: E402
from fishuav_swarm.config import load_config  # noqa: E402
from fishuav_swarm.launch.graph import NodeSpec, agent_specs, make_node  # noqa: E402


class Fuzzer(Node):
    """At least 1000 malformed or hostile messages on every input topic of the graph, a seeded variety."""

    def __init__(self, context: Context, dt: float) -> None:
        super().__init__("fuzzer", context=context)
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock

        self.dt = dt
        self.pubs = {
            "sensing": self.create_publisher(Float64MultiArray, names.sensing_topic(0), qos.STATE_QOS),
            "exchange": self.create_publisher(Float64MultiArray, names.diffusion_topic(1), qos.EXCHANGE_QOS),
            "estimate": self.create_publisher(Float64MultiArray, names.estimate_topic(0), qos.STATE_QOS),
            "status": self.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS),
            "cmd_vel": self.create_publisher(codecs.TwistStamped, names.cmd_vel_topic(2), qos.COMMAND_QOS),
            "odom": self.create_publisher(Odometry, names.odom_topic(0), qos.STATE_QOS),
            "attacker_odom": self.create_publisher(Odometry, names.ATTACKER_ODOM, qos.STATE_QOS),
            "clock": self.create_publisher(Clock, names.CLOCK, qos.CLOCK_QOS),
        }
        self.Clock = Clock
        self.sent = dict.fromkeys(self.pubs, 0)

    def _record(self, schema, rng, base: dict) -> Float64MultiArray:
        variant = int(rng.integers(0, 7))
        fields = dict(base)
        label = list(fields)[int(rng.integers(2, len(fields)))]
        if variant == 0:
            fields[label] = np.full(np.size(fields[label]), np.nan)
        elif variant == 1:
            fields[label] = np.full(np.size(fields[label]), rng.choice([1e308, -1e308, np.inf, -np.inf]))
        elif variant == 2:
            fields["step"] = rng.choice([-5, 10**6, 3.5])
        elif variant == 3:
            return Float64MultiArray(data=list(rng.normal(size=int(rng.integers(0, 40)))))  # no layout at all
        elif variant == 4:
            fields[label] = np.zeros(np.size(fields[label]) + 1)  # wrong length
        elif variant == 5:
            fields[list(fields)[1]] = 77  # unknown sender / agent id
        msg = records.encode(schema, fields)
        if variant == 6 and msg.layout.dim:
            msg.layout.dim[-1].label = "bogus"  # wrong label
        return msg

    def _odometry(self, rng, child: str):
        variant = int(rng.integers(0, 6))
        position = rng.normal(size=3) * 10
        stamp = int(rng.integers(1, 60)) * self.dt
        if variant == 0:
            position[int(rng.integers(0, 3))] = np.nan
        elif variant == 1:
            position[0] = 1e308
        elif variant == 2:
            stamp = 10**5 * self.dt  # far future
        elif variant == 3:
            stamp = 0.0123  # off the step grid
        msg = codecs.odometry_from_state(position, np.zeros(3), np.zeros(3), np.zeros(3), stamp,
                                         child if variant != 4 else "nobody/base_link")
        if variant == 5:
            msg.header.frame_id = "map"
        return msg

    def volley(self, rng: np.random.Generator) -> None:
        vec = [1.0, 2.0, 3.0]
        only = os.environ.get("FUZZ_TOPICS")  # debugging aid: a comma-separated subset of the topics
        if only:
            publish = {key: pub.publish for key, pub in self.pubs.items()}
            for key, pub in self.pubs.items():
                if key not in only.split(","):
                    pub.publish = lambda msg: None  # noqa: ARG005
            self._restore = publish
        self.pubs["sensing"].publish(self._record(records.SENSING, rng, {
            "step": 0, "agent": 0, "food_direction": vec, "food_distance": [5.0], "attacker_direction": vec,
            "attacker_distance": [5.0], "degree": 2, "neighbors": [1], "sensed_ids": [1],
            "sensed_positions": vec, "sensed_velocities": vec}))
        self.pubs["exchange"].publish(self._record(records.EXCHANGE, rng, {
            "step": 0, "sender": 1, "degree": 2, "position": vec, "velocity": vec, "psi_food": vec,
            "psi_attacker": vec, "psi_velocity": vec}))
        self.pubs["estimate"].publish(self._record(records.ESTIMATE, rng, {
            "step": 0, "agent": 0, "zone": 1, "w_food": vec, "w_attacker": vec, "w_food_noncoop": vec,
            "w_attacker_noncoop": vec, "command": vec}))
        self.pubs["status"].publish(self._record(records.STATUS, rng, {"step": 0, "alive": [0, 1, 2], "done": 0}))
        bad_cmd = [np.nan, 0, 0] if rng.random() < 0.5 else [np.inf, -np.inf, 1e308]
        cmd = codecs.twist_stamped(bad_cmd, float(rng.integers(0, 60)) * self.dt)
        if rng.random() < 0.3:
            cmd = codecs.twist_stamped([1.0, 0.0, 0.0], float(rng.integers(0, 60)) * self.dt, frame_id="map")
        self.pubs["cmd_vel"].publish(cmd)
        self.pubs["odom"].publish(self._odometry(rng, names.base_link(0)))
        self.pubs["attacker_odom"].publish(self._odometry(rng, names.ATTACKER_BASE_LINK))
        self.pubs["clock"].publish(self.Clock(clock=codecs.stamp_from_seconds(float(rng.uniform(0, 1e6)))))
        for key in self.sent:
            self.sent[key] += 1


PER_TOPIC = 1000  # hostile messages on every input topic


def fuzz(ros_context, rate: float = 40.0, duration: float = 32.0) -> dict[str, int]:
    """``rate`` hostile volleys (one message per topic) per wall second during a run paced to real time;
    returns what was sent per topic."""
    config = load_config("evade", overrides={"swarm": {"n": 3}, "mission": {"seed": 12}})
    world = make_node(NodeSpec("world"), config, "kinematic", ros_context,
                      {"duration": duration, "barrier_timeout": 30.0, "rtf": 1.0}, barrier_timeout=30.0)
    nodes = [make_node(spec, config, "kinematic", ros_context, barrier_timeout=30.0) for spec in agent_specs(config)]
    fuzzer = Fuzzer(ros_context, config.swarm.dt)
    executor = EventsExecutor(context=ros_context)
    for node in [world, fuzzer, *nodes]:
        executor.add_node(node)
    reported: dict[str, dict[str, int]] = {}
    fuzzer.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                               lambda msg: reported.update(diagnostics.decode_rejections(msg)), qos.READER_QOS)
    rng = np.random.default_rng(2024)
    during_run = 0
    next_volley = time.monotonic()
    try:
        while not world.done:  # paced to real time under `rate` hostile volleys a second
            if fuzzer.sent["odom"] < PER_TOPIC + 100 and time.monotonic() >= next_volley:
                fuzzer.volley(rng)
                during_run = fuzzer.sent["odom"]
                next_volley += 1.0 / rate
            executor.spin_once(timeout_sec=0.002)
        for node in [world, *nodes]:
            (node.rejected.diagnostics if hasattr(node, "rejected") else node.diagnostics).flush()
        for _ in range(100):
            executor.spin_once(timeout_sec=0.01)
        counted = {node.get_fully_qualified_name(): dict(node.rejected.by_reason if hasattr(node, "rejected")
                                                         else node.rejected_by_reason) for node in [world, *nodes]}
    finally:
        executor.shutdown()
        for node in [world, fuzzer, *nodes]:
            node.destroy_node()
    assert during_run >= PER_TOPIC and min(fuzzer.sent.values()) >= PER_TOPIC, fuzzer.sent
    print("lost agents:", world.summary["lost_agents"], "rejected by the world:", dict(world.rejected.by_reason))
    steps = round(world.summary["sim_time_s"] / config.swarm.dt)
    assert assert_equal_to_reference(config, "kinematic", world) == steps  # the outcome did not change
    diffusion = {n.agent_id: n for n in nodes if type(n).__name__ == "DiffusionNode"}
    uav2 = next(n for n in nodes if type(n).__name__ == "UavNode" and n.agent_id == 2)
    attacker = next(n for n in nodes if type(n).__name__ == "AttackerNode")
    assert diffusion[0].rejected.total >= 400  # sensing + odometry
    assert world.rejected.total >= 400 and attacker.rejected.total >= 200
    assert uav2.rejected_commands >= 200
    for name, counts in counted.items():  # every node's counts went out on /diagnostics
        if counts:
            assert reported[name] == {**counts, "total": sum(counts.values())}, name
    print("sent per topic:", fuzzer.sent)
    print("rejected per node (/diagnostics):", {name: c["total"] for name, c in sorted(reported.items())})
    return fuzzer.sent


if __name__ == "__main__":
    context = Context()
    rclpy.init(context=context)
    try:
        fuzz(context, rate=float(sys.argv[1]) if len(sys.argv) > 1 else 40.0,
             duration=float(sys.argv[2]) if len(sys.argv) > 2 else 32.0)
        print("outcome unchanged: trajectories bit-identical to the reference engine")
    finally:
        rclpy.try_shutdown(context=context)
