"""Combination weights a_lk, SPEC §3.4 (4.3), computed locally by agent k.

Agent k knows its own degree n_k and, from their payloads, its neighbours' degrees n_l; a degree counts the
node itself (n = |N| = 1 + links). Inputs are batched: ``own_degree`` (B,), ``neighbor_degrees`` (B, K) and
``neighbor_mask`` (B, K) for padded neighbour slots. The result is (B, 1 + K): column 0 is a_kk, columns
1..K are a_lk for the neighbour slots (0 where masked), and every row sums to 1.

An own degree smaller than 1 + the number of neighbours present (a stale count) is raised to it, so the
weights stay non-negative.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _degrees(own_degree: np.ndarray, neighbor_degrees: np.ndarray,
             neighbor_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mask = np.asarray(neighbor_mask, dtype=bool)
    present = mask.sum(axis=-1)
    n_k = np.maximum(np.asarray(own_degree, dtype=float), 1.0 + present)
    n_l = np.where(mask, np.asarray(neighbor_degrees, dtype=float), 1.0)
    return n_k, n_l, mask


def uniform_weights(own_degree: np.ndarray, neighbor_degrees: np.ndarray,
                    neighbor_mask: np.ndarray) -> np.ndarray:
    """Uniform weights a_lk = 1/n_k, SPEC §3.4 (n_k = 1 + neighbours present)."""
    mask = np.asarray(neighbor_mask, dtype=bool)
    n_k = 1.0 + mask.sum(axis=-1)
    neighbors = np.where(mask, 1.0 / n_k[..., None], 0.0)
    return np.concatenate([(1.0 / n_k)[..., None], neighbors], axis=-1)


def metropolis_weights(own_degree: np.ndarray, neighbor_degrees: np.ndarray,
                       neighbor_mask: np.ndarray) -> np.ndarray:
    """Metropolis weights a_lk = 1/max(n_k, n_l), a_kk = 1 − Σ_l a_lk, SPEC §3.4 (default rule)."""
    n_k, n_l, mask = _degrees(own_degree, neighbor_degrees, neighbor_mask)
    neighbors = np.where(mask, 1.0 / np.maximum(n_k[..., None], n_l), 0.0)
    own = 1.0 - neighbors.sum(axis=-1)
    return np.concatenate([own[..., None], neighbors], axis=-1)


def relative_degree_weights(own_degree: np.ndarray, neighbor_degrees: np.ndarray,
                            neighbor_mask: np.ndarray) -> np.ndarray:
    """Relative-degree weights a_lk = n_l / Σ_{m∈N_k} n_m, SPEC §3.4."""
    n_k, n_l, mask = _degrees(own_degree, neighbor_degrees, neighbor_mask)
    n_l = np.where(mask, n_l, 0.0)
    total = n_k + n_l.sum(axis=-1)
    return np.concatenate([n_k[..., None], n_l], axis=-1) / total[..., None]


WEIGHT_RULES: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
    "metropolis": metropolis_weights,
    "uniform": uniform_weights,
    "relative_degree": relative_degree_weights,
}


def combination_weights(rule: str, own_degree: np.ndarray, neighbor_degrees: np.ndarray,
                        neighbor_mask: np.ndarray) -> np.ndarray:
    """Weights [a_kk, a_lk...] (B, 1 + K) of the rule named ``rule`` (SPEC §3.4)."""
    try:
        function = WEIGHT_RULES[rule]
    except KeyError:
        raise ValueError(f"unknown combination rule {rule!r} (known: {', '.join(WEIGHT_RULES)})") from None
    return function(own_degree, neighbor_degrees, neighbor_mask)
