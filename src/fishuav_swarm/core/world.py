"""The simulated environment of SPEC §3.5/§4.7, shared by the reference engine and the ROS world node.

Ground truth in, per-agent views out: the radio graph N_k, degrees, who senses whom within R_s, each
agent's sensor noise, the end test and the fleet metrics. Agents are always ordered by ascending id, so
results do not depend on message arrival order.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fishuav_swarm.core import graph, metrics, rng
from fishuav_swarm.core import obstacles as obstacle_rules
from fishuav_swarm.core.obstacles import Obstacles
from fishuav_swarm.core.params import SwarmParams
from fishuav_swarm.core.target import tracking_lag as target_tracking_lag

ALL_WITHIN_FACTOR = 1.5  # forage end: every UAV within 1.5 r_p = 15 m of the target (SPEC §5)


@dataclasses.dataclass(frozen=True)
class WorldView:
    """What the radio and the proximity sensors give the B alive agents at one step (rows = agents)."""

    ids: np.ndarray  # (B,) agent ids, ascending
    adjacency: np.ndarray  # (B, B) bool, the diffusion graph (SPEC §3.5)
    degrees: np.ndarray  # (B,) |N_k| counting k
    neighbor_rows: np.ndarray  # (B, K) rows of graph neighbours, ascending id
    neighbor_mask: np.ndarray  # (B, K) bool
    sensed_rows: np.ndarray  # (B, M) rows of UAVs within R_s, ascending id
    sensed_mask: np.ndarray  # (B, M) bool
    pairs: FleetPairs | None = None  # what the metrics reuse (perceive(..., close_radius=...))


@dataclasses.dataclass(frozen=True)
class FleetPairs:
    """What one pass over the fleet's pairs gave :func:`perceive` that :func:`step_metrics` needs again."""

    links: tuple[np.ndarray, np.ndarray]  # the graph's links (i, j), i < j, row-major = graph.upper_links(adjacency)
    min_separation: float  # = metrics.min_pairwise_separation(positions)
    close_radius: float  # 2 r_cap
    close_pairs: int  # pairs with ‖x_i − x_j‖² < close_radius², the count behind metrics.safety


def perceive(ids: np.ndarray, positions: np.ndarray, params: SwarmParams,
             occluders: Obstacles | None = None, close_radius: float | None = None,
             buffers: graph.PairBuffers | None = None) -> WorldView:
    """Radio graph and sensing sets of the alive agents from their true positions (SPEC §3.5).

    ``occluders`` (``world.occlusion`` on, SPEC §8.2): a radio link or a proximity reading whose segment crosses
    an obstacle is lost; a blocked pair is no candidate link, so the next nearest neighbour may be taken.
    ``close_radius`` (2 r_cap): also keep what :func:`step_metrics` would compute from the same pairs again
    (``WorldView.pairs``: the graph's row-major links, the minimum separation, the pairs closer than 2 r_cap).
    One compiled pass over the pairs (:func:`fishuav_swarm.core.graph.fleet_pairs`) gives the candidates within
    R and the sensed rows within R_s; :func:`perceive_oracle` is the same view from the separate searches.
    ``buffers``: the caller's reused memory for the sensed rows and the adjacency
    (:class:`fishuav_swarm.core.graph.PairBuffers`).
    """
    n = len(positions)
    blocked = _blocker(positions, occluders)
    first, second, distance, sensed_rows, sensed_mask, separation, close = graph.fleet_pairs(
        positions, params.comm_range, params.sensing_range, -1.0 if close_radius is None else close_radius, buffers)
    first, second = graph.links_from_pairs(n, first, second, distance, params.max_neighbors,
                                           None if blocked is None else (lambda a, b: ~blocked(a, b)))
    pairs = None
    if close_radius is not None:
        pairs = FleetPairs(links=graph.row_major_links(n, first, second), min_separation=separation,
                           close_radius=float(close_radius), close_pairs=close)
    return _view(ids, n, first, second, sensed_rows, sensed_mask, blocked, pairs,
                 None if buffers is None else buffers.adjacency(n))


def perceive_oracle(ids: np.ndarray, positions: np.ndarray, params: SwarmParams,
                    occluders: Obstacles | None = None) -> WorldView:
    """:func:`perceive` from :func:`fishuav_swarm.core.graph.diffusion_links` and ``range_rows`` (the oracle)."""
    n = len(positions)
    blocked = _blocker(positions, occluders)
    if blocked is None:
        first, second = graph.diffusion_links(positions, params.comm_range, params.max_neighbors)
    else:
        first, second = graph.diffusion_links(positions, params.comm_range, params.max_neighbors,
                                              lambda a, b: ~blocked(a, b))
    sensed_rows, sensed_mask = graph.range_rows(positions, params.sensing_range)  # = padded_rows(within_range)
    return _view(ids, n, first, second, sensed_rows, sensed_mask, blocked, None)


def _blocker(positions: np.ndarray, occluders: Obstacles | None):
    """``blocked(first, second) -> (P,) bool`` of the pairs whose segment crosses an occluder; None without."""
    if occluders is None or not len(occluders):
        return None

    def blocked_pairs(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return obstacle_rules.segment_blocked(positions[first], positions[second], occluders)
    return blocked_pairs


def _view(ids: np.ndarray, n: int, first: np.ndarray, second: np.ndarray, sensed_rows: np.ndarray,
          sensed_mask: np.ndarray, blocked, pairs: FleetPairs | None, adjacency: np.ndarray | None = None
          ) -> WorldView:
    """The :class:`WorldView` of the links (first, second) and the sensed rows (SPEC §3.5); ``adjacency``: an
    all-False (n, n) matrix to set the links in."""
    adjacency = graph.symmetric_adjacency(n, first, second, adjacency)  # = graph.diffusion_graph
    neighbor_rows, neighbor_mask = graph.link_rows(n, first, second)  # = padded_rows(adjacency)
    if blocked is not None and sensed_mask.any():
        sensed_rows, sensed_mask = _visible_rows(sensed_rows, sensed_mask, blocked)
    degrees = 1 + neighbor_mask.sum(axis=1)  # = node_degrees(adjacency)
    return WorldView(ids=np.asarray(ids), adjacency=adjacency, degrees=degrees,
                     neighbor_rows=neighbor_rows, neighbor_mask=neighbor_mask, sensed_rows=sensed_rows,
                     sensed_mask=sensed_mask, pairs=pairs)


def _visible_rows(rows: np.ndarray, mask: np.ndarray, blocked) -> tuple[np.ndarray, np.ndarray]:
    """The sensed slots without those behind an obstacle, compacted to the front (ascending order kept)."""
    agent, slot = np.nonzero(mask)
    keep = ~blocked(agent, rows[agent, slot])
    out_rows, out_mask = np.zeros_like(rows), np.zeros_like(mask)
    for k in range(rows.shape[0]):
        kept = rows[k][mask[k]][keep[agent == k]]
        out_rows[k, :kept.size], out_mask[k, :kept.size] = kept, True
    return out_rows, out_mask


def line_of_sight(observers: np.ndarray, source: np.ndarray | None, occluders: Obstacles | None) -> np.ndarray | None:
    """(B,) bool: whether each observer sees ``source`` (SPEC §8.2 occlusion); None without occlusion."""
    if occluders is None or not len(occluders) or source is None:
        return None
    observers = np.asarray(observers, dtype=float).reshape(-1, 3)
    return ~obstacle_rules.segment_blocked(observers, np.broadcast_to(np.asarray(source, dtype=float),
                                                                     observers.shape), occluders)


def lines_of_sight(observers: np.ndarray, sources: np.ndarray | None, occluders: Obstacles | None) -> np.ndarray | None:
    """(B, K) bool: whether each observer sees each of the K ``sources`` (K, 3) (SPEC §8.2, §8.3); None without
    occlusion or sources."""
    if occluders is None or not len(occluders) or sources is None:
        return None
    sources = np.asarray(sources, dtype=float).reshape(-1, 3)
    return np.stack([line_of_sight(observers, source, occluders) for source in sources], axis=1)


def radio_generators(seed: int, n: int) -> list[np.random.Generator]:
    """Each receiver's message-loss generator (stream RADIO), index = agent id."""
    return [rng.agent_generator(seed, k, rng.RADIO) for k in range(n)]


def drop_exchanges(view: WorldView, generators: list[np.random.Generator], drop_rate: float) -> WorldView:
    """Radio message loss: each graph neighbour's exchange reaches agent k with probability 1 − p.

    Draw order in ``fishuav_swarm.core.rng`` (stream RADIO). The graph, and so every degree, is unchanged:
    a lost message is missing from k's combine (its weights renormalise, SPEC §3.4) and from its δ.
    """
    if drop_rate <= 0.0:
        return view
    mask = view.neighbor_mask.copy()
    for row, k in enumerate(view.ids):
        slots = np.flatnonzero(mask[row])
        lost = generators[int(k)].random(slots.size) < drop_rate
        mask[row, slots[lost]] = False
    return dataclasses.replace(view, neighbor_mask=mask)


def sensor_generators(seed: int, n: int) -> list[np.random.Generator]:
    """Each UAV's own sensor-noise generator (stream SENSOR), index = agent id."""
    return [rng.agent_generator(seed, k, rng.SENSOR) for k in range(n)]


def draw_fleet_noise(generators: list[np.random.Generator], ids: np.ndarray, with_attacker: bool | int) -> np.ndarray:
    """One step of sensor noise for the alive agents, in id order: (B, 1 + K, 4); ``with_attacker`` is the
    number of attackers K (a bool: 0 or 1)."""
    rows = 1 + int(with_attacker)
    if len(ids) == 0:
        return np.zeros((0, rows, rng.BEARING_SIZE))
    noise = np.empty((len(ids), rows * rng.BEARING_SIZE))
    for generator, out in zip([generators[k] for k in np.asarray(ids).tolist()], noise, strict=True):
        generator.standard_normal(out=out)  # = rng.draw_sensor_noise_into(generator, out) (one call of S x 4)
    return noise.reshape(len(ids), rows, rng.BEARING_SIZE)


def draw_fleet_noise_oracle(generators: list[np.random.Generator], ids: np.ndarray,
                            with_attacker: bool | int) -> np.ndarray:
    """:func:`draw_fleet_noise` agent by agent through :func:`fishuav_swarm.core.rng.draw_sensor_noise_into`
    (the oracle; SPEC §3.1 draw order)."""
    rows = 1 + int(with_attacker)
    if len(ids) == 0:
        return np.zeros((0, rows, rng.BEARING_SIZE))
    noise = np.empty((len(ids), rows, rng.BEARING_SIZE))
    for row, k in enumerate(np.asarray(ids).tolist()):
        rng.draw_sensor_noise_into(generators[k], noise[row])
    return noise


def commands_by_id(ids: np.ndarray, previous_ids: np.ndarray, previous_commands: np.ndarray) -> np.ndarray:
    """(B, 3) the previous step's command of each of ``ids`` (NaN where an agent had none)."""
    out = np.full((len(ids), 3), np.nan)
    where = {int(k): row for row, k in enumerate(np.asarray(previous_ids).tolist())}
    for row, k in enumerate(np.asarray(ids).tolist()):
        if k in where:
            out[row] = previous_commands[where[k]]
    return out


def colliding_ids(ids: np.ndarray, positions: np.ndarray, obstacles: Obstacles | None, body_radius: float) -> list[int]:
    """The UAVs inside some obstacle's r_b, φ_o(x_k) < r_b (SPEC §8.2 collisions), ascending ids."""
    if obstacles is None or not len(obstacles) or len(ids) == 0:
        return []
    hit = obstacle_rules.collisions(positions, obstacles, body_radius)
    return [int(k) for k in np.asarray(ids)[hit]]


def collision_summary(events: list[dict[str, float]], obstacles: Obstacles | None) -> dict | None:
    """summary.json ``obstacle_collisions``: UAV-steps inside an obstacle, which agents, the first time."""
    if obstacles is None or not len(obstacles):
        return None
    return {"count": len(events), "agents": sorted({int(e["agent"]) for e in events}),
            "first_time_s": min((e["t"] for e in events), default=None)}


def centroid(positions: np.ndarray) -> np.ndarray:
    return np.mean(np.asarray(positions, dtype=float), axis=0)


def mission_reached(end_test: str, positions: np.ndarray, target: np.ndarray, arrival_radius: float,
                    attacker_radius: float) -> bool:
    """End test of SPEC §5 on the survivors' true positions.

    forage: centroid within r_arr (5 m) of the target and every UAV within 1.5 r_p (15 m);
    evade / chase: centroid within 1.5 r_p (15 m).
    """
    if len(positions) == 0:
        return False
    target = np.asarray(target, dtype=float)
    to_centroid = float(np.linalg.norm(centroid(positions) - target))
    if end_test == "forage":
        farthest = float(np.max(np.linalg.norm(positions - target, axis=1)))
        return to_centroid <= arrival_radius and farthest <= ALL_WITHIN_FACTOR * attacker_radius
    return to_centroid <= ALL_WITHIN_FACTOR * attacker_radius


def step_metrics(positions: np.ndarray, velocities: np.ndarray, adjacency: np.ndarray, zone: np.ndarray,
                 w_food: np.ndarray, w_food_noncoop: np.ndarray, w_attacker: np.ndarray | None,
                 w_attacker_noncoop: np.ndarray | None, target: np.ndarray,
                 attacker_position: np.ndarray | None, commands_flown: np.ndarray | None = None,
                 wind: np.ndarray | None = None, target_velocity: np.ndarray | None = None,
                 obstacles: Obstacles | None = None, body_radius: float = 0.3,
                 capture_radius: float = 1.0, pairs: FleetPairs | None = None) -> dict[str, float]:
    """The per-step metrics row (SPEC §6 quantities) of the alive fleet.

    ``commands_flown`` (B, 3): each agent's command over the Δt that ended at this step (NaN rows: none yet),
    for the velocity tracking error; ``wind`` (3,): the fleet's mean wind over the coming Δt (SPEC §8.4);
    ``target_velocity`` (3,): the true u⁰ of a moving target (SPEC §8.1; ``target`` is then its position now),
    for the target columns and the tracking lag; ``obstacles``: the minimum clearance φ_o − r_b over the fleet
    and the number of UAVs inside an obstacle's r_b (SPEC §8.2); ``capture_radius`` r_cap: the swarm shape's safety
    counts the UAV pairs closer than 2 r_cap (:func:`fishuav_swarm.core.metrics.swarm_shape`). ``pairs``: what
    :func:`perceive` found on these same ``positions`` and this ``adjacency`` (``WorldView.pairs``): the links,
    separation and close-pair count are then taken from it instead of searched again (the same values).
    """
    if pairs is not None and pairs.close_radius != 2.0 * float(capture_radius):
        pairs = None
    counts = metrics.zone_counts(zone)
    if pairs is None:
        separation = metrics.min_pairwise_separation(positions)
        spacing = metrics.median_neighbor_distance(positions, adjacency)
        connectivity = graph.algebraic_connectivity(adjacency)
        shape = metrics.swarm_shape(positions, velocities, adjacency, capture_radius)
    else:
        separation = pairs.min_separation
        spacing = metrics.median_link_distance(positions, *pairs.links)
        connectivity = graph.algebraic_connectivity(adjacency, pairs.links)
        shape = metrics.swarm_shape(positions, velocities, adjacency, capture_radius, links=pairs.links,
                                    close_pairs=pairs.close_pairs)
    row = {
        "alive": float(len(positions)),
        "min_separation": separation,
        "median_neighbor_distance": spacing,
        "zone_1": counts[1], "zone_2": counts[2], "zone_3": counts[3], "zone_4": counts[4],
        "msd_target_diffusion": metrics.mean_square_deviation(w_food, target),
        "msd_target_noncooperative": metrics.mean_square_deviation(w_food_noncoop, target),
        "algebraic_connectivity": connectivity,
        "mean_speed": metrics.mean_speed(velocities),
        "centroid_to_target": float(np.linalg.norm(centroid(positions) - np.asarray(target, dtype=float))),
        **shape,
    }
    if obstacles is not None and len(obstacles):
        clear = obstacle_rules.clearance(positions, obstacles, body_radius)
        row["min_clearance"] = float(clear.min()) if clear.size else float("nan")
        row["obstacle_collisions"] = float(np.count_nonzero(clear < 0.0))
    if target_velocity is not None:
        row["target_x"], row["target_y"], row["target_z"] = (float(v) for v in np.asarray(target, dtype=float))
        row["tracking_lag"] = target_tracking_lag(w_food, target, target_velocity) if len(w_food) else float("nan")
    if commands_flown is not None:
        row["velocity_tracking_rms"] = metrics.velocity_tracking_rms(velocities, commands_flown)
    if wind is not None:
        row["wind_x"], row["wind_y"], row["wind_z"] = (float(v) for v in wind)
    if attacker_position is not None and w_attacker is not None:
        row.update(attacker_msd(w_attacker, w_attacker_noncoop, attacker_position))
    return row


def attacker_msd(w_attacker: np.ndarray, w_attacker_noncoop: np.ndarray, attacker_positions: np.ndarray
                 ) -> dict[str, float]:
    """Attacker-estimate MSD columns: ``msd_attacker_diffusion`` / ``_noncooperative`` (K = 1: the attacker's;
    K > 1: the mean over attackers, with ``msd_attacker_<j>_diffusion`` / ``_noncooperative`` per attacker j,
    SPEC §8.3). ``w_*`` (B, K, 3) (or (B, 3) for one), ``attacker_positions`` (K, 3) (or (3,))."""
    truth = np.asarray(attacker_positions, dtype=float).reshape(-1, 3)
    k = truth.shape[0]
    w = np.asarray(w_attacker, dtype=float).reshape(-1, k, 3)
    w_nc = np.asarray(w_attacker_noncoop, dtype=float).reshape(-1, k, 3)
    if k == 1:
        return {"msd_attacker_diffusion": metrics.mean_square_deviation(w[:, 0], truth[0]),
                "msd_attacker_noncooperative": metrics.mean_square_deviation(w_nc[:, 0], truth[0])}
    out: dict[str, float] = {}
    for kind, estimate in (("diffusion", w), ("noncooperative", w_nc)):
        error = estimate - truth[None]
        # one contiguous row per attacker, reduced along it: the sums of mean_square_deviation(w[:, j], truth[j])
        per_attacker = np.mean(np.ascontiguousarray(np.sum(error * error, axis=-1).T), axis=1)
        for j, value in enumerate(per_attacker.tolist()):
            out[f"msd_attacker_{j}_{kind}"] = value
    for kind in ("diffusion", "noncooperative"):
        out[f"msd_attacker_{kind}"] = float(np.mean([out[f"msd_attacker_{j}_{kind}"] for j in range(k)]))
    return out
