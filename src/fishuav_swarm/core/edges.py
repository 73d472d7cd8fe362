"""Fragment edges and the reunion velocity v^b, SPEC §4.3 (4.15)/(4.16).

Agent k sees the UAVs it senses within R_s as padded arrays (B, M, ·) with a mask and their ids. Those
within R (``comm_range``) form N_k^R, used for the edge tests; those beyond R but within R_s are the
candidates of C_k. Offsets are in k's frame W (:mod:`.frame`).
"""

from __future__ import annotations

import numba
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

    Exact distance ties go to the lowest id. Padded inputs (B, M, ·); returns (B, 3). The padded slots are
    the pool of :func:`reunion_velocity_rows` (slot (b, m) is pool row b·M + m), so both give the same bits.
    """
    position = np.ascontiguousarray(position, dtype=float)
    sensed_positions = np.asarray(sensed_positions, dtype=float)
    batch = position.shape[0]
    slots = sensed_positions.shape[1] if sensed_positions.ndim == 3 else 0
    if slots == 0:
        return np.zeros((batch, 3))
    ids = np.broadcast_to(np.asarray(sensed_ids), (batch, slots)).astype(np.int64)
    mask = np.broadcast_to(np.asarray(sensed_mask, dtype=bool), (batch, slots))
    rows = np.arange(batch * slots, dtype=np.int64).reshape(batch, slots)
    return reunion_velocity_rows(position, frame, np.broadcast_to(sensed_positions, (batch, slots, 3)).reshape(-1, 3),
                                 ids.reshape(-1), rows, mask, comm_range, sensing_range)


def reunion_velocity_rows(position: np.ndarray, frame: np.ndarray, pool_positions: np.ndarray, pool_ids: np.ndarray,
                          rows: np.ndarray, mask: np.ndarray, comm_range: float, sensing_range: float) -> np.ndarray:
    """:func:`reunion_velocity`, SPEC §4.3 (4.15)/(4.16), with the sensed UAVs as rows of a pool.

    Slot (b, m) of agent b is UAV ``rows[b, m]`` of ``pool_positions`` (P, 3) / ``pool_ids`` (P,), used where
    ``mask[b, m]``; the reference engine passes the fleet arrays and its (N, M) sensed rows, so nothing is
    gathered. One compiled pass over the slots with the operations of :func:`reunion_velocity_dense` (edge
    flags (4.15) and C_k as in :func:`edge_flags`, :func:`reunion_candidates`): bit-identical.
    """
    position = np.ascontiguousarray(position, dtype=float)
    batch = position.shape[0]
    rows = np.asarray(rows, dtype=np.int64)
    if rows.ndim != 2 or rows.shape[1] == 0:
        return np.zeros((batch, 3))
    frame = np.broadcast_to(np.asarray(frame, dtype=float), (batch, 3, 3))
    shape = (batch, rows.shape[1])
    return _reunion_kernel(position, np.ascontiguousarray(frame),
                           np.ascontiguousarray(np.asarray(pool_positions, dtype=float).reshape(-1, 3)),
                           np.ascontiguousarray(np.asarray(pool_ids).reshape(-1), dtype=np.int64),
                           np.ascontiguousarray(np.broadcast_to(rows, shape)),
                           np.ascontiguousarray(np.broadcast_to(np.asarray(mask, dtype=bool), shape)),
                           float(comm_range), float(sensing_range))


@numba.njit(cache=True, inline="always")
def _slot_offset(position: np.ndarray, frame: np.ndarray, pool_positions: np.ndarray, b: int,
                 row: int) -> tuple[float, float, float, float, float, float]:
    """Offset x_l − x_k of pool row ``row`` from agent b, its length, and x^k_l = Wᵀ(x_l − x_k) components 1
    and 2 (ahead, side), summed in einsum's order."""
    ox = pool_positions[row, 0] - position[b, 0]
    oy = pool_positions[row, 1] - position[b, 1]
    oz = pool_positions[row, 2] - position[b, 2]
    ahead = frame[b, 0, 0] * ox + frame[b, 1, 0] * oy + frame[b, 2, 0] * oz
    side = frame[b, 0, 1] * ox + frame[b, 1, 1] * oy + frame[b, 2, 1] * oz
    return ox, oy, oz, np.sqrt(ox * ox + oy * oy + oz * oz), ahead, side


@numba.njit(cache=True)
def _reunion_kernel(position: np.ndarray, frame: np.ndarray, pool_positions: np.ndarray, pool_ids: np.ndarray,
                    rows: np.ndarray, mask: np.ndarray, comm_range: float, sensing_range: float) -> np.ndarray:
    """Pass 1: edge flags over the slots within R (stops once k is on no edge: C_k = ∅, v^b = 0); pass 2 (only
    on an edge): the closest candidate beyond R, offsets recomputed with the same operations."""
    batch, slots = mask.shape
    result = np.zeros((batch, 3))
    for b in range(batch):
        front = left = right = True
        for m in range(slots):
            if not mask[b, m]:
                continue
            ox, oy, oz, d, ahead, side = _slot_offset(position, frame, pool_positions, b, rows[b, m])
            if d <= comm_range:
                if ahead > 0.0:
                    front = False
                if side > 0.0:
                    left = False
                if side < 0.0:
                    right = False
                if not (front or left or right):
                    break
        if not (front or left or right):
            continue
        best = -1
        best_distance = 0.0
        best_x = best_y = best_z = 0.0
        for m in range(slots):
            if not mask[b, m]:
                continue
            row = rows[b, m]
            ox, oy, oz, d, ahead, side = _slot_offset(position, frame, pool_positions, b, row)
            if not (d > comm_range and d <= sensing_range):
                continue
            if not ((front and ahead > 0.0) or (left and side > 0.0) or (right and side < 0.0)):
                continue
            if best < 0 or d < best_distance or (d == best_distance and pool_ids[row] < pool_ids[rows[b, best]]):
                best, best_distance = m, d
                best_x, best_y, best_z = ox, oy, oz
        if best >= 0:
            result[b, 0] = best_x / best_distance
            result[b, 1] = best_y / best_distance
            result[b, 2] = best_z / best_distance
    return result


def reunion_velocity_dense(position: np.ndarray, frame: np.ndarray, sensed_positions: np.ndarray,
                     sensed_ids: np.ndarray, sensed_mask: np.ndarray, comm_range: float,
                     sensing_range: float) -> np.ndarray:
    """:func:`reunion_velocity` with padded numpy arrays (the exact oracle of the compiled kernel)."""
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
