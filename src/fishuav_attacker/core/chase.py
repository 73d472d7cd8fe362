"""The attackers: chase with a noisy, filtered target estimate, SPEC §4.6 (4.34)–(4.36) and §8.3.

Each attacker runs §4.6 on its own (:func:`attacker_step`); a pack of K only shares the choice of whom to chase
(:func:`assign_targets`, the ``tactic`` of each): ``nearest`` (thesis), ``split`` (greedy assignment, SPEC §8.3,
after Janosov et al., "Group chasing tactics: how to catch a faster prey", New J. Phys. 19, 053003, 2017) and
``intercept`` (the prediction chasers of the same paper: aim at where the chased UAV will be, w^n + τ u^n,
with u^n from an α–β track and τ = distance / own speed, capped).

An attacker's sensing and filtering reuse the swarm's batched measurement and adapt functions with a
batch of one, so the §3.1 noise model has one implementation. Its noise comes from
``agent_generator(seed, attacker_stream_id(j), SENSOR)`` (attacker 0: ``ATTACKER_ID``), 3 + 1 normals per
step while a UAV is alive (:func:`fishuav_swarm.core.rng.draw_bearing_noise`), and none when no UAV is left.

Per step i (SPEC §4.7 step 6, from the state at i): choose the nearest UAV (true positions at i, exact ties
to the lowest id); measure it, s^n = w^p + d^n u^n; filter, w^n_i = (1 − ν) w^n_{i−1} + ν s^n_i (w^n_0 = s^n_0;
as in (4.35) the filter is not reset when the chased UAV changes); chase, v^p_{i+1} = c v_max
unit(w^n_i − w^p_i); move, w^p_{i+1} = w^p_i + Δt v^p_{i+1}. Captures (step 8) are tested after the UAVs move.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fishuav_swarm.core import atc, measurement, target
from fishuav_swarm.core.agent import avoid_obstacles
from fishuav_swarm.core.obstacles import Obstacles, segment_blocked
from fishuav_swarm.core.params import AttackerParams, SwarmParams, WorldParams

NO_TARGET = -1
AVOID_FALLBACK = np.array([[0.0, 0.0, 1.0]])  # tangent hint of the attacker's avoidance when its goal gives none


@dataclasses.dataclass(frozen=True)
class AttackerState:
    """The attacker at step i (world ENU, SI)."""

    position: np.ndarray  # (3,) m, w^p_i
    velocity: np.ndarray  # (3,) m/s, v^p_i, the velocity it flew into w^p_i with
    target_estimate: np.ndarray  # (3,) m, w^n of the last step: filtered location of the chased UAV
    target_id: int = NO_TARGET  # id of the UAV chased in the last step
    step: int = 0  # steps taken
    target_velocity: np.ndarray | None = None  # (3,) m/s, u^n: intercept's track of the chased UAV (else None)

    @classmethod
    def initial(cls, start: np.ndarray | tuple[float, float, float]) -> AttackerState:
        """At rest at ``start`` with no target yet."""
        position = np.asarray(start, dtype=float).reshape(3)
        return cls(position=position.copy(), velocity=np.zeros(3), target_estimate=position.copy())


def nearest_uav(attacker_position: np.ndarray, uav_positions: np.ndarray, uav_ids: np.ndarray) -> int:
    """Row of the UAV closest to the attacker, exact ties to the lowest id, SPEC §4.6; −1 if none."""
    uav_positions = np.asarray(uav_positions, dtype=float).reshape(-1, 3)
    if uav_positions.shape[0] == 0:
        return NO_TARGET
    distance = np.linalg.norm(uav_positions - np.asarray(attacker_position, dtype=float), axis=-1)
    tied = np.flatnonzero(distance == distance.min())
    return int(tied[np.argmin(np.asarray(uav_ids)[tied])])


def nearest_uavs(attacker_positions: np.ndarray, uav_positions: np.ndarray, uav_ids: np.ndarray) -> np.ndarray:
    """:func:`nearest_uav` of every attacker at once (the same distances); (K,) int, −1 without UAVs."""
    attackers = np.asarray(attacker_positions, dtype=float).reshape(-1, 3)
    uavs = np.asarray(uav_positions, dtype=float).reshape(-1, 3)
    if uavs.shape[0] == 0:
        return np.full(attackers.shape[0], NO_TARGET, dtype=np.int64)
    distance = np.linalg.norm(uavs[None, :, :] - attackers[:, None, :], axis=-1)
    ids = np.asarray(uav_ids)
    rows = np.empty(attackers.shape[0], dtype=np.int64)
    for j in range(attackers.shape[0]):
        tied = np.flatnonzero(distance[j] == distance[j].min())
        rows[j] = tied[0] if tied.size == 1 else tied[np.argmin(ids[tied])]
    return rows


def assign_targets(attacker_positions: np.ndarray, tactics: tuple[str, ...], uav_positions: np.ndarray,
                   uav_ids: np.ndarray) -> np.ndarray:
    """Row of the UAV each attacker chases this step, SPEC §8.3; (K,) int, −1 where no UAV is left.

    ``nearest`` and ``intercept`` attackers take their nearest UAV (:func:`nearest_uav`). The ``split``
    attackers are assigned greedily: the closest split-attacker–UAV pair first, then the closest pair among
    the attackers and UAVs left, and so on (exact ties: lowest attacker index, then lowest UAV id); a split
    attacker left without a free UAV takes its nearest.
    """
    attackers = np.asarray(attacker_positions, dtype=float).reshape(-1, 3)
    uavs = np.asarray(uav_positions, dtype=float).reshape(-1, 3)
    ids = np.asarray(uav_ids)
    rows = nearest_uavs(attackers, uavs, ids)
    splitting = [j for j, tactic in enumerate(tactics) if tactic == "split"]
    if len(splitting) < 2 or uavs.shape[0] == 0:
        return rows
    distance = np.linalg.norm(attackers[splitting][:, None, :] - uavs[None, :, :], axis=-1)
    free_attackers, free_uavs = list(range(len(splitting))), list(range(uavs.shape[0]))
    while free_attackers and free_uavs:
        block = distance[np.ix_(free_attackers, free_uavs)]
        a, u = np.nonzero(block == block.min())
        best = min(zip(a.tolist(), u.tolist(), strict=True),
                   key=lambda pair: (free_attackers[pair[0]], ids[free_uavs[pair[1]]]))
        attacker_row, uav_row = free_attackers[best[0]], free_uavs[best[1]]
        rows[splitting[attacker_row]] = uav_row
        free_attackers.remove(attacker_row)
        free_uavs.remove(uav_row)
    return rows


def intercept_point(target_estimate: np.ndarray, target_velocity: np.ndarray, attacker_position: np.ndarray,
                    speed: float, horizon: float) -> np.ndarray:
    """Aim of the ``intercept`` tactic w^n + τ u^n, τ = min(‖w^n − w^p‖ / (c v_max), τ_max), SPEC §8.3; (3,)."""
    distance = float(np.linalg.norm(np.asarray(target_estimate, dtype=float) - np.asarray(attacker_position)))
    tau = min(distance / speed, horizon) if speed > 0.0 else 0.0
    return np.asarray(target_estimate, dtype=float) + tau * np.asarray(target_velocity, dtype=float)


def target_measurement(attacker_position: np.ndarray, target_position: np.ndarray, noise: np.ndarray,
                       sigma_direction: float, sigma_range: float) -> np.ndarray:
    """Measured UAV location s^n = w^p + d^n u^n, SPEC §4.6 (4.34) with the §3.1 noise; (3,).

    ``noise`` (4,): standard-normal direction (3) then range (1) draws.
    """
    observer = np.asarray(attacker_position, dtype=float).reshape(1, 3)
    noise = np.asarray(noise, dtype=float)
    direction, distance = measurement.noisy_bearing(observer, np.asarray(target_position, dtype=float),
                                                    noise[None, :3], noise[None, 3], sigma_direction,
                                                    sigma_range)
    return measurement.measured_location(observer, direction, distance)[0]


def target_estimate_update(previous_estimate: np.ndarray, measured: np.ndarray, step_size: float) -> np.ndarray:
    """Target filter w^n_i = (1 − ν) w^n_{i−1} + ν s^n_i, SPEC §4.6 (4.35); (3,)."""
    return atc.adapt_step(np.asarray(previous_estimate)[None], np.asarray(measured)[None], step_size)[0]


def chase_velocity(target_estimate: np.ndarray, attacker_position: np.ndarray, speed_ratio: float,
                   v_max: float) -> np.ndarray:
    """Chase velocity v^p_{i+1} = c v_max unit(w^n_i − w^p_i), SPEC §4.6 (4.36); (3,), 0 on the target."""
    offset = np.asarray(target_estimate, dtype=float) - np.asarray(attacker_position, dtype=float)
    distance = float(np.linalg.norm(offset))
    if distance == 0.0:
        return np.zeros(3)
    return speed_ratio * v_max * offset / distance


def advance_position(position: np.ndarray, velocity: np.ndarray, dt: float) -> np.ndarray:
    """Position update w^p_{i+1} = w^p_i + Δt v^p_{i+1}, SPEC §4.6 (4.36, index corrected)."""
    return np.asarray(position, dtype=float) + dt * np.asarray(velocity, dtype=float)


def attacker_step(state: AttackerState, uav_positions: np.ndarray, uav_ids: np.ndarray, noise: np.ndarray,
                  attacker: AttackerParams, swarm: SwarmParams, obstacles: Obstacles | None = None,
                  world: WorldParams | None = None, target_row: int | None = None) -> AttackerState:
    """One attacker step i -> i+1 from the UAV positions at i, SPEC §4.6 (4.34)–(4.36).

    ``uav_positions`` (N, 3) and ``uav_ids`` (N,) are the UAVs still alive; ``noise`` (4,) is ignored when
    N = 0 (then the attacker hovers and the caller must not draw). ``target_row``: the UAV to chase
    (:func:`assign_targets`); None = the nearest. With ``obstacles`` the attacker obeys the UAVs' avoidance
    rule (SPEC §8.2: an obstacle is a refuge), heading for its target estimate. The ``intercept`` tactic
    (SPEC §8.3) tracks the chased UAV with the α–β filter of SPEC §8.1 (ν, κ = ``velocity_gain``; u^n reset
    to 0 when it changes UAV) and heads for :func:`intercept_point`.
    """
    row = nearest_uav(state.position, uav_positions, uav_ids) if target_row is None else int(target_row)
    if row == NO_TARGET:
        return dataclasses.replace(state, velocity=np.zeros(3), target_id=NO_TARGET, step=state.step + 1)
    target_position = np.asarray(uav_positions, dtype=float).reshape(-1, 3)[row]
    measured = target_measurement(state.position, target_position, noise, swarm.sigma_direction,
                                  swarm.sigma_range)
    seen = True  # SPEC §8.2 occlusion: a measurement through an obstacle is lost (the noise is drawn anyway)
    if world is not None and world.occlusion and obstacles is not None and len(obstacles):
        seen = not bool(segment_blocked(state.position[None], target_position[None], obstacles)[0])
    target_id = int(np.asarray(uav_ids)[row])
    track = None
    if attacker.tactic == "intercept":
        estimate, track = _intercept_track(state, measured, seen, target_id, attacker, swarm.dt)
        aim = intercept_point(estimate, track, state.position, attacker.speed_ratio * swarm.v_max,
                              attacker.prediction_horizon)
    else:
        if state.step == 0:
            estimate = np.array(measured, copy=True)
        elif seen:
            estimate = target_estimate_update(state.target_estimate, measured, attacker.step_size)
        else:
            estimate = state.target_estimate.copy()
        aim = estimate
    velocity = chase_velocity(aim, state.position, attacker.speed_ratio, swarm.v_max)
    if obstacles is not None and len(obstacles):
        velocity = avoid_obstacles(velocity[None], state.position[None], aim[None], AVOID_FALLBACK, obstacles,
                                   world, attacker.speed_ratio * swarm.v_max)[0]
    return AttackerState(position=advance_position(state.position, velocity, swarm.dt), velocity=velocity,
                         target_estimate=estimate, target_id=target_id, step=state.step + 1, target_velocity=track)


def _intercept_track(state: AttackerState, measured: np.ndarray, seen: bool, target_id: int,
                     attacker: AttackerParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The α–β track (w^n, u^n) of the chased UAV (SPEC §8.1's filter on the attacker's own measurement)."""
    if state.step == 0:
        return np.array(measured, copy=True), np.zeros(3)
    velocity = (state.target_velocity if state.target_velocity is not None and target_id == state.target_id
                else np.zeros(3))
    predicted = target.cv_predict(state.target_estimate[None], velocity[None], dt)
    if not seen:
        return predicted[0], velocity.copy()
    estimate, track = target.cv_adapt(predicted, velocity[None], measured[None], attacker.step_size,
                                      attacker.velocity_gain, dt)
    return estimate[0], track[0]


def pack_step(states: list[AttackerState], uav_positions: np.ndarray, uav_ids: np.ndarray, noises: np.ndarray,
              team: tuple[AttackerParams, ...], swarm: SwarmParams, obstacles: Obstacles | None = None,
              world: WorldParams | None = None) -> list[AttackerState]:
    """Every attacker's step i -> i+1 from the state at i, SPEC §8.3: targets by tactic, then §4.6 each.

    ``noises`` (K, 4): attacker j's bearing draws (ignored without UAVs). K = 1 with ``nearest`` is
    :func:`attacker_step` alone.
    """
    rows = assign_targets(np.array([s.position for s in states]).reshape(-1, 3), tuple(m.tactic for m in team),
                          uav_positions, uav_ids)
    return [attacker_step(state, uav_positions, uav_ids, noise, member, swarm, obstacles, world, int(row))
            for state, noise, member, row in zip(states, noises, team, rows, strict=True)]


def capturing_attacker(uav_start: np.ndarray, uav_end: np.ndarray, attacker_starts: np.ndarray,
                       attacker_ends: np.ndarray, team: tuple[AttackerParams, ...]) -> np.ndarray:
    """SPEC §4.6 capture test against every attacker (SPEC §8.3): (N,) index of the first attacker (in
    attacker order) that catches each UAV over the step, −1 where none does."""
    by = np.full(np.asarray(uav_end).reshape(-1, 3).shape[0], NO_TARGET, dtype=np.int64)
    for j, member in enumerate(team):
        caught = captured(uav_start, uav_end, attacker_starts[j], attacker_ends[j], member.capture_radius,
                          member.capture_by_segment)
        by = np.where((by == NO_TARGET) & caught, j, by)
    return by


def captured_at_end(uav_positions: np.ndarray, attacker_position: np.ndarray, capture_radius: float) -> np.ndarray:
    """Capture test ‖x_k − w^p‖ < r_cap at the step's end, SPEC §4.6; (N,) bool."""
    offsets = np.asarray(uav_positions, dtype=float).reshape(-1, 3) - np.asarray(attacker_position, dtype=float)
    return np.linalg.norm(offsets, axis=-1) < capture_radius


def captured_during_step(uav_start: np.ndarray, uav_end: np.ndarray, attacker_start: np.ndarray,
                         attacker_end: np.ndarray, capture_radius: float) -> np.ndarray:
    """Capture by closest approach over the step's two straight segments, SPEC §4.6; (N,) bool.

    Both move at constant velocity over the same interval, so the distance at fraction t ∈ [0, 1] is
    ‖r_0 + t (r_1 − r_0)‖ with r = x_k − w^p; its minimum over t (endpoints included) is compared with r_cap.
    """
    start = np.asarray(uav_start, dtype=float).reshape(-1, 3) - np.asarray(attacker_start, dtype=float)
    end = np.asarray(uav_end, dtype=float).reshape(-1, 3) - np.asarray(attacker_end, dtype=float)
    change = end - start
    length2 = np.sum(change * change, axis=-1)
    t = np.where(length2 > 0.0, -np.sum(start * change, axis=-1) / np.where(length2 > 0.0, length2, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = start + t[:, None] * change
    return np.linalg.norm(closest, axis=-1) < capture_radius


def captured(uav_start: np.ndarray, uav_end: np.ndarray, attacker_start: np.ndarray, attacker_end: np.ndarray,
             capture_radius: float, by_segment: bool) -> np.ndarray:
    """The capture test of SPEC §4.6: end-of-step distance, or closest approach if ``by_segment``; (N,) bool."""
    if by_segment:
        return captured_during_step(uav_start, uav_end, attacker_start, attacker_end, capture_radius)
    return captured_at_end(uav_end, attacker_end, capture_radius)
