"""Fleet metrics of SPEC §6: separation, spacing, estimation error, zones and speed, and the swarm shape (order,
polarisation, union, safety) of flocking benchmarks (whole-fleet inputs)."""

from __future__ import annotations

import numba
import numpy as np

from fishuav_swarm.core import zones
from fishuav_swarm.core.graph import link_lengths, min_distance, pairwise_distances, upper_links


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
    return median_link_distance(positions, first, second)


def median_link_distance(positions: np.ndarray, first: np.ndarray, second: np.ndarray) -> float:
    """:func:`median_neighbor_distance` (SPEC §6) of the graph whose row-major links i < j are (first, second)."""
    if first.size == 0:
        return float("nan")
    return sorted_median(link_lengths(positions, first, second))


def sorted_median(values: np.ndarray) -> float:
    """np.median of a non-empty 1-D array by one sort: the middle value, or the middle two's mean formed as np.mean
    forms it, (a + b) / 2 (nan if any value is nan)."""
    ordered = np.sort(np.asarray(values, dtype=float))
    if np.isnan(ordered[-1]):
        return float("nan")
    half = ordered.size // 2
    return float(ordered[half]) if ordered.size % 2 else float((ordered[half - 1] + ordered[half]) / 2.0)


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
    codes = (zones.ZONE_I, zones.ZONE_II, zones.ZONE_III, zones.ZONE_IV)
    zone = np.asarray(zone).reshape(-1)
    if zone.size and zone.dtype.kind in "iu" and zone.min() >= 0:  # one pass; other codes are simply not listed
        counts = np.bincount(zone, minlength=max(codes) + 1).tolist()
        return {code: counts[code] for code in codes}
    return {code: int(np.sum(zone == code)) for code in codes}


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


# --- swarm shape (the flocking-benchmark set, e.g. swarmlab's): order, union, safety ---------------------------

MOVING_SPEED = 1e-6  # m/s: slower agents have no heading and are left out of order / polarisation


@numba.njit(cache=True)
def _heading_sum(velocities: np.ndarray) -> tuple[np.ndarray, int]:
    """Σ_k v_k/‖v_k‖ over the agents that move (‖v_k‖ > MOVING_SPEED) and their number M."""
    total = np.zeros(3)
    moving = 0
    for k in range(velocities.shape[0]):
        speed = np.sqrt(velocities[k, 0] ** 2 + velocities[k, 1] ** 2 + velocities[k, 2] ** 2)
        if speed > MOVING_SPEED:
            total += velocities[k] / speed
            moving += 1
    return total, moving


def _headings(velocities: np.ndarray) -> tuple[np.ndarray, int]:
    return _heading_sum(np.ascontiguousarray(np.asarray(velocities, dtype=float).reshape(-1, 3)))


def _polarisation(total: np.ndarray, m: int) -> float:
    return float(np.sqrt(total @ total) / m) if m else float("nan")


def _order(total: np.ndarray, m: int) -> float:
    return float((total @ total - m) / (m * (m - 1))) if m >= 2 else float("nan")


def polarisation(velocities: np.ndarray) -> float:
    """Polarisation ‖(1/M) Σ_k v_k/‖v_k‖‖ over the M moving agents: 1 all aligned, about 1/√M disordered
    (nan when none moves)."""
    return _polarisation(*_headings(velocities))


def order(velocities: np.ndarray) -> float:
    """swarmlab's order φ_order = 1/(M(M−1)) Σ_{i≠j} cos∠(v_i, v_j) over the M moving agents, in [−1/(M−1), 1]
    (nan below two). Equals (M P² − 1)/(M − 1) with P the :func:`polarisation` (Σ_{i≠j} û_i·û_j = ‖Σû‖² − M)."""
    return _order(*_headings(velocities))


@numba.njit(cache=True)
def _component_count(n: int, first: np.ndarray, second: np.ndarray) -> int:
    """Connected components of n nodes joined by the links (first, second): union-find with path halving."""
    parent = np.arange(n)
    components = n
    for e in range(first.size):
        a, b = first[e], second[e]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            parent[a] = b
            components -= 1
    return components


@numba.njit(cache=True)
def _pairs_closer_than(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, radius: float) -> int:
    """Number of pairs i < j with ‖x_i − x_j‖² < radius² (coordinate columns and a float per-row count: the inner
    loop vectorises; exact below 2⁵³ pairs)."""
    n = xs.size
    limit = radius * radius
    count = 0
    for i in range(n):
        xi, yi, zi = xs[i], ys[i], zs[i]
        row = 0.0
        for j in range(i + 1, n):
            dx, dy, dz = xi - xs[j], yi - ys[j], zi - zs[j]
            row += 1.0 if dx * dx + dy * dy + dz * dz < limit else 0.0
        count += int(row)
    return count


def union(adjacency: np.ndarray) -> float:
    """Union 1 − (C − 1)/(N − 1) of a graph with C connected components on N nodes: 1 connected, 0 all
    isolated (1 for a single node, nan for none)."""
    n = np.shape(adjacency)[0]
    if n == 0:
        return float("nan")
    if n == 1:
        return 1.0
    first, second = upper_links(np.asarray(adjacency, dtype=bool))
    return union_links(n, first, second)


def union_links(n: int, first: np.ndarray, second: np.ndarray) -> float:
    """:func:`union` of the graph on n nodes whose row-major links i < j are (first, second)."""
    if n == 0:
        return float("nan")
    if n == 1:
        return 1.0
    components = _component_count(n, np.ascontiguousarray(first, dtype=np.int64),
                                  np.ascontiguousarray(second, dtype=np.int64))
    return float(1.0 - (components - 1) / (n - 1))


def safety(positions: np.ndarray, capture_radius: float) -> float:
    """Fraction of the N(N−1)/2 UAV pairs closer than 2 r_cap (‖x_i − x_j‖ < 2 r_cap; 0: every pair clear, nan
    below two UAVs)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = positions.shape[0]
    if n < 2:
        return float("nan")
    xs, ys, zs = (np.ascontiguousarray(positions[:, axis]) for axis in range(3))
    return safety_from_count(_pairs_closer_than(xs, ys, zs, 2.0 * float(capture_radius)), n)


def safety_from_count(close_pairs: int, n: int) -> float:
    """:func:`safety` of n UAVs of which ``close_pairs`` pairs are closer than 2 r_cap (nan below two UAVs)."""
    if n < 2:
        return float("nan")
    return float(close_pairs / (n * (n - 1) / 2))


def swarm_shape(positions: np.ndarray, velocities: np.ndarray, adjacency: np.ndarray,
                capture_radius: float, links: tuple[np.ndarray, np.ndarray] | None = None,
                close_pairs: int | None = None) -> dict[str, float]:
    """The shape columns of a metrics row: ``order``, ``polarisation``, ``union`` (of ``adjacency``, the radio
    graph) and ``safety`` (pairs closer than 2 r_cap).

    ``links``: the graph's row-major links i < j (:func:`fishuav_swarm.core.graph.row_major_links`), for
    ``union`` without scanning ``adjacency``; ``close_pairs``: the count behind ``safety`` when already known
    (:func:`fishuav_swarm.core.graph.fleet_pairs` with radius 2 r_cap)."""
    total, m = _headings(velocities)
    n = np.shape(adjacency)[0]
    return {"order": _order(total, m), "polarisation": _polarisation(total, m),
            "union": union(adjacency) if links is None else union_links(n, *links),
            "safety": (safety(positions, capture_radius) if close_pairs is None
                       else safety_from_count(close_pairs, np.shape(positions)[0]))}
