"""The compiled fast paths equal their exact dense / numpy oracles bit for bit, and so does the engine."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse
from scipy.sparse import csgraph

from fishuav_swarm.config import load_config
from fishuav_swarm.core import agent, combination, edges, frame, graph, lattice, metrics, rng, world
from fishuav_swarm.core.params import SwarmParams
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


@pytest.mark.parametrize("n", SIZES)
def test_link_and_pair_helpers_equal_dense(n: int) -> None:
    for positions in fleets(n, n + 11):
        distances = graph.pairwise_distances(positions)
        upper_first, upper_second = np.triu_indices(n, k=1)
        for radius in (3.0, 9.0, 30.0):
            keep = distances[upper_first, upper_second] <= radius
            first, second, distance = graph.range_pairs(positions, radius)
            assert np.array_equal(first, upper_first[keep]) and np.array_equal(second, upper_second[keep])
            assert np.array_equal(distance, distances[upper_first, upper_second][keep])
        for max_neighbors in (1, 3, 6):
            dense = graph.diffusion_graph_dense(positions, 9.0, max_neighbors)
            first, second = graph.diffusion_links(positions, 9.0, max_neighbors)
            assert np.all(first < second) and np.array_equal(graph.symmetric_adjacency(n, first, second), dense)
            assert all(np.array_equal(a, b) for a, b in zip(graph.link_rows(n, first, second),
                                                           graph.padded_rows_loop(dense), strict=True))
            assert all(np.array_equal(a, b) for a, b in zip(graph.link_rows(n, second, first, width=7),
                                                           graph.padded_rows_loop(dense, width=7), strict=True))
            rows, columns = np.nonzero(dense)
            upper = rows < columns
            assert all(np.array_equal(a, b) for a, b in zip(graph.upper_links(dense), (rows[upper], columns[upper]),
                                                           strict=True))
    with pytest.raises(ValueError):
        graph.link_rows(3, np.array([0, 0]), np.array([1, 2]), width=1)


def test_upper_links_of_an_asymmetric_matrix_keep_numpy_order() -> None:
    matrix = np.random.default_rng(4).random((40, 40)) < 0.2
    rows, columns = np.nonzero(matrix)
    upper = rows < columns
    first, second = graph.upper_links(matrix)
    assert np.array_equal(first, rows[upper]) and np.array_equal(second, columns[upper])


def random_graphs(n: int, seed: int) -> list[np.ndarray]:
    """Diffusion graphs of lattices (connected, usually), a path (tiny λ₂), a cycle (λ₂ double), a graph with an
    isolated node, two far apart lattices, a random sparse graph and an empty one."""
    generator = np.random.default_rng(seed)
    graphs = [graph.diffusion_graph(lattice.initial_positions(n, 6.0, jitter, seed), 9.0, links)
              for jitter, links in ((0.3, 3), (0.0, 3), (0.3, 6))]
    path = np.zeros((n, n), dtype=bool)
    path[np.arange(n - 1), np.arange(1, n)] = True
    cycle = path.copy()
    cycle[0, n - 1] = True
    isolated = graphs[0].copy()
    isolated[n // 2, :] = isolated[:, n // 2] = False
    half = n // 2
    far = np.concatenate([lattice.initial_positions(half, 6.0, 0.3, seed),
                          lattice.initial_positions(n - half, 6.0, 0.3, seed + 1) + 500.0])
    sparse_random = np.triu(generator.random((n, n)) < 4.0 / n, k=1)
    graphs += [path, cycle, isolated, graph.diffusion_graph(far, 9.0, 3), sparse_random, np.zeros((n, n), bool)]
    return [g | g.T for g in graphs]


@pytest.mark.parametrize("n", [2, 3, 27, 150, 151, 220, 400])
def test_algebraic_connectivity_matches_dense_oracle(n: int) -> None:
    for adjacency in random_graphs(n, n):
        dense = graph.algebraic_connectivity_dense(adjacency)
        assert graph.algebraic_connectivity(adjacency) == pytest.approx(dense, rel=1e-9, abs=1e-9)
        laplacian = graph.laplacian_csc(adjacency)
        components = csgraph.connected_components(laplacian, directed=False)[0]
        assert graph.component_count(laplacian.indptr, laplacian.indices) == components
        assert (components > 1) == (dense < 1e-9)
        if components == 1 and n > 2:
            assert graph.algebraic_connectivity_deflated(laplacian) == pytest.approx(dense, rel=1e-9)
        if n > graph.DENSE_EIGEN_LIMIT:
            assert graph.algebraic_connectivity_shift_invert(adjacency) == pytest.approx(dense, rel=1e-9, abs=1e-9)
    assert graph.algebraic_connectivity(np.zeros((1, 1), bool)) == 0.0
    assert graph.algebraic_connectivity(np.zeros((0, 0), bool)) == 0.0


@pytest.mark.parametrize("n", [1, 5, 160])
def test_laplacian_kernel_equals_scipy_assembly(n: int) -> None:
    generator = np.random.default_rng(n)
    for adjacency in (*random_graphs(max(n, 2), n)[:5], generator.random((n, n)) < 0.1):  # last: asymmetric
        adjacency = adjacency[:n, :n].copy()
        np.fill_diagonal(adjacency, False)
        fast, oracle = graph.laplacian_csc(adjacency), graph.laplacian_csc_coo(adjacency)
        for attribute in ("indptr", "indices", "data"):
            assert np.array_equal(getattr(fast, attribute), getattr(oracle, attribute))
    loops = np.eye(n, dtype=bool)  # self-loops and weights take the scipy path
    assert np.array_equal(graph.laplacian_csc(loops).toarray(), graph.laplacian_csc_coo(loops).toarray())
    weighted = generator.random((n, n))
    assert np.array_equal(graph.laplacian_csc(weighted).toarray(), graph.laplacian_csc_coo(weighted).toarray())


def sensed_pool(seed: int, batch: int, pool_size: int, slots: int) -> tuple[np.ndarray, ...]:
    """A pool of UAVs, (batch, slots) rows into it (masked slots point anywhere) and agents inside the pool."""
    generator = np.random.default_rng(seed)
    pool_positions = generator.uniform(0.0, 40.0, (pool_size, 3))
    pool_positions[: pool_size // 4] = np.round(pool_positions[: pool_size // 4] / 3.0) * 3.0  # distance ties
    pool_velocities = generator.normal(size=(pool_size, 3))
    pool_ids = generator.permutation(10 * pool_size)[:pool_size]
    rows = generator.integers(0, pool_size, (batch, slots))
    mask = generator.random((batch, slots)) < 0.7
    if batch:
        mask[0] = False  # an agent that senses nobody
    position = np.round(generator.uniform(0.0, 40.0, (batch, 3)) / 3.0) * 3.0
    if batch > 1 and slots:
        position[1] = pool_positions[rows[1, 0]] + [9.0, 0.0, 0.0]  # exactly at R from a sensed UAV
    if batch > 2 and slots > 2 and pool_size > 2:  # agent 2 senses two UAVs 12 m away: the lower id wins
        pool_positions[0], pool_positions[1] = position[2] + [12.0, 0.0, 0.0], position[2] + [0.0, 12.0, 0.0]
        mask[2] = False
        mask[2, :2] = True
        rows[2, :2] = (1, 0) if pool_ids[1] < pool_ids[0] else (0, 1)  # lower id in the first slot ...
        rows[3, :2], mask[3] = rows[2, 1::-1], mask[2]  # ... and in the second
        position[3] = position[2]
    return pool_positions, pool_velocities, pool_ids, rows, mask, position


@pytest.mark.parametrize(("batch", "pool_size", "slots"), [(1, 1, 1), (1, 5, 0), (7, 30, 12), (60, 80, 50)])
def test_sensed_row_kernels_equal_the_padded_oracles(batch: int, pool_size: int, slots: int) -> None:
    pool_positions, pool_velocities, pool_ids, rows, mask, position = sensed_pool(batch + slots, batch, pool_size,
                                                                                  slots)
    local = frame.local_frame(np.random.default_rng(batch).normal(size=(batch, 3)))
    sensed_positions, sensed_velocities, sensed_ids = pool_positions[rows], pool_velocities[rows], pool_ids[rows]
    for comm_range, sensing_range in ((9.0, 30.0), (4.0, 12.0)):
        fast = edges.reunion_velocity_rows(position, local, pool_positions, pool_ids, rows, mask, comm_range,
                                           sensing_range)
        assert np.array_equal(fast, edges.reunion_velocity_dense(position, local, sensed_positions, sensed_ids, mask,
                                                                 comm_range, sensing_range))
        assert np.array_equal(fast, edges.reunion_velocity(position, local, sensed_positions, sensed_ids, mask,
                                                           comm_range, sensing_range))
    velocity, own = np.random.default_rng(1).normal(size=(2, batch, 3))
    for safe in (4.0, 15.0):
        fast = combination.separation_guard_rows(velocity, position, own, pool_positions, pool_velocities, rows, mask,
                                                 safe, 1.5, 1.0, 3.0)
        padded = (velocity, position, own, sensed_positions, sensed_velocities, mask, safe, 1.5, 1.0, 3.0)
        assert np.array_equal(fast, combination.separation_guard_dense(*padded))
        assert np.array_equal(fast, combination.separation_guard(*padded))


def test_sensed_forms_round_trip() -> None:
    pool_positions, pool_velocities, pool_ids, rows, mask, _ = sensed_pool(3, 6, 20, 9)
    indexed = agent.gather_sensed(pool_ids, pool_positions, pool_velocities, rows, mask)
    padded = agent.gather_sensed_padded(pool_ids, pool_positions, pool_velocities, rows, mask)
    assert np.array_equal(padded.positions, pool_positions[rows]) and np.array_equal(padded.ids, pool_ids[rows])
    some = np.array([4, 1])
    taken, taken_padded = agent.take_rows(indexed, some).padded(), agent.take_rows(padded, some)
    for field in ("ids", "positions", "velocities", "mask"):
        assert np.array_equal(getattr(taken, field), getattr(taken_padded, field))
    stacked = agent.concatenate_rows([agent.take_rows(indexed, [k]) for k in range(6)])
    assert stacked.rows is None and np.array_equal(stacked.positions, padded.positions)


@pytest.mark.parametrize(("scenario", "n", "steps"), [("evade", 60, 8), ("forage", 27, 5), ("chase", 1, 3)])
def test_decide_batch_equals_ros_style_single_agents(scenario: str, n: int, steps: int) -> None:
    """The reference engine's batch (indexed sensed rows) equals one decide per agent with the padded sensed
    UAVs a UAV node builds (only its sensed UAVs, mask all True), bit for bit."""
    config = load_config(scenario, overrides={"swarm": {"n": n}, "mission": {"seed": 5}})
    engine = ReferenceEngine(config, "kinematic")
    params: SwarmParams = config.swarm
    for _ in range(steps):
        ids = engine.alive_ids
        positions, velocities = engine.positions[ids], engine.velocities[ids]
        view = world.perceive(ids, positions, params)
        noise = world.draw_fleet_noise(world.sensor_generators(9, n), ids, engine.k)
        attacker = engine.attacker_positions
        observation = agent.make_observation(positions, velocities, view.degrees, engine.target, attacker, noise,
                                             params)
        payloads = agent.adapt_phase(engine.memory, observation, params)
        neighbors = agent.gather_payloads(payloads, view.neighbor_rows)
        sensed = agent.gather_sensed(ids, positions, velocities, view.sensed_rows, view.sensed_mask)
        memory, commands = agent.decide_phase(engine.memory, observation, payloads, neighbors, view.neighbor_mask,
                                              sensed, params)
        for row in range(len(ids)):
            mine = view.sensed_rows[row][view.sensed_mask[row]]
            single = agent.SensedUAVs(ids=ids[mine][None, :], positions=positions[mine][None],
                                      velocities=velocities[mine][None], mask=np.ones((1, mine.size), bool))
            r = [row]
            memory_1, command_1 = agent.decide_phase(
                agent.take_rows(engine.memory, r), agent.take_rows(observation, r), agent.take_rows(payloads, r),
                agent.take_rows(neighbors, r), view.neighbor_mask[r], single, params)
            assert np.array_equal(command_1, commands[r])
            for field in ("w_food", "w_attacker", "v_global", "v_attacker", "zone"):
                assert np.array_equal(getattr(memory_1, field), getattr(memory, field)[r]), field
        engine.step()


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
           (combination, "separation_guard", combination.separation_guard_dense),
           (graph, "diffusion_links", lambda p, r, k: tuple(
               np.nonzero(np.triu(graph.diffusion_graph_dense(p, r, k), k=1)))),
           (graph, "link_rows", lambda n, first, second: graph.padded_rows_loop(
               graph.symmetric_adjacency(n, first, second))),
           (graph, "algebraic_connectivity",
            lambda adjacency, links=None: graph.algebraic_connectivity_dense(adjacency)),
           (world, "perceive", lambda ids, positions, params, occluders=None, close_radius=None, buffers=None:
               world.perceive_oracle(ids, positions, params, occluders)),  # no pairs: the metrics search again
           (agent, "gather_sensed", agent.gather_sensed_padded),
           (edges, "reunion_velocity_rows", lambda position, local, pool_positions, pool_ids, rows, mask, r, r_s:
               edges.reunion_velocity_dense(position, local, pool_positions[rows], pool_ids[rows], mask, r, r_s)),
           (combination, "separation_guard_rows", lambda v, x, own, pool_x, pool_v, rows, mask, *gains:
               combination.separation_guard_dense(v, x, own, pool_x[rows], pool_v[rows], mask, *gains))]


def run(scenario: str, seed: int, n: int, vehicle: str, steps: int, fast_attacker: bool = False) -> list:
    overrides = {"swarm": {"n": n}, "mission": {"seed": seed}}
    if fast_attacker:  # captures (dead agents leave the batch) and lost exchanges (masked neighbour slots)
        overrides = {"swarm": {"n": n, "drop_rate": 0.2}, "mission": {"seed": seed}, "attacker": {"speed_ratio": 2.5}}
    engine = ReferenceEngine(load_config(scenario, overrides=overrides), vehicle)
    records = [engine.step() for _ in range(steps)]
    assert not fast_attacker or engine.captures
    return records


@pytest.mark.parametrize(("scenario", "seed", "n", "vehicle", "steps", "fast_attacker"),
                         [("forage", 1, 27, "kinematic", 30, False), ("evade", 7, 27, "dynamic", 10, False),
                          ("chase", 3, 27, "kinematic", 30, False), ("evade", 2, 200, "kinematic", 6, False),
                          ("evade", 1, 60, "kinematic", 12, True)])
def test_engine_fast_equals_oracle_path(monkeypatch: pytest.MonkeyPatch, scenario: str, seed: int, n: int,
                                        vehicle: str, steps: int, fast_attacker: bool) -> None:
    fast = run(scenario, seed, n, vehicle, steps, fast_attacker)
    for owner, name, oracle in ORACLES:
        monkeypatch.setattr(owner, name, oracle)
    monkeypatch.setattr(world, "draw_fleet_noise", lambda generators, ids, with_attacker: np.stack(
        [np.stack([rng.draw_bearing_noise(generators[int(k)]) for _ in range(2 if with_attacker else 1)])
         for k in ids]) if len(ids) else np.zeros((0, 2 if with_attacker else 1, rng.BEARING_SIZE)))
    exact = run(scenario, seed, n, vehicle, steps, fast_attacker)
    for a, b in zip(fast, exact, strict=True):
        for field in ("ids", "positions", "velocities", "commands", "zone", "w_food", "w_attacker", "adjacency"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (a.step, field)
        for key in ("min_separation", "median_neighbor_distance", "mean_speed"):
            assert np.array_equal(a.metrics[key], b.metrics[key], equal_nan=True), (a.step, key)
        assert a.metrics["algebraic_connectivity"] == pytest.approx(b.metrics["algebraic_connectivity"], rel=1e-9,
                                                                    abs=1e-9)


@pytest.mark.parametrize("batch", [1, 5, 27])
def test_local_frame_equals_the_np_cross_oracle(batch: int) -> None:
    """frame.local_frame (cross products by frame.cross_rows) is bit for bit local_frame_numpy (np.cross), signs of
    zero included, for general, vertical (the x̂ fallback), axis-aligned and zero-component headings."""
    generator = np.random.default_rng(batch)
    special = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -2.0], [1e-5, 0.0, 1.0], [-0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                        [0.0, -1.0, 0.0], [-0.0, -0.0, -1.0], [3.0, -0.0, 0.0]])
    for trial in range(40):
        heading = generator.normal(size=(batch, 3)) * generator.choice([1e-4, 1.0, 30.0])
        if trial % 2:
            rows = generator.integers(0, batch, size=min(batch, 3))
            heading[rows] = special[generator.integers(0, len(special), size=len(rows))]
        fast, oracle = frame.local_frame(heading), frame.local_frame_numpy(heading)
        assert np.array_equal(fast, oracle) and np.array_equal(np.signbit(fast), np.signbit(oracle))
    a, b = generator.normal(size=(batch, 3)), generator.normal(size=(batch, 3))
    assert np.array_equal(frame.cross_rows(a, b), np.cross(a, b))
    assert np.array_equal(frame.cross_rows(frame.UNIT_Z_ROW, b), np.cross(frame.UNIT_Z, b))


def test_sorted_median_and_link_lengths_equal_numpy() -> None:
    """metrics.sorted_median is np.median (odd, even, ties, nan) and graph.link_lengths is graph.pair_distances."""
    generator = np.random.default_rng(5)
    for size in range(1, 90):
        values = generator.normal(size=size) * generator.choice([1e-3, 1.0, 1e3])
        if size % 7 == 0:
            values[: size // 2] = values[0]  # ties
        assert metrics.sorted_median(values) == float(np.median(values))
    assert np.isnan(metrics.sorted_median(np.array([1.0, np.nan, 2.0])))
    positions = generator.normal(scale=10.0, size=(40, 3))
    first, second = generator.integers(0, 40, size=(2, 300))
    assert np.array_equal(graph.link_lengths(positions, first, second), graph.pair_distances(positions, first, second))


@pytest.mark.parametrize("batch", [1, 27])
def test_heading_and_clip_kernels_equal_their_numpy_oracles(batch: int) -> None:
    """frame.heading_vector and combination.clip_speed (compiled rows) are bit for bit their numpy oracles, with
    vanishing, threshold-sized and non-finite candidates and speeds at, below and above v_max."""
    generator = np.random.default_rng(batch + 100)
    for _ in range(60):
        own, global_, position, food = (generator.normal(size=(batch, 3)) * generator.choice([1e-4, 1e-3, 1.0, 10.0])
                                        for _ in range(4))
        for candidate in (own, global_):
            candidate[generator.random(batch) < 0.3] = 0.0
        on_food = generator.random(batch) < 0.2
        food[on_food] = position[on_food]  # w^f − x vanishes
        if batch > 1:
            own[0] = [np.nan, 0.0, 0.0]
        fast = frame.heading_vector(own, global_, position, food)
        oracle = frame.heading_vector_numpy(own, global_, position, food)
        assert np.array_equal(fast, oracle, equal_nan=True) and np.array_equal(np.signbit(fast), np.signbit(oracle))
        velocity = generator.normal(size=(batch, 3)) * generator.choice([0.0, 1.0, 3.0, 10.0])
        velocity[0] = velocity[0] / max(np.linalg.norm(velocity[0]), 1e-300) * 3.0  # at v_max (rounded)
        fast, oracle = combination.clip_speed(velocity, 3.0), combination.clip_speed_numpy(velocity, 3.0)
        assert np.array_equal(fast, oracle) and np.array_equal(np.signbit(fast), np.signbit(oracle))
