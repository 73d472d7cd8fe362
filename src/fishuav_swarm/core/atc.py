"""Simplified adapt-then-combine diffusion, SPEC §3.2 (4.27)–(4.31) and §3.3 (4.23)/(4.33).

Batched over agents: own quantities are (B, 3); neighbour intermediates are padded (B, K, 3) with a
boolean mask (B, K); weights are (B, 1 + K) from :mod:`.weights` (column 0 = own weight a_kk).
"""

from __future__ import annotations

import numpy as np


def adapt_step(previous_estimate: np.ndarray, measurement: np.ndarray, step_size: float) -> np.ndarray:
    """ATC adapt step ψ = (1 − μ) w_{i−1} + μ s, SPEC §3.2 (4.30)."""
    return (1.0 - step_size) * np.asarray(previous_estimate, dtype=float) + step_size * np.asarray(
        measurement, dtype=float)


def combine_step(own_intermediate: np.ndarray, neighbor_intermediates: np.ndarray, weights: np.ndarray,
                 neighbor_mask: np.ndarray) -> np.ndarray:
    """ATC combine step w_k = Σ_{l∈N_k} a_lk ψ_l, SPEC §3.2 (4.30); (B, 3)."""
    weights = np.asarray(weights, dtype=float)
    mask = np.asarray(neighbor_mask, dtype=bool)
    neighbor_weights = np.where(mask, weights[:, 1:], 0.0)
    neighbors = np.where(mask[..., None], np.asarray(neighbor_intermediates, dtype=float), 0.0)
    own = weights[:, :1] * np.asarray(own_intermediate, dtype=float)
    return own + (neighbor_weights[..., None] * neighbors).sum(axis=1)


def combine_many(own_intermediates: np.ndarray, neighbor_intermediates: np.ndarray, weights: np.ndarray,
                 neighbor_mask: np.ndarray) -> np.ndarray:
    """:func:`combine_step` for S quantities sharing one set of weights (the K attackers' ψ^p, SPEC §8.3):
    own (B, S, 3), neighbours (B, L, S, 3); (B, S, 3), element by element the same sums in the same order."""
    weights = np.asarray(weights, dtype=float)
    mask = np.asarray(neighbor_mask, dtype=bool)
    neighbor_weights = np.where(mask, weights[:, 1:], 0.0)
    neighbors = np.where(mask[..., None, None], np.asarray(neighbor_intermediates, dtype=float), 0.0)
    own = weights[:, :1, None] * np.asarray(own_intermediates, dtype=float)
    return own + (neighbor_weights[..., None, None] * neighbors).sum(axis=1)


def initial_estimate(first_measurement: np.ndarray) -> np.ndarray:
    """Initial estimate w_{k,0} = s_{k,0}, SPEC §3.2."""
    return np.array(first_measurement, dtype=float, copy=True)


def attacker_velocity_estimate(attacker_estimate: np.ndarray, previous_attacker_estimate: np.ndarray,
                               dt: float) -> np.ndarray:
    """Attacker velocity v^p_{k,i} = (w^p_{k,i} − w^p_{k,i−1})/Δt, SPEC §3.2 (4.31)."""
    return (np.asarray(attacker_estimate, dtype=float) - np.asarray(previous_attacker_estimate, dtype=float)) / dt


def global_velocity_adapt(previous_global_velocity: np.ndarray, own_velocity: np.ndarray,
                          step_size: float) -> np.ndarray:
    """v^g adapt step ψ^v = (1 − μ_v) v^g_{k,i−1} + μ_v v_{k,i}, SPEC §3.3 (4.33).

    The same convex update as :func:`adapt_step`; v_{k,i} is the agent's own commanded velocity.
    Combine with :func:`combine_step` over the neighbours' ψ^v_l (SPEC §3.3: (4.33)'s ψ_k is a typo).
    """
    return adapt_step(previous_global_velocity, own_velocity, step_size)


def noncooperative_step(previous_estimate: np.ndarray, measurement: np.ndarray, step_size: float) -> np.ndarray:
    """Non-cooperative baseline w_{k,i} = (1 − μ) w_{k,i−1} + μ s_{k,i} (adapt only), SPEC §6.5."""
    return adapt_step(previous_estimate, measurement, step_size)


def gated_neighbors(own_intermediate: np.ndarray, neighbor_intermediates: np.ndarray, neighbor_mask: np.ndarray,
                    position: np.ndarray, sigma_direction: float, sigma_range: float,
                    gate_sigmas: float) -> np.ndarray:
    """Resilient combine (X, issue 'faults'): keep only neighbours whose ψ_l lies within a gate of the own ψ_k.

    The gate is ``gate_sigmas`` times the measurement spread σ_s = sqrt(3 d² σ_u² + σ_d²) (SPEC §5, tr Cov(s)),
    with d = ‖ψ_k − x_k‖ the agent's own estimate of its distance to the source. Honest neighbours'
    intermediates differ by about μ σ_s; a neighbour broadcasting a location more than the gate away is left out
    of this step's combine (its weight is renormalised away, SPEC §3.4). Returns the gated mask (B, K).
    """
    own = np.asarray(own_intermediate, dtype=float)
    distance = np.linalg.norm(own - np.asarray(position, dtype=float), axis=-1)
    spread = np.sqrt(3.0 * distance ** 2 * sigma_direction ** 2 + sigma_range ** 2)
    offsets = np.linalg.norm(np.asarray(neighbor_intermediates, dtype=float) - own[:, None, :], axis=-1)
    return np.asarray(neighbor_mask, dtype=bool) & (offsets <= gate_sigmas * spread[:, None])
