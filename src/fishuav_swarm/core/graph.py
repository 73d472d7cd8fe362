"""The radio model: diffusion graph, range sets and padded neighbour lists, SPEC §3.5.

Unlike the per-agent rules, these functions take the whole fleet: a world/radio node (or the reference
engine) calls them with the positions of the UAVs still alive, ordered by id, and hands each agent its rows.
Row order = the caller's order, which is also the tie-break order.
"""

from __future__ import annotations

import numpy as np


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """Euclidean distance matrix (N, N) of positions (N, 3)."""
    positions = np.asarray(positions, dtype=float)
    return np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)


def within_range(positions: np.ndarray, radius: float) -> np.ndarray:
    """Range set {l ≠ k : ‖x_l − x_k‖ ≤ radius} as a symmetric (N, N) bool matrix, SPEC §3.5 (N_k^R)."""
    inside = pairwise_distances(positions) <= radius
    np.fill_diagonal(inside, False)
    return inside


def diffusion_graph(positions: np.ndarray, comm_range: float, max_neighbors: int) -> np.ndarray:
    """Greedy degree-bounded symmetric graph within R, SPEC §3.5; (N, N) bool adjacency without self-loops.

    Pairs within ``comm_range`` are taken by increasing distance (exact ties by (i, j), i < j) and linked
    when both endpoints still have fewer than ``max_neighbors`` links.
    """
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


def padded_rows(adjacency: np.ndarray, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour indices of every row, ascending, padded: ``(indices (N, K) int, mask (N, K) bool)``.

    Padding slots hold index 0 with mask False. ``width`` defaults to the largest row count (at least 1).
    """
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
    adjacency = np.asarray(adjacency, dtype=float)
    n = adjacency.shape[0]
    if n < 2:
        return 0.0
    degrees = adjacency.sum(axis=1)
    if n <= DENSE_EIGEN_LIMIT:
        return float(max(np.linalg.eigvalsh(np.diag(degrees) - adjacency)[1], 0.0))
    from scipy import sparse  # noqa: PLC0415 (only large fleets pay the import)
    from scipy.sparse.linalg import eigsh  # noqa: PLC0415

    laplacian = (sparse.diags(degrees) - sparse.csr_matrix(adjacency)).tocsc()
    values = eigsh(laplacian, k=2, sigma=-1e-2, which="LM", return_eigenvectors=False)
    return float(max(np.sort(values)[1], 0.0))
