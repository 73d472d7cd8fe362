"""λ₂ for large fleets: the sparse shift-invert path agrees with the dense eigensolver."""

from __future__ import annotations

import numpy as np
import pytest

from fishuav_swarm.core import graph, lattice


@pytest.mark.parametrize("n", [216, 400])
def test_sparse_algebraic_connectivity_matches_dense(n):
    positions = lattice.initial_positions(n, 6.0, 0.3, seed=1)
    adjacency = graph.diffusion_graph(positions, 9.0, 3)
    assert n > graph.DENSE_EIGEN_LIMIT
    laplacian = np.diag(adjacency.sum(axis=1)) - adjacency.astype(float)
    dense = np.linalg.eigvalsh(laplacian)[1]
    assert dense > 1e-3  # the lattice graph is connected
    assert graph.algebraic_connectivity(adjacency) == pytest.approx(dense, rel=1e-9)


def test_disconnected_large_graph_has_zero_connectivity():
    positions = np.concatenate([lattice.initial_positions(100, 6.0, 0.3, seed=2),
                                lattice.initial_positions(100, 6.0, 0.3, seed=3) + 500.0])
    adjacency = graph.diffusion_graph(positions, 9.0, 3)
    assert graph.algebraic_connectivity(adjacency) == pytest.approx(0.0, abs=1e-9)
