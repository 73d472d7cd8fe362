"""Velocity combination (4.24)/(4.25), the v_max clip (SPEC §4.5) and the separation guard (SPEC §4.5b).

Batched: velocities (B, 3); the guard sees every UAV the agent senses within R_s, padded (B, M, 3) + mask.
"""

from __future__ import annotations

import numba
import numpy as np

MIN_PREDICTED_DISTANCE = 0.05  # m, floor of d̂ in the separation guard (SPEC §4.5b)


def switching_indicator(v_avoid: np.ndarray, v_reunion: np.ndarray) -> np.ndarray:
    """Switch I = 0 if v^a = v^b = 0, else 1, SPEC §4.5 (4.25); (B,) float."""
    active = np.any(np.asarray(v_avoid) != 0.0, axis=-1) | np.any(np.asarray(v_reunion) != 0.0, axis=-1)
    return active.astype(float)


def combined_velocity(v_avoid: np.ndarray, v_reunion: np.ndarray, v_global: np.ndarray, cohesion: np.ndarray,
                      alpha: float, beta: float, gamma: float, lambda_: float) -> np.ndarray:
    """v = λI(αv^a + βv^b) + (1 − λI)v^g + γδ, SPEC §4.5 (4.24); (B, 3), before the v_max clip."""
    share = lambda_ * switching_indicator(v_avoid, v_reunion)[:, None]
    return (share * (alpha * np.asarray(v_avoid, dtype=float) + beta * np.asarray(v_reunion, dtype=float))
            + (1.0 - share) * np.asarray(v_global, dtype=float) + gamma * np.asarray(cohesion, dtype=float))


def clip_speed(velocity: np.ndarray, v_max: float) -> np.ndarray:
    """Scale v to v_max when ‖v‖ > v_max, SPEC §4.5; (B, 3).

    (B, 3) rows by one compiled pass (‖v‖ with numpy's order: squares summed x, y, z); :func:`clip_speed_numpy`
    is the oracle and handles other shapes.
    """
    velocity = np.asarray(velocity, dtype=float)
    if velocity.ndim != 2 or velocity.shape[1] != 3:
        return clip_speed_numpy(velocity, v_max)
    return _clip_speed_kernel(np.ascontiguousarray(velocity), float(v_max))


def clip_speed_numpy(velocity: np.ndarray, v_max: float) -> np.ndarray:
    """:func:`clip_speed` with numpy (the exact oracle; any leading shape)."""
    velocity = np.asarray(velocity, dtype=float)
    speed = np.linalg.norm(velocity, axis=-1, keepdims=True)
    return np.where(speed > v_max, velocity * (v_max / np.where(speed > 0.0, speed, 1.0)), velocity)


@numba.njit(cache=True)
def _clip_speed_kernel(velocity: np.ndarray, v_max: float) -> np.ndarray:
    out = np.empty(velocity.shape)
    for k in range(velocity.shape[0]):
        vx, vy, vz = velocity[k, 0], velocity[k, 1], velocity[k, 2]
        speed = np.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > v_max:
            factor = v_max / (speed if speed > 0.0 else 1.0)
            vx, vy, vz = vx * factor, vy * factor, vz * factor
        out[k, 0], out[k, 1], out[k, 2] = vx, vy, vz
    return out


def separation_guard(velocity: np.ndarray, position: np.ndarray, own_velocity: np.ndarray,
                     sensed_positions: np.ndarray, sensed_velocities: np.ndarray, sensed_mask: np.ndarray,
                     safe_distance: float, gain: float, horizon: float, v_max: float) -> np.ndarray:
    """Separation guard v <- clip(v + k_sep Σ_{d̂ < r_safe} (r_safe/d̂ − 1)(x̂_k − x̂_l)), SPEC §4.5b; (B, 3).

    Predicted positions x̂ = x + τ v use the current (measured) velocities of k and of each sensed l;
    d̂ = ‖x̂_k − x̂_l‖ is floored at 0.05 m. Padded inputs (B, M, ·): the slots are the pool of
    :func:`separation_guard_rows` (slot (b, m) is pool row b·M + m), so both give the same bits.
    """
    position = np.asarray(position, dtype=float)
    batch = position.shape[0]
    sensed_positions = np.asarray(sensed_positions, dtype=float)
    slots = sensed_positions.shape[1] if sensed_positions.ndim == 3 else 0
    shape = (batch, slots, 3)
    rows = np.arange(batch * slots, dtype=np.int64).reshape(batch, slots)
    return separation_guard_rows(velocity, position, own_velocity,
                                 np.broadcast_to(sensed_positions, shape).reshape(-1, 3),
                                 np.broadcast_to(np.asarray(sensed_velocities, dtype=float), shape).reshape(-1, 3),
                                 rows, np.broadcast_to(np.asarray(sensed_mask, dtype=bool), shape[:2]),
                                 safe_distance, gain, horizon, v_max)


def separation_guard_rows(velocity: np.ndarray, position: np.ndarray, own_velocity: np.ndarray,
                          pool_positions: np.ndarray, pool_velocities: np.ndarray, rows: np.ndarray,
                          mask: np.ndarray, safe_distance: float, gain: float, horizon: float,
                          v_max: float) -> np.ndarray:
    """:func:`separation_guard`, SPEC §4.5b, with the sensed UAVs as rows of a pool.

    Slot (b, m) of agent b is UAV ``rows[b, m]`` of ``pool_positions`` / ``pool_velocities`` (P, 3), used
    where ``mask[b, m]``. The sum is one compiled pass over the slots in slot order with the operations of
    :func:`separation_guard_dense` (bit-identical).
    """
    position = np.asarray(position, dtype=float)
    batch = position.shape[0]
    rows = np.asarray(rows, dtype=np.int64).reshape(batch, -1)
    shape = rows.shape
    push = _separation_push_kernel(
        np.ascontiguousarray(np.broadcast_to(position, (batch, 3))),
        np.ascontiguousarray(np.broadcast_to(np.asarray(own_velocity, dtype=float), (batch, 3))),
        np.ascontiguousarray(np.asarray(pool_positions, dtype=float).reshape(-1, 3)),
        np.ascontiguousarray(np.asarray(pool_velocities, dtype=float).reshape(-1, 3)),
        np.ascontiguousarray(rows),
        np.ascontiguousarray(np.broadcast_to(np.asarray(mask, dtype=bool), shape)),
        float(safe_distance), float(horizon))
    return clip_speed(np.asarray(velocity, dtype=float) + gain * push, v_max)


@numba.njit(cache=True)
def _separation_push_kernel(position: np.ndarray, own_velocity: np.ndarray, pool_positions: np.ndarray,
                            pool_velocities: np.ndarray, rows: np.ndarray, mask: np.ndarray, safe_distance: float,
                            horizon: float) -> np.ndarray:
    """Σ_l (r_safe/d̂ − 1)(x̂_k − x̂_l) over the close sensed slots, (B, 3); the terms left out are exact zeros."""
    batch, slots = mask.shape
    total = np.zeros((batch, 3))
    predicted = np.empty(pool_positions.shape)  # x̂_l = x_l + τ v_l, once per pool row
    for row in range(pool_positions.shape[0]):
        for c in range(3):
            predicted[row, c] = pool_positions[row, c] + horizon * pool_velocities[row, c]
    for b in range(batch):
        sx = position[b, 0] + horizon * own_velocity[b, 0]
        sy = position[b, 1] + horizon * own_velocity[b, 1]
        sz = position[b, 2] + horizon * own_velocity[b, 2]
        for m in range(slots):
            if not mask[b, m]:
                continue
            row = rows[b, m]
            ax = sx - predicted[row, 0]
            ay = sy - predicted[row, 1]
            az = sz - predicted[row, 2]
            distance = np.sqrt(ax * ax + ay * ay + az * az)
            if distance < MIN_PREDICTED_DISTANCE:
                distance = MIN_PREDICTED_DISTANCE
            if distance < safe_distance:
                push = safe_distance / distance - 1.0
                total[b, 0] += push * ax
                total[b, 1] += push * ay
                total[b, 2] += push * az
    return total


def separation_guard_dense(velocity: np.ndarray, position: np.ndarray, own_velocity: np.ndarray,
                     sensed_positions: np.ndarray, sensed_velocities: np.ndarray, sensed_mask: np.ndarray,
                     safe_distance: float, gain: float, horizon: float, v_max: float) -> np.ndarray:
    """:func:`separation_guard` with padded numpy arrays (the exact oracle of the compiled kernel)."""
    predicted_self = np.asarray(position, dtype=float) + horizon * np.asarray(own_velocity, dtype=float)
    predicted_others = (np.asarray(sensed_positions, dtype=float)
                        + horizon * np.asarray(sensed_velocities, dtype=float))
    away = predicted_self[:, None, :] - predicted_others
    distance = np.maximum(np.linalg.norm(away, axis=-1), MIN_PREDICTED_DISTANCE)
    close = np.asarray(sensed_mask, dtype=bool) & (distance < safe_distance)
    push = np.where(close, safe_distance / distance - 1.0, 0.0)
    return clip_speed(np.asarray(velocity, dtype=float) + gain * (push[..., None] * away).sum(axis=1), v_max)
