"""Bearing measurements and the measured location s, SPEC §3.1 (4.5)–(4.7) and §3.2.

Batch convention: ``observer`` is (B, 3) (one row per measuring agent), ``source`` is (B, 3) or (3,)
(broadcast), noise arrays are standard-normal draws (B, 3) and (B,) from :mod:`.rng`, so tests can pass
zeros. The same functions serve the UAVs (observer = UAV, source = food or attacker) and the attacker
(observer = attacker, source = the UAV it chases, SPEC §4.6 (4.34)).
"""

from __future__ import annotations

import numpy as np


def true_bearing(observer: np.ndarray, source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True unit direction u⁰ and range d⁰, SPEC §3.1 (4.5)–(4.6).

    u⁰ = (w⁰ − x)/‖w⁰ − x‖ = [cφcθ, cφsθ, sφ] with θ the azimuth and φ the elevation; d⁰ = ‖w⁰ − x‖.
    When observer and source coincide the direction is undefined and u⁰ = 0 is returned.
    Returns ``(direction (B, 3), distance (B,))``.
    """
    offset = np.asarray(source, dtype=float) - np.asarray(observer, dtype=float)
    distance = np.linalg.norm(offset, axis=-1)
    safe = np.where(distance > 0.0, distance, 1.0)
    direction = np.where(distance[..., None] > 0.0, offset / safe[..., None], 0.0)
    return direction, distance


def noisy_bearing(observer: np.ndarray, source: np.ndarray, direction_noise: np.ndarray,
                  range_noise: np.ndarray, sigma_direction: float,
                  sigma_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Noisy direction u = u⁰ + σ_u n^u (not renormalised) and range d = d⁰ + σ_d n^d, SPEC §3.1 (4.7).

    ``direction_noise`` (B, 3) and ``range_noise`` (B,) are standard-normal draws.
    Returns ``(direction (B, 3), distance (B,))`` as a sensor would report them.
    """
    direction, distance = true_bearing(observer, source)
    return (direction + sigma_direction * np.asarray(direction_noise, dtype=float),
            distance + sigma_range * np.asarray(range_noise, dtype=float))


def measured_location(observer: np.ndarray, direction: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Measured location s = x + d u, SPEC §3.2 (from (4.29)); (B, 3).

    Noise-free, s equals the source exactly; with noise it is unbiased because u is not renormalised.
    """
    return (np.asarray(observer, dtype=float)
            + np.asarray(distance, dtype=float)[..., None] * np.asarray(direction, dtype=float))
