"""Agent phases, parameters, generators, lattice and metrics of the swarm core (SPEC §3–§5, §4.7)."""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from pathlib import Path

import numpy as np
import pytest
import yaml

import fishuav_attacker.core
import fishuav_swarm.core
from fishuav_dynamics.core.paramspec import ConfigError
from fishuav_swarm.core import agent, combination, graph, lattice, metrics, rng, zones
from fishuav_swarm.core.params import AttackerParams, MissionParams, SwarmParams

CONFIG = Path(__file__).resolve().parents[1] / "config"
FOOD = np.array([50.0, 50.0, 50.0])


# --- params ----------------------------------------------------------------------------------------------

def _yaml_block(name: str) -> dict:
    """A block's own keys in defaults.yaml (nested blocks such as mission.target_motion left out)."""
    block = yaml.safe_load((CONFIG / "defaults.yaml").read_text())["/**"]["ros__parameters"][name]
    return {key: value for key, value in block.items() if not isinstance(value, dict)}


@pytest.mark.parametrize(("cls", "block"), [(SwarmParams, "swarm"), (AttackerParams, "attacker"),
                                            (MissionParams, "mission")])
def test_param_fields_are_exactly_the_yaml_keys_with_the_same_defaults(cls, block):
    values = _yaml_block(block)
    assert [f.name for f in dataclasses.fields(cls)] == list(values)
    assert cls.from_mapping(values) == cls()
    assert cls.from_yaml(CONFIG / "defaults.yaml") == cls()


def test_scenario_files_load():
    chase = AttackerParams.from_yaml(CONFIG / "defaults.yaml", CONFIG / "chase.yaml")
    assert chase.start == (-20.0, -20.0, -20.0)
    assert MissionParams.from_yaml(CONFIG / "defaults.yaml", CONFIG / "forage.yaml").scenario == "forage"
    assert not AttackerParams.from_yaml(CONFIG / "defaults.yaml", CONFIG / "forage.yaml").enabled


@pytest.mark.parametrize(("cls", "values", "field"), [
    (SwarmParams, {"n": 0}, "swarm.n"),
    (SwarmParams, {"n": 2.5}, "swarm.n"),
    (SwarmParams, {"dt": 0.0}, "swarm.dt"),
    (SwarmParams, {"max_neighbors": 0}, "swarm.max_neighbors"),
    (SwarmParams, {"attacker_radius": 0.0}, "swarm.attacker_radius"),
    (SwarmParams, {"combination_rule": "maximum_degree"}, "swarm.combination_rule"),
    (SwarmParams, {"sensing_range": 20.0}, "swarm.sensing_range"),  # must exceed 2 r_p = 20 m
    (SwarmParams, {"comm_range": 6.0}, "swarm.comm_range"),  # must exceed r = 6 m
    (SwarmParams, {"separation_guard": 1}, "swarm.separation_guard"),
    (SwarmParams, {"lambda": 0.5}, "swarm.lambda"),
    (AttackerParams, {"start": [1.0, 2.0]}, "attacker.start"),
    (AttackerParams, {"speed_ratio": 0.0}, "attacker.speed_ratio"),
    (MissionParams, {"end_test": "patrol"}, "mission.end_test"),  # scenario names are files: load_config checks
    (MissionParams, {"seed": -1}, "mission.seed"),
])
def test_invalid_config_names_the_field(cls, values, field):
    with pytest.raises(ConfigError) as error:
        cls.from_mapping(values)
    assert error.value.field == field


def test_cores_do_not_import_rclpy():
    for package in (fishuav_swarm.core, fishuav_attacker.core):
        for module in pkgutil.iter_modules(package.__path__):
            source = Path(importlib.import_module(f"{package.__name__}.{module.name}").__file__).read_text()
            assert "rclpy" not in source, module.name


# --- rng -------------------------------------------------------------------------------------------------

def test_generators_are_reproducible_and_independent_per_agent_and_stream():
    a = rng.agent_generator(7, 3, rng.SENSOR).standard_normal(5)
    np.testing.assert_array_equal(a, rng.agent_generator(7, 3, rng.SENSOR).standard_normal(5))
    assert not np.allclose(a, rng.agent_generator(7, 4, rng.SENSOR).standard_normal(5))
    assert not np.allclose(a, rng.agent_generator(7, 3, rng.LATTICE).standard_normal(5))
    assert not np.allclose(a, rng.agent_generator(8, 3, rng.SENSOR).standard_normal(5))
    assert not np.allclose(a, rng.agent_generator(7, rng.ATTACKER_ID, rng.SENSOR).standard_normal(5))


def test_sensor_noise_draw_order_is_food_then_attacker_direction_then_range():
    reference = rng.agent_generator(7, 2, rng.SENSOR)
    expected = [reference.standard_normal(3), reference.standard_normal(),
                reference.standard_normal(3), reference.standard_normal()]
    noise = rng.draw_sensor_noise(rng.agent_generator(7, 2, rng.SENSOR), with_attacker=True)
    assert noise.shape == (2, 4)
    np.testing.assert_array_equal(noise[0], np.append(expected[0], expected[1]))
    np.testing.assert_array_equal(noise[1], np.append(expected[2], expected[3]))
    assert rng.draw_sensor_noise(rng.agent_generator(7, 2, rng.SENSOR), with_attacker=False).shape == (1, 4)


# --- lattice ---------------------------------------------------------------------------------------------

def test_default_lattice_is_three_cubed_with_spacing_r_and_corner_at_origin():
    points = lattice.lattice_positions(27, 6.0)
    assert lattice.lattice_shape(27) == (3, 3, 3)
    np.testing.assert_array_equal(points.min(axis=0), [0, 0, 0])
    np.testing.assert_array_equal(points.max(axis=0), [12, 12, 12])
    assert len({tuple(p) for p in points}) == 27
    np.testing.assert_array_equal(points[:4], [[0, 0, 0], [6, 0, 0], [12, 0, 0], [0, 6, 0]])  # x fastest
    nearest = np.sort(graph.pairwise_distances(points), axis=1)[:, 1]
    np.testing.assert_allclose(nearest, 6.0)


@pytest.mark.parametrize(("n", "shape"), [(1, (1, 1, 1)), (2, (2, 1, 1)), (8, (2, 2, 2)), (10, (3, 2, 2)),
                                          (13, (3, 3, 2)), (28, (4, 3, 3)), (64, (4, 4, 4))])
def test_lattice_shape_is_the_smallest_near_cube(n, shape):
    assert lattice.lattice_shape(n) == shape
    assert len({tuple(p) for p in lattice.lattice_positions(n, 1.0)}) == n


def test_initial_jitter_comes_from_the_lattice_stream():
    positions = lattice.initial_positions(27, 6.0, 0.3, seed=7)
    jitter = 0.3 * rng.agent_generator(7, rng.FLEET_ID, rng.LATTICE).standard_normal((27, 3))
    np.testing.assert_array_equal(positions, lattice.lattice_positions(27, 6.0) + jitter)
    assert np.std(positions - lattice.lattice_positions(27, 6.0)) == pytest.approx(0.3, rel=0.25)
    np.testing.assert_array_equal(positions, lattice.initial_positions(27, 6.0, 0.3, seed=7))


# --- agent phases ----------------------------------------------------------------------------------------

def _fleet_step_inputs(positions, velocities, attacker, seed_step, params):
    """Observation, payload, neighbour payloads, sensed UAVs of the whole fleet at one step."""
    adjacency = graph.diffusion_graph(positions, params.comm_range, params.max_neighbors)
    indices, mask = graph.padded_rows(adjacency, params.max_neighbors)
    sensed_indices, sensed_mask = graph.padded_rows(graph.within_range(positions, params.sensing_range))
    generator = np.random.default_rng(seed_step)
    noise = generator.standard_normal((len(positions), 2 if attacker is not None else 1, 4))
    observation = agent.make_observation(positions, velocities, graph.node_degrees(adjacency), FOOD, attacker,
                                         noise, params)
    sensed = agent.gather_sensed(np.arange(len(positions)), positions, velocities, sensed_indices, sensed_mask)
    return observation, indices, mask, sensed


def _fleet_run(params, steps, attacker_start=(5.0, 5.0, 5.0), per_agent=False):
    """Kinematic fleet with a straight-flying attacker; B = N calls or N calls with B = 1 per phase."""
    positions = lattice.initial_positions(params.n, params.ideal_distance, params.lattice_jitter, seed=3)
    velocities = np.zeros_like(positions)
    memory = agent.AgentMemory.initial(params.n)
    attacker = None if attacker_start is None else np.array(attacker_start, dtype=float)
    history = []
    for i in range(steps):
        observation, indices, mask, sensed = _fleet_step_inputs(positions, velocities, attacker, 100 + i, params)
        if per_agent:
            rows = [[k] for k in range(params.n)]
            payload = agent.concatenate_rows([agent.adapt_phase(agent.take_rows(memory, r),
                                                                agent.take_rows(observation, r), params)
                                              for r in rows])
            neighbor_payloads = agent.gather_payloads(payload, indices)
            results = [agent.decide_phase(agent.take_rows(memory, r), agent.take_rows(observation, r),
                                          agent.take_rows(payload, r), agent.take_rows(neighbor_payloads, r),
                                          mask[r], agent.take_rows(sensed, r), params) for r in rows]
            memory = agent.concatenate_rows([m for m, _ in results])
            command = np.concatenate([v for _, v in results])
        else:
            payload = agent.adapt_phase(memory, observation, params)
            memory, command = agent.decide_phase(memory, observation, payload,
                                                 agent.gather_payloads(payload, indices), mask, sensed, params)
        history.append((observation, payload, memory, command))
        positions = positions + params.dt * command
        velocities = command
        if attacker is not None:
            attacker = attacker + params.dt * np.array([1.2, 0.8, 0.4])
    return history


@pytest.mark.parametrize("attacker_start", [(5.0, 5.0, 5.0), None])
def test_batch_of_agents_equals_one_call_per_agent(attacker_start):
    params = SwarmParams()
    batched = _fleet_run(params, 12, attacker_start)
    single = _fleet_run(params, 12, attacker_start, per_agent=True)
    for (_, payload_b, memory_b, command_b), (_, payload_s, memory_s, command_s) in zip(batched, single,
                                                                                        strict=True):
        np.testing.assert_allclose(command_b, command_s, rtol=0, atol=0)
        for name in ("psi_food", "psi_attacker", "psi_velocity"):
            np.testing.assert_allclose(getattr(payload_b, name), getattr(payload_s, name), rtol=0, atol=0)
        for f in dataclasses.fields(memory_b):
            np.testing.assert_allclose(getattr(memory_b, f.name), getattr(memory_s, f.name), rtol=0, atol=0)
    if attacker_start is not None:  # the case exercised the attacker rules
        assert np.any(batched[0][2].zone == zones.ZONE_IV)


def test_first_step_initialises_estimates_from_the_measurement():
    params = SwarmParams()
    observation, payload, memory, command = _fleet_run(params, 1)[0]
    s_food = observation.position + observation.food_distance[:, None] * observation.food_direction
    s_attacker = (observation.position[:, None, :]
                  + observation.attacker_distance[..., None] * observation.attacker_direction)  # (B, K, 3)
    np.testing.assert_array_equal(memory.w_food, s_food)
    np.testing.assert_array_equal(memory.w_attacker, s_attacker)
    np.testing.assert_array_equal(memory.w_food_noncoop, s_food)
    np.testing.assert_array_equal(memory.v_global, 0.0)
    np.testing.assert_array_equal(memory.v_attacker, 0.0)
    np.testing.assert_array_equal(memory.step, 1)
    np.testing.assert_array_equal(memory.v_command, command)


def test_second_step_uses_atc_attacker_velocity_and_own_command():
    params = SwarmParams()
    history = _fleet_run(params, 2)
    (_, _, memory_0, command_0), (observation_1, payload_1, memory_1, _) = history
    s_food = observation_1.position + observation_1.food_distance[:, None] * observation_1.food_direction
    np.testing.assert_allclose(payload_1.psi_food, 0.5 * memory_0.w_food + 0.5 * s_food)
    np.testing.assert_allclose(payload_1.psi_velocity, 0.5 * memory_0.v_global + 0.5 * command_0)
    np.testing.assert_allclose(memory_1.v_attacker, (memory_1.w_attacker - memory_0.w_attacker) / params.dt)
    np.testing.assert_allclose(memory_1.w_attacker_prev, memory_0.w_attacker)
    np.testing.assert_allclose(memory_1.w_food_noncoop, 0.5 * memory_0.w_food_noncoop + 0.5 * s_food)
    assert not np.allclose(memory_1.w_food, memory_1.w_food_noncoop)  # diffusion did combine


def test_decide_combines_the_neighbours_intermediates_with_metropolis_weights():
    # k (degree 3) with neighbours of degree 3 and 2: a = 1/3 each; the thesis's (4.33) would keep own ψ^v
    params = SwarmParams()
    memory = dataclasses.replace(agent.AgentMemory.initial(1), step=np.array([1]))
    observation = agent.Observation(position=np.zeros((1, 3)), velocity=np.zeros((1, 3)),
                                    food_direction=np.array([[1.0, 0, 0]]), food_distance=np.array([40.0]),
                                    degree=np.array([3]))
    own = agent.ExchangePayload(psi_food=np.array([[30.0, 0, 0]]), psi_attacker=np.zeros((1, 3)),
                                psi_velocity=np.array([[3.0, 0, 0]]), position=np.zeros((1, 3)),
                                velocity=np.zeros((1, 3)), degree=np.array([3]))
    neighbors = agent.ExchangePayload(psi_food=np.array([[[0.0, 30, 0], [0, 0, 30], [9, 9, 9]]]),
                                      psi_attacker=np.zeros((1, 3, 3)),
                                      psi_velocity=np.array([[[0.0, 3, 0], [0, 0, 3], [9, 9, 9]]]),
                                      position=np.array([[[6.0, 0, 0], [0, 6, 0], [9, 9, 9]]]),
                                      velocity=np.zeros((1, 3, 3)), degree=np.array([[3, 2, 9]]))
    sensed = agent.SensedUAVs(ids=np.zeros((1, 1), int), positions=np.zeros((1, 1, 3)),
                              velocities=np.zeros((1, 1, 3)), mask=np.zeros((1, 1), bool))
    new, _ = agent.decide_phase(memory, observation, own, neighbors, np.array([[True, True, False]]), sensed,
                                params)
    np.testing.assert_allclose(new.w_food, [[10.0, 10.0, 10.0]])
    np.testing.assert_allclose(new.v_global, [[1.0, 1.0, 1.0]])


def test_without_attacker_all_agents_forage_and_speed_is_bounded():
    params = SwarmParams()
    history = _fleet_run(params, 20, attacker_start=None)
    for observation, _, memory, command in history:
        assert observation.attacker_direction is None
        np.testing.assert_array_equal(memory.zone, zones.ZONE_I)
        assert np.linalg.norm(command, axis=1).max() <= params.v_max + 1e-12


def test_guard_off_reproduces_the_plain_velocity_and_guard_on_separates():
    params = SwarmParams()
    plain = dataclasses.replace(params, separation_guard=False)
    # a lone agent with a sensed UAV 3.5 m east that is not a graph neighbour
    observation = agent.Observation(position=np.zeros((1, 3)), velocity=np.zeros((1, 3)),
                                    food_direction=np.array([[1.0, 0, 0]]), food_distance=np.array([40.0]),
                                    degree=np.array([1]))
    memory = agent.AgentMemory.initial(1)
    payload = agent.adapt_phase(memory, observation, params)
    none = agent.take_rows(payload, np.zeros((1, 3), dtype=int))
    sensed = agent.SensedUAVs(ids=np.array([[5]]), positions=np.array([[[3.5, 0, 0]]]),
                              velocities=np.zeros((1, 1, 3)), mask=np.array([[True]]))
    no_neighbors = np.zeros((1, 3), bool)
    _, v_plain = agent.decide_phase(memory, observation, payload, none, no_neighbors, sensed, plain)
    _, v_guard = agent.decide_phase(memory, observation, payload, none, no_neighbors, sensed, params)
    v_a = np.array([[1.0, 0, 0]])  # Zone I, 40 m from the food
    expected_plain = combination.clip_speed(combination.combined_velocity(
        v_a, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), 1.0, 2.0, 2.0, 0.5), 2.0)
    np.testing.assert_allclose(v_plain, expected_plain)
    np.testing.assert_allclose(v_plain, [[0.5, 0.0, 0.0]])
    np.testing.assert_allclose(v_guard, [[0.5 - 1.5 * (4.0 / 3.5 - 1.0) * 3.5, 0.0, 0.0]], atol=1e-12)


# --- metrics ---------------------------------------------------------------------------------------------

def test_metrics_hand_cases():
    positions = np.array([[0.0, 0, 0], [3.0, 0, 0], [3.0, 4.0, 0], [10.0, 10.0, 10.0]])
    adjacency = np.zeros((4, 4), bool)
    adjacency[0, 1] = adjacency[1, 0] = adjacency[1, 2] = adjacency[2, 1] = adjacency[0, 2] = adjacency[2, 0] = True
    assert metrics.min_pairwise_separation(positions) == pytest.approx(3.0)
    assert metrics.median_neighbor_distance(positions, adjacency) == pytest.approx(4.0)  # edges 3, 4, 5
    assert metrics.mean_square_deviation(np.array([[1.0, 0, 0], [0.0, 3, 0]]), np.zeros(3)) == pytest.approx(5.0)
    assert metrics.zone_counts(np.array([1, 1, 4, 2])) == {1: 2, 2: 1, 3: 0, 4: 1}
    assert metrics.mean_speed(np.array([[3.0, 4, 0], [0.0, 0, 1]])) == pytest.approx(3.0)
    assert metrics.min_pairwise_separation(positions[:1]) == float("inf")
