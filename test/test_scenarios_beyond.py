"""Beyond the thesis (SPEC §8.1–§8.2): the moving target and obstacles through the whole stack — scenario
files, configuration errors, the school getting through forests and a wall gap, graph == reference."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_graph import assert_equal_to_reference

from fishuav_dynamics import ConfigError
from fishuav_swarm.config import load_config, scenario_names
from fishuav_swarm.engine.reference import ReferenceEngine, run_reference
from fishuav_swarm.launch.graph import run_single

ROOT = Path(__file__).resolve().parents[1]
NEW_SCENARIOS = ("moving_target", "forest", "wall", "forest_evade")
PILLAR = {"shape": "cylinder", "center": [25.0, 25.0], "radius": 2.0, "z_min": -100.0, "z_max": 100.0}


def test_every_scenario_file_is_a_scenario_and_loads():
    names = scenario_names()
    assert names[:3] == ("forage", "evade", "chase")
    assert set(NEW_SCENARIOS) <= set(names)
    for name in names:
        config = load_config(name)
        assert config.mission.scenario == name
    assert len(load_config("forest").obstacles) >= 20
    assert load_config("moving_target").target_motion.moving


def test_cli_lists_scenarios_and_a_typo_names_the_valid_ones():
    helped = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--help"], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert all(name in helped.stdout for name in NEW_SCENARIOS)
    typo = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--scenario", "forst"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert typo.returncode == 2 and "forest" in typo.stderr and "wall" in typo.stderr


@pytest.mark.parametrize(("overrides", "field"), [
    ({"world": {"obstacles": [PILLAR]}}, "world.obstacles"),  # a list of maps: not the encoding
    ({"world": {"obstacles": {"names": ["a"], "a": dict(PILLAR, shape="cone")}}}, "world.obstacles.a.shape"),
    ({"world": {"obstacles": {"names": ["a"], "a": dict(PILLAR, radius=float("nan"))}}}, "world.obstacles.a.radius"),
    ({"world": {"obstacles": {"names": ["a"], "a": dict(PILLAR, z_max=float("inf"))}}}, "world.obstacles.a.z_max"),
    ({"world": {"obstacles": {"names": ["a"], "a": dict(PILLAR, center=[5.0, 5.0])}}}, "world.obstacles.a"),
    ({"world": {"obstacles": {"names": ["a"], "a": dict(PILLAR, center=[50.0, 50.0])}}}, "world.obstacles.a"),
    ({"world": {"obstacles": {"names": ["a", "b"], "a": PILLAR}}}, "world.obstacles.b"),
    ({"mission": {"target_motion": {"kind": "circle", "radius": 0.0}}}, "mission.target_motion.radius"),
    ({"mission": {"target_motion": {"kind": "spiral"}}}, "mission.target_motion.kind"),
    ({"swarm": {"target_estimator": "constant_velocity", "target_velocity_gain": 3.5}},
     "swarm.target_velocity_gain"),
    ({"world": {"occlusion": "yes"}}, "world.occlusion"),
])
def test_bad_obstacles_and_target_motion_name_the_entry(overrides, field):
    with pytest.raises(ConfigError) as caught:
        load_config("forage", overrides=overrides)
    assert caught.value.field == field


def test_bad_obstacle_file_exits_2_naming_the_entry_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    world:\n      obstacles:\n        names: [p]\n"
                   "        p: {shape: box, min: [0.0, 40.0, 0.0], max: [40.0, 39.0, 10.0]}\n")
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--config", str(bad),
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "world.obstacles.p.max" in done.stderr
    assert not out.exists()


def test_static_target_and_no_obstacles_keep_the_thesis_run_bit_for_bit():
    """The extensions' defaults change nothing: the same run with every new key at its default, spelt out."""
    plain = load_config("evade", overrides={"swarm": {"n": 8}})
    spelt = load_config("evade", overrides={"swarm": {"n": 8, "target_estimator": "position"},
                                            "mission": {"target_motion": {"kind": "static", "speed": 3.0}},
                                            "world": {"occlusion": True, "obstacles": {"names": []}}})
    a, b = ReferenceEngine(plain, "kinematic"), ReferenceEngine(spelt, "kinematic")
    for _ in range(40):
        ra, rb = a.step(), b.step()
        assert np.array_equal(ra.positions, rb.positions) and np.array_equal(ra.commands, rb.commands)


@pytest.mark.parametrize("scenario", NEW_SCENARIOS)
def test_graph_equals_reference_in_the_new_scenarios(scenario, ros_context):
    config = load_config(scenario, overrides={"swarm": {"n": 5}, "mission": {"seed": 4}})
    _, world, _ = run_single(config, vehicle="kinematic", duration=4.0, context=ros_context, barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "kinematic", world) == 20


def test_graph_equals_reference_with_occlusion_and_the_velocity_estimator(ros_context):
    config = load_config("forest_evade", overrides={
        "swarm": {"n": 6, "target_estimator": "constant_velocity"}, "mission": {"seed": 2, "target_motion": {
            "kind": "linear", "velocity": [0.5, -0.3, 0.0]}}, "world": {"occlusion": True}})
    _, world, _ = run_single(config, vehicle="dynamic", duration=4.0, context=ros_context, barrier_timeout=20.0)
    assert assert_equal_to_reference(config, "dynamic", world) == 20


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["forest", "forest_evade", "wall", "wall_evade"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_school_gets_through_forest_and_wall_without_touching(scenario, seed):
    """SPEC §8.2's property: dynamic vehicles, forage and evade, 3 seeds: reached, 0 collisions, 0 caught in
    forage (in evade the attacker may still take a UAV: the thesis's own evade is not capture-free)."""
    overrides: dict = {"mission": {"seed": seed}}
    name = scenario
    if scenario == "wall_evade":  # the wall with the evade attacker
        name = "wall"
        overrides["attacker"] = {"enabled": True, "start": [5.0, 5.0, 5.0]}
        overrides["mission"]["end_test"] = "evade"
    summary = run_reference(load_config(name, overrides=overrides), vehicle="dynamic", show_progress=False)
    assert summary["reached"], summary
    assert summary["obstacle_collisions"]["count"] == 0
    assert summary["min_clearance_m"] > 0.0
    if not load_config(name, overrides=overrides).attacker.enabled:
        assert summary["captured"] == []


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_circling_target_is_caught_up_with_only_with_the_velocity_estimator(seed):
    """SPEC §8.1: the constant-velocity estimator with the feed-forward reaches a target circling at 0.8 m/s."""
    tracked = run_reference(load_config("moving_target", overrides={"mission": {"seed": seed}}),
                            vehicle="kinematic", show_progress=False)
    assert tracked["reached"]
    assert abs(tracked["target_motion"]["tracking_lag_m"]) < 0.1
    plain = run_reference(load_config("moving_target", overrides={
        "mission": {"seed": seed}, "swarm": {"target_estimator": "position"}}), vehicle="kinematic",
        show_progress=False, duration=120.0)
    assert plain["target_motion"]["tracking_lag_m"] > 2 * abs(tracked["target_motion"]["tracking_lag_m"])


def test_the_configuration_reference_is_generated_and_current():
    from fishuav_swarm import config_docs

    page = (ROOT / "config" / "README.md").read_text()
    assert page == config_docs.render(), "run python -m fishuav_swarm.config_docs --out config/README.md"
    for key in ("`world.wind.gust_std`", "`mission.target_motion.kind`", "`world.obstacle_range`",
                "`vehicle.controller`", "`swarm.target_estimator`", "| `forest` |"):
        assert key in page
