"""Random generators of a run: one independent stream per (seed, agent, purpose), SPEC §3.1 and §5.

Every random number of a run comes from ``agent_generator(seed, agent_id, stream)``, a
``numpy.random.Generator`` (PCG64) seeded by ``SeedSequence([seed, agent_id, stream])``. A process that
owns an agent (a ROS node, or the in-process reference engine looping over the fleet) builds the same
generator from the same three integers, so a distributed run and the reference engine draw the same numbers.

Streams:

* ``SENSOR = 0``: per-step measurement noise. ``agent_id = k`` for UAV k (0-based fleet index), and
  ``agent_id = attacker_stream_id(j) = ATTACKER_ID + j`` for attacker j's measurement of its target UAV
  (attacker 0 = ``ATTACKER_ID``, the thesis's single attacker; SPEC §8.3).
* ``LATTICE = 1``: the initial lattice jitter, one generator for the whole fleet with ``agent_id = 0``;
  one call ``standard_normal((n, 3))`` (row k = UAV k's x, y, z), scaled by ``lattice_jitter``.
* ``RADIO = 2``: message loss of the radio model (``swarm.drop_rate`` > 0 only), ``agent_id = k`` for the
  receiver k: every step one ``random(K)`` over k's graph neighbours in ascending id; neighbour j's exchange
  is lost when its draw is below the drop rate. With ``drop_rate = 0`` nothing is drawn.

Draw order of one network step (each agent advances only its own generator):

* UAV k, every step while it is alive: target (food) bearing first, then one bearing per attacker in
  attacker order j = 0..K-1 (SPEC §8.3). One bearing is ``standard_normal(3)`` (direction noise n^u,
  multiplied by sigma_u) followed by ``standard_normal()`` (range noise n^d, multiplied by sigma_d). So
  4 (1 + K) normals per step: 4 without an attacker, 8 with one. A captured UAV draws nothing more; the
  others' streams are unaffected.
* Attacker j, every step while at least one UAV is alive: one bearing (3 + 1 normals, same order) of the
  UAV it chases, from ``agent_generator(seed, attacker_stream_id(j), SENSOR)``. With no UAV left it draws
  nothing.

:func:`draw_sensor_noise` and :func:`draw_bearing_noise` implement that order; use them, never draw by hand.
"""

from __future__ import annotations

import numpy as np

SENSOR = 0
LATTICE = 1
RADIO = 2
ATTACKER_ID = 1_000_000  # attacker j draws from agent id ATTACKER_ID + j (UAV ids stay below it)
MAX_ATTACKERS = 1000  # attacker stream ids ATTACKER_ID .. ATTACKER_ID + 999 (the wind's 2e6 is far above)
FLEET_ID = 0  # agent_id used by fleet-wide streams (LATTICE)

BEARING_SIZE = 4  # direction noise (3) then range noise (1)
FOOD_ROW = 0
ATTACKER_ROW = 1


def agent_generator(seed: int, agent_id: int, stream: int) -> np.random.Generator:
    """The generator of one agent's stream: PCG64 from ``SeedSequence([seed, agent_id, stream])``."""
    if min(seed, agent_id, stream) < 0:
        raise ValueError(f"seed, agent_id and stream must be >= 0, got {seed}, {agent_id}, {stream}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, agent_id, stream])))


def attacker_stream_id(index: int) -> int:
    """The SENSOR stream's agent id of attacker ``index`` (0-based): ATTACKER_ID + index (SPEC §8.3)."""
    if not 0 <= index < MAX_ATTACKERS:
        raise ValueError(f"attacker index must be in 0..{MAX_ATTACKERS - 1}, got {index}")
    return ATTACKER_ID + index


def draw_bearing_noise(generator: np.random.Generator) -> np.ndarray:
    """Standard-normal noise of one bearing measurement: (4,) = direction (3) then range (1)."""
    direction = generator.standard_normal(3)
    distance = generator.standard_normal()
    return np.append(direction, distance)


def draw_sensor_noise(generator: np.random.Generator, with_attacker: bool | int) -> np.ndarray:
    """One step's standard-normal sensor noise of one UAV: (S, 4), row 0 food, rows 1..K the attackers.

    ``with_attacker``: the number of attackers K (a bool: 0 or 1, the thesis).

    Columns 0..2 are the direction noise, column 3 the range noise (multiply by sigma_u, sigma_d).
    Stack the rows of B agents to (B, S, 4) for the batched measurement functions.
    """
    rows = 1 + int(with_attacker)
    return draw_sensor_noise_into(generator, np.empty((rows, BEARING_SIZE)))


def draw_sensor_noise_into(generator: np.random.Generator, out: np.ndarray) -> np.ndarray:
    """:func:`draw_sensor_noise` written into a C-contiguous (S, 4) ``out`` (returned).

    One ``standard_normal`` call of S x 4 values: a Generator draws normals one after another without
    caching, so this is exactly the sequence of S bearings of :func:`draw_bearing_noise` (3 then 1 each).
    """
    generator.standard_normal(out=out.reshape(-1))
    return out
