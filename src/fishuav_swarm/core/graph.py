"""The radio model: diffusion graph, range sets and padded neighbour lists, SPEC §3.5.

Unlike the per-agent rules, these functions take the whole fleet: a world/radio node (or the reference
engine) calls them with the positions of the UAVs still alive, ordered by id, and hands each agent its rows.
Row order = the caller's order, which is also the tie-break order.

The fleet-wide searches run compiled pair loops (:func:`range_pairs`, :func:`range_rows`,
:func:`min_distance`) instead of building (N, N) float temporaries; each distance is computed with the
same operations as :func:`pairwise_distances`, so the results are identical to the exact dense versions
kept here as ``*_dense`` / ``padded_rows_loop`` (compared in test/test_graph_fast.py).
"""

from __future__ import annotations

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


@numba.njit(cache=True)
def _distance(positions: np.ndarray, i: int, j: int) -> float:
    """‖x_i − x_j‖ with numpy's operation order (squares summed x, y, z; no fused multiply-add)."""
    dx = positions[i, 0] - positions[j, 0]
    dy = positions[i, 1] - positions[j, 1]
    dz = positions[i, 2] - positions[j, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def _pairs_kernel(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = positions.shape[0]
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            if _distance(positions, i, j) <= radius:
                count += 1
    first = np.empty(count, dtype=np.int64)
    second = np.empty(count, dtype=np.int64)
    distance = np.empty(count)
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            d = _distance(positions, i, j)
            if d <= radius:
                first[p], second[p], distance[p] = i, j, d
                p += 1
    return first, second, distance


@numba.njit(cache=True)
def _rows_kernel(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    n = positions.shape[0]
    counts = np.zeros(n, dtype=np.int64)
    for i in range(n):
        for j in range(i + 1, n):
            if _distance(positions, i, j) <= radius:
                counts[i] += 1
                counts[j] += 1
    width = max(counts.max(), 1) if n else 1
    indices = np.zeros((n, width), dtype=np.int64)
    mask = np.zeros((n, width), dtype=np.bool_)
    fill = np.zeros(n, dtype=np.int64)
    for i in range(n):  # row r receives its i < r first (outer loop), then its j > r: ascending
        for j in range(i + 1, n):
            if _distance(positions, i, j) <= radius:
                indices[i, fill[i]] = j
                mask[i, fill[i]] = True
                fill[i] += 1
                indices[j, fill[j]] = i
                mask[j, fill[j]] = True
                fill[j] += 1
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


def _symmetric(n: int, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    adjacency = np.zeros((n, n), dtype=bool)
    adjacency[first, second] = True
    adjacency[second, first] = True
    return adjacency


def within_range(positions: np.ndarray, radius: float) -> np.ndarray:
    """Range set {l ≠ k : ‖x_l − x_k‖ ≤ radius} as a symmetric (N, N) bool matrix, SPEC §3.5 (N_k^R)."""
    positions = _as_positions(positions)
    first, second, _ = range_pairs(positions, radius)
    return _symmetric(positions.shape[0], first, second)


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
    when both endpoints still have fewer than ``max_neighbors`` links.
    """
    positions = _as_positions(positions)
    n = positions.shape[0]
    first, second, pair_distance = range_pairs(positions, comm_range)
    order = np.lexsort((second, first, pair_distance))
    first, second = first[order], second[order]
    taken = _greedy_links(first, second, n, int(max_neighbors))
    return _symmetric(n, first[taken], second[taken])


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
def algebraic_connectivity(adjacency: np.ndarray) -> float:
    """λ₂ of the graph Laplacian L = D − A (0 for a disconnected graph or a single node).

    Dense ``eigvalsh`` for small fleets; for large ones (the graph has degree ≤ N_max, so L is sparse) the
    two smallest eigenvalues by shift-invert Lanczos around a small negative shift, O(N) instead of O(N³).
    """
    adjacency = np.asarray(adjacency)
    n = adjacency.shape[0]
    if n < 2:
        return 0.0
    if n <= DENSE_EIGEN_LIMIT:
        adjacency = adjacency.astype(float)
        return float(max(np.linalg.eigvalsh(np.diag(adjacency.sum(axis=1)) - adjacency)[1], 0.0))
    from scipy.sparse.linalg import eigsh  # noqa: PLC0415 (only large fleets pay the import)

    values = eigsh(laplacian_csc(adjacency), k=2, sigma=-1e-2, which="LM", return_eigenvectors=False)
    return float(max(np.sort(values)[1], 0.0))


def laplacian_csc(adjacency: np.ndarray) -> object:
    """L = D − A as a scipy CSC matrix built from the edge list (no dense float copy of A).

    The same matrix (structure, values, sorted indices, no stored zeros) as
    ``(sparse.diags(degrees) - sparse.csr_matrix(adjacency)).tocsc()``.
    """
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
