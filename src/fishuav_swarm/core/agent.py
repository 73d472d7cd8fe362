"""One UAV's network step, split into the two phases a distributed agent needs, SPEC §4.7.

Batched over B agents (B = 1 in a UAV node, B = N in the reference engine); there is one implementation.

Per step i, for each agent k:

1. (world side) :func:`make_observation`: own position/velocity, noisy bearings of the food and of each of
   the K attackers (SPEC §3.1, §8.3), and the degree |N_k| of the current diffusion graph (SPEC §3.5).
2. :func:`adapt_phase`: s = x + d u, ψ^f, ψ^p (SPEC §3.2) and ψ^v (SPEC §3.3) -> :class:`ExchangePayload`,
   sent to the graph neighbours.
3. :func:`decide_phase`: with the neighbours' payloads and the UAVs sensed within R_s, combine w^f, w^p,
   v^g; v^p (4.31); zone and v^a (§4.1); frame (§4.2); edges and v^b (§4.3); δ (§4.4); v (4.24), v_max clip
   (§4.5), separation guard (§4.5b). Returns the new :class:`AgentMemory` and the command v_{k,i+1}.

Attackers (SPEC §8.3): every attacker quantity carries an attacker axis, (B, K, 3) (K = 1 for the thesis's
one; without an attacker one slot of zeros). Per attacker j the §3.2 estimate runs on its own; the zones
follow the nearest estimated attacker, and Zone IV flees every attacker within r_p.

Initial step (memory.step == 0): w_0 = s_0 for every estimate (no combine), v^g_0 = 0 and v^p_0 = 0.
Which UAV set feeds which rule: graph neighbours N_k (payloads) -> ATC and δ; sensed UAVs within R ->
edge tests; sensed within R_s but beyond R -> C_k; all sensed UAVs -> separation guard.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TypeVar

import numpy as np

from fishuav_swarm.core import atc, cohesion, combination, decide, edges, frame, measurement, target, weights, zones
from fishuav_swarm.core import obstacles as obstacle_rules
from fishuav_swarm.core.obstacles import Obstacles
from fishuav_swarm.core.params import SwarmParams, WorldParams
from fishuav_swarm.core.rng import ATTACKER_ROW, FOOD_ROW

Batch = TypeVar("Batch")


@dataclasses.dataclass(frozen=True)
class Observation:
    """What agent k has at the start of step i (all world ENU, SI)."""

    position: np.ndarray  # (B, 3) m, own position x_{k,i}
    velocity: np.ndarray  # (B, 3) m/s, own measured velocity (separation-guard prediction)
    food_direction: np.ndarray  # (B, 3) noisy direction u^f (not unit)
    food_distance: np.ndarray  # (B,) m, noisy range d^f
    degree: np.ndarray  # (B,) int, |N_k| in the current diffusion graph, counting k
    attacker_direction: np.ndarray | None = None  # (B, K, 3) u^p per attacker; None: no attacker in the scenario
    attacker_distance: np.ndarray | None = None  # (B, K) m, d^p
    food_visible: np.ndarray | None = None  # (B,) bool, line of sight to the food (None: always; SPEC §8.2)
    attacker_visible: np.ndarray | None = None  # (B, K) bool, line of sight to each attacker (None: always)


@dataclasses.dataclass(frozen=True)
class ExchangePayload:
    """What agent k sends its graph neighbours in step i; neighbour payloads are padded to (B, K, ·)."""

    psi_food: np.ndarray  # (B, 3) m, ψ^f_{k,i}
    psi_attacker: np.ndarray  # (B, K, 3) m, ψ^p_{k,i} per attacker (one slot of zeros without an attacker)
    psi_velocity: np.ndarray  # (B, 3) m/s, ψ^v_{k,i}
    position: np.ndarray  # (B, 3) m, x_{k,i} (for δ)
    velocity: np.ndarray  # (B, 3) m/s, measured velocity (informational)
    degree: np.ndarray  # (B,) int, n_k (for the weights)
    psi_food_velocity: np.ndarray | None = None  # (B, 3) m/s, ψ^u_{k,i} (constant_velocity estimator only)


@dataclasses.dataclass(frozen=True)
class SensedUAVs:
    """UAVs agent k senses within R_s (itself excluded): slots (B, M) with a mask.

    Padded (``rows`` None): ``ids`` (B, M), ``positions`` / ``velocities`` (B, M, 3), slot by slot. Indexed
    (``rows`` given, :func:`gather_sensed`): ``ids`` (P,), ``positions`` / ``velocities`` (P, 3) are a pool
    (the fleet) and slot (b, m) is pool row ``rows[b, m]``. Both forms give the same decisions bit for bit.
    """

    ids: np.ndarray  # (B, M) int, fleet ids (tie-break of the reunion target); (P,) when indexed
    positions: np.ndarray  # (B, M, 3) m; (P, 3) when indexed
    velocities: np.ndarray  # (B, M, 3) m/s; (P, 3) when indexed
    mask: np.ndarray  # (B, M) bool
    rows: np.ndarray | None = None  # (B, M) int pool rows; None: padded

    def padded(self) -> SensedUAVs:
        """The same slots in the padded form (copies of the pool rows; masked slots hold pool row 0 or 0)."""
        if self.rows is None:
            return self
        ids, positions, velocities, rows, mask = self.pool()
        if ids.size == 0:
            return SensedUAVs(ids=np.zeros(rows.shape, dtype=ids.dtype), positions=np.zeros(rows.shape + (3,)),
                              velocities=np.zeros(rows.shape + (3,)), mask=mask)
        return SensedUAVs(ids=np.take(ids, rows, axis=0), positions=np.take(positions, rows, axis=0),
                          velocities=np.take(velocities, rows, axis=0), mask=mask)

    def pool(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(ids (P,), positions (P, 3), velocities (P, 3), rows (B, M), mask (B, M))`` of either form."""
        mask = np.asarray(self.mask, dtype=bool)
        if self.rows is not None:
            return (np.asarray(self.ids), np.asarray(self.positions, dtype=float),
                    np.asarray(self.velocities, dtype=float), np.asarray(self.rows, dtype=np.int64), mask)
        batch, slots = mask.shape
        rows = np.arange(batch * slots, dtype=np.int64).reshape(batch, slots)
        return (np.asarray(self.ids).reshape(-1), np.asarray(self.positions, dtype=float).reshape(-1, 3),
                np.asarray(self.velocities, dtype=float).reshape(-1, 3), rows, mask)


@dataclasses.dataclass(frozen=True)
class AgentMemory:
    """Everything agent k keeps between steps; (B, ·) arrays."""

    step: np.ndarray  # (B,) int, network steps completed
    w_food: np.ndarray  # (B, 3) m, w^f_{k,i}
    w_attacker: np.ndarray  # (B, K, 3) m, w^p_{k,i} per attacker
    w_attacker_prev: np.ndarray  # (B, K, 3) m, w^p_{k,i-1}
    v_global: np.ndarray  # (B, 3) m/s, v^g_{k,i}
    v_attacker: np.ndarray  # (B, K, 3) m/s, v^p_{k,i} (4.31)
    v_command: np.ndarray  # (B, 3) m/s, v_{k,i+1}: the last command (v_{k,0} = 0)
    w_food_noncoop: np.ndarray  # (B, 3) m, non-cooperative baseline of w^f
    w_attacker_noncoop: np.ndarray  # (B, K, 3) m, non-cooperative baseline of w^p
    zone: np.ndarray  # (B,) int, ZONE_I..ZONE_IV of the last decision
    u_food: np.ndarray | None = None  # (B, 3) m/s, u^f_{k,i}: target velocity estimate (SPEC §8.1; 0 = position)
    u_food_noncoop: np.ndarray | None = None  # (B, 3) m/s, its non-cooperative baseline

    @classmethod
    def initial(cls, batch: int, attackers: int = 1) -> AgentMemory:
        """Memory before the first step (v_{k,0} = 0; estimates are set from s_0 at step 0); ``attackers``:
        the attacker slots K (at least 1: without an attacker one slot stays zero)."""
        zeros = np.zeros((batch, 3))
        per_attacker = np.zeros((batch, max(1, int(attackers)), 3))
        return cls(step=np.zeros(batch, dtype=np.int64), w_food=zeros, w_attacker=per_attacker,
                   w_attacker_prev=per_attacker, v_global=zeros, v_attacker=per_attacker, v_command=zeros,
                   w_food_noncoop=zeros, w_attacker_noncoop=per_attacker,
                   zone=np.full(batch, zones.ZONE_I, dtype=np.int64), u_food=zeros, u_food_noncoop=zeros)


def take_rows(batch: Batch, rows: np.ndarray | Sequence[int] | slice) -> Batch:
    """The agents ``rows`` of a batched dataclass (Observation, payload, memory, ...); None fields stay None.

    An indexed :class:`SensedUAVs` keeps its pool and takes the agents' slot rows and mask.
    """
    if isinstance(batch, SensedUAVs) and batch.rows is not None:
        return dataclasses.replace(batch, rows=np.asarray(batch.rows)[rows], mask=np.asarray(batch.mask)[rows])
    return dataclasses.replace(batch, **{f.name: (None if getattr(batch, f.name) is None
                                                  else np.asarray(getattr(batch, f.name))[rows])
                                         for f in dataclasses.fields(batch)})


def concatenate_rows(batches: Sequence[Batch]) -> Batch:
    """Stack batched dataclasses of the same type along the agent axis (indexed SensedUAVs: padded copies)."""
    batches = [b.padded() if isinstance(b, SensedUAVs) else b for b in batches]
    first = batches[0]
    return dataclasses.replace(first, **{f.name: (None if getattr(first, f.name) is None else
                                                  np.concatenate([getattr(b, f.name) for b in batches]))
                                         for f in dataclasses.fields(first)})


def make_observation(position: np.ndarray, velocity: np.ndarray, degree: np.ndarray, food: np.ndarray,
                     attacker: np.ndarray | None, noise: np.ndarray, params: SwarmParams,
                     food_visible: np.ndarray | None = None,
                     attacker_visible: np.ndarray | None = None) -> Observation:
    """World side of SPEC §3.1 / §8.3: noisy bearings of the food and of every attacker for B agents.

    ``attacker``: None, (3,) (one) or (K, 3) (attacker j = row j). ``noise`` is (B, 1 + K, 4) from
    :func:`fishuav_swarm.core.rng.draw_sensor_noise` (row 0 food, row 1 + j attacker j), drawn whether or not
    a bearing is seen (streams never depend on occlusion). ``food_visible`` (B,) / ``attacker_visible`` (B, K)
    bool (SPEC §8.2 occlusion; None = seen): an unseen bearing is not used.
    """
    noise = np.asarray(noise, dtype=float)
    attackers = None if attacker is None else np.asarray(attacker, dtype=float).reshape(-1, 3)
    sources = 1 + (0 if attackers is None else attackers.shape[0])
    if not (np.ndim(position) == 2 and np.shape(position)[1] == 3 and np.ndim(food) == 1 and np.size(food) == 3
            and noise.ndim == 3 and noise.shape[0] == np.shape(position)[0] and noise.shape[1] >= sources
            and noise.shape[2] >= 4):
        return make_observation_numpy(position, velocity, degree, food, attacker, noise, params, food_visible,
                                      attacker_visible)
    food_direction, food_distance = decide.noisy_bearings(position, np.reshape(food, (1, 3)), noise, FOOD_ROW,
                                                          params.sigma_direction, params.sigma_range)
    attacker_direction = attacker_distance = None
    if attackers is not None:
        attacker_direction, attacker_distance = decide.noisy_bearings(position, attackers, noise, ATTACKER_ROW,
                                                                      params.sigma_direction, params.sigma_range)
    return _observation(position, velocity, degree, food_direction.reshape(-1, 3), food_distance.reshape(-1),
                        attacker_direction, attacker_distance, food_visible, attacker_visible)


def make_observation_numpy(position: np.ndarray, velocity: np.ndarray, degree: np.ndarray, food: np.ndarray,
                           attacker: np.ndarray | None, noise: np.ndarray, params: SwarmParams,
                           food_visible: np.ndarray | None = None,
                           attacker_visible: np.ndarray | None = None) -> Observation:
    """:func:`make_observation`, SPEC §3.1 / §8.3, with :func:`measurement.noisy_bearing` (any broadcastable
    shapes; the exact oracle of the compiled bearings)."""
    noise = np.asarray(noise, dtype=float)
    food_direction, food_distance = measurement.noisy_bearing(
        position, food, noise[:, FOOD_ROW, :3], noise[:, FOOD_ROW, 3], params.sigma_direction, params.sigma_range)
    attacker_direction = attacker_distance = None
    if attacker is not None:
        attackers = np.asarray(attacker, dtype=float).reshape(-1, 3)  # every attacker at once: (B, K, ·), the
        rows = slice(ATTACKER_ROW, ATTACKER_ROW + attackers.shape[0])  # same arithmetic per (agent, attacker)
        attacker_direction, attacker_distance = measurement.noisy_bearing(
            np.asarray(position, dtype=float)[:, None, :], attackers, noise[:, rows, :3], noise[:, rows, 3],
            params.sigma_direction, params.sigma_range)
    return _observation(position, velocity, degree, food_direction, food_distance, attacker_direction,
                        attacker_distance, food_visible, attacker_visible)


def _observation(position: np.ndarray, velocity: np.ndarray, degree: np.ndarray, food_direction: np.ndarray,
                 food_distance: np.ndarray, attacker_direction: np.ndarray | None,
                 attacker_distance: np.ndarray | None, food_visible: np.ndarray | None,
                 attacker_visible: np.ndarray | None) -> Observation:
    """The :class:`Observation` of SPEC §3.1's bearings (visibility flags as bool, None where not given)."""
    return Observation(position=np.asarray(position, dtype=float), velocity=np.asarray(velocity, dtype=float),
                       food_direction=food_direction, food_distance=food_distance,
                       degree=np.asarray(degree, dtype=np.int64), attacker_direction=attacker_direction,
                       attacker_distance=attacker_distance,
                       food_visible=None if food_visible is None else np.asarray(food_visible, dtype=bool),
                       attacker_visible=None if attacker_visible is None or attacker_direction is None
                       else np.asarray(attacker_visible, dtype=bool).reshape(attacker_distance.shape))


def _measured_locations(observation: Observation, slots: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """s^f (B, 3) and s^p (B, K, 3) (``slots`` zeros without an attacker)."""
    s_food = measurement.measured_location(observation.position, observation.food_direction,
                                           observation.food_distance)
    if observation.attacker_direction is None:
        return s_food, np.zeros((s_food.shape[0], slots, 3))
    s_attacker = measurement.measured_location(observation.position[:, None, :], observation.attacker_direction,
                                               observation.attacker_distance)
    return s_food, s_attacker


def adapt_phase(memory: AgentMemory, observation: Observation, params: SwarmParams) -> ExchangePayload:
    """Adapt phase of SPEC §4.7 steps 1, 3, 4: this agent's exchange payload (ψ^f, ψ^p, ψ^v, x, v, n_k).

    At step 0 ψ^f = s^f, ψ^p = s^p and ψ^v = 0 (the decide phase then sets w_0 = s_0 without combining).
    A bearing the agent does not see (SPEC §8.2 occlusion) is not adapted to: ψ = w (constant_velocity: the
    prediction, ψ^f = w̄, ψ^u = u^f); at step 0 every agent uses its first bearing (the mission briefing).
    The position estimator runs as one compiled pass per row (:func:`fishuav_swarm.core.decide.adapt_rows`);
    :func:`adapt_phase_numpy` is its oracle and the constant-velocity path.
    """
    if decide.adapt_covers(params, memory, observation):
        psi_food, psi_attacker, psi_velocity, position = decide.adapt_rows(memory, observation, params)
        return ExchangePayload(psi_food=psi_food, psi_attacker=psi_attacker, psi_velocity=psi_velocity,
                               position=position, velocity=np.array(observation.velocity, dtype=float),
                               degree=np.asarray(observation.degree, dtype=np.int64))
    return adapt_phase_numpy(memory, observation, params)


def adapt_phase_numpy(memory: AgentMemory, observation: Observation, params: SwarmParams) -> ExchangePayload:
    """:func:`adapt_phase`, SPEC §4.7 steps 1, 3, 4, in NumPy: every estimator, and the exact oracle of the
    compiled pass (``test/test_decide_kernel.py``)."""
    first = (memory.step == 0)[:, None]
    s_food, s_attacker = _measured_locations(observation, memory.w_attacker.shape[1])
    psi_food_velocity = None
    if params.target_estimator == "constant_velocity":  # SPEC §8.1 predict + adapt (step 0: w_0 = s_0, u_0 = 0)
        u_food = _velocity_estimate(memory.u_food, memory.w_food)
        w_bar = target.cv_predict(memory.w_food, u_food, params.dt)
        psi_cv, psi_u = target.cv_adapt(w_bar, u_food, s_food, params.step_size, params.target_velocity_gain,
                                        params.dt)
        if observation.food_visible is not None:
            hidden = ~observation.food_visible[:, None]
            psi_cv, psi_u = np.where(hidden, w_bar, psi_cv), np.where(hidden, u_food, psi_u)
        psi_food = np.where(first, s_food, psi_cv)
        psi_food_velocity = np.where(first, 0.0, psi_u)
    else:
        psi_food = np.where(first, s_food, _adapt_seen(memory.w_food, s_food, observation.food_visible,
                                                      params.step_size))
    psi_attacker = np.where(first[:, :, None], s_attacker, _adapt_seen(memory.w_attacker, s_attacker,
                                                                       observation.attacker_visible, params.step_size))
    psi_velocity = np.where(first, 0.0, atc.global_velocity_adapt(memory.v_global, memory.v_command,
                                                                   params.global_velocity_step))
    return ExchangePayload(psi_food=psi_food, psi_attacker=psi_attacker, psi_velocity=psi_velocity,
                           position=np.array(observation.position, dtype=float),
                           velocity=np.array(observation.velocity, dtype=float),
                           degree=np.asarray(observation.degree, dtype=np.int64), psi_food_velocity=psi_food_velocity)


def _adapt_seen(w: np.ndarray, s: np.ndarray, visible: np.ndarray | None, step_size: float) -> np.ndarray:
    """(4.27)/(4.30) adapt where the bearing was seen, ψ = w where it was not (SPEC §8.2 occlusion);
    ``visible`` has the shape of ``w`` without its last axis."""
    psi = atc.adapt_step(w, s, step_size)
    return psi if visible is None else np.where(np.asarray(visible, dtype=bool)[..., None], psi, w)


def _noncoop_seen(w: np.ndarray, s: np.ndarray, visible: np.ndarray | None, step_size: float) -> np.ndarray:
    """The non-cooperative baseline's step where the bearing was seen, held where it was not."""
    step = atc.noncooperative_step(w, s, step_size)
    return step if visible is None else np.where(np.asarray(visible, dtype=bool)[..., None], step, w)


def _velocity_estimate(u: np.ndarray | None, like: np.ndarray) -> np.ndarray:
    """A memory's u^f, zeros where a memory predates the estimator (``None``)."""
    return np.zeros_like(like) if u is None else u


def decide_phase(memory: AgentMemory, observation: Observation, own: ExchangePayload,
                 neighbors: ExchangePayload, neighbor_mask: np.ndarray, sensed: SensedUAVs,
                 params: SwarmParams, obstacles: Obstacles | None = None,
                 world: WorldParams | None = None) -> tuple[AgentMemory, np.ndarray]:
    """Combine and decide, SPEC §4.7 steps 3–5: the new memory and the command v_{k,i+1} (B, 3), world ENU.

    ``neighbors`` holds the graph neighbours' payloads padded to (B, K, ·) with ``neighbor_mask`` (B, K);
    ``sensed`` the UAVs within R_s. Own memory and observation give x_k, v_{k,i} and the non-cooperative
    baseline. ``obstacles`` (with ``world``'s constants) adds the SPEC §8.2 avoidance after the guard.

    The configurations :func:`fishuav_swarm.core.decide.covers` names (plain combine, position estimator) run as
    one compiled pass per row (:func:`fishuav_swarm.core.decide.decide_rows`; B = 1 in a node, B = N in the
    reference engine); the rest, and the exact oracle of that pass, is :func:`decide_phase_numpy`.
    """
    if decide.covers(params, memory, observation, own, neighbors, neighbor_mask, sensed):
        (w_food, w_attacker, w_attacker_prev, v_attacker, v_global, w_food_noncoop, w_attacker_noncoop, zone,
         velocity, left) = decide.decide_rows(memory, observation, own, neighbors, neighbor_mask, sensed, params)
        if obstacles is not None and len(obstacles):
            velocity = avoid_obstacles(velocity, np.asarray(observation.position, dtype=float), w_food, left,
                                       obstacles, world, params.v_max)
        return AgentMemory(step=memory.step + 1, w_food=w_food, w_attacker=w_attacker,
                           w_attacker_prev=w_attacker_prev, v_global=v_global, v_attacker=v_attacker,
                           v_command=velocity, w_food_noncoop=w_food_noncoop, w_attacker_noncoop=w_attacker_noncoop,
                           zone=zone, u_food=memory.u_food, u_food_noncoop=memory.u_food_noncoop), velocity
    return decide_phase_numpy(memory, observation, own, neighbors, neighbor_mask, sensed, params, obstacles, world)


def decide_phase_numpy(memory: AgentMemory, observation: Observation, own: ExchangePayload,
                       neighbors: ExchangePayload, neighbor_mask: np.ndarray, sensed: SensedUAVs,
                       params: SwarmParams, obstacles: Obstacles | None = None,
                       world: WorldParams | None = None) -> tuple[AgentMemory, np.ndarray]:
    """:func:`decide_phase`, SPEC §4.7 steps 3–5, in NumPy: every configuration, and the exact oracle of the
    compiled pass (``test/test_decide_kernel.py``)."""
    first = memory.step == 0
    first3 = first[:, None]
    has_attacker = observation.attacker_direction is not None
    mask = np.asarray(neighbor_mask, dtype=bool)
    position = np.asarray(observation.position, dtype=float)

    # SPEC §3.2–§3.4: combine the intermediates (step 0: w_0 = s_0, v^g_0 = 0)
    first_slots = first[:, None, None]  # the (B, K, 3) attacker arrays' step-0 rows
    slots = own.psi_attacker.shape[1]
    a = weights.combination_weights(params.combination_rule, own.degree, neighbors.degree, mask)
    a_food, mask_food = a, mask
    attacker_weights = [(a, mask)] * slots  # per attacker j: its combine weights and mask
    if params.resilient_combine:
        def gated(own_psi: np.ndarray, neighbor_psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            kept = atc.gated_neighbors(own_psi, neighbor_psi, mask, position, params.sigma_direction,
                                       params.sigma_range, params.resilience_gate)
            return weights.combination_weights(params.combination_rule, own.degree, neighbors.degree, kept), kept
        a_food, mask_food = gated(own.psi_food, neighbors.psi_food)
        attacker_weights = [gated(own.psi_attacker[:, j], neighbors.psi_attacker[:, :, j]) for j in range(slots)]
    w_food = np.where(first3, own.psi_food, atc.combine_step(own.psi_food, neighbors.psi_food, a_food, mask_food))
    if params.resilient_combine:  # each attacker's own gated weights
        combined = np.stack([atc.combine_step(own.psi_attacker[:, j], neighbors.psi_attacker[:, :, j], a_j, mask_j)
                             for j, (a_j, mask_j) in enumerate(attacker_weights)], axis=1)
    else:  # one set of weights: every attacker in one call (bit-identical to the per-attacker loop, tested)
        combined = atc.combine_many(own.psi_attacker, neighbors.psi_attacker, a, mask)
    w_attacker = np.where(first_slots, own.psi_attacker, combined)
    w_attacker_prev = np.where(first_slots, w_attacker, memory.w_attacker)
    v_attacker = atc.attacker_velocity_estimate(w_attacker, w_attacker_prev, params.dt)
    v_global = np.where(first3, 0.0, atc.combine_step(own.psi_velocity, neighbors.psi_velocity, a, mask))
    s_food, s_attacker = _measured_locations(observation, slots)
    u_food = u_food_noncoop = memory.u_food
    if params.target_estimator == "constant_velocity":  # SPEC §8.1: ψ^u combined with ψ^f's weights
        u_food = np.where(first3, 0.0, atc.combine_step(own.psi_food_velocity, neighbors.psi_food_velocity, a_food,
                                                          mask_food))
        u_prev_nc = _velocity_estimate(memory.u_food_noncoop, s_food)
        w_nc, u_nc = target.cv_noncooperative_step(memory.w_food_noncoop, u_prev_nc, s_food,
                                                   params.step_size, params.target_velocity_gain, params.dt)
        if observation.food_visible is not None:
            hidden = ~observation.food_visible[:, None]
            w_nc = np.where(hidden, target.cv_predict(memory.w_food_noncoop, u_prev_nc, params.dt), w_nc)
            u_nc = np.where(hidden, u_prev_nc, u_nc)
        w_food_noncoop = np.where(first3, s_food, w_nc)
        u_food_noncoop = np.where(first3, 0.0, u_nc)
    else:
        w_food_noncoop = np.where(first3, s_food, _noncoop_seen(memory.w_food_noncoop, s_food,
                                                                observation.food_visible, params.step_size))
    w_attacker_noncoop = np.where(first_slots, s_attacker, _noncoop_seen(
        memory.w_attacker_noncoop, s_attacker, observation.attacker_visible, params.step_size))

    # SPEC §4.1–§4.5b (§8.3 with several attackers): motion rules
    zone, v_avoid = zones.pack_avoidance(position, w_food, w_attacker if has_attacker else None, v_attacker,
                                         params.attacker_radius, params.arrival_radius)
    if params.target_estimator == "constant_velocity" and params.target_feedforward:  # SPEC §8.1 pursuit
        pursuit = target.pursuit_velocity(position, w_food, u_food, params.arrival_radius, params.alpha)
        v_avoid = np.where((zone == zones.ZONE_I)[:, None], pursuit, v_avoid)
    heading = frame.heading_vector(memory.v_command, v_global, position, w_food)
    local = frame.local_frame(heading)
    sensed_ids, sensed_positions, sensed_velocities, sensed_rows, sensed_mask = sensed.pool()
    v_reunion = edges.reunion_velocity_rows(position, local, sensed_positions, sensed_ids, sensed_rows, sensed_mask,
                                            params.comm_range, params.sensing_range)
    delta = cohesion.cohesion_term(position, neighbors.position, mask, params.ideal_distance)
    velocity = combination.combined_velocity(v_avoid, v_reunion, v_global, delta, params.alpha, params.beta,
                                             params.gamma, params.lambda_)
    velocity = combination.clip_speed(velocity, params.v_max)
    if params.separation_guard:
        velocity = combination.separation_guard_rows(
            velocity, position, observation.velocity, sensed_positions, sensed_velocities, sensed_rows,
            sensed_mask, params.separation_radius, params.separation_gain, params.separation_horizon, params.v_max)
    if obstacles is not None and len(obstacles):
        velocity = avoid_obstacles(velocity, position, w_food, local[:, :, 1], obstacles, world, params.v_max)

    new_memory = AgentMemory(step=memory.step + 1, w_food=w_food, w_attacker=w_attacker,
                             w_attacker_prev=w_attacker_prev, v_global=v_global, v_attacker=v_attacker,
                             v_command=velocity, w_food_noncoop=w_food_noncoop,
                             w_attacker_noncoop=w_attacker_noncoop, zone=zone, u_food=u_food,
                             u_food_noncoop=u_food_noncoop)
    return new_memory, velocity


def avoid_obstacles(velocity: np.ndarray, position: np.ndarray, goal: np.ndarray, fallback: np.ndarray,
                    obstacles: Obstacles, world: WorldParams | None, v_max: float) -> np.ndarray:
    """SPEC §8.2 avoidance (revised, :func:`fishuav_swarm.core.obstacles.avoid_obstacles`) with the
    ``world`` block's constants: the UAVs' and the attacker's one call."""
    w = world or WorldParams()
    return obstacle_rules.avoid_obstacles(velocity, position, goal, fallback, obstacles, sensing_range=w.obstacle_range,
                                          body_radius=w.body_radius, influence=w.obstacle_influence,
                                          gain=w.obstacle_gain, horizon=w.obstacle_horizon,
                                          standoff=w.obstacle_standoff, v_max=v_max)


def broadcast_payload(payload: ExchangePayload, agent_ids: np.ndarray, params: SwarmParams) -> ExchangePayload:
    """What the agents actually send (X, issue 'faults'): the configured liar adds ``liar_offset`` to the
    ψ^f and ψ^p it broadcasts; everyone else sends the truth. The liar's own combine uses its true ψ."""
    lying = np.asarray(agent_ids) == params.liar
    if params.liar < 0 or not lying.any():
        return payload
    offset = np.where(lying[:, None], np.asarray(params.liar_offset, dtype=float), 0.0)
    return dataclasses.replace(payload, psi_food=payload.psi_food + offset,
                               psi_attacker=payload.psi_attacker + offset[:, None, :])


def gather_payloads(payloads: ExchangePayload, neighbor_indices: np.ndarray) -> ExchangePayload:
    """Whole-fleet helper: the (N, K, ·) neighbour payloads of every agent from the (N, ·) payloads.

    ``neighbor_indices`` (N, K) from :func:`fishuav_swarm.core.graph.padded_rows`; masked slots are filled
    with some agent's data and must be ignored through the mask.
    """
    return take_rows(payloads, np.asarray(neighbor_indices))


def gather_sensed(ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray, sensed_indices: np.ndarray,
                  sensed_mask: np.ndarray) -> SensedUAVs:
    """Whole-fleet helper: each agent's sensed UAVs from fleet arrays (N,), (N, 3) and padded rows (N, M).

    Indexed form (nothing copied per slot): the fleet arrays are the pool and ``sensed_indices`` its rows.
    :func:`gather_sensed_padded` is the same set copied out slot by slot.
    """
    return SensedUAVs(ids=np.asarray(ids), positions=np.asarray(positions, dtype=float),
                      velocities=np.asarray(velocities, dtype=float), mask=np.asarray(sensed_mask, dtype=bool),
                      rows=np.asarray(sensed_indices, dtype=np.int64))


def gather_sensed_padded(ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                         sensed_indices: np.ndarray, sensed_mask: np.ndarray) -> SensedUAVs:
    """:func:`gather_sensed` in the padded form: (N, M, ·) copies of the sensed rows (the oracle)."""
    return SensedUAVs(ids=np.asarray(ids), positions=np.asarray(positions, dtype=float),
                      velocities=np.asarray(velocities, dtype=float), mask=np.asarray(sensed_mask, dtype=bool),
                      rows=np.asarray(sensed_indices, dtype=np.int64)).padded()
