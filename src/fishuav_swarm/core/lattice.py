"""Initial formation, SPEC §5: a lattice with spacing r, corner at the origin, plus N(0, jitter²) jitter.

N = 27 gives the 3×3×3 lattice of the SPEC. Other N (documented generalisation): the box a×b×c with
a ≥ b ≥ c, every side k or k + 1 where k = ⌊∛N⌋, chosen as the first of (k,k,k), (k+1,k,k), (k+1,k+1,k),
(k+1,k+1,k+1) with a·b·c ≥ N, filled x fastest, then y, then z (UAV j at (j mod a, ⌊j/a⌋ mod b, ⌊j/ab⌋)·r).
The jitter is one ``standard_normal((N, 3))`` call of the fleet's LATTICE generator (:mod:`.rng`).
"""

from __future__ import annotations

import numpy as np

from fishuav_swarm.core.rng import FLEET_ID, LATTICE, agent_generator


def lattice_shape(n: int) -> tuple[int, int, int]:
    """Box sides (a, b, c), a ≥ b ≥ c, of the near-cubic lattice that holds n UAVs."""
    if n < 1:
        raise ValueError(f"need at least one UAV, got {n}")
    side = int(round(n ** (1.0 / 3.0)))
    while side ** 3 > n:
        side -= 1
    while (side + 1) ** 3 <= n:
        side += 1
    for shape in ((side, side, side), (side + 1, side, side), (side + 1, side + 1, side),
                  (side + 1, side + 1, side + 1)):
        if shape[0] * shape[1] * shape[2] >= n:
            return shape
    raise AssertionError("unreachable: (k+1)^3 > n")


def lattice_positions(n: int, spacing: float) -> np.ndarray:
    """Initial lattice, SPEC §5: points (n, 3) of :func:`lattice_shape`, spacing r, corner at the origin."""
    a, b, _ = lattice_shape(n)
    index = np.arange(n)
    cells = np.stack([index % a, (index // a) % b, index // (a * b)], axis=-1)
    return spacing * cells.astype(float)


def initial_positions(n: int, spacing: float, jitter: float, seed: int) -> np.ndarray:
    """Initial positions, SPEC §5: (n, 3) world ENU, the lattice plus N(0, jitter²) from the LATTICE stream."""
    generator = agent_generator(seed, FLEET_ID, LATTICE)
    return lattice_positions(n, spacing) + jitter * generator.standard_normal((n, 3))
