"""The local heading frame W of agent k, SPEC §4.2 (replaces the non-orthogonal (4.14)), and (4.13).

Columns of W: e1 = heading, e2 = left, e3 = e1 × e2 (up when the heading is horizontal). W is a proper
rotation, so ‖x^k_l‖ = ‖x_l − x_k‖ and handedness is kept.
"""

from __future__ import annotations

import numpy as np

MIN_NORM = 1e-3  # below it a heading candidate or a cross product counts as zero
UNIT_X = np.array([1.0, 0.0, 0.0])
UNIT_Z = np.array([0.0, 0.0, 1.0])


def heading_vector(own_velocity: np.ndarray, global_velocity: np.ndarray, position: np.ndarray,
                   food_estimate: np.ndarray) -> np.ndarray:
    """Heading h = v_k, else v^g_k, else w^f_k − x_k (first with norm > 1e-3), SPEC §4.2; (B, 3).

    If all three vanish (at rest, on the food) the heading is east (x̂), so W is always defined.
    """
    candidates = [np.asarray(own_velocity, dtype=float), np.asarray(global_velocity, dtype=float),
                  np.asarray(food_estimate, dtype=float) - np.asarray(position, dtype=float)]
    heading = np.broadcast_to(UNIT_X, candidates[0].shape)
    for candidate in reversed(candidates):
        usable = np.linalg.norm(candidate, axis=-1) > MIN_NORM
        heading = np.where(usable[..., None], candidate, heading)
    return heading


def local_frame(heading: np.ndarray) -> np.ndarray:
    """W = [e1 e2 e3] (B, 3, 3) with e1 = h/‖h‖, e2 = ẑ×e1/‖ẑ×e1‖ (x̂×e1 if tiny), e3 = e1×e2, SPEC §4.2."""
    heading = np.asarray(heading, dtype=float)
    e1 = heading / np.linalg.norm(heading, axis=-1, keepdims=True)
    left = np.cross(UNIT_Z, e1)
    left_norm = np.linalg.norm(left, axis=-1, keepdims=True)
    fallback = np.cross(UNIT_X, e1)
    left = np.where(left_norm >= MIN_NORM, left, fallback)
    e2 = left / np.linalg.norm(left, axis=-1, keepdims=True)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def local_offsets(frame: np.ndarray, position: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Offsets in k's frame x^k_l = Wᵀ(x_l − x_k), SPEC §4.2 (4.13); others (B, M, 3) -> (B, M, 3)."""
    offsets = np.asarray(others, dtype=float) - np.asarray(position, dtype=float)[:, None, :]
    return np.einsum("bji,bmj->bmi", np.asarray(frame, dtype=float), offsets)
