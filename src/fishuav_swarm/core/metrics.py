"""Fleet metrics of SPEC §6: separation, spacing, estimation error, zones and speed (whole-fleet inputs)."""

from __future__ import annotations

import numpy as np

from fishuav_swarm.core import zones
from fishuav_swarm.core.graph import min_distance, pair_distances, pairwise_distances, upper_links


def min_pairwise_separation(positions: np.ndarray) -> float:
    """Smallest distance between two UAVs, m (inf with fewer than two)."""
    return min_distance(positions)


def min_pairwise_separation_dense(positions: np.ndarray) -> float:
    """:func:`min_pairwise_separation` from the full distance matrix (the exact oracle)."""
    distances = pairwise_distances(positions)
    if distances.shape[0] < 2:
        return float("inf")
    return float(distances[np.triu_indices(distances.shape[0], k=1)].min())


def median_neighbor_distance(positions: np.ndarray, adjacency: np.ndarray) -> float:
    """Median length of the graph's edges, m (nan without edges)."""
    first, second = upper_links(adjacency)  # = np.nonzero(adjacency) with first < second, in that order
    if first.size == 0:
        return float("nan")
    return float(np.median(pair_distances(positions, first, second)))


def median_neighbor_distance_dense(positions: np.ndarray, adjacency: np.ndarray) -> float:
    """:func:`median_neighbor_distance` from the full distance matrix (the exact oracle)."""
    distances = pairwise_distances(positions)
    upper = np.triu(np.asarray(adjacency, dtype=bool), k=1)
    if not upper.any():
        return float("nan")
    return float(np.median(distances[upper]))


def mean_square_deviation(estimates: np.ndarray, truth: np.ndarray) -> float:
    """MSD = mean_k ‖w_k − w⁰‖², m² (estimates (B, 3), truth (3,) or (B, 3))."""
    error = np.asarray(estimates, dtype=float) - np.asarray(truth, dtype=float)
    return float(np.mean(np.sum(error * error, axis=-1)))


def zone_counts(zone: np.ndarray) -> dict[int, int]:
    """Number of agents in each zone {ZONE_I: …, ZONE_II: …, ZONE_III: …, ZONE_IV: …}."""
    zone = np.asarray(zone)
    return {code: int(np.sum(zone == code)) for code in (zones.ZONE_I, zones.ZONE_II, zones.ZONE_III,
                                                         zones.ZONE_IV)}


def mean_speed(velocities: np.ndarray) -> float:
    """Mean of ‖v_k‖ over the agents, m/s (nan for none)."""
    velocities = np.asarray(velocities, dtype=float)
    if velocities.shape[0] == 0:
        return float("nan")
    return float(np.mean(np.linalg.norm(velocities, axis=-1)))


def velocity_tracking_rms(velocities: np.ndarray, commands_flown: np.ndarray) -> float:
    """RMS over the agents of ‖v_k(t_i) − u_k,i−1‖, the command each flew over the last Δt, m/s (SPEC §8.4).

    Rows of ``commands_flown`` that are NaN (an agent with no command yet) are left out; nan for none.
    """
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    commands = np.asarray(commands_flown, dtype=float).reshape(-1, 3)
    known = np.all(np.isfinite(commands), axis=1)
    if not known.any():
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((velocities[known] - commands[known]) ** 2, axis=1))))
