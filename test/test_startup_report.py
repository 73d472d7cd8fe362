"""A run that does not start says why: the endpoints discovery has not shown, or, with the graph complete, the
agents whose first state never reached the world (the runner's start-up timeout used to say only "graph not
discovered")."""

from __future__ import annotations

import time

import pytest

from fishuav_swarm.config import load_config
from fishuav_swarm.launch import launcher
from fishuav_swarm.launch.graph import NodeSpec, make_node


@pytest.fixture
def lonely_world(ros_context, tmp_path):
    """A world node of a 3-agent run with none of its workers."""
    config = load_config("evade", overrides={"swarm": {"n": 3}, "mission": {"seed": 4}})
    world = make_node(NodeSpec("world"), config, "kinematic", ros_context,
                      {"duration": 6.0, "barrier_timeout": 20.0, "out_dir": tmp_path})
    time.sleep(0.3)  # its own endpoints into its graph view
    try:
        yield world
    finally:
        world.destroy_node()


def test_the_gaps_name_each_missing_endpoint_and_stop_at_the_limit(lonely_world):
    everything = lonely_world.graph_gaps()
    assert lonely_world.graph_gaps(limit=1) == everything[:1]
    assert not lonely_world.graph_ready()
    for k in range(3):  # the world reads odometry itself: 1 of world + diffusion + attacker
        assert f"/uav_{k}/odom: 1 of 3 subscribers" in everything
        assert f"/uav_{k}/cmd_vel: 0 of 1 subscribers" in everything  # the UAV's
        assert f"/uav_{k}/cmd_vel: 0 of 1 publishers" in everything  # the diffusion node's
        assert f"/uav_{k}/sensing: 0 of 1 subscribers" in everything
        assert f"/uav_{k}/estimate: 0 of 1 publishers" in everything
    assert "/swarm/status: 0 of 7 subscribers" in everything  # 2 per agent and the attacker
    assert len(everything) == 5 * 3 + 1  # the attacker's odometry needs only the world as a reader: no gap


def test_the_start_up_failure_lists_the_first_gaps(lonely_world):
    text = launcher.startup_failure(lonely_world, 120.0, shown=2)
    assert text.startswith("graph not discovered within 120.0 s (still missing: /uav_0/odom: 1 of 3 subscribers; ")
    assert text.endswith(", ...)")
    whole = launcher.startup_failure(lonely_world, 120.0, shown=50)
    assert "..." not in whole and whole.count(" of ") == len(lonely_world.graph_gaps())
