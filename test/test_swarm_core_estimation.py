"""Measurement, combination weights, graph and ATC diffusion (SPEC §3; §6 items 4–7)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fishuav_swarm.core import agent, atc, graph, lattice, measurement, metrics, rng, weights
from fishuav_swarm.core.params import SwarmParams

FOOD = np.array([50.0, 50.0, 50.0])


# --- §3.1 / §3.2 measurement ---------------------------------------------------------------------------

def test_noise_free_measured_location_is_the_source_exactly():
    observer = np.array([[0.0, 0.0, 0.0], [12.0, -3.0, 7.0], [50.0, 50.0, 49.0]])
    zeros3, zeros = np.zeros((3, 3)), np.zeros(3)
    direction, distance = measurement.noisy_bearing(observer, FOOD, zeros3, zeros, 0.05, 0.5)
    np.testing.assert_allclose(measurement.measured_location(observer, direction, distance),
                               np.broadcast_to(FOOD, (3, 3)), atol=1e-12)


def test_true_direction_is_azimuth_elevation_form():
    observer = np.array([[1.0, 2.0, 3.0]])
    source = np.array([4.0, -2.0, 8.0])
    direction, distance = measurement.true_bearing(observer, source)
    offset = source - observer[0]
    azimuth = np.arctan2(offset[1], offset[0])
    elevation = np.arcsin(offset[2] / np.linalg.norm(offset))
    expected = [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    np.testing.assert_allclose(direction[0], expected, atol=1e-12)
    assert distance[0] == pytest.approx(np.linalg.norm(offset))


def test_noise_is_added_unnormalised_and_scaled_by_sigma():
    observer = np.zeros((1, 3))
    direction, distance = measurement.noisy_bearing(observer, np.array([10.0, 0.0, 0.0]),
                                                    np.array([[1.0, 2.0, -1.0]]), np.array([3.0]), 0.05, 0.5)
    np.testing.assert_allclose(direction[0], [1.05, 0.10, -0.05])
    assert distance[0] == pytest.approx(11.5)


def test_coincident_observer_and_source_give_zero_direction_not_nan():
    direction, distance = measurement.true_bearing(np.array([[1.0, 1.0, 1.0]]), np.array([1.0, 1.0, 1.0]))
    assert np.all(direction == 0.0) and distance[0] == 0.0


def test_measured_location_is_unbiased_with_spec_covariance():
    generator = np.random.default_rng(3)
    samples = 200_000
    observer = np.zeros((samples, 3))
    source = np.array([30.0, 40.0, 0.0])  # d = 50 m
    direction, distance = measurement.noisy_bearing(observer, source, generator.standard_normal((samples, 3)),
                                                    generator.standard_normal(samples), 0.05, 0.5)
    s = measurement.measured_location(observer, direction, distance)
    np.testing.assert_allclose(s.mean(axis=0), source, atol=0.05)
    expected_trace = 0.5**2 + 3 * 50.0**2 * 0.05**2 + 3 * 0.5**2 * 0.05**2  # 19.002 m^2
    assert np.trace(np.cov(s.T)) == pytest.approx(expected_trace, rel=0.02)


# --- §3.4 weights ---------------------------------------------------------------------------------------

def _fleet_weight_matrix(adjacency: np.ndarray, rule: str) -> np.ndarray:
    """A[l, k] = a_lk assembled from every agent's local weights."""
    indices, mask = graph.padded_rows(adjacency, 3)
    degree = graph.node_degrees(adjacency)
    local = weights.combination_weights(rule, degree, degree[indices], mask)
    n = adjacency.shape[0]
    matrix = np.zeros((n, n))
    for k in range(n):
        matrix[k, k] = local[k, 0]
        for slot in range(indices.shape[1]):
            if mask[k, slot]:
                matrix[indices[k, slot], k] = local[k, 1 + slot]
    return matrix


@pytest.fixture(scope="module")
def lattice_graph() -> np.ndarray:
    positions = lattice.initial_positions(27, 6.0, 0.3, seed=11)
    return graph.diffusion_graph(positions, 9.0, 3)


def test_metropolis_weights_are_symmetric_and_doubly_stochastic(lattice_graph):
    matrix = _fleet_weight_matrix(lattice_graph, "metropolis")
    np.testing.assert_allclose(matrix, matrix.T, atol=1e-15)
    np.testing.assert_allclose(matrix.sum(axis=0), 1.0, atol=1e-12)
    np.testing.assert_allclose(matrix.sum(axis=1), 1.0, atol=1e-12)
    assert matrix.min() >= 0.0
    assert np.all((matrix > 0) == (lattice_graph | np.eye(27, dtype=bool)))


@pytest.mark.parametrize("rule", ["uniform", "relative_degree"])
def test_other_rules_are_left_stochastic_but_not_doubly(lattice_graph, rule):
    matrix = _fleet_weight_matrix(lattice_graph, rule)
    np.testing.assert_allclose(matrix.sum(axis=0), 1.0, atol=1e-12)
    assert np.abs(matrix.sum(axis=1) - 1.0).max() > 0.05


def test_metropolis_hand_case():
    # k has degree 3 (two links); neighbours have degrees 4 and 2
    local = weights.metropolis_weights(np.array([3]), np.array([[4, 2, 9]]), np.array([[True, True, False]]))
    np.testing.assert_allclose(local, [[1 - 1 / 4 - 1 / 3, 1 / 4, 1 / 3, 0.0]])


def test_relative_degree_hand_case():
    local = weights.relative_degree_weights(np.array([3]), np.array([[4, 2, 0]]),
                                            np.array([[True, True, False]]))
    np.testing.assert_allclose(local, [[3 / 9, 4 / 9, 2 / 9, 0.0]])


@pytest.mark.parametrize("rule", ["metropolis", "uniform", "relative_degree"])
def test_lone_node_keeps_all_weight(rule):
    local = weights.combination_weights(rule, np.array([1]), np.zeros((1, 3), dtype=int), np.zeros((1, 3), bool))
    np.testing.assert_array_equal(local, [[1.0, 0.0, 0.0, 0.0]])


def test_stale_own_degree_is_raised_so_weights_stay_non_negative():
    local = weights.metropolis_weights(np.array([1]), np.array([[1, 1, 1]]), np.ones((1, 3), bool))
    np.testing.assert_allclose(local, [[0.25, 0.25, 0.25, 0.25]])


def test_unknown_rule_is_rejected():
    with pytest.raises(ValueError, match="unknown combination rule"):
        weights.combination_weights("max_degree", np.array([1]), np.zeros((1, 1)), np.zeros((1, 1), bool))


def test_combine_ignores_masked_slots_even_if_they_hold_garbage():
    psi_own = np.array([[1.0, 2.0, 3.0]])
    psi_neighbors = np.array([[[3.0, 2.0, 1.0], [1e9, -1e9, 1e9]]])
    mask = np.array([[True, False]])
    a = np.array([[0.5, 0.5, 123.0]])
    np.testing.assert_allclose(atc.combine_step(psi_own, psi_neighbors, a, mask), [[2.0, 2.0, 2.0]])


# --- §3.5 graph ------------------------------------------------------------------------------------------

def test_graph_is_symmetric_degree_bounded_and_within_range(lattice_graph):
    positions = lattice.initial_positions(27, 6.0, 0.3, seed=11)
    assert np.array_equal(lattice_graph, lattice_graph.T)
    assert not lattice_graph.diagonal().any()
    assert lattice_graph.sum(axis=1).max() <= 3
    assert np.all(graph.pairwise_distances(positions)[lattice_graph] <= 9.0)
    assert graph.algebraic_connectivity(lattice_graph) > 0.0  # the default lattice graph is connected


def test_graph_random_clouds_respect_the_degree_bound():
    generator = np.random.default_rng(5)
    for _ in range(20):
        positions = generator.uniform(0.0, 15.0, size=(30, 3))
        adjacency = graph.diffusion_graph(positions, 9.0, 3)
        assert np.array_equal(adjacency, adjacency.T)
        assert adjacency.sum(axis=1).max() <= 3


def test_graph_greedy_takes_shortest_pairs_and_breaks_exact_ties_by_index():
    # hub 0 with five spokes: four at exactly 5 m (ids 1..4) and one at 4 m (id 5); N_max = 3
    positions = np.array([[0, 0, 0], [5, 0, 0], [0, 5, 0], [-5, 0, 0], [0, -5, 0], [0, 0, 4.0]], dtype=float)
    adjacency = graph.diffusion_graph(positions, 9.0, 3)
    assert list(np.flatnonzero(adjacency[0])) == [1, 2, 5]


def test_graph_excludes_pairs_beyond_range():
    positions = np.array([[0.0, 0, 0], [9.0, 0, 0], [18.01, 0, 0]])
    adjacency = graph.diffusion_graph(positions, 9.0, 3)
    assert adjacency[0, 1] and adjacency[1, 0] and not adjacency[1, 2] and not adjacency[0, 2]


def test_algebraic_connectivity_known_graphs():
    path = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    assert graph.algebraic_connectivity(path) == pytest.approx(1.0)
    complete = ~np.eye(4, dtype=bool)
    assert graph.algebraic_connectivity(complete) == pytest.approx(4.0)
    split = np.zeros((4, 4), dtype=bool)
    split[0, 1] = split[1, 0] = split[2, 3] = split[3, 2] = True
    assert graph.algebraic_connectivity(split) == pytest.approx(0.0, abs=1e-12)
    assert graph.algebraic_connectivity(np.zeros((1, 1), dtype=bool)) == 0.0


def test_padded_rows_are_ascending_with_mask():
    adjacency = np.array([[0, 1, 1], [1, 0, 0], [1, 0, 0]], dtype=bool)
    indices, mask = graph.padded_rows(adjacency, 3)
    np.testing.assert_array_equal(mask, [[1, 1, 0], [1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(indices[0, :2], [1, 2])
    with pytest.raises(ValueError):
        graph.padded_rows(adjacency, 1)


# --- §6.4–6.7 diffusion on a static lattice, through the real agent phases -----------------------------

def _static_run(params: SwarmParams, steps: int, seed: int, noise_free: bool = False,
                initial_memory: agent.AgentMemory | None = None):
    """Run the agent phases on a static 27-UAV lattice; yield the memory after every step."""
    positions = lattice.initial_positions(params.n, params.ideal_distance, params.lattice_jitter, seed)
    adjacency = graph.diffusion_graph(positions, params.comm_range, params.max_neighbors)
    indices, mask = graph.padded_rows(adjacency, params.max_neighbors)
    degree = graph.node_degrees(adjacency)
    no_sensed = agent.SensedUAVs(ids=np.zeros((params.n, 1), int), positions=np.zeros((params.n, 1, 3)),
                                 velocities=np.zeros((params.n, 1, 3)), mask=np.zeros((params.n, 1), bool))
    generators = [rng.agent_generator(seed, k, rng.SENSOR) for k in range(params.n)]
    memory = initial_memory if initial_memory is not None else agent.AgentMemory.initial(params.n)
    for _ in range(steps):
        noise = np.stack([rng.draw_sensor_noise(g, with_attacker=False) for g in generators])
        if noise_free:
            noise = np.zeros_like(noise)
        observation = agent.make_observation(positions, np.zeros((params.n, 3)), degree, FOOD, None, noise,
                                             params)
        payload = agent.adapt_phase(memory, observation, params)
        memory, _ = agent.decide_phase(memory, observation, payload, agent.gather_payloads(payload, indices),
                                       mask, no_sensed, params)
        yield memory, positions


def test_noise_free_diffusion_contracts_at_least_geometrically():
    params = SwarmParams()
    generator = np.random.default_rng(2)
    start = agent.AgentMemory.initial(params.n)
    start = dataclasses.replace(start, step=np.ones(params.n, dtype=np.int64),
                                w_food=FOOD + generator.normal(0.0, 20.0, (params.n, 3)))
    initial_error = np.linalg.norm(start.w_food - FOOD, axis=1).max()
    for i, (memory, _) in enumerate(_static_run(params, 30, seed=4, noise_free=True, initial_memory=start), 1):
        error = np.linalg.norm(memory.w_food - FOOD, axis=1).max()
        assert error <= (1 - params.step_size) ** i * initial_error * (1 + 1e-9) + 1e-9
    assert error < 1e-6


@pytest.fixture(scope="module")
def static_msd() -> dict[str, float]:
    """Time-averaged MSD (steps 50..1500) of the diffusion and non-cooperative food estimates."""
    params = SwarmParams()
    diffusion, noncoop = [], []
    for step, (memory, _) in enumerate(_static_run(params, 1500, seed=9)):
        if step >= 50:
            diffusion.append(metrics.mean_square_deviation(memory.w_food, FOOD))
            noncoop.append(metrics.mean_square_deviation(memory.w_food_noncoop, FOOD))
    positions = lattice.initial_positions(params.n, params.ideal_distance, params.lattice_jitter, seed=9)
    distance = np.linalg.norm(FOOD - positions, axis=1)
    trace_cov = (params.sigma_range**2 + 3 * distance**2 * params.sigma_direction**2
                 + 3 * params.sigma_range**2 * params.sigma_direction**2)
    mu = params.step_size
    return {"diffusion": float(np.mean(diffusion)), "noncoop": float(np.mean(noncoop)),
            "theory_noncoop": float(mu / (2 - mu) * trace_cov.mean())}


def test_noncooperative_msd_matches_theory(static_msd):
    # SPEC §6.5: μ/(2−μ)·tr Cov(s) = 14.7 m² here; ±10 %
    assert static_msd["theory_noncoop"] == pytest.approx(14.7, abs=0.3)
    assert static_msd["noncoop"] == pytest.approx(static_msd["theory_noncoop"], rel=0.10)


def test_diffusion_msd_below_half_of_noncooperative(static_msd):
    # SPEC §6.6 (static): ratio 0.23 in the prototype
    ratio = static_msd["diffusion"] / static_msd["noncoop"]
    assert ratio <= 0.5
    assert ratio == pytest.approx(0.23, abs=0.07)


def _global_velocity_iterations(adjacency: np.ndarray, rule: str, velocities: np.ndarray,
                                steps: int) -> np.ndarray:
    indices, mask = graph.padded_rows(adjacency, 3)
    degree = graph.node_degrees(adjacency)
    a = weights.combination_weights(rule, degree, degree[indices], mask)
    v_global = np.zeros_like(velocities)
    for _ in range(steps):
        psi = atc.global_velocity_adapt(v_global, velocities, 0.5)
        v_global = atc.combine_step(psi, psi[indices], a, mask)
    return v_global


def test_global_velocity_mean_equals_fleet_mean_with_metropolis(lattice_graph):
    # SPEC §6.7: mean_k v^g = mean_k v to 1e-6 (constant, different velocities)
    velocities = np.random.default_rng(8).normal(0.0, 1.0, (27, 3))
    v_global = _global_velocity_iterations(lattice_graph, "metropolis", velocities, 40)
    np.testing.assert_allclose(v_global.mean(axis=0), velocities.mean(axis=0), atol=1e-6)


def test_global_velocity_converges_to_common_velocity(lattice_graph):
    common = np.array([0.3, -1.2, 0.7])
    v_global = _global_velocity_iterations(lattice_graph, "metropolis", np.tile(common, (27, 1)), 40)
    np.testing.assert_allclose(v_global, np.tile(common, (27, 1)), atol=1e-6)


def test_uniform_weights_bias_the_mean_where_metropolis_does_not():
    # path 0-1-2: uniform weights converge to a degree-weighted (Perron) mean, not the plain mean
    path = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    velocities = np.array([[3.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0]])
    metropolis = _global_velocity_iterations(path, "metropolis", velocities, 60).mean(axis=0)
    uniform = _global_velocity_iterations(path, "uniform", velocities, 60).mean(axis=0)
    assert metropolis[0] == pytest.approx(1.0, abs=1e-9)
    assert abs(uniform[0] - 1.0) > 0.05
