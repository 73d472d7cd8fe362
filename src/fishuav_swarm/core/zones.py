"""Attacker zones I–IV and the avoidance velocity v^a, SPEC §4.1 (4.9)–(4.12), for K attackers §8.3.

All from agent k's own estimates: ρ = ‖x_k − w^p_k‖. Boundaries: Zone I is ρ > 2 r_p strictly, Zone IV is
ρ < r_p strictly, so ρ = 2 r_p and ρ = r_p both fall in the band between (II or III); the Zone-IV velocity
is 0 at ρ = r_p, so v^a is continuous there. Without an attacker every agent is in Zone I.
"""

from __future__ import annotations

import numpy as np

ZONE_I = 1  # attacker far: forage
ZONE_II = 2  # attacker approaching, r_p <= rho <= 2 r_p: hold (v^a = 0)
ZONE_III = 3  # attacker receding, r_p <= rho <= 2 r_p: move against its velocity
ZONE_IV = 4  # attacker within r_p: flee
ATTACKER_AT_REST_SPEED = 1e-3  # m/s; at or below it the attacker counts as approaching (Zone II)


def attacker_zone(position: np.ndarray, attacker_estimate: np.ndarray | None,
                  attacker_velocity: np.ndarray | None, attacker_radius: float) -> np.ndarray:
    """Zone I–IV of each agent, SPEC §4.1; (B,) int (ZONE_I..ZONE_IV).

    II (approaching) when (v^p)ᵀ(x − w^p) > 0 or ‖v^p‖ ≤ 1e-3 (conservative); III otherwise.
    ``attacker_estimate is None`` means there is no attacker: Zone I.
    """
    position = np.asarray(position, dtype=float)
    if attacker_estimate is None:
        return np.full(position.shape[0], ZONE_I, dtype=np.int64)
    away = position - np.asarray(attacker_estimate, dtype=float)
    rho = np.linalg.norm(away, axis=-1)
    v_p = np.asarray(attacker_velocity, dtype=float)
    approaching = (np.einsum("bj,bj->b", v_p, away) > 0.0) | (
        np.linalg.norm(v_p, axis=-1) <= ATTACKER_AT_REST_SPEED)
    band = np.where(approaching, ZONE_II, ZONE_III)
    return np.where(rho > 2.0 * attacker_radius, ZONE_I,
                    np.where(rho < attacker_radius, ZONE_IV, band)).astype(np.int64)


def foraging_velocity(position: np.ndarray, food_estimate: np.ndarray, arrival_radius: float) -> np.ndarray:
    """Zone-I velocity v^a = (w^f − x)/max(‖w^f − x‖, r_arr), SPEC §4.1 (4.9) with r_arr; (B, 3).

    Unit speed beyond r_arr, slowing linearly to 0 at the food; r_arr = 0 gives the thesis's unit vector.
    """
    offset = np.asarray(food_estimate, dtype=float) - np.asarray(position, dtype=float)
    scale = np.maximum(np.linalg.norm(offset, axis=-1), arrival_radius)
    return offset / np.where(scale > 0.0, scale, 1.0)[..., None]


def receding_velocity(attacker_velocity: np.ndarray) -> np.ndarray:
    """Zone-III velocity v^a = −v^p/‖v^p‖, SPEC §4.1 (4.11); (B, 3), 0 where v^p = 0."""
    v_p = np.asarray(attacker_velocity, dtype=float)
    speed = np.linalg.norm(v_p, axis=-1)
    return -v_p / np.where(speed > 0.0, speed, 1.0)[..., None]


def fleeing_velocity(position: np.ndarray, attacker_estimate: np.ndarray, attacker_radius: float) -> np.ndarray:
    """Zone-IV velocity v^a = (r_p/ρ − 1)(x − w^p), SPEC §4.1 (4.12); (B, 3), 0 where ρ = 0."""
    away = np.asarray(position, dtype=float) - np.asarray(attacker_estimate, dtype=float)
    rho = np.linalg.norm(away, axis=-1)
    gain = np.where(rho > 0.0, attacker_radius / np.where(rho > 0.0, rho, 1.0) - 1.0, 0.0)
    return gain[..., None] * away


def avoidance_velocity(zone: np.ndarray, position: np.ndarray, food_estimate: np.ndarray,
                       attacker_estimate: np.ndarray | None, attacker_velocity: np.ndarray | None,
                       attacker_radius: float, arrival_radius: float) -> np.ndarray:
    """Avoidance velocity v^a of each agent's zone, SPEC §4.1 (4.9)–(4.12); (B, 3)."""
    zone = np.asarray(zone)[..., None]
    v_a = np.where(zone == ZONE_I, foraging_velocity(position, food_estimate, arrival_radius), 0.0)
    if attacker_estimate is None:
        return v_a
    v_a = np.where(zone == ZONE_III, receding_velocity(attacker_velocity), v_a)
    return np.where(zone == ZONE_IV, fleeing_velocity(position, attacker_estimate, attacker_radius), v_a)


def nearest_attacker(position: np.ndarray, attacker_estimates: np.ndarray) -> np.ndarray:
    """j* = argmin_j ρ_j, ρ_j = ‖x_k − w^{p_j}_k‖, SPEC §8.3; (B,) int (exact ties: the lowest j)."""
    away = np.asarray(position, dtype=float)[:, None, :] - np.asarray(attacker_estimates, dtype=float)
    return np.argmin(np.linalg.norm(away, axis=-1), axis=1)


def pack_fleeing_velocity(position: np.ndarray, attacker_estimates: np.ndarray, attacker_radius: float) -> np.ndarray:
    """Zone-IV velocity with K attackers v^a = Σ_{j: ρ_j < r_p} (r_p/ρ_j − 1)(x − w^{p_j}), SPEC §8.3; (B, 3)."""
    away = np.asarray(position, dtype=float)[:, None, :] - np.asarray(attacker_estimates, dtype=float)
    rho = np.linalg.norm(away, axis=-1)
    gain = np.where((rho > 0.0) & (rho < attacker_radius), attacker_radius / np.where(rho > 0.0, rho, 1.0) - 1.0, 0.0)
    return (gain[..., None] * away).sum(axis=1)


def pack_avoidance(position: np.ndarray, food_estimate: np.ndarray, attacker_estimates: np.ndarray | None,
                   attacker_velocities: np.ndarray, attacker_radius: float,
                   arrival_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Zone and v^a of each agent with K estimated attackers (B, K, 3), SPEC §8.3; ``(zone (B,), v^a (B, 3))``.

    Zones I–III are §4.1's with the nearest estimated attacker j*; Zone IV (some ρ_j < r_p, so ρ_{j*} < r_p)
    flees every attacker within r_p (:func:`pack_fleeing_velocity`). K = 1 is §4.1 exactly; None: no attacker.
    """
    position = np.asarray(position, dtype=float)
    if attacker_estimates is None:
        zone = attacker_zone(position, None, None, attacker_radius)
        return zone, avoidance_velocity(zone, position, food_estimate, None, None, attacker_radius, arrival_radius)
    estimates = np.asarray(attacker_estimates, dtype=float)
    velocities = np.asarray(attacker_velocities, dtype=float)
    if estimates.shape[1] == 1:  # the thesis's one attacker, (4.9)–(4.12) as printed
        zone = attacker_zone(position, estimates[:, 0], velocities[:, 0], attacker_radius)
        return zone, avoidance_velocity(zone, position, food_estimate, estimates[:, 0], velocities[:, 0],
                                        attacker_radius, arrival_radius)
    rows = np.arange(position.shape[0])
    nearest = nearest_attacker(position, estimates)
    estimate, velocity = estimates[rows, nearest], velocities[rows, nearest]
    zone = attacker_zone(position, estimate, velocity, attacker_radius)
    v_a = avoidance_velocity(zone, position, food_estimate, estimate, velocity, attacker_radius, arrival_radius)
    flee = pack_fleeing_velocity(position, estimates, attacker_radius)
    return zone, np.where((zone == ZONE_IV)[:, None], flee, v_a)
