"""The radio model: diffusion graph, range sets and padded neighbour lists, SPEC §3.5.

Unlike the per-agent rules, these functions take the whole fleet: a world/radio node (or the reference
engine) calls them with the positions of the UAVs still alive, ordered by id, and hands each agent its rows.
Row order = the caller's order, which is also the tie-break order.

The fleet-wide searches run compiled pair loops (:func:`range_pairs`, :func:`range_rows`,
:func:`min_distance`) instead of building (N, N) float temporaries; each distance is computed with the
same operations as :func:`pairwise_distances`, so the results are identical to the exact dense versions
kept here as ``*_dense`` / ``padded_rows_loop`` (compared in test/test_fast_paths.py). The diffusion graph's
neighbour rows come from its link list (:func:`diffusion_links`, :func:`link_rows`), not from a scan of
the (N, N) matrix. λ₂ (:func:`algebraic_connectivity`) is checked against the dense ``eigvalsh`` oracle.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable

import numba
import numpy as np


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """Euclidean distance matrix (N, N) of positions (N, 3)."""
    positions = np.asarray(positions, dtype=float)
    return np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)


def pair_distances(positions: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """‖x_first − x_second‖ per pair, bit-identical to the entries of :func:`pairwise_distances`."""
    positions = np.asarray(positions, dtype=float)
    return np.linalg.norm(positions[first] - positions[second], axis=-1)


def link_lengths(positions: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """:func:`pair_distances` (its oracle) from one compiled loop, bit-identical."""
    return _link_lengths_kernel(_as_positions(positions), np.ascontiguousarray(first, dtype=np.int64),
                                np.ascontiguousarray(second, dtype=np.int64))


@numba.njit(cache=True)
def _link_lengths_kernel(positions: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    out = np.empty(first.shape[0])
    for k in range(first.shape[0]):
        out[k] = _distance(positions, first[k], second[k])
    return out


@numba.njit(cache=True)
def _distance(positions: np.ndarray, i: int, j: int) -> float:
    """‖x_i − x_j‖ with numpy's operation order (squares summed x, y, z; no fused multiply-add)."""
    dx = positions[i, 0] - positions[j, 0]
    dy = positions[i, 1] - positions[j, 1]
    dz = positions[i, 2] - positions[j, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _columns(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y, z as three contiguous columns (the row loops below then vectorise)."""
    n = positions.shape[0]
    xs, ys, zs = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        xs[i], ys[i], zs[i] = positions[i, 0], positions[i, 1], positions[i, 2]
    return xs, ys, zs


@numba.njit(cache=True)
def _distance_row(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, i: int, start: int, out: np.ndarray) -> None:
    """out[j] = ‖x_i − x_j‖ for j >= start, with :func:`_distance`'s operations (for j < i the differences
    change sign, their squares do not, so the distance is bit-identical to ‖x_j − x_i‖)."""
    xi, yi, zi = xs[i], ys[i], zs[i]
    for j in range(start, xs.size):
        dx = xi - xs[j]
        dy = yi - ys[j]
        dz = zi - zs[j]
        out[j] = np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _pairs_kernel(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs i < j within ``radius`` in (i, j) order: one distance row per i, compacted without branches."""
    n = positions.shape[0]
    xs, ys, zs = _columns(positions)
    row = np.empty(n)
    hits = np.empty(n + 1, dtype=np.int64)
    capacity = max(16, 8 * n)
    first = np.empty(capacity, dtype=np.int64)
    second = np.empty(capacity, dtype=np.int64)
    distance = np.empty(capacity)
    count = 0
    for i in range(n):
        _distance_row(xs, ys, zs, i, i + 1, row)
        found = 0
        for j in range(i + 1, n):  # few hits within R: a branch predicts well
            if row[j] <= radius:
                hits[found] = j
                found += 1
        if count + found > capacity:
            capacity = max(2 * capacity, count + found)
            first = np.concatenate((first[:count], np.empty(capacity - count, dtype=np.int64)))
            second = np.concatenate((second[:count], np.empty(capacity - count, dtype=np.int64)))
            distance = np.concatenate((distance[:count], np.empty(capacity - count)))
        for h in range(found):
            j = hits[h]
            first[count], second[count], distance[count] = i, j, row[j]
            count += 1
    return first[:count].copy(), second[:count].copy(), distance[:count].copy()


@numba.njit(cache=True)
def _rows_kernel(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Padded range rows: an (N, N) within-radius table from full distance rows, then each row compacted."""
    n = positions.shape[0]
    xs, ys, zs = _columns(positions)
    inside = np.empty((n, n), dtype=np.bool_)
    row = np.empty(n)
    counts = np.zeros(n, dtype=np.int64)
    for i in range(n):
        _distance_row(xs, ys, zs, i, 0, row)
        count = 0
        for j in range(n):
            inside[i, j] = row[j] <= radius
            count += inside[i, j]
        if inside[i, i]:
            inside[i, i] = False
            count -= 1
        counts[i] = count
    width = max(counts.max(), 1) if n else 1
    indices = np.zeros((n, width), dtype=np.int64)
    mask = np.zeros((n, width), dtype=np.bool_)
    hits = np.empty(n + 1, dtype=np.int64)
    for i in range(n):  # ascending j
        found = 0
        for j in range(n):
            hits[found] = j
            found += inside[i, j]
        indices[i, :found] = hits[:found]
        mask[i, :found] = True
    return indices, mask


@numba.njit(cache=True)
def _min_distance_kernel(positions: np.ndarray) -> float:
    n = positions.shape[0]
    best = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            d = _distance(positions, i, j)
            if d < best:
                best = d
    return best


def _as_positions(positions: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(-1, 3))


def range_pairs(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs i < j with ‖x_i − x_j‖ ≤ radius, sorted by (i, j): ``(first, second, distance)``.

    The same set and distances as the upper triangle of :func:`pairwise_distances` ``<= radius``, from a
    compiled pair loop (no (N, N) temporaries).
    """
    return _pairs_kernel(_as_positions(positions), float(radius))


def range_rows(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`padded_rows` of :func:`within_range` without the (N, N) matrix: ``(indices (N, K), mask (N, K))``."""
    return _rows_kernel(_as_positions(positions), float(radius))


def min_distance(positions: np.ndarray) -> float:
    """Smallest ‖x_i − x_j‖ over pairs i ≠ j, as the minimum of :func:`pairwise_distances` (inf below 2)."""
    return float(_min_distance_kernel(_as_positions(positions)))


@numba.njit(cache=True)
def _grown(values: np.ndarray, count: int, need: int) -> np.ndarray:
    """``values[:count]`` in a buffer of at least ``need`` slots (doubling)."""
    out = np.empty(max(2 * values.size, need), dtype=values.dtype)
    out[:count] = values[:count]
    return out


@numba.njit(cache=True)
def _fleet_pairs_kernel(positions: np.ndarray, comm_limit: float, sensing_limit: float, close_limit: float,
                        sensed_second: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int,
                                   float, int]:
    """One pass over the pairs i < j on the squared distance s (:func:`_distance`'s operations before its root):
    candidates s <= ``comm_limit`` with their distance √s, sensed pairs s <= ``sensing_limit``, the smallest s and
    the pairs with s < ``close_limit`` (the limits from :func:`sqrt_limit`). Row k of the sensed rows lists the
    i < k (from pairs (i, k), visited in ascending i) before the j > k (from pair (k, j), ascending j): ascending,
    as a full-row scan gives it (:func:`_fill_rows_kernel` writes them). The inner loop stays scalar (its strict
    minimum is no vector reduction): on this project's machines numba's vectorised pair loops ran 3–4× slower than
    the scalar one. ``sensed_second`` is scratch, replaced by a larger one when too small; returns the candidates,
    the sensed pairs (``sensed_second``, ``sensed_start``), the row counts, the width K, the minimum and the count."""
    n = positions.shape[0]
    xs, ys, zs = _columns(positions)
    hits = np.empty(n + 1, dtype=np.int64)
    near = np.empty(n + 1, dtype=np.int64)
    first = np.empty(max(16, 8 * n), dtype=np.int64)
    second = np.empty(first.size, dtype=np.int64)
    distance = np.empty(first.size)
    count = 0
    sensed_start = np.zeros(n + 1, dtype=np.int64)
    sensed = 0
    counts = np.zeros(n, dtype=np.int64)
    best = np.inf
    close = 0
    for i in range(n):
        xi, yi, zi = xs[i], ys[i], zs[i]
        found = 0
        linked = 0
        for j in range(i + 1, n):
            dx = xi - xs[j]
            dy = yi - ys[j]
            dz = zi - zs[j]
            square = dx * dx + dy * dy + dz * dz
            if square < best:
                best = square
            close += square < close_limit
            hits[found] = j  # branch-free: about a third of the fleet is within R_s
            found += square <= sensing_limit
            if square <= comm_limit:  # few within R: the branch predicts well
                near[linked] = j
                linked += 1
        if sensed + found > sensed_second.size:
            sensed_second = _grown(sensed_second, sensed, sensed + found)
        for h in range(found):
            sensed_second[sensed + h] = hits[h]
            counts[hits[h]] += 1
        counts[i] += found
        sensed += found
        sensed_start[i + 1] = sensed
        if count + linked > first.size:
            first, second = _grown(first, count, count + linked), _grown(second, count, count + linked)
            distance = _grown(distance, count, count + linked)
        for h in range(linked):
            j = near[h]
            first[count], second[count] = i, j
            distance[count] = _distance(positions, i, j)
            count += 1
    width = max(counts.max(), 1) if n else 1
    return (first[:count].copy(), second[:count].copy(), distance[:count].copy(), sensed_second, sensed_start,
            counts, width, np.sqrt(best), close)


@numba.njit(cache=True)
def _fill_rows_kernel(sensed_second: np.ndarray, sensed_start: np.ndarray, counts: np.ndarray, width: int,
                      flat_indices: np.ndarray, flat_mask: np.ndarray) -> None:
    """The padded rows (N, K) of the sensed pairs (i, sensed_second[p]), p in sensed_start[i]..[i+1], row-major in
    the first N·K slots of ``flat_indices`` / ``flat_mask`` (padding index 0, mask False). Row k = its partners
    i < k (the transposed pairs, gathered first in a compact int32 table: the scattered writes stay in cache)
    then j > k (its own pairs), each ascending; every row is then written once, in order."""
    n = counts.size
    lower_start = np.zeros(n + 1, dtype=np.int64)
    for k in range(n):
        lower_start[k + 1] = lower_start[k] + counts[k] - (sensed_start[k + 1] - sensed_start[k])
    lower = np.empty(lower_start[n], dtype=np.int32)
    fill = lower_start[:n].copy()
    for i in range(n):
        for p in range(sensed_start[i], sensed_start[i + 1]):
            j = sensed_second[p]
            lower[fill[j]] = i
            fill[j] += 1
    for k in range(n):
        base = k * width
        slot = 0
        for p in range(lower_start[k], lower_start[k + 1]):
            flat_indices[base + slot] = lower[p]
            slot += 1
        for p in range(sensed_start[k], sensed_start[k + 1]):
            flat_indices[base + slot] = sensed_second[p]
            slot += 1
        for q in range(slot, width):
            flat_indices[base + q] = 0
        for q in range(width):
            flat_mask[base + q] = q < slot


def sqrt_limit(radius: float) -> float:
    """The largest float s with fl(√s) <= ``radius`` (−inf if none): for every s >= 0, including ±inf and NaN,
    ``s <= sqrt_limit(r)`` ⟺ ``np.sqrt(s) <= r``, since the correctly rounded root is monotone. So the range tests
    ‖x_i − x_j‖ <= r of :func:`range_pairs` / :func:`range_rows` (SPEC §3.5) hold on the squared distance."""
    radius = float(radius)
    if math.isnan(radius) or radius < 0.0:
        return -math.inf
    if radius == math.inf:
        return math.inf
    limit = radius * radius
    while math.sqrt(limit) > radius:
        limit = math.nextafter(limit, -math.inf)
    while math.sqrt(math.nextafter(limit, math.inf)) <= radius:
        limit = math.nextafter(limit, math.inf)
    return limit


class PairBuffers:
    """Memory :func:`fleet_pairs` reuses from call to call (one per caller, e.g. a reference engine): its scratch,
    and its padded sensed rows once no view of the previous ones is alive (fresh pages cost a page fault each:
    about 1000 a step at N = 1000, several ms on this project's virtual machines)."""

    def __init__(self) -> None:
        self.scratch = np.empty(0, dtype=np.int64)
        self.indices = np.empty(0, dtype=np.int64)
        self.mask = np.empty(0, dtype=np.bool_)
        self.adjacency_buffer = np.zeros((0, 0), dtype=bool)

    def adjacency(self, n: int) -> np.ndarray:
        """An all-False (n, n) bool matrix for :func:`symmetric_adjacency`: the kept one, cleared, if nothing else
        refers to it (a step record may keep its adjacency), else a new one (kept from now on)."""
        if self.adjacency_buffer.shape == (n, n) and sys.getrefcount(self.adjacency_buffer) <= 2:
            self.adjacency_buffer.fill(False)
        else:
            self.adjacency_buffer = np.zeros((n, n), dtype=bool)
        return self.adjacency_buffer

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The row buffers to write into: the kept ones if nothing else refers to them, else empty (new ones)."""
        free = sys.getrefcount(self.indices) <= 2 and sys.getrefcount(self.mask) <= 2  # self + the argument
        return (self.indices, self.mask) if free else (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.bool_))


def fleet_pairs(positions: np.ndarray, comm_range: float, sensing_range: float, close_radius: float = -1.0,
                buffers: PairBuffers | None = None,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, int]:
    """SPEC §3.5 and §6 from one pass over the fleet's pairs: ``(first, second, distance)`` = :func:`range_pairs`
    within R, ``(indices, mask)`` = :func:`range_rows` within R_s, the smallest pair distance = :func:`min_distance`
    and the number of pairs closer than ``close_radius`` (``metrics.safety``'s count; 0 for a negative radius),
    all bit-identical to those (test/test_n1000_paths.py). With ``buffers`` the rows are views into reused memory
    (C-contiguous, the same values); they stay valid for as long as they are referenced."""
    close_radius = float(close_radius)
    positions = _as_positions(positions)
    n = positions.shape[0]
    if buffers is None:
        scratch, flat_indices, flat_mask = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64),
                                            np.empty(0, dtype=np.bool_))
    else:
        scratch, (flat_indices, flat_mask) = buffers.scratch, buffers.rows()
    if scratch.size < 32 * n:
        scratch = np.empty(max(16, 32 * n), dtype=np.int64)
    first, second, distance, scratch, sensed_start, counts, width, best, close = _fleet_pairs_kernel(
        positions, sqrt_limit(comm_range), sqrt_limit(sensing_range),
        close_radius * close_radius if close_radius >= 0.0 else -math.inf, scratch)
    if flat_indices.size < n * width:  # numpy's allocation (large arrays get huge pages where the kernel allows)
        flat_indices = np.empty(n * width + n * width // 4, dtype=np.int64)
    if flat_mask.size < n * width:
        flat_mask = np.empty(flat_indices.size, dtype=np.bool_)
    _fill_rows_kernel(scratch, sensed_start, counts, int(width), flat_indices, flat_mask)
    if buffers is not None:
        buffers.scratch, buffers.indices, buffers.mask = scratch, flat_indices, flat_mask
    indices, mask = flat_indices[:n * width].reshape(n, width), flat_mask[:n * width].reshape(n, width)
    return first, second, distance, indices, mask, float(best), int(close)


def symmetric_adjacency(n: int, first: np.ndarray, second: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Symmetric (n, n) bool adjacency with the links (first, second) set both ways (SPEC §3.5); ``out``: an
    all-False (n, n) bool matrix to set them in (:meth:`PairBuffers.adjacency`)."""
    adjacency = np.zeros((n, n), dtype=bool) if out is None else out
    adjacency[first, second] = True
    adjacency[second, first] = True
    return adjacency


def within_range(positions: np.ndarray, radius: float) -> np.ndarray:
    """Range set {l ≠ k : ‖x_l − x_k‖ ≤ radius} as a symmetric (N, N) bool matrix, SPEC §3.5 (N_k^R)."""
    positions = _as_positions(positions)
    first, second, _ = range_pairs(positions, radius)
    return symmetric_adjacency(positions.shape[0], first, second)


def within_range_dense(positions: np.ndarray, radius: float) -> np.ndarray:
    """:func:`within_range` from the full distance matrix (the exact O(N²) oracle)."""
    inside = pairwise_distances(positions) <= radius
    np.fill_diagonal(inside, False)
    return inside


@numba.njit(cache=True)
def _greedy_links(first: np.ndarray, second: np.ndarray, n: int, max_neighbors: int) -> np.ndarray:
    """Take the ordered candidate pairs while both endpoints have fewer than ``max_neighbors`` links."""
    taken = np.zeros(first.size, dtype=np.bool_)
    links = np.zeros(n, dtype=np.int64)
    for p in range(first.size):
        i, j = first[p], second[p]
        if links[i] < max_neighbors and links[j] < max_neighbors:
            taken[p] = True
            links[i] += 1
            links[j] += 1
    return taken


def diffusion_graph(positions: np.ndarray, comm_range: float, max_neighbors: int) -> np.ndarray:
    """Greedy degree-bounded symmetric graph within R, SPEC §3.5; (N, N) bool adjacency without self-loops.

    Pairs within ``comm_range`` are taken by increasing distance (exact ties by (i, j), i < j) and linked
    when both endpoints still have fewer than ``max_neighbors`` links (:func:`diffusion_links`).
    """
    positions = _as_positions(positions)
    return symmetric_adjacency(positions.shape[0], *diffusion_links(positions, comm_range, max_neighbors))


def diffusion_links(positions: np.ndarray, comm_range: float, max_neighbors: int,
                    pair_filter: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The links (i, j), i < j, of :func:`diffusion_graph` (SPEC §3.5) in the order they are taken.

    ``pair_filter(first, second) -> keep (bool)``, if given, drops candidate pairs before the greedy choice
    (line of sight, SPEC §8.2 occlusion: a blocked pair is no link, and the next nearest may take its place).
    """
    positions = _as_positions(positions)
    return links_from_pairs(positions.shape[0], *range_pairs(positions, comm_range), max_neighbors, pair_filter)


def links_from_pairs(n: int, first: np.ndarray, second: np.ndarray, pair_distance: np.ndarray, max_neighbors: int,
                     pair_filter: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`diffusion_links` (SPEC §3.5) from the candidate pairs within R in (i, j) order (:func:`range_pairs`)."""
    if pair_filter is not None and first.size:
        keep = np.asarray(pair_filter(first, second), dtype=bool)
        first, second, pair_distance = first[keep], second[keep], pair_distance[keep]
    # range_pairs is already in (i, j) order, so a stable sort by distance is np.lexsort((second, first, distance))
    order = np.argsort(pair_distance, kind="stable")
    first, second = first[order], second[order]
    taken = _greedy_links(first, second, int(n), int(max_neighbors))
    return first[taken], second[taken]


def row_major_links(n: int, first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Links (i, j), i < j, each once, sorted by (i, j): :func:`upper_links` of their symmetric adjacency."""
    first, second = np.asarray(first, dtype=np.int64), np.asarray(second, dtype=np.int64)
    order = np.argsort(first * max(int(n), 1) + second)  # unique keys
    return np.ascontiguousarray(first[order]), np.ascontiguousarray(second[order])


@numba.njit(cache=True)
def _link_rows_kernel(n: int, first: np.ndarray, second: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    indices = np.zeros((n, width), dtype=np.int64)
    mask = np.zeros((n, width), dtype=np.bool_)
    counts = np.zeros(n, dtype=np.int64)
    for p in range(first.size):
        for a, b in ((first[p], second[p]), (second[p], first[p])):
            slot = counts[a]  # insertion into the ascending row
            while slot > 0 and indices[a, slot - 1] > b:
                indices[a, slot] = indices[a, slot - 1]
                slot -= 1
            indices[a, slot] = b
            counts[a] += 1
    for k in range(n):
        mask[k, :counts[k]] = True
    return indices, mask


def link_rows(n: int, first: np.ndarray, second: np.ndarray, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`padded_rows` of the symmetric graph with links (first, second), i ≠ j, each once, without the
    (N, N) matrix: ``(indices (N, K), mask (N, K))``, rows ascending, padding index 0 / mask False."""
    first, second = np.asarray(first, dtype=np.int64), np.asarray(second, dtype=np.int64)
    counts = np.bincount(first, minlength=n) + np.bincount(second, minlength=n) if first.size else np.zeros(n, int)
    width = max(int(counts.max(initial=0)), 1) if width is None else width
    if counts.size and counts.max() > width:
        raise ValueError(f"a row has {counts.max()} neighbours, more than width {width}")
    return _link_rows_kernel(int(n), first, second, int(width))


@numba.njit(cache=True)
def _upper_links_kernel(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = adjacency.shape[0]
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            count += adjacency[i, j]
    first = np.empty(count, dtype=np.int64)
    second = np.empty(count, dtype=np.int64)
    p = 0
    for i in range(n):
        for j in range(i + 1, n):  # sparse rows: a branch predicts well
            if adjacency[i, j]:
                first[p], second[p] = i, j
                p += 1
    return first, second


def upper_links(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entries (i, j) with i < j of a bool matrix in row-major order: ``np.nonzero`` filtered to i < j."""
    adjacency = np.ascontiguousarray(adjacency, dtype=bool)
    if adjacency.ndim != 2 or adjacency.shape[0] != adjacency.shape[1]:
        raise ValueError(f"adjacency must be square, got shape {adjacency.shape}")
    return _upper_links_kernel(adjacency)


def diffusion_graph_dense(positions: np.ndarray, comm_range: float, max_neighbors: int) -> np.ndarray:
    """:func:`diffusion_graph` from the full distance matrix with a Python greedy loop (the exact oracle)."""
    distances = pairwise_distances(positions)
    n = distances.shape[0]
    first, second = np.triu_indices(n, k=1)
    pair_distance = distances[first, second]
    keep = pair_distance <= comm_range
    first, second, pair_distance = first[keep], second[keep], pair_distance[keep]
    order = np.lexsort((second, first, pair_distance))
    adjacency = np.zeros((n, n), dtype=bool)
    links = np.zeros(n, dtype=np.int64)
    for i, j in zip(first[order], second[order], strict=True):
        if links[i] < max_neighbors and links[j] < max_neighbors:
            adjacency[i, j] = adjacency[j, i] = True
            links[i] += 1
            links[j] += 1
    return adjacency


def node_degrees(adjacency: np.ndarray) -> np.ndarray:
    """Degree n_k = |N_k| counting the node itself (SPEC §3.4); (N,) int."""
    return 1 + np.asarray(adjacency, dtype=bool).sum(axis=1)


@numba.njit(cache=True)
def _padded_rows_kernel(adjacency: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    n = adjacency.shape[0]
    indices = np.zeros((n, width), dtype=np.int64)
    mask = np.zeros((n, width), dtype=np.bool_)
    for k in range(n):
        slot = 0
        for j in range(adjacency.shape[1]):
            if adjacency[k, j]:
                indices[k, slot] = j
                mask[k, slot] = True
                slot += 1
    return indices, mask


def padded_rows(adjacency: np.ndarray, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour indices of every row, ascending, padded: ``(indices (N, K) int, mask (N, K) bool)``.

    Padding slots hold index 0 with mask False. ``width`` defaults to the largest row count (at least 1).
    """
    adjacency = np.ascontiguousarray(adjacency, dtype=bool)
    counts = adjacency.sum(axis=1)
    width = max(int(counts.max(initial=0)), 1) if width is None else width
    if counts.size and counts.max() > width:
        raise ValueError(f"a row has {counts.max()} neighbours, more than width {width}")
    return _padded_rows_kernel(adjacency, int(width))


def padded_rows_loop(adjacency: np.ndarray, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`padded_rows` row by row (the straightforward oracle)."""
    adjacency = np.asarray(adjacency, dtype=bool)
    counts = adjacency.sum(axis=1)
    width = max(int(counts.max(initial=0)), 1) if width is None else width
    if counts.size and counts.max() > width:
        raise ValueError(f"a row has {counts.max()} neighbours, more than width {width}")
    n = adjacency.shape[0]
    indices = np.zeros((n, width), dtype=np.int64)
    mask = np.zeros((n, width), dtype=bool)
    for k in range(n):
        row = np.flatnonzero(adjacency[k])
        indices[k, :row.size] = row
        mask[k, :row.size] = True
    return indices, mask


DENSE_EIGEN_LIMIT = 150  # above this many nodes λ₂ comes from a sparse shift-invert solve
EIGEN_SHIFT = -1e-2  # σ of the shift-invert solve: L − σI is positive definite, λ₂ = σ + 1/θ_max
START_SEED = 0  # the fixed pseudo-random Lanczos start vector (projected off the constant vector)
# ARPACK stops at a residual ‖r‖ <= tol·θ; for a symmetric operator some eigenvalue lies within ‖r‖ of θ, so
# |Δλ₂| = |Δθ|/θ² <= tol·(λ₂ − σ): relative error <= tol·(1 + |σ|/λ₂) <= 1e-9 for λ₂ >= 1.2e-3, and
# absolute error <= 1.2e-12 below
EIGEN_TOL = 1e-10


def algebraic_connectivity(adjacency: np.ndarray, links: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """λ₂ of the graph Laplacian L = D − A (0 for a disconnected graph or a single node), SPEC §6.

    Dense ``eigvalsh`` for small fleets (:func:`algebraic_connectivity_dense`). Large boolean graphs (degree
    ≤ N_max, so L is sparse): a disconnected graph has λ₂ = 0 exactly (components counted on L's pattern, no
    eigen-solve); a connected one has L's null space spanned by the constant vector 1, so λ₂ is the largest
    eigenvalue θ of (L − σI)⁻¹ on 1⊥, one Lanczos (ARPACK) value with the constant vector projected out
    (:func:`algebraic_connectivity_deflated`). Agrees with the dense solver to ~1e-12 (test/test_graph_metrics.py).

    ``links``: the bool graph's row-major links i < j (:func:`row_major_links`); L and L − σI are then built from
    them (:func:`laplacian_csc_links`, :func:`algebraic_connectivity_deflated_fast`): the same solver on the same
    arrays, so the same λ₂ bit for bit (test/test_n1000_paths.py).
    """
    adjacency = np.asarray(adjacency)
    n = adjacency.shape[0]
    if n < 2:
        return 0.0
    if n <= DENSE_EIGEN_LIMIT:
        return algebraic_connectivity_dense(adjacency)
    if adjacency.dtype != bool:  # weighted: no component shortcut
        return algebraic_connectivity_shift_invert(adjacency)
    if links is not None:
        laplacian = laplacian_csc_links(n, *links)
        if component_count(laplacian.indptr, laplacian.indices) > 1:
            return 0.0
        return algebraic_connectivity_deflated_fast(laplacian)
    laplacian = laplacian_csc(adjacency)
    if component_count(laplacian.indptr, laplacian.indices) > 1:
        return 0.0
    return algebraic_connectivity_deflated(laplacian)


def algebraic_connectivity_dense(adjacency: np.ndarray) -> float:
    """λ₂ of L = D − A from the dense ``numpy.linalg.eigvalsh`` (the oracle; O(N³))."""
    adjacency = np.asarray(adjacency)
    if adjacency.shape[0] < 2:
        return 0.0
    adjacency = adjacency.astype(float)
    return float(max(np.linalg.eigvalsh(np.diag(adjacency.sum(axis=1)) - adjacency)[1], 0.0))


def algebraic_connectivity_shift_invert(adjacency: np.ndarray) -> float:
    """λ₂ as the second of the two smallest eigenvalues of L by shift-invert Lanczos around σ (k = 2)."""
    from scipy.sparse.linalg import eigsh  # noqa: PLC0415 (only large fleets pay the import)

    values = eigsh(laplacian_csc(adjacency), k=2, sigma=EIGEN_SHIFT, which="LM", return_eigenvectors=False)
    return float(max(np.sort(values)[1], 0.0))


def algebraic_connectivity_deflated(laplacian: object) -> float:
    """λ₂ of a connected graph's Laplacian (scipy sparse, N > 2): σ + 1/θ, θ the largest eigenvalue of
    P (L − σI)⁻¹ P with P = I − 11ᵀ/N (1 is an eigenvector of (L − σI)⁻¹, so P commutes with it and the
    eigenvalues on 1⊥ are 1/(λ_i − σ), i ≥ 2). L − σI is positive definite: LU without pivoting, minimum
    degree ordering on its symmetric pattern.
    """
    from scipy import sparse  # noqa: PLC0415 (only large fleets pay the import)

    n = laplacian.shape[0]
    return _deflated_connectivity((laplacian - EIGEN_SHIFT * sparse.identity(n, format="csc")).tocsc(),
                                  np.random.default_rng(START_SEED).standard_normal(n))


def shifted_laplacian(laplacian: object) -> object:
    """L − σI of a connected graph's :func:`laplacian_csc` (every diagonal entry stored) without scipy's sparse
    subtraction: the same CSC arrays and values (deg − σ on the diagonal, −1 elsewhere)."""
    from scipy import sparse  # noqa: PLC0415 (only large fleets pay the import)

    n = laplacian.shape[0]
    columns = np.repeat(np.arange(n, dtype=laplacian.indices.dtype), np.diff(laplacian.indptr))
    data = laplacian.data.copy()
    diagonal = laplacian.indices == columns
    if np.count_nonzero(diagonal) != n:  # an isolated node: its diagonal entry is new, let scipy place it
        return (laplacian - EIGEN_SHIFT * sparse.identity(n, format="csc")).tocsc()
    data[diagonal] = data[diagonal] - EIGEN_SHIFT * 1.0  # scipy: L.data − (σ · I.data)
    return sparse.csc_matrix((data, laplacian.indices.copy(), laplacian.indptr.copy()), shape=(n, n))


@functools.lru_cache(maxsize=8)
def _start_vector(n: int) -> np.ndarray:
    """The fixed Lanczos start of :func:`algebraic_connectivity_deflated` for n nodes (read-only)."""
    start = np.random.default_rng(START_SEED).standard_normal(n)
    start.flags.writeable = False
    return start


def algebraic_connectivity_deflated_fast(laplacian: object) -> float:
    """:func:`algebraic_connectivity_deflated` (λ₂, SPEC §6) with L − σI built by :func:`shifted_laplacian` and the
    start vector cached: the same solver on the same inputs (only for a connected graph, N > 2)."""
    return _deflated_connectivity(shifted_laplacian(laplacian), _start_vector(laplacian.shape[0]))


def _deflated_connectivity(shifted: object, start: np.ndarray) -> float:
    """σ + 1/θ from the factor of L − σI (``shifted``) and the start vector before projection."""
    from scipy.sparse.linalg import LinearOperator, eigsh, splu  # noqa: PLC0415

    n = shifted.shape[0]
    factor = splu(shifted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def projected_inverse(x: np.ndarray) -> np.ndarray:
        y = factor.solve(x - x.mean())
        return y - y.mean()

    operator = LinearOperator((n, n), matvec=projected_inverse, dtype=float)
    theta = eigsh(operator, k=1, which="LA", v0=start - start.mean(), tol=EIGEN_TOL, return_eigenvectors=False)[0]
    return float(max(EIGEN_SHIFT + 1.0 / theta, 0.0))


@numba.njit(cache=True)
def _component_count_kernel(indptr: np.ndarray, indices: np.ndarray) -> int:
    n = indptr.size - 1
    seen = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)
    components = 0
    for root in range(n):
        if seen[root]:
            continue
        components += 1
        seen[root] = True
        stack[0] = root
        top = 1
        while top:
            top -= 1
            node = stack[top]
            for p in range(indptr[node], indptr[node + 1]):
                other = indices[p]
                if not seen[other]:
                    seen[other] = True
                    stack[top] = other
                    top += 1
    return components


def component_count(indptr: np.ndarray, indices: np.ndarray) -> int:
    """Number of connected components of the symmetric sparsity pattern (CSR/CSC ``indptr``, ``indices``)."""
    return int(_component_count_kernel(np.asarray(indptr, dtype=np.int64), np.asarray(indices, dtype=np.int64)))


@numba.njit(cache=True)
def _laplacian_kernel(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSC arrays of D − A for a bool adjacency without self-loops (row-major scan; rows ascend per column)."""
    n = adjacency.shape[0]
    degrees = np.zeros(n, dtype=np.int64)
    column_counts = np.zeros(n, dtype=np.int64)
    for i in range(n):
        for j in range(n):
            if adjacency[i, j]:
                degrees[i] += 1
                column_counts[j] += 1
    indptr = np.zeros(n + 1, dtype=np.int64)
    for j in range(n):
        indptr[j + 1] = indptr[j] + column_counts[j] + (1 if degrees[j] > 0 else 0)
    indices = np.empty(indptr[n], dtype=np.int64)
    data = np.empty(indptr[n])
    fill = indptr[:n].copy()
    for i in range(n):  # column j receives its rows in ascending i
        if degrees[i] > 0:  # the diagonal entry sits between column i's rows < i and > i
            indices[fill[i]] = i
            data[fill[i]] = float(degrees[i])
            fill[i] += 1
        for j in range(n):
            if adjacency[i, j]:
                indices[fill[j]] = i
                data[fill[j]] = -1.0
                fill[j] += 1
    return indptr, indices, data


def laplacian_csc(adjacency: np.ndarray) -> object:
    """L = D − A as a scipy CSC matrix built from the edge list (no dense float copy of A).

    The same matrix (structure, values, sorted indices, no stored zeros) as
    ``(sparse.diags(degrees) - sparse.csr_matrix(adjacency)).tocsc()`` (:func:`laplacian_csc_coo` builds it
    through scipy); a bool adjacency without self-loops goes through one compiled scan.
    """
    from scipy import sparse  # noqa: PLC0415 (only large fleets pay the import)

    adjacency = np.asarray(adjacency)
    if adjacency.dtype != bool or np.diagonal(adjacency).any():
        return laplacian_csc_coo(adjacency)
    n = adjacency.shape[0]
    indptr, indices, data = _laplacian_kernel(np.ascontiguousarray(adjacency))
    index_type = np.int32 if indices.size < np.iinfo(np.int32).max else np.int64
    return sparse.csc_matrix((data, indices.astype(index_type), indptr.astype(index_type)), shape=(n, n))


@numba.njit(cache=True)
def _laplacian_links_kernel(n: int, first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_laplacian_kernel`'s CSC arrays from row-major links i < j: column k holds its rows h < k (from
    links (h, k), placed at node h), then its diagonal and rows j > k (placed at node k), ascending."""
    degrees = np.zeros(n, dtype=np.int64)
    for p in range(first.size):
        degrees[first[p]] += 1
        degrees[second[p]] += 1
    indptr = np.zeros(n + 1, dtype=np.int64)
    for j in range(n):
        indptr[j + 1] = indptr[j] + degrees[j] + (1 if degrees[j] > 0 else 0)
    indices = np.empty(indptr[n], dtype=np.int64)
    data = np.empty(indptr[n])
    fill = indptr[:n].copy()
    p = 0
    for i in range(n):
        if degrees[i] > 0:
            indices[fill[i]] = i
            data[fill[i]] = float(degrees[i])
            fill[i] += 1
        while p < first.size and first[p] == i:
            j = second[p]
            indices[fill[j]] = i
            data[fill[j]] = -1.0
            fill[j] += 1
            indices[fill[i]] = j
            data[fill[i]] = -1.0
            fill[i] += 1
            p += 1
    return indptr, indices, data


def laplacian_csc_links(n: int, first: np.ndarray, second: np.ndarray) -> object:
    """:func:`laplacian_csc` (L = D − A, SPEC §6) of the graph with row-major links (first, second), i < j, each
    once (:func:`row_major_links`), without scanning the (N, N) matrix: the same arrays and index type."""
    from scipy import sparse  # noqa: PLC0415 (only large fleets pay the import)

    indptr, indices, data = _laplacian_links_kernel(int(n), np.ascontiguousarray(first, dtype=np.int64),
                                                    np.ascontiguousarray(second, dtype=np.int64))
    index_type = np.int32 if indices.size < np.iinfo(np.int32).max else np.int64
    return sparse.csc_matrix((data, indices.astype(index_type), indptr.astype(index_type)), shape=(n, n))


def laplacian_csc_coo(adjacency: np.ndarray) -> object:
    """:func:`laplacian_csc` through scipy's COO -> CSC conversion (the oracle)."""
    from scipy import sparse  # noqa: PLC0415 (only large fleets pay the import)

    if np.asarray(adjacency).dtype != bool:  # weighted: the general expression
        adjacency = np.asarray(adjacency, dtype=float)
        return (sparse.diags(adjacency.sum(axis=1)) - sparse.csr_matrix(adjacency)).tocsc()
    adjacency = np.asarray(adjacency, dtype=bool)
    n = adjacency.shape[0]
    rows, columns = np.nonzero(adjacency)
    degrees = np.bincount(rows, minlength=n).astype(float)
    nodes = np.flatnonzero(degrees)
    data = np.concatenate([np.full(rows.size, -1.0), degrees[nodes]])
    laplacian = sparse.csc_matrix((data, (np.concatenate([rows, nodes]), np.concatenate([columns, nodes]))),
                                  shape=(n, n))
    laplacian.sort_indices()
    return laplacian
