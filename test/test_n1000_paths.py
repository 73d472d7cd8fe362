"""The N = 1000 step's fast paths (issue 16, round 3) equal their oracles bit for bit: the one-pass pair search of
``world.perceive`` (``graph.fleet_pairs``), the metrics that reuse its pairs (``world.FleetPairs``), the Laplacian
from the link list and the batched sensor noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import sparse

from fishuav_swarm.config import load_config
from fishuav_swarm.core import graph, lattice, metrics, obstacles, world
from fishuav_swarm.engine.reference import ReferenceEngine

SIZES = (0, 1, 2, 3, 5, 27, 150, 151, 400)


def fleets(n: int, seed: int) -> list[np.ndarray]:
    """Random, exact lattice (distances exactly 6, 8.48…, 12 …), jittered lattice, coarse grid (duplicates, ties),
    a collinear line with spacing 3 (distances exactly 3, 6, 9, 30), and a fleet with NaN and far rows."""
    generator = np.random.default_rng(seed)
    if n == 0:
        return [np.zeros((0, 3))]
    line = np.zeros((n, 3))
    line[:, 0] = 3.0 * np.arange(n)
    odd = lattice.initial_positions(n, 6.0, 0.3, seed)
    odd[::7] = np.nan
    odd[3::11] = 1e6
    return [generator.uniform(0.0, 6.0 * n ** (1 / 3), (n, 3)), lattice.initial_positions(n, 6.0, 0.0, seed),
            lattice.initial_positions(n, 6.0, 0.3, seed), generator.integers(0, 4, (n, 3)).astype(float) * 3.0,
            line, odd]


def equal(a: object, b: object) -> bool:
    """Bit for bit: same dtype, shape, values, NaN positions and signs of zero."""
    a, b = np.asarray(a), np.asarray(b)
    return (a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
            and (a.dtype.kind != "f" or np.array_equal(np.signbit(a), np.signbit(b))))


def close_pair_count(positions: np.ndarray, radius: float) -> int:
    """The pairs metrics.safety counts (its compiled kernel, the oracle of fleet_pairs' count)."""
    xs, ys, zs = (np.ascontiguousarray(positions[:, axis]) for axis in range(3))
    return int(metrics._pairs_closer_than(xs, ys, zs, radius))


@pytest.mark.parametrize("n", SIZES)
def test_fleet_pairs_equal_the_separate_searches(n: int) -> None:
    for positions in fleets(n, n + 3):
        for comm_range, sensing_range in ((9.0, 30.0), (30.0, 9.0), (3.0, 6.0), (6.0, 6.0), (0.0, 12.0)):
            for close_radius in (2.0, 6.0, -1.0):
                first, second, distance, rows, mask, separation, close = graph.fleet_pairs(
                    positions, comm_range, sensing_range, close_radius)
                oracle = graph.range_pairs(positions, comm_range)
                assert all(equal(a, b) for a, b in zip((first, second, distance), oracle, strict=True))
                oracle_rows = graph.range_rows(positions, sensing_range)
                assert equal(rows, oracle_rows[0]) and equal(mask, oracle_rows[1])
                assert all(equal(a, b) for a, b in zip(
                    (rows, mask), graph.padded_rows_loop(graph.within_range_dense(positions, sensing_range)),
                    strict=True))
                assert equal(separation, graph.min_distance(positions))
                assert close == (close_pair_count(positions, close_radius) if close_radius >= 0 else 0)


def test_sqrt_limit_is_the_exact_squared_range_test() -> None:
    generator = np.random.default_rng(0)
    radii = [0.0, 5e-324, 1e-300, 1e-10, 0.3, 1.0, 2.0, 3.0, 6.0, 9.0, 12.0, 30.0, 1e10, 1e154, 1.7e308,
             *generator.uniform(0.0, 100.0, 200)]
    for radius in radii:
        limit = graph.sqrt_limit(radius)
        squares = [radius * radius, limit, 0.0, math.inf, math.nan]
        for base in (radius * radius, limit):
            value = base
            for _ in range(4):
                value = math.nextafter(value, -math.inf)
                squares.append(value)
            value = base
            for _ in range(4):
                value = math.nextafter(value, math.inf)
                squares.append(value)
        for square in squares:
            if square >= 0.0 or math.isnan(square):
                assert (square <= limit) == (np.sqrt(square) <= radius), (radius, square)
    assert graph.sqrt_limit(-1.0) == -math.inf and graph.sqrt_limit(math.nan) == -math.inf
    assert graph.sqrt_limit(math.inf) == math.inf
    assert graph.sqrt_limit(9.0) == 81.00000000000001  # √81.00000000000001 rounds to 9


def occluders() -> obstacles.Obstacles:
    return obstacles.combine(obstacles.sphere("a", (9.0, 9.0, 6.0), 2.0), obstacles.box("b", (20, 0, 0), (22, 30, 12)))


@pytest.mark.parametrize("n", SIZES)
def test_perceive_equals_the_oracle_view(n: int) -> None:
    params = load_config("evade").swarm
    ids = np.arange(n) * 2 + 1
    for positions in fleets(n, n + 5):
        for occluder in (None, occluders()):
            fast = world.perceive(ids, positions, params, occluder, close_radius=2.0)
            oracle = world.perceive_oracle(ids, positions, params, occluder)
            assert equal(world.perceive(ids, positions, params, occluder).adjacency, oracle.adjacency)
            for field in ("ids", "adjacency", "degrees", "neighbor_rows", "neighbor_mask", "sensed_rows",
                          "sensed_mask"):
                assert equal(getattr(fast, field), getattr(oracle, field)), field
            pairs = fast.pairs
            assert all(equal(a, b) for a, b in zip(pairs.links, graph.upper_links(oracle.adjacency), strict=True))
            assert equal(pairs.min_separation, metrics.min_pairwise_separation(positions))
            assert pairs.close_pairs == close_pair_count(positions, 2.0) and pairs.close_radius == 2.0


@pytest.mark.parametrize("n", [1, 2, 3, 27, 150, 151, 220, 400])
def test_laplacian_and_connectivity_from_links_equal_the_matrix_path(n: int) -> None:
    generator = np.random.default_rng(n)
    graphs = [graph.diffusion_graph(lattice.initial_positions(n, 6.0, jitter, n), 9.0, links)
              for jitter, links in ((0.3, 3), (0.0, 3), (0.3, 6), (3.0, 3))]
    path = np.zeros((n, n), dtype=bool)
    path[np.arange(n - 1), np.arange(1, n)] = True
    random_graph = np.triu(generator.random((n, n)) < 4.0 / n, k=1)
    graphs += [path | path.T, random_graph | random_graph.T, np.zeros((n, n), bool)]
    for adjacency in graphs:
        links = graph.upper_links(adjacency)
        fast, oracle = graph.laplacian_csc_links(n, *links), graph.laplacian_csc(adjacency)
        for attribute in ("indptr", "indices", "data"):
            assert equal(getattr(fast, attribute), getattr(oracle, attribute)), attribute
        assert fast.shape == oracle.shape
        assert equal(graph.algebraic_connectivity(adjacency, links), graph.algebraic_connectivity(adjacency))
        if n > 2:
            scipy_shifted = (oracle - graph.EIGEN_SHIFT * sparse.identity(n, format="csc")).tocsc()
            shifted = graph.shifted_laplacian(oracle)
            for attribute in ("indptr", "indices", "data"):
                assert equal(getattr(shifted, attribute), getattr(scipy_shifted, attribute)), attribute
            if graph.component_count(oracle.indptr, oracle.indices) == 1:
                assert equal(graph.algebraic_connectivity_deflated_fast(oracle),
                             graph.algebraic_connectivity_deflated(oracle))
        assert equal(metrics.union_links(n, *links), metrics.union(adjacency))
        positions = lattice.initial_positions(n, 6.0, 0.3, n)
        assert equal(metrics.median_link_distance(positions, *links),
                     metrics.median_neighbor_distance(positions, adjacency))
        shuffled = generator.permutation(links[0].size)
        assert all(equal(a, b) for a, b in zip(graph.row_major_links(n, links[0][shuffled], links[1][shuffled]),
                                               links, strict=True))
    assert equal(metrics.safety_from_count(0, 1), metrics.safety(np.zeros((1, 3)), 1.0))


@pytest.mark.parametrize(("scenario", "n", "steps", "vehicle"), [
    ("evade", 160, 6, "kinematic"), ("forage", 200, 4, "kinematic"), ("pack", 27, 6, "dynamic"),
    ("forest", 27, 4, "dynamic"), ("chase", 2, 4, "kinematic"), ("evade", 1, 3, "kinematic")])
def test_step_metrics_from_the_view_equal_the_searches(scenario: str, n: int, steps: int, vehicle: str) -> None:
    """Engine states: step_metrics with ``pairs`` from perceive equals it without, every column bit for bit."""
    config = load_config(scenario, overrides={"swarm": {"n": n}, "mission": {"seed": 3}})
    engine = ReferenceEngine(config, vehicle)
    captured: list[tuple[tuple, dict]] = []
    original = world.step_metrics

    def spy(*args: object, **kwargs: object) -> dict[str, float]:
        captured.append((args, kwargs))
        return original(*args, **kwargs)

    world.step_metrics = spy
    try:
        for _ in range(steps):
            engine.step()
    finally:
        world.step_metrics = original
    for args, kwargs in captured:
        assert kwargs["pairs"] is not None
        fast = original(*args, **kwargs)
        slow = original(*args, **{**kwargs, "pairs": None})
        assert list(fast) == list(slow)
        assert all(equal(fast[key], slow[key]) for key in slow), [k for k in slow if not equal(fast[k], slow[k])]
        mismatched = original(*args, **{**kwargs, "capture_radius": 2.5 * kwargs["capture_radius"]})
        assert equal(mismatched["safety"], original(*args, **{**kwargs, "pairs": None,
                                                               "capture_radius": 2.5 * kwargs["capture_radius"]})[
            "safety"])


@pytest.mark.parametrize("attackers", [0, 1, 3, True, False])
def test_fleet_noise_equals_the_per_agent_oracle(attackers: int | bool) -> None:
    n = 30
    fast_generators, oracle_generators = world.sensor_generators(4, n), world.sensor_generators(4, n)
    generator = np.random.default_rng(1)
    for step in range(12):
        ids = np.sort(generator.choice(n, size=int(generator.integers(0, n + 1)), replace=False))
        if step == 0:
            ids = np.arange(n)
        if step == 1:
            ids = np.array([7])
        fast = world.draw_fleet_noise(fast_generators, ids, attackers)
        oracle = world.draw_fleet_noise_oracle(oracle_generators, ids, attackers)
        assert equal(fast, oracle) and fast.flags.c_contiguous
    assert all(a.bit_generator.state == b.bit_generator.state for a, b in zip(fast_generators, oracle_generators,
                                                                              strict=True))


def test_fleet_pairs_buffers_reuse_only_free_memory() -> None:
    """Reused row buffers give the same rows; rows still referenced are never overwritten."""
    buffers = graph.PairBuffers()
    kept = []
    for n in (400, 27, 0, 1, 150, 400, 401, 2):
        for positions in fleets(n, n + 9):
            fresh = graph.fleet_pairs(positions, 9.0, 30.0, 2.0)
            reused = graph.fleet_pairs(positions, 9.0, 30.0, 2.0, buffers)
            assert all(equal(a, b) for a, b in zip(fresh, reused, strict=True))
            assert reused[3].flags.c_contiguous and reused[4].flags.c_contiguous
            if n in (27, 401):
                kept.append((reused[3], reused[4], fresh[3].copy(), fresh[4].copy()))
            del reused
    for indices, mask, indices_then, mask_then in kept:
        assert equal(indices, indices_then) and equal(mask, mask_then)
    scratch = buffers.scratch
    graph.fleet_pairs(fleets(5, 1)[0], 9.0, 30.0, 2.0, buffers)
    assert buffers.scratch is scratch  # big enough: kept


def test_engine_reuses_perceive_buffers() -> None:
    """An engine with its perceive buffers and one without fly the same steps bit for bit, and the adjacency a
    kept step record holds is never overwritten."""
    config = load_config("evade", overrides={"swarm": {"n": 200}, "mission": {"seed": 4}})
    engines = [ReferenceEngine(config, "kinematic"), ReferenceEngine(config, "kinematic")]
    engines[1].pair_buffers = None
    kept = []
    for step in range(5):
        records = [engine.step() for engine in engines]
        for field in ("positions", "velocities", "commands", "zone", "w_food", "w_attacker", "adjacency"):
            assert equal(getattr(records[0], field), getattr(records[1], field)), field
        assert all(equal(records[0].metrics[key], records[1].metrics[key]) for key in records[1].metrics)
        if step % 2:
            kept.append((records[0].adjacency, records[1].adjacency))
    assert all(equal(a, b) for a, b in kept)


@pytest.mark.parametrize("n", [0, 1, 2, 27, 151])
def test_perceive_with_buffers_equals_without(n: int) -> None:
    params = load_config("evade").swarm
    buffers = graph.PairBuffers()
    held = []
    for positions in fleets(n, n + 2) * 2:
        ids = np.arange(n)
        fast = world.perceive(ids, positions, params, None, 2.0, buffers)
        oracle = world.perceive_oracle(ids, positions, params)
        for field in ("adjacency", "degrees", "neighbor_rows", "neighbor_mask", "sensed_rows", "sensed_mask"):
            assert equal(getattr(fast, field), getattr(oracle, field)), field
        if len(held) < 3:
            held.append((fast, oracle))
    for fast, oracle in held:
        assert equal(fast.adjacency, oracle.adjacency) and equal(fast.sensed_rows, oracle.sensed_rows)
