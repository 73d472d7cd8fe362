"""Several attackers (SPEC §8.3): configuration, tactics, zones, both engines, the graph and the outputs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import tagged_env, worker_pids
from std_msgs.msg import Float64MultiArray

from fishuav_attacker.core import chase
from fishuav_dynamics import ConfigError
from fishuav_msgs_py import names, records
from fishuav_swarm.config import load_config
from fishuav_swarm.core import agent, rng, world, zones
from fishuav_swarm.core.params import AttackerParams, SwarmParams
from fishuav_swarm.engine.reference import ReferenceEngine, run_reference
from fishuav_swarm.launch.graph import agent_specs, run_single

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"swarm": {"n": 8}, "mission": {"seed": 4}}


def team_tree(*starts, **common) -> dict:
    entries = {f"a{j}": {"start": list(start), **common} for j, start in enumerate(starts)}
    return {"names": list(entries), **entries}


# --------------------------------------------------------------------------- configuration
def test_the_attacker_block_alone_is_k_1_and_an_explicit_single_entry_flies_the_same_bit_for_bit(tmp_path):
    plain = load_config("evade", overrides=SMALL)
    assert plain.attacker_names == ("attacker",) and len(plain.team) == 1
    tree = load_config("evade", overrides={**SMALL, "attackers": team_tree((5.0, 5.0, 5.0))})
    assert tree.attacker_names == ("a0",) and tree.team[0].start == plain.attacker.start
    a = run_reference(plain, vehicle="kinematic", duration=20.0, out_dir=tmp_path / "a", show_progress=False,
                      record=False)
    b = run_reference(tree, vehicle="kinematic", duration=20.0, out_dir=tmp_path / "b", show_progress=False,
                      record=False)
    for name in ("trajectories.csv", "metrics.csv"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text(), name
    assert a["captured"] == b["captured"] and a["attackers"][0]["captures"] == len(a["captured"])
    none = load_config("forage", overrides=SMALL)
    assert none.team == () and none.attacker_names == ()


def test_the_team_round_trips_through_the_resolved_parameter_file(tmp_path):
    config = load_config("pack_split", overrides=SMALL)
    path = tmp_path / "resolved.yaml"
    path.write_text(config.to_ros_params_yaml())
    again = load_config(config_file=path)
    assert again.attacker_names == ("west", "south", "ahead") and again.team == config.team
    assert all(m.tactic == "split" for m in again.team)
    flat = dict(config.flat_items())
    assert flat["attackers.names"] == ["west", "south", "ahead"] and flat["attackers.ahead.start"] == [25.0, 25.0, 6.0]


@pytest.mark.parametrize(("tree", "field"), [
    ({"names": []}, "attackers.names"),                                            # K = 0 with attackers enabled
    (team_tree((6.2, 6.1, 6.0)), "attackers.a0.start"),                           # inside a UAV's capture radius
    (team_tree((-20.0, 0.0, 0.0), (30.0, 0.0, 0.0), (-20.0, 0.0, 0.0)), "attackers.a2.start"),  # same start
    (team_tree((float("nan"), 0.0, 0.0)), "attackers.a0.start"),                  # NaN
    (team_tree((-20.0, 0.0, 0.0), speed_ratio=-1.0), "attackers.a0.speed_ratio"),  # out of range
    (team_tree((-20.0, 0.0, 0.0), tactic="ambush"), "attackers.a0.tactic"),        # not a tactic
    ({"names": ["a0"], "a0": {"start": [-20.0, 0.0, 0.0], "colour": "red"}}, "attackers.a0.colour"),
    ({"names": ["a0"], "a1": {"start": [-20.0, 0.0, 0.0]}}, "attackers.a1"),      # not listed
    ({"names": ["a0", "a0"], "a0": {"start": [1.0, 2.0, 3.0]}}, "attackers.names"),  # listed twice
    ({**team_tree((-20.0, 0.0, 0.0)), "count": 2}, "attackers.count"),            # more than listed
    ({**team_tree((-20.0, 0.0, 0.0)), "count": 0}, "attackers.count"),            # K = 0
    ({"names": ["north\n"], "north\n": {"start": [-20.0, 0.0, 0.0]}}, "attackers.names"),  # not a plain name
])
def test_bad_attacker_entries_are_refused_naming_the_entry(tree, field):
    with pytest.raises(ConfigError) as raised:
        load_config("evade", overrides={**SMALL, "attackers": tree})
    assert raised.value.field == field or raised.value.field.startswith(field + "[")


def test_count_flies_the_first_k_listed_entries():
    for k in (1, 2, 3, 4):
        config = load_config("pack", overrides={**SMALL, "attackers": {"count": k}})
        assert config.attacker_names == ("west", "south", "ahead", "above")[:k]
        assert len(config.team) == k == len(ReferenceEngine(config, "kinematic").attackers)


def test_a_bad_entry_exits_2_from_the_command_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    attackers:\n      names: [a, b]\n"
                   "      a: {start: [-20.0, 0.0, 0.0]}\n      b: {start: [-20.0, 0.0, 0.0]}\n")
    result = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--config", str(bad),
                             "--duration", "1", "--quiet", "--no-plot", "--out", str(tmp_path / "out")], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "attackers.b.start" in result.stderr


# --------------------------------------------------------------------------- tactics and zones
def test_split_assigns_different_uavs_greedily_closest_pair_first():
    uavs = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    attackers = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    ids = np.array([3, 4, 5])
    nearest = chase.assign_targets(attackers, ("nearest",) * 3, uavs, ids)
    assert nearest.tolist() == [0, 0, 2]
    split = chase.assign_targets(attackers, ("split",) * 3, uavs, ids)
    assert split.tolist() == [0, 1, 2]  # (a0, u0) at 1 m first; a1 then takes u1 (8 m), a2 the last one
    mixed = chase.assign_targets(attackers, ("nearest", "split", "split"), uavs, ids)
    assert mixed.tolist() == [0, 0, 2]  # only split attackers share out; a1 and a2 take different UAVs
    one_uav = chase.assign_targets(attackers, ("split",) * 3, uavs[:1], ids[:1])
    assert one_uav.tolist() == [0, 0, 0]  # no free UAV left: the nearest
    assert chase.assign_targets(attackers, ("split",) * 3, np.zeros((0, 3)), ids[:0]).tolist() == [-1, -1, -1]
    tie = chase.assign_targets(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), ("split",) * 2,
                               np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), np.array([9, 2]))
    assert tie.tolist() == [1, 0]  # exact ties: the lowest attacker index gets the lowest UAV id


def test_intercept_aims_ahead_of_a_moving_uav_and_closes_faster_than_nearest():
    swarm = SwarmParams(sigma_direction=0.0, sigma_range=0.0)
    times = {}
    for tactic in ("nearest", "intercept"):
        params = AttackerParams(start=(0.0, -20.0, 0.0), speed_ratio=1.0, tactic=tactic)
        state = chase.AttackerState.initial(params.start)
        uav = np.array([-20.0, 0.0, 0.0])
        for step in range(400):
            uav = uav + swarm.dt * np.array([1.5, 0.0, 0.0])  # crossing at 1.5 m/s; the attacker flies 2 m/s
            state = chase.attacker_step(state, uav[None], np.array([0]), np.zeros(4), params, swarm)
            if np.linalg.norm(state.position - uav) < 1.0:
                times[tactic] = step
                break
        if tactic == "intercept":
            assert state.target_velocity[0] == pytest.approx(1.5, abs=0.05)  # its track found the UAV's velocity
    assert times["intercept"] < 0.8 * times["nearest"], times


def test_zones_follow_the_nearest_estimate_and_zone_iv_flees_every_attacker_within_r_p():
    position = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    estimates = np.array([[[6.0, 0.0, 0.0], [0.0, 8.0, 0.0]],    # both inside r_p = 10
                          [[15.0, 0.0, 0.0], [0.0, 40.0, 0.0]],  # the nearest (15 m) decides: band II/III
                          [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])   # both far: Zone I
    velocities = np.zeros_like(estimates)
    food = np.array([[50.0, 50.0, 50.0]] * 3)
    zone, v_a = zones.pack_avoidance(position, food, estimates, velocities, 10.0, 5.0)
    assert zone.tolist() == [zones.ZONE_IV, zones.ZONE_II, zones.ZONE_I]
    expected = (10.0 / 6.0 - 1.0) * np.array([-6.0, 0.0, 0.0]) + (10.0 / 8.0 - 1.0) * np.array([0.0, -8.0, 0.0])
    np.testing.assert_allclose(v_a[0], expected)
    np.testing.assert_array_equal(v_a[1], 0.0)  # Zone II holds
    # K = 1 is SPEC §4.1 exactly
    one = estimates[:, :1]
    zone_1, v_1 = zones.pack_avoidance(position, food, one, velocities[:, :1], 10.0, 5.0)
    z = zones.attacker_zone(position, one[:, 0], velocities[:, 0], 10.0)
    np.testing.assert_array_equal(zone_1, z)
    np.testing.assert_array_equal(v_1, zones.avoidance_velocity(z, position, food, one[:, 0], velocities[:, 0],
                                                                10.0, 5.0))


def test_each_uav_draws_food_then_every_attacker_in_order_and_attacker_j_has_its_own_stream():
    generators = world.sensor_generators(3, 2)
    noise = world.draw_fleet_noise(generators, np.array([0, 1]), 3)
    assert noise.shape == (2, 4, 4)
    again = rng.agent_generator(3, 1, rng.SENSOR).standard_normal(16).reshape(4, 4)
    np.testing.assert_array_equal(noise[1], again)
    assert rng.attacker_stream_id(0) == rng.ATTACKER_ID and rng.attacker_stream_id(2) == rng.ATTACKER_ID + 2
    engine = ReferenceEngine(load_config("pack", overrides=SMALL), "kinematic")
    first = [rng.agent_generator(4, rng.ATTACKER_ID + j, rng.SENSOR).standard_normal(4) for j in range(3)]
    for j, g in enumerate(engine.attacker_generators):
        np.testing.assert_array_equal(g.standard_normal(4), first[j])


def test_every_uav_runs_one_estimate_per_attacker_and_diffusion_beats_going_alone():
    config = load_config("pack", overrides={"swarm": {"n": 27}, "mission": {"seed": 1}})
    engine = ReferenceEngine(config, "kinematic")
    for _ in range(150):
        record = engine.step()
    assert engine.memory.w_attacker.shape == (len(engine.alive_ids), 3, 3)
    np.testing.assert_array_equal(record.attacker_position.shape, (3, 3))
    rows = [engine.step().metrics for _ in range(50)]
    for j in range(3):
        diffusion = np.mean([r[f"msd_attacker_{j}_diffusion"] for r in rows])
        alone = np.mean([r[f"msd_attacker_{j}_noncooperative"] for r in rows])
        assert diffusion < 0.6 * alone, (j, diffusion, alone)  # SPEC §6.6, per attacker


# --------------------------------------------------------------------------- the graph
@pytest.mark.parametrize("scenario", ["pack", "pack_split"])
def test_graph_with_three_attackers_equals_the_reference_bit_for_bit(scenario, ros_context, tmp_path):
    config = load_config(scenario, overrides={**SMALL, "attacker": {"speed_ratio": 1.5}})
    assert [s.label() for s in agent_specs(config) if s.kind == "attacker"] == ["attacker:0", "attacker:1",
                                                                                 "attacker:2"]
    summary, world_node, _ = run_single(config, vehicle="kinematic", duration=20.0, context=ros_context,
                                        barrier_timeout=20.0, out_dir=tmp_path / "ros", record=False)
    engine = ReferenceEngine(config, "kinematic")
    for record in world_node.records:
        reference = engine.step()
        assert np.array_equal(reference.ids, record["ids"]), record["step"]
        assert np.array_equal(reference.positions, record["positions"]), record["step"]
        assert np.array_equal(reference.commands, record["commands"]), record["step"]
    assert len(world_node.records) == 100 and summary["lost_agents"] == []
    ref = run_reference(config, vehicle="kinematic", duration=20.0, out_dir=tmp_path / "ref", show_progress=False,
                        record=False)
    for name in ("metrics.csv", "trajectories.csv"):
        assert (tmp_path / "ros" / name).read_text() == (tmp_path / "ref" / name).read_text(), name
    assert summary["captured"] == ref["captured"] and len(summary["captured"]) >= 2  # c = 1.5 catches
    assert summary["attackers"] == ref["attackers"]
    assert sum(a["captures"] for a in summary["attackers"]) == len(summary["captured"])
    with open(tmp_path / "ros" / "metrics.csv") as f:
        last = list(csv.DictReader(f))[-1]
    assert sum(float(last[f"captured_by_{j}"]) for j in range(3)) == float(last["captured_total"])
    with open(tmp_path / "ros" / "trajectories.csv") as f:
        attacker_ids = {int(r["agent"]) for r in csv.DictReader(f) if r["role"] == "attacker"}
    assert attacker_ids == {-1, -2, -3}


def test_a_psi_with_the_wrong_number_of_attackers_is_rejected_and_counted(ros_context):
    from rclpy.experimental import EventsExecutor  # noqa: PLC0415

    from fishuav_swarm.launch.graph import NodeSpec, make_node  # noqa: PLC0415

    config = load_config("pack", overrides=SMALL)
    node = make_node(NodeSpec("diffusion", 0), config, "kinematic", ros_context)
    try:
        good = {"step": 0, "sender": 1, "degree": 2, "position": [0, 0, 0], "velocity": [0, 0, 0],
                "psi_food": [1, 2, 3], "psi_attacker": [0.0] * 9, "psi_velocity": [0, 0, 0]}
        node.on_exchange(1, records.encode(records.EXCHANGE, good))
        assert node.rejected.total == 0
        node.on_exchange(2, records.encode(records.EXCHANGE, dict(good, sender=2, psi_attacker=[0.0] * 3)))
        assert node.rejected.by_reason["wrong_length"] == 1
        msg = Float64MultiArray()
        node.on_sensing(msg)  # an empty record
        assert node.rejected.total == 2
        EventsExecutor(context=ros_context)  # the node lives in a context an executor can spin
    finally:
        node.destroy_node()
    assert names.attacker_odom_topic(0) == "/attacker/odom" and names.attacker_odom_topic(2) == "/attacker_2/odom"


@pytest.mark.slow
def test_multi_process_pack_writes_the_reference_files(tmp_path):
    common = ["--scenario", "pack_split", "--n", "6", "--seed", "2", "--vehicle", "kinematic", "--duration", "8",
              "--quiet", "--no-plot"]
    run = [sys.executable, "-m", "fishuav_swarm.run"]
    subprocess.run([*run, "--engine", "reference", "--out", str(tmp_path / "ref"), *common], check=True, cwd=ROOT,
                   capture_output=True)
    result = subprocess.run([*run, "--engine", "ros", "--layout", "agent", "--out", str(tmp_path / "ros"), *common],
                            cwd=ROOT, capture_output=True, text=True, timeout=600, env=tagged_env(tmp_path.name))
    assert result.returncode == 0, result.stderr[-2000:]
    for name in ("trajectories.csv", "metrics.csv"):
        assert (tmp_path / "ros" / name).read_text() == (tmp_path / "ref" / name).read_text(), name
    summary = json.loads((tmp_path / "ros" / "summary.json").read_text())
    assert [a["name"] for a in summary["attackers"]] == ["west", "south", "ahead"]
    assert worker_pids(tmp_path.name) == []


def test_observation_carries_one_bearing_per_attacker():
    params = SwarmParams()
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    attackers = np.array([[10.0, 0.0, 0.0], [0.0, 20.0, 0.0], [0.0, 0.0, -5.0]])
    observation = agent.make_observation(positions, np.zeros((2, 3)), np.array([1, 1]), np.array([50.0, 0, 0]),
                                         attackers, np.zeros((2, 4, 4)), params)
    assert observation.attacker_direction.shape == (2, 3, 3)
    np.testing.assert_allclose(observation.attacker_distance[0], [10.0, 20.0, 5.0])
    np.testing.assert_allclose(observation.attacker_distance[1], [9.0, np.hypot(1.0, 20.0), np.hypot(1.0, 5.0)])


# --------------------------------------------------------------------------- fast paths and their oracles
def test_one_combine_for_every_attacker_equals_the_per_attacker_combine_bit_for_bit():
    from fishuav_swarm.core import atc, weights  # noqa: PLC0415

    generator = np.random.default_rng(5)
    for batch, links, k in ((1, 1, 1), (7, 3, 4), (27, 6, 3), (5, 9, 2)):
        own = generator.normal(size=(batch, k, 3)) * 30
        neighbors = generator.normal(size=(batch, links, k, 3)) * 30
        mask = generator.random((batch, links)) < 0.7
        degree = generator.integers(1, 6, size=batch)
        a = weights.combination_weights("metropolis", degree, generator.integers(1, 6, size=(batch, links)), mask)
        many = atc.combine_many(own, neighbors, a, mask)
        for j in range(k):
            assert np.array_equal(many[:, j], atc.combine_step(own[:, j], neighbors[:, :, j], a, mask))


def test_batched_bearings_and_nearest_uavs_equal_the_one_at_a_time_oracles():
    from fishuav_swarm.core import measurement  # noqa: PLC0415

    generator = np.random.default_rng(8)
    params = SwarmParams()
    positions = generator.normal(size=(9, 3)) * 20
    attackers = generator.normal(size=(4, 3)) * 20
    noise = generator.normal(size=(9, 5, 4))
    observation = agent.make_observation(positions, np.zeros((9, 3)), np.ones(9, dtype=int), np.zeros(3), attackers,
                                         noise, params)
    for j in range(4):
        direction, distance = measurement.noisy_bearing(positions, attackers[j], noise[:, 1 + j, :3],
                                                        noise[:, 1 + j, 3], params.sigma_direction, params.sigma_range)
        assert np.array_equal(observation.attacker_direction[:, j], direction)
        assert np.array_equal(observation.attacker_distance[:, j], distance)
    ids = np.arange(9)[::-1].copy()
    rows = chase.nearest_uavs(attackers, positions, ids)
    assert rows.tolist() == [chase.nearest_uav(a, positions, ids) for a in attackers]
    tied = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert chase.nearest_uavs(np.zeros((1, 3)), tied, np.array([5, 2])).tolist() == [1]


def test_the_per_attacker_msd_equals_one_mean_square_deviation_per_attacker_bit_for_bit():
    from fishuav_swarm.core import metrics  # noqa: PLC0415

    generator = np.random.default_rng(3)
    for batch in (1, 7, 8, 9, 27, 64, 513):
        w, w_nc = generator.normal(size=(2, batch, 4, 3)) * 10
        truth = generator.normal(size=(4, 3)) * 10
        row = world.attacker_msd(w, w_nc, truth)
        for j in range(4):
            assert row[f"msd_attacker_{j}_diffusion"] == metrics.mean_square_deviation(w[:, j], truth[j])
            assert row[f"msd_attacker_{j}_noncooperative"] == metrics.mean_square_deviation(w_nc[:, j], truth[j])
