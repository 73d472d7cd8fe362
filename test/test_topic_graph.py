"""``python -m fishuav_msgs_py.topic graph``: the live node graph read from the ROS graph API and drawn."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from fishuav_msgs_py import names
from fishuav_msgs_py import topic as inspector
from fishuav_swarm.config import load_config
from fishuav_swarm.launch.graph import agent_specs, make_node

ROOT = Path(__file__).resolve().parents[1]


def test_the_graph_of_a_small_live_swarm_is_read_and_drawn(ros_context, tmp_path):
    config = load_config("pack", overrides={"swarm": {"n": 2}, "attackers": {"count": 2}})
    nodes = [make_node(spec, config, "kinematic", ros_context) for spec in agent_specs(config)]
    nodes.append(make_node(inspector_spec("world"), config, "kinematic", ros_context))
    probe = inspector.make_node(ros_context)
    try:
        picture = inspector.read_graph(probe, spin_time=1.0)
        assert {"/uav_0/uav", "/uav_0/diffusion", "/uav_1/uav", "/attacker/attacker", "/attacker_1/attacker",
                "/world"} <= set(picture.nodes)
        assert probe.get_fully_qualified_name() not in picture.nodes
        edges = set(picture.edges)
        assert ("/uav_0/uav", names.odom_topic(0)) in edges and (names.odom_topic(0), "/world") in edges
        assert ("/world", names.sensing_topic(1)) in edges and (names.sensing_topic(1), "/uav_1/diffusion") in edges
        assert ("/attacker_1/attacker", names.attacker_odom_topic(1)) in edges
        assert "/rosout" not in picture.topics and "/parameter_events" not in picture.topics
        grouped = inspector.read_graph(probe, group=True)
        assert "/uav_*/odom" in grouped.topics and "/uav_*/uav" in grouped.nodes
        assert len(grouped.nodes) < len(picture.nodes)
        svg = inspector.draw_graph(grouped, tmp_path / "graph.svg")
        text = svg.read_text()
        assert text.startswith("<?xml") and "/uav_*/odom" in text and "/world" in text
        assert inspector.draw_graph(picture, tmp_path / "graph.png").read_bytes()[:4] == b"\x89PNG"
    finally:
        for node in [*nodes, probe]:
            node.destroy_node()


def inspector_spec(kind: str):
    from fishuav_swarm.launch.graph import NodeSpec  # noqa: PLC0415

    return NodeSpec(kind)


def test_the_graph_verb_says_so_when_nothing_runs(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID="97", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run([sys.executable, "-m", "fishuav_msgs_py.topic", "graph", "--out", str(tmp_path / "g.svg"),
                             "--spin-time", "0.5"], capture_output=True, text=True, timeout=60, cwd=ROOT, env=env)
    assert result.returncode == 1 and "no other node" in result.stderr
    assert not (tmp_path / "g.svg").exists()
