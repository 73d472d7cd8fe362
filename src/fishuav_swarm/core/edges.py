"""Fragment edges and the reunion velocity v^b, SPEC §4.3 (4.15)/(4.16).

Agent k sees the UAVs it senses within R_s as padded arrays (B, M, ·) with a mask and their ids. Those
within R (``comm_range``) form N_k^R, used for the edge tests; those beyond R but within R_s are the
candidates of C_k. Offsets are in k's frame W (:mod:`.frame`).
"""

from __future__ import annotations

import numpy as np

from fishuav_swarm.core.frame import local_offsets as frame_offsets


def edge_flags(local_offsets: np.ndarray, near_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Front, left and right edge flags over N_k^R, SPEC §4.3; three (B,) bool arrays.

    Front: no l ∈ N_k^R with x^k_l(1) > 0; left: none with x^k_l(2) > 0; right: none with x^k_l(2) < 0.
    A node with N_k^R = ∅ is on every edge.
    """
    near = np.asarray(near_mask, dtype=bool)
    offsets = np.asarray(local_offsets, dtype=float)
    front = ~np.any(near & (offsets[..., 0] > 0.0), axis=-1)
    left = ~np.any(near & (offsets[..., 1] > 0.0), axis=-1)
    right = ~np.any(near & (offsets[..., 1] < 0.0), axis=-1)
    return front, left, right


def reunion_candidates(local_offsets: np.ndarray, far_mask: np.ndarray, front: np.ndarray, left: np.ndarray,
                       right: np.ndarray) -> np.ndarray:
    """C_k: sensed UAVs outside N_k^R in the half-space of an edge k is on, SPEC §4.3; (B, M) bool.

    l ∈ C_k iff R < ‖x_l − x_k‖ ≤ R_s (``far_mask``) and [front ∧ x^k_l(1) > 0] ∨ [left ∧ x^k_l(2) > 0]
    ∨ [right ∧ x^k_l(2) < 0].
    """
    offsets = np.asarray(local_offsets, dtype=float)
    ahead = front[:, None] & (offsets[..., 0] > 0.0)
    to_left = left[:, None] & (offsets[..., 1] > 0.0)
    to_right = right[:, None] & (offsets[..., 1] < 0.0)
    return np.asarray(far_mask, dtype=bool) & (ahead | to_left | to_right)


def reunion_velocity(position: np.ndarray, frame: np.ndarray, sensed_positions: np.ndarray,
                     sensed_ids: np.ndarray, sensed_mask: np.ndarray, comm_range: float,
                     sensing_range: float) -> np.ndarray:
    """Reunion velocity v^b = unit(x_l̂ − x_k), l̂ = argmin_{C_k} ‖x_l − x_k‖, or 0 if C_k = ∅, SPEC §4.3 (4.16).

    Exact distance ties go to the lowest id. Returns (B, 3).
    """
    offsets_world = np.asarray(sensed_positions, dtype=float) - np.asarray(position, dtype=float)[:, None, :]
    distance = np.linalg.norm(offsets_world, axis=-1)
    sensed = np.asarray(sensed_mask, dtype=bool)
    near = sensed & (distance <= comm_range)
    far = sensed & (distance > comm_range) & (distance <= sensing_range)
    offsets = frame_offsets(frame, position, sensed_positions)
    front, left, right = edge_flags(offsets, near)
    candidates = reunion_candidates(offsets, far, front, left, right)
    found = candidates.any(axis=-1)
    if not found.any():
        return np.zeros(offsets_world.shape[:1] + (3,))
    masked_distance = np.where(candidates, distance, np.inf)
    closest = masked_distance == masked_distance.min(axis=-1, keepdims=True)
    ids = np.where(candidates & closest, np.asarray(sensed_ids), np.iinfo(np.int64).max)
    chosen = np.argmin(ids, axis=-1)
    rows = np.arange(distance.shape[0])
    direction = offsets_world[rows, chosen] / np.where(found, distance[rows, chosen], 1.0)[:, None]
    return np.where(found[:, None], direction, 0.0)
