"""bench/graph_floor.py runs its lockstep to the end (the floor numbers in the README come from it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("take", ["typed", "raw"])
def test_graph_floor_runs_the_lockstep_message_pattern_to_the_end(tmp_path, take):
    out = tmp_path / "floor.json"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([sys.executable, str(REPO / "bench" / "graph_floor.py"), "--n", "4", "--layouts",
                           "packed,single", "--ticks", "25", "--timeout", "60", "--take", take, "--json", str(out)],
                          env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = {row["layout"]: row for row in json.loads(out.read_text())}
    assert rows["packed"]["processes"] == 3 and rows["single"]["processes"] == 1
    for row in rows.values():
        assert row["ticks"] == 15 and row["rtf"] > 0 and row["take"] == take
        # world: clock, status, a sensing record per agent; per agent: exchange, cmd, estimate, odom; attacker
        assert row["published_per_tick"] == 2 + 4 + 4 * 4 + 1
    # single layout: this process takes every delivery of the tick, exactly once each
    sys.path.insert(0, str(REPO / "bench"))
    import graph_floor

    neighbours, _ = graph_floor.topology(4)
    n = 4
    deliveries = ((2 * n + 1)  # status: every UAV and diffusion node, the attacker
                  + n + n  # sensing, own odometry to the diffusion node
                  + sum(len(ns) for ns in neighbours)  # exchanges, one per neighbour
                  + n + n + n + n  # cmd_vel, odometry to the attacker and to the world, estimates
                  + 1)  # the attacker's odometry
    assert rows["single"]["received_per_tick_here"] == deliveries
    assert rows["packed"]["received_per_tick_here"] == n + n + 1  # the world's: odometry, estimates, attacker
