"""The ROS 2 graph: bit-identical to the reference engine, neighbours only, robust to bad input and lost agents."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import tagged_env, worker_pids
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from fishuav_msgs_py import codecs, diagnostics, names, qos, records
from fishuav_swarm.config import load_config
from fishuav_swarm.engine.reference import ReferenceEngine, run_reference
from fishuav_swarm.launch.graph import NodeSpec, agent_specs, make_node, run_single
from fishuav_swarm.launch.launcher import shm_files

ROOT = Path(__file__).resolve().parents[1]


def assert_equal_to_reference(config, vehicle, world) -> int:
    engine = ReferenceEngine(config, vehicle)
    for record in world.records:
        reference = engine.step()
        assert reference.step == record["step"]
        assert np.array_equal(reference.ids, record["ids"]), record["step"]
        assert np.array_equal(reference.positions, record["positions"]), record["step"]
        assert np.array_equal(reference.commands, record["commands"]), record["step"]
    return len(world.records)


@pytest.mark.parametrize("scenario", ["forage", "evade", "chase"])
def test_single_layout_equals_reference_engine_bit_for_bit(scenario, ros_context):
    config = load_config(scenario, overrides={"swarm": {"n": 6}, "mission": {"seed": 11}})
    summary, world, _ = run_single(config, vehicle="kinematic", duration=8.0, context=ros_context,
                                   barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "kinematic", world) == 40
    assert summary["sim_time_s"] == pytest.approx(8.0) and summary["lost_agents"] == []


def test_radio_message_loss_is_the_same_in_the_graph_and_the_engine(ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 6, "drop_rate": 0.3}, "mission": {"seed": 9}})
    _, world, nodes = run_single(config, vehicle="kinematic", duration=6.0, context=ros_context, barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "kinematic", world) == 30
    heard = sum(len(n.consumed) for n in nodes if type(n).__name__ == "DiffusionNode")
    links = sum(int(r["adjacency"].sum()) for r in world.records)
    assert 0.55 * links < heard < 0.85 * links  # about 70 % of the exchanges arrive


def test_liar_and_resilient_combine_are_the_same_in_the_graph_and_the_engine(ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 6, "liar": 2, "resilient_combine": True},
                                             "mission": {"seed": 9}})
    _, world, _ = run_single(config, vehicle="kinematic", duration=6.0, context=ros_context, barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "kinematic", world) == 30


def test_single_layout_with_quadrotor_dynamics_equals_reference(ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 4}, "mission": {"seed": 2}})
    _, world, _ = run_single(config, vehicle="dynamic", duration=4.0, context=ros_context, barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "dynamic", world) == 20


WINDY = {"world": {"wind": {"mean": [3.0, -2.0, 0.5], "gust_std": 1.0, "turbulence_std": 0.4}}}


@pytest.mark.parametrize(("mode", "controller"), [("reduced", "thesis_pi"), ("full", "thesis"),
                                                  ("full", "geometric"), ("thesis_full", "thesis_pi")])
def test_graph_equals_reference_with_wind_drag_motor_lag_and_every_controller(mode, controller, ros_context):
    vehicle = {"mode": mode, "controller": controller, "linear_drag": 0.1, "motor_time_constant": 0.02}
    config = load_config("evade", overrides={"swarm": {"n": 4}, "mission": {"seed": 5}, "vehicle": vehicle,
                                             "attacker": {"capture_radius": 4.0}, **WINDY})
    summary, world, _ = run_single(config, vehicle="dynamic", duration=3.0, context=ros_context,
                                   barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "dynamic", world) == 15
    engine = ReferenceEngine(config, "dynamic")
    rows = [engine.step().metrics for _ in range(15)]
    for ours, theirs in zip(world.metrics_rows, rows, strict=True):  # the wind columns and the tracking error too
        for key in ("wind_x", "wind_y", "wind_z", "velocity_tracking_rms", "min_separation", "order", "polarisation",
                    "union", "safety"):
            assert ours[key] == theirs[key] or (np.isnan(ours[key]) and np.isnan(theirs[key])), key
    assert summary["wind"]["mean_m_s"][0] == pytest.approx(3.0, abs=1.5)


def test_captures_remove_agents_in_the_graph_as_in_the_engine(ros_context, tmp_path):
    config = load_config("evade", overrides={"swarm": {"n": 8}, "attacker": {"speed_ratio": 1.5},
                                             "mission": {"seed": 3}})
    summary, world, _ = run_single(config, vehicle="kinematic", duration=40.0, context=ros_context,
                                   barrier_timeout=20.0, out_dir=tmp_path / "ros", record=False)
    engine = ReferenceEngine(config, "kinematic")
    assert_equal_to_reference(config, "kinematic", world)
    for _ in world.records:
        engine.step()
    assert summary["captured"] == [c["agent"] for c in engine.captures]
    assert summary["captured"], "a fast attacker should catch someone in 40 s"
    # the files too, captured_total included (a step's row counts the captures over that step, as the engine's)
    run_reference(config, vehicle="kinematic", duration=40.0, out_dir=tmp_path / "ref", show_progress=False,
                  record=False)
    for name in ("metrics.csv", "trajectories.csv"):
        assert (tmp_path / "ros" / name).read_text() == (tmp_path / "ref" / name).read_text(), name


def test_diffusion_nodes_only_ever_use_their_current_neighbours_exchange(ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 9}, "mission": {"seed": 5}})
    _, world, nodes = run_single(config, vehicle="kinematic", duration=10.0, context=ros_context, barrier_timeout=20.0)
    graphs = {r["step"]: (list(r["graph_ids"]), r["adjacency"]) for r in world.records}
    diffusion = [n for n in nodes if type(n).__name__ == "DiffusionNode"]
    used = 0
    for node in diffusion:
        for step, sender in node.consumed:
            ids, adjacency = graphs[step]
            assert adjacency[ids.index(node.agent_id), ids.index(sender)], (node.agent_id, step, sender)
            used += 1
        assert len(node.subscribed_senders) <= config.swarm.max_neighbors + node.neighbor_cache
    assert used > 9 * 50 * 0.5  # on average more than half a neighbour per agent per step was heard


class Heckler(Node):
    """Publishes malformed and hostile messages on every input topic of agent 0 and the world."""

    def __init__(self, context: Context) -> None:
        super().__init__("heckler", context=context)
        self.sensing = self.create_publisher(Float64MultiArray, names.sensing_topic(0), qos.STATE_QOS)
        self.exchange = self.create_publisher(Float64MultiArray, names.diffusion_topic(1), qos.EXCHANGE_QOS)
        self.estimate = self.create_publisher(Float64MultiArray, names.estimate_topic(0), qos.STATE_QOS)
        self.status = self.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS)
        self.cmd = self.create_publisher(codecs.TwistStamped, names.cmd_vel_topic(2), qos.COMMAND_QOS)
        self.sent = 0

    def volley(self, rng: np.random.Generator) -> None:
        good_exchange = {"step": 0, "sender": 1, "degree": 2, "position": [0, 0, 0], "velocity": [0, 0, 0],
                         "psi_food": [1, 2, 3], "psi_attacker": [0, 0, 0], "psi_velocity": [0, 0, 0]}
        bad = [
            dict(good_exchange, psi_food=[np.nan, 0, 0]),
            dict(good_exchange, sender=7),
            dict(good_exchange, step=10**6),
            dict(good_exchange, degree=0.5),
            dict(good_exchange, position=[1e308, np.inf, 0]),
        ]
        for fields in bad:
            self.exchange.publish(records.encode(records.EXCHANGE, fields))
        wrong = Float64MultiArray(data=list(rng.normal(size=int(rng.integers(0, 40)))))
        for pub in (self.sensing, self.exchange, self.estimate):
            pub.publish(wrong)
        self.sensing.publish(records.encode(records.SENSING, {"step": 0, "agent": 5, "food_direction": [1, 0, 0],
                                                             "food_distance": [1], "degree": 1, "neighbors": [],
                                                             "sensed_ids": [], "sensed_positions": [],
                                                             "sensed_velocities": []}))
        self.estimate.publish(records.encode(records.ESTIMATE, {"step": 3, "agent": 4, "zone": 1, "w_food": [0] * 3,
                                                               "w_attacker": [0] * 3, "w_food_noncoop": [0] * 3,
                                                               "w_attacker_noncoop": [0] * 3, "command": [0] * 3}))
        self.cmd.publish(codecs.twist_stamped([np.nan, 0, 0], 0.0))
        self.sent += 10 + 1


def test_hostile_messages_are_rejected_counted_and_change_nothing(ros_context):
    config = load_config("evade", overrides={"swarm": {"n": 3}, "mission": {"seed": 4}})
    world = make_node(NodeSpec("world"), config, "kinematic", ros_context, {"duration": 6.0, "barrier_timeout": 20.0})
    nodes = [make_node(spec, config, "kinematic", ros_context) for spec in agent_specs(config)]
    heckler = Heckler(ros_context)
    reported: dict[str, dict[str, int]] = {}  # the latest /diagnostics counts per node
    heckler.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                                lambda msg: reported.update(diagnostics.decode_rejections(msg)), qos.READER_QOS)
    executor = EventsExecutor(context=ros_context)
    for node in [world, heckler, *nodes]:
        executor.add_node(node)
    rng = np.random.default_rng(0)
    spins = 0
    try:
        while not world.done:
            if spins % 20 == 0 and heckler.sent < 1100:
                heckler.volley(rng)
            executor.spin_once(timeout_sec=0.01)
            spins += 1
        counted = {n.get_fully_qualified_name(): dict(n.rejected.by_reason) for n in [world, *nodes]
                   if hasattr(n, "rejected")}
        counted.update({n.get_fully_qualified_name(): dict(n.rejected_by_reason) for n in nodes
                        if hasattr(n, "rejected_by_reason")})
        for node in [world, *nodes]:  # the last change of every counter goes out
            (node.rejected.diagnostics if hasattr(node, "rejected") else node.diagnostics).flush()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(
                {k: v for k, v in reported.get(name, {}).items() if k != "total"} != counts
                for name, counts in counted.items() if counts):
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        for node in [world, heckler, *nodes]:
            node.destroy_node()
    assert assert_equal_to_reference(config, "kinematic", world) == 30
    diffusion0 = next(n for n in nodes if type(n).__name__ == "DiffusionNode" and n.agent_id == 0)
    assert diffusion0.rejected.total > 0 and world.rejected.total > 0
    assert {"wrong_labels", "wrong_agent"} <= set(diffusion0.rejected.by_reason) | set(world.rejected.by_reason)
    for name, counts in counted.items():  # every node's counts are on /diagnostics, reason by reason
        if counts:
            assert reported[name] == {**counts, "total": sum(counts.values())}, name
    assert sum(reported[name]["total"] for name in counted if counted[name]) == sum(
        sum(c.values()) for c in counted.values())


def test_a_silent_agent_is_declared_lost_and_the_run_goes_on(ros_context):
    config = load_config("forage", overrides={"swarm": {"n": 4}, "mission": {"seed": 1}})
    world = make_node(NodeSpec("world"), config, "kinematic", ros_context, {"duration": 6.0, "barrier_timeout": 1.0})
    nodes = {spec: make_node(spec, config, "kinematic", ros_context, barrier_timeout=1.0)
             for spec in agent_specs(config)}
    executor = EventsExecutor(context=ros_context)
    for node in [world, *nodes.values()]:
        executor.add_node(node)
    killed = False
    try:
        while not world.done:
            executor.spin_once(timeout_sec=0.01)
            if not killed and world.step >= 10:
                for spec in (NodeSpec("uav", 2), NodeSpec("diffusion", 2)):
                    executor.remove_node(nodes[spec])  # agent 2 goes silent mid-run
                killed = True
    finally:
        executor.shutdown()
        for node in [world, *nodes.values()]:
            node.destroy_node()
    summary = world.summary
    assert [lost["agent"] for lost in summary["lost_agents"]] == [2]
    assert summary["sim_time_s"] == pytest.approx(6.0)
    assert 2 not in world.records[-1]["ids"] and len(world.records[-1]["ids"]) == 3


@pytest.mark.slow
@pytest.mark.parametrize("spawn", ["fork", "exec"])
def test_multi_process_agent_layout_writes_the_reference_trajectories(tmp_path, spawn):
    shm_before = shm_files()
    common = ["--scenario", "chase", "--n", "9", "--seed", "5", "--vehicle", "kinematic", "--duration", "12",
              "--quiet", "--no-plot"]
    env_run = [sys.executable, "-m", "fishuav_swarm.run"]
    subprocess.run([*env_run, "--engine", "reference", "--out", str(tmp_path / "ref"), *common], check=True,
                   cwd=ROOT, capture_output=True)
    result = subprocess.run([*env_run, "--engine", "ros", "--layout", "agent", "--spawn", spawn, "--out",
                             str(tmp_path / "ros"), *common], cwd=ROOT, capture_output=True, text=True, timeout=600,
                            env=tagged_env(tmp_path.name))
    assert result.returncode == 0, result.stderr[-2000:]
    ref = (tmp_path / "ref" / "trajectories.csv").read_text()
    ros = (tmp_path / "ros" / "trajectories.csv").read_text()
    assert ros == ref
    with open(tmp_path / "ros" / "trajectories.csv") as f:
        assert len(list(csv.DictReader(f))) == 60 * 10
    assert worker_pids(tmp_path.name) == []
    assert not (shm_files() - shm_before), "Fast DDS shared memory left behind"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_the_runner_stops_every_process_and_flushes_outputs(tmp_path, sig):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "fishuav_swarm.run", "--layout", "agent", "--n", "4",
                             "--vehicle", "kinematic", "--rtf", "4", "--out", str(out), "--quiet",
                             "--no-plot"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=tagged_env(tmp_path.name))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        metrics = out / "metrics.csv"
        if metrics.exists() and len(metrics.read_text().splitlines()) > 5:
            break
        time.sleep(0.2)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < summary["sim_time_s"] < 300
    assert len((out / "metrics.csv").read_text().splitlines()) >= 5
    from rosbags.highlevel import AnyReader

    with AnyReader([out / "bag"]) as reader:  # the bag of a run cut short is finalised and readable
        assert sum(1 for _ in reader.messages(connections=[c for c in reader.connections if c.topic == "/clock"])) >= 5
    time.sleep(0.5)
    assert worker_pids(tmp_path.name) == []


def test_every_run_leaves_a_rosbag2_mcap_bag_that_rosbags_and_mcap_ros2_read_back(tmp_path, ros_context):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    config = load_config("evade", overrides={"swarm": {"n": 3}, "mission": {"seed": 8}})
    summary, world, _ = run_single(config, vehicle="dynamic", duration=4.0, context=ros_context, out_dir=tmp_path,
                                   barrier_timeout=20.0)
    steps = round(summary["sim_time_s"] / config.swarm.dt)
    assert steps == 20
    odom_stamps: dict[str, set[int]] = {}
    odom_first_last: dict[str, list] = {}
    counts: dict[str, int] = {}
    with AnyReader([tmp_path / "bag"]) as reader:
        for connection, timestamp, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic.endswith("/odom") and connection.topic.startswith("/uav_"):
                msg = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                assert stamp == timestamp
                odom_stamps.setdefault(connection.topic, set()).add(stamp)
                p = msg.pose.pose.position
                odom_first_last.setdefault(connection.topic, {})[stamp] = (p.x, p.y, p.z)
    for k in range(3):
        for leaf in ("cmd_vel", "diffusion", "sensing", "estimate"):
            assert counts[f"/uav_{k}/{leaf}"] == steps, (k, leaf)
        assert len(odom_stamps[f"/uav_{k}/odom"]) == steps + 1  # t_0 .. t_20 (t_0 may repeat at start-up)
    assert counts["/clock"] == steps and counts["/swarm/markers"] == steps
    assert counts["/swarm/status"] >= steps + 1 and counts["/attacker/odom"] >= steps + 1
    with open(tmp_path / "trajectories.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["agent"] == "0"]
    dt_ns = round(config.swarm.dt * 1e9)
    for row in (rows[0], rows[-1]):
        stamp = round(float(row["t"]) / config.swarm.dt) * dt_ns
        assert odom_first_last["/uav_0/odom"][stamp] == (float(row["x"]), float(row["y"]), float(row["z"]))
    mcap_file = next((tmp_path / "bag").glob("*.mcap"))
    decoded = sum(1 for m in read_ros2_messages(str(mcap_file), topics=["/uav_1/cmd_vel"]))
    assert decoded == steps


@pytest.mark.slow
def test_workers_exit_when_the_world_process_dies(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "fishuav_swarm.run", "--layout", "agent", "--n", "3",
                             "--vehicle", "kinematic", "--rtf", "2", "--out", str(tmp_path / "run"), "--quiet",
                             "--no-plot", "--no-record"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=tagged_env(tmp_path.name))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (tmp_path / "run" / "metrics.csv").exists():
        time.sleep(0.2)
    # the world (and metrics.csv) starts in the runner before the zygote has forked every worker (~2 s later)
    workers = worker_pids(tmp_path.name)
    while time.monotonic() < deadline and len(workers) < 4:
        time.sleep(0.2)
        workers = worker_pids(tmp_path.name)
    time.sleep(1.0)
    assert len(workers) == 4
    proc.kill()  # SIGKILL: no clean-up code of the runner runs
    proc.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        left = worker_pids(tmp_path.name)
        if not left:
            break
        time.sleep(0.2)
    assert not left, f"workers still alive 15 s after the world died: {left}"
    from fishuav_swarm.launch.launcher import remove_orphaned_shm

    remove_orphaned_shm(set())  # the SIGKILLed runner left its segments: clean our own


@pytest.mark.slow
def test_killing_three_agent_processes_mid_run_the_survivors_still_forage(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "fishuav_swarm.run", "--layout", "agent", "--n", "9",
                             "--scenario", "forage", "--vehicle", "kinematic", "--barrier-timeout", "2",
                             "--out", str(out), "--quiet", "--no-plot", "--no-record"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=tagged_env(tmp_path.name))
    rng = np.random.default_rng(3)
    victims = sorted(rng.choice(9, size=3, replace=False).tolist())
    kill_after_rows = sorted(rng.integers(20, 120, size=3).tolist())  # metrics rows (steps) at which to kill
    killed = []
    deadline = time.monotonic() + 300
    while len(killed) < 3 and time.monotonic() < deadline and proc.poll() is None:
        metrics = out / "metrics.csv"
        rows = len(metrics.read_text().splitlines()) - 1 if metrics.exists() else 0
        if rows >= kill_after_rows[len(killed)]:
            victim = victims[len(killed)]
            pids = worker_pids(tmp_path.name, f"^fw uav:{victim}$")
            assert len(pids) == 1, pids
            os.kill(pids[0], signal.SIGKILL)
            killed.append(victim)
        time.sleep(0.05)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(lost["agent"] for lost in summary["lost_agents"]) == victims
    assert all(lost["t"] > 0 for lost in summary["lost_agents"])
    assert summary["reached"] and summary["survivors"] == 6
    from fishuav_swarm.launch.launcher import remove_orphaned_shm

    remove_orphaned_shm(set())  # SIGKILLed workers leave their Fast DDS segments: clean our own


@pytest.mark.slow
def test_fuzz_a_thousand_hostile_messages_on_every_input_topic(ros_context):
    """scripts/fuzz_graph.py: >= 1000 malformed messages on each of 8 input topics during a 32 s paced run: no
    crash, every rejection counted and on /diagnostics, trajectories bit-identical to the reference engine."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import fuzz_graph

    sent = fuzz_graph.fuzz(ros_context)
    assert len(sent) == 8 and min(sent.values()) >= fuzz_graph.PER_TOPIC
