"""The local heading frame W of agent k, SPEC §4.2 (replaces the non-orthogonal (4.14)), and (4.13).

Columns of W: e1 = heading, e2 = left, e3 = e1 × e2 (up when the heading is horizontal). W is a proper
rotation, so ‖x^k_l‖ = ‖x_l − x_k‖ and handedness is kept.
"""

from __future__ import annotations

import numba
import numpy as np

MIN_NORM = 1e-3  # below it a heading candidate or a cross product counts as zero
UNIT_X = np.array([1.0, 0.0, 0.0])
UNIT_Z = np.array([0.0, 0.0, 1.0])


def heading_vector(own_velocity: np.ndarray, global_velocity: np.ndarray, position: np.ndarray,
                   food_estimate: np.ndarray) -> np.ndarray:
    """Heading h = v_k, else v^g_k, else w^f_k − x_k (first with norm > 1e-3), SPEC §4.2; (B, 3).

    If all three vanish (at rest, on the food) the heading is east (x̂), so W is always defined. (B, 3) inputs
    take one compiled pass (norms in numpy's order); :func:`heading_vector_numpy` is the oracle.
    """
    arrays = [np.asarray(a, dtype=float) for a in (own_velocity, global_velocity, position, food_estimate)]
    if any(a.ndim != 2 or a.shape != arrays[0].shape for a in arrays) or arrays[0].shape[1] != 3:
        return heading_vector_numpy(*arrays)
    return _heading_kernel(*(np.ascontiguousarray(a) for a in arrays))


def heading_vector_numpy(own_velocity: np.ndarray, global_velocity: np.ndarray, position: np.ndarray,
                         food_estimate: np.ndarray) -> np.ndarray:
    """:func:`heading_vector` with numpy (the exact oracle; any broadcastable shapes)."""
    candidates = [np.asarray(own_velocity, dtype=float), np.asarray(global_velocity, dtype=float),
                  np.asarray(food_estimate, dtype=float) - np.asarray(position, dtype=float)]
    heading = np.broadcast_to(UNIT_X, candidates[0].shape)
    for candidate in reversed(candidates):
        usable = np.linalg.norm(candidate, axis=-1) > MIN_NORM
        heading = np.where(usable[..., None], candidate, heading)
    return heading


@numba.njit(cache=True)
def _heading_kernel(own_velocity: np.ndarray, global_velocity: np.ndarray, position: np.ndarray,
                    food_estimate: np.ndarray) -> np.ndarray:
    out = np.empty(own_velocity.shape)
    for k in range(own_velocity.shape[0]):
        hx, hy, hz = 1.0, 0.0, 0.0
        for which in range(3):
            if which == 0:
                cx, cy, cz = own_velocity[k, 0], own_velocity[k, 1], own_velocity[k, 2]
            elif which == 1:
                cx, cy, cz = global_velocity[k, 0], global_velocity[k, 1], global_velocity[k, 2]
            else:
                cx = food_estimate[k, 0] - position[k, 0]
                cy = food_estimate[k, 1] - position[k, 1]
                cz = food_estimate[k, 2] - position[k, 2]
            if np.sqrt(cx * cx + cy * cy + cz * cz) > MIN_NORM:
                hx, hy, hz = cx, cy, cz
                break
        out[k, 0], out[k, 1], out[k, 2] = hx, hy, hz
    return out


def local_frame(heading: np.ndarray) -> np.ndarray:
    """W = [e1 e2 e3] (B, 3, 3) with e1 = h/‖h‖, e2 = ẑ×e1/‖ẑ×e1‖ (x̂×e1 if tiny), e3 = e1×e2, SPEC §4.2.

    The cross products by :func:`cross_rows` (bit-identical to np.cross, a fraction of its call cost);
    :func:`local_frame_numpy` is the oracle.
    """
    heading = np.asarray(heading, dtype=float)
    if heading.ndim != 2:
        return local_frame_numpy(heading)
    e1 = heading / np.linalg.norm(heading, axis=-1, keepdims=True)
    left = cross_rows(UNIT_Z_ROW, e1)
    left_norm = np.linalg.norm(left, axis=-1, keepdims=True)
    fallback = cross_rows(UNIT_X_ROW, e1)
    left = np.where(left_norm >= MIN_NORM, left, fallback)
    e2 = left / np.linalg.norm(left, axis=-1, keepdims=True)
    e3 = cross_rows(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def local_frame_numpy(heading: np.ndarray) -> np.ndarray:
    """:func:`local_frame` with np.cross (the exact oracle; any leading shape)."""
    heading = np.asarray(heading, dtype=float)
    e1 = heading / np.linalg.norm(heading, axis=-1, keepdims=True)
    left = np.cross(UNIT_Z, e1)
    left_norm = np.linalg.norm(left, axis=-1, keepdims=True)
    fallback = np.cross(UNIT_X, e1)
    left = np.where(left_norm >= MIN_NORM, left, fallback)
    e2 = left / np.linalg.norm(left, axis=-1, keepdims=True)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


UNIT_X_ROW, UNIT_Z_ROW = UNIT_X[None, :], UNIT_Z[None, :]


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of (B, 3) or (1, 3) arrays (a (1, 3) row is used for every row): np.cross's products and
    differences in its order (a1 b2 − a2 b1, a2 b0 − a0 b2, a0 b1 − a1 b0), so bit-identical to it."""
    return _cross_rows(np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float))


@numba.njit(cache=True)
def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    rows = max(a.shape[0], b.shape[0])
    out = np.empty((rows, 3))
    for k in range(rows):
        i = 0 if a.shape[0] == 1 else k
        j = 0 if b.shape[0] == 1 else k
        x0, x1, x2, y0, y1, y2 = a[i, 0], a[i, 1], a[i, 2], b[j, 0], b[j, 1], b[j, 2]
        out[k, 0] = x1 * y2 - x2 * y1
        out[k, 1] = x2 * y0 - x0 * y2
        out[k, 2] = x0 * y1 - x1 * y0
    return out


def local_offsets(frame: np.ndarray, position: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Offsets in k's frame x^k_l = Wᵀ(x_l − x_k), SPEC §4.2 (4.13); others (B, M, 3) -> (B, M, 3)."""
    offsets = np.asarray(others, dtype=float) - np.asarray(position, dtype=float)[:, None, :]
    return np.einsum("bji,bmj->bmi", np.asarray(frame, dtype=float), offsets)
