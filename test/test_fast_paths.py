"""The compiled fast paths equal their exact dense / numpy oracles bit for bit, and so does the engine."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from fishuav_swarm.config import load_config
from fishuav_swarm.core import combination, edges, frame, graph, lattice, metrics, rng, world
from fishuav_swarm.engine.reference import ReferenceEngine

SIZES = (0, 1, 2, 5, 27, 150, 151, 400)


def fleets(n: int, seed: int) -> list[np.ndarray]:
    """Random, exact lattice (distance ties), jittered lattice and coarse-grid (many ties, duplicates)."""
    generator = np.random.default_rng(seed)
    exact = lattice.initial_positions(n, 6.0, 0.0, seed) if n else np.zeros((0, 3))
    jittered = lattice.initial_positions(n, 6.0, 0.3, seed) if n else np.zeros((0, 3))
    return [generator.uniform(0.0, 6.0 * max(n, 1) ** (1 / 3), (n, 3)), exact, jittered,
            generator.integers(0, 4, (n, 3)).astype(float) * 3.0]


@pytest.mark.parametrize("n", SIZES)
def test_graph_searches_equal_dense(n: int) -> None:
    for positions in fleets(n, n + 1):
        for radius in (3.0, 6.0, 9.0, 30.0):
            dense = graph.within_range_dense(positions, radius)
            assert np.array_equal(graph.within_range(positions, radius), dense)
            fast_rows = graph.range_rows(positions, radius)
            loop_rows = graph.padded_rows_loop(dense)
            assert all(np.array_equal(a, b) for a, b in zip(fast_rows, loop_rows, strict=True))
            assert all(np.array_equal(a, b) for a, b in zip(graph.padded_rows(dense), loop_rows, strict=True))
        for max_neighbors in (1, 3, 6):
            adjacency = graph.diffusion_graph(positions, 9.0, max_neighbors)
            assert np.array_equal(adjacency, graph.diffusion_graph_dense(positions, 9.0, max_neighbors))
            assert np.array_equal(metrics.median_neighbor_distance(positions, adjacency),
                                  metrics.median_neighbor_distance_dense(positions, adjacency), equal_nan=True)
            if n > 1:
                laplacian = graph.laplacian_csc(adjacency)
                weighted = adjacency.astype(float)
                reference = (sparse.diags(weighted.sum(axis=1)) - sparse.csr_matrix(weighted)).tocsc()
                for attribute in ("indptr", "indices", "data"):
                    assert np.array_equal(getattr(laplacian, attribute), getattr(reference, attribute))
        assert metrics.min_pairwise_separation(positions) == metrics.min_pairwise_separation_dense(positions)


def test_padded_rows_width_checks() -> None:
    adjacency = graph.within_range_dense(lattice.initial_positions(27, 6.0, 0.0, 1), 9.0)
    indices, mask = graph.padded_rows(adjacency, width=30)
    loop_indices, loop_mask = graph.padded_rows_loop(adjacency, width=30)
    assert np.array_equal(indices, loop_indices) and np.array_equal(mask, loop_mask)
    with pytest.raises(ValueError):
        graph.padded_rows(adjacency, width=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_motion_kernels_equal_numpy(seed: int) -> None:
    generator = np.random.default_rng(seed)
    batch, slots = 60, 40
    position = generator.uniform(0.0, 40.0, (batch, 3))
    sensed = generator.uniform(0.0, 40.0, (batch, slots, 3))
    sensed[:, :5] = np.round(position[:, None, :] + generator.integers(-2, 3, (batch, 5, 3)) * 3.0)  # ties
    sensed[:, 5] = position + [9.0, 0.0, 0.0]  # exactly at R
    ids = np.sort(generator.choice(10 * slots, (batch, slots)), axis=1)
    mask = generator.random((batch, slots)) < 0.8
    headings = generator.normal(size=(batch, 3))
    headings[:10] = [1.0, 0.0, 0.0]
    local = frame.local_frame(headings)
    for comm_range, sensing_range in ((9.0, 30.0), (4.0, 12.0)):
        assert np.array_equal(edges.reunion_velocity(position, local, sensed, ids, mask, comm_range, sensing_range),
                              edges.reunion_velocity_dense(position, local, sensed, ids, mask, comm_range,
                                                           sensing_range))
    velocity = generator.normal(size=(batch, 3))
    own = generator.normal(size=(batch, 3))
    sensed_velocity = generator.normal(size=(batch, slots, 3))
    for safe in (4.0, 15.0):
        args = (velocity, position, own, sensed, sensed_velocity, mask, safe, 1.5, 1.0, 3.0)
        assert np.array_equal(combination.separation_guard(*args), combination.separation_guard_dense(*args))


@pytest.mark.parametrize("with_attacker", [False, True])
def test_fleet_noise_keeps_the_streams(with_attacker: bool) -> None:
    fast, slow = world.sensor_generators(5, 30), world.sensor_generators(5, 30)
    ids = np.arange(3, 30, 2)
    for _ in range(3):
        expected = np.stack([np.stack([rng.draw_bearing_noise(slow[k]) for _ in range(2 if with_attacker else 1)])
                             for k in ids])
        assert np.array_equal(world.draw_fleet_noise(fast, ids, with_attacker), expected)


ORACLES = [(graph, "within_range", graph.within_range_dense), (graph, "diffusion_graph", graph.diffusion_graph_dense),
           (graph, "padded_rows", graph.padded_rows_loop),
           (graph, "range_rows", lambda p, r: graph.padded_rows_loop(graph.within_range_dense(p, r))),
           (metrics, "min_pairwise_separation", metrics.min_pairwise_separation_dense),
           (metrics, "median_neighbor_distance", metrics.median_neighbor_distance_dense),
           (edges, "reunion_velocity", edges.reunion_velocity_dense),
           (combination, "separation_guard", combination.separation_guard_dense)]


def run(scenario: str, seed: int, n: int, vehicle: str, steps: int) -> list:
    config = load_config(scenario, overrides={"swarm": {"n": n}, "mission": {"seed": seed}})
    engine = ReferenceEngine(config, vehicle)
    return [engine.step() for _ in range(steps)]


@pytest.mark.parametrize(("scenario", "seed", "n", "vehicle", "steps"),
                         [("forage", 1, 27, "kinematic", 30), ("evade", 7, 27, "dynamic", 10),
                          ("chase", 3, 27, "kinematic", 30), ("evade", 2, 200, "kinematic", 6)])
def test_engine_fast_equals_oracle_path(monkeypatch: pytest.MonkeyPatch, scenario: str, seed: int, n: int,
                                        vehicle: str, steps: int) -> None:
    fast = run(scenario, seed, n, vehicle, steps)
    for owner, name, oracle in ORACLES:
        monkeypatch.setattr(owner, name, oracle)
    monkeypatch.setattr(world, "draw_fleet_noise", lambda generators, ids, with_attacker: np.stack(
        [np.stack([rng.draw_bearing_noise(generators[int(k)]) for _ in range(2 if with_attacker else 1)])
         for k in ids]) if len(ids) else np.zeros((0, 2 if with_attacker else 1, rng.BEARING_SIZE)))
    exact = run(scenario, seed, n, vehicle, steps)
    for a, b in zip(fast, exact, strict=True):
        for field in ("ids", "positions", "velocities", "commands", "zone", "w_food", "w_attacker", "adjacency"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (a.step, field)
        for key in ("min_separation", "median_neighbor_distance", "mean_speed"):
            assert np.array_equal(a.metrics[key], b.metrics[key], equal_nan=True), (a.step, key)
