"""Cohesion term δ, SPEC §4.4 (corrects (4.18)–(4.19)).

Over the diffusion neighbours N_k \\ {k} (padded (B, K, 3) with a mask (B, K)). δ is in metres: it attracts
beyond r and repels inside it; multiplied by γ in (4.24), a pair's spacing error evolves as e <- (1 − 2γΔt)e.
"""

from __future__ import annotations

import numpy as np


def cohesion_term(position: np.ndarray, neighbor_positions: np.ndarray, neighbor_mask: np.ndarray,
                  ideal_distance: float) -> np.ndarray:
    """Cohesion δ_k = mean_{l∈N_k\\k} (1 − r/‖x_l − x_k‖)(x_l − x_k), SPEC §4.4; (B, 3), 0 with no neighbours.

    A neighbour at the same position as k contributes 0 (its direction is undefined).
    """
    mask = np.asarray(neighbor_mask, dtype=bool)
    offsets = np.asarray(neighbor_positions, dtype=float) - np.asarray(position, dtype=float)[:, None, :]
    distance = np.linalg.norm(offsets, axis=-1)
    gain = np.where(mask & (distance > 0.0), 1.0 - ideal_distance / np.where(distance > 0.0, distance, 1.0), 0.0)
    count = mask.sum(axis=-1)
    total = (gain[..., None] * offsets).sum(axis=1)
    return total / np.maximum(count, 1)[:, None]
