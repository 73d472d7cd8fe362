"""The decide phase of SPEC §4.7 steps 3–5 as one compiled pass per agent row (issue 16).

:func:`decide_rows` computes, for B agent rows, everything :func:`fishuav_swarm.core.agent.decide_phase_numpy`
computes for the configurations it covers (:func:`covers`): the plain ATC combine (§3.2–§3.4, any weight rule),
the position estimator and its non-cooperative baseline (§6.5), v^p (4.31), zones and v^a with K >= 1 attackers or
none (§4.1, §8.3), heading and frame (§4.2), edges and v^b (§4.3), δ (§4.4), (4.24), the v_max clip (§4.5) and the
separation guard (§4.5b), with occlusion flags (§8.2) honoured. The obstacle avoidance stays NumPy (the kernel
hands it the frame's e2). Resilient combine and the constant-velocity target estimator stay on the NumPy path.

Bit identity with the NumPy oracle: every floating-point operation is NumPy's, in NumPy's order — reductions
along a last axis by :func:`_pairwise_sum` (NumPy's pairwise summation, identity 0.0 first), along a middle axis
(``sum(axis=1)`` of (B, L, 3)) one after the other from 0.0, ``einsum("bj,bj->b")`` as ((0 + p0) + p2) + p1,
norms as sqrt((x² + y²) + z²), cross products in np.cross's order; no transcendentals. Masked slots take part in
the sums as NumPy's ``where(mask, ·, 0.0)`` terms do, so signs of zero agree too (``test/test_decide_kernel.py``).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numba
import numpy as np

from fishuav_swarm.core.combination import MIN_PREDICTED_DISTANCE
from fishuav_swarm.core.frame import MIN_NORM
from fishuav_swarm.core.zones import ATTACKER_AT_REST_SPEED, ZONE_I, ZONE_II, ZONE_III, ZONE_IV

if TYPE_CHECKING:
    from fishuav_swarm.core.agent import AgentMemory, ExchangePayload, Observation, SensedUAVs
    from fishuav_swarm.core.params import SwarmParams

RULES = {"metropolis": 0, "uniform": 1, "relative_degree": 2}  # SPEC §3.4 weight rules the kernel knows


@numba.njit(cache=True)
def _pairwise_block(values: np.ndarray, start: int, count: int) -> float:
    """NumPy's pairwise summation of at most 128 items: a plain loop from -0.0 below 8 items, else 8 running
    sums, combined ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the rest one by one."""
    if count < 8:
        total = -0.0
        for i in range(count):
            total += values[start + i]
        return total
    r0, r1, r2, r3 = values[start], values[start + 1], values[start + 2], values[start + 3]
    r4, r5, r6, r7 = values[start + 4], values[start + 5], values[start + 6], values[start + 7]
    i = 8
    end = count - count % 8
    while i < end:
        r0 += values[start + i]
        r1 += values[start + i + 1]
        r2 += values[start + i + 2]
        r3 += values[start + i + 3]
        r4 += values[start + i + 4]
        r5 += values[start + i + 5]
        r6 += values[start + i + 6]
        r7 += values[start + i + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < count:
        total += values[start + i]
        i += 1
    return total


@numba.njit(cache=True, inline="always")
def _left_half(count: int) -> int:
    half = count // 2
    return half - half % 8


@numba.njit(cache=True)
def _pairwise_sum(values: np.ndarray, start: int, count: int) -> float:
    """NumPy's pairwise summation of ``values[start:start + count]`` (the inner loop of ``add.reduce`` along a
    contiguous axis): blocks of at most 128 by :func:`_pairwise_block`, larger spans split in two halves (the left
    one a multiple of 8) and summed left + right. The recursion runs on an explicit stack (a recursive function
    loaded from numba's cache crashed)."""
    if count <= 128:
        return _pairwise_block(values, start, count)
    starts = np.empty(64, dtype=np.int64)
    counts = np.empty(64, dtype=np.int64)
    stages = np.zeros(64, dtype=np.int64)  # 0: new, 1: left half pending, 2: right half pending
    lefts = np.empty(64)
    depth = 0
    starts[0], counts[0] = start, count
    while True:
        if counts[depth] > 128:  # split: the left half first
            stages[depth] = 1
            starts[depth + 1], counts[depth + 1], stages[depth + 1] = starts[depth], _left_half(counts[depth]), 0
            depth += 1
            continue
        result = _pairwise_block(values, starts[depth], counts[depth])
        depth -= 1
        while depth >= 0 and stages[depth] == 2:  # both halves done: left + right
            result = lefts[depth] + result
            depth -= 1
        if depth < 0:
            return result
        lefts[depth] = result  # the left half is done: now the right one
        stages[depth] = 2
        half = _left_half(counts[depth])
        starts[depth + 1], counts[depth + 1], stages[depth + 1] = starts[depth] + half, counts[depth] - half, 0
        depth += 1


def row_sum(values: np.ndarray) -> np.ndarray:
    """``values.sum(axis=-1)`` of a (B, L) float array by :func:`_pairwise_sum`, as SPEC §3.4's a_kk = 1 − Σ a_lk
    is summed (tested against NumPy)."""
    return _row_sum(np.ascontiguousarray(values, dtype=np.float64))


@numba.njit(cache=True)
def _row_sum(values: np.ndarray) -> np.ndarray:
    out = np.empty(values.shape[0])
    for b in range(values.shape[0]):
        out[b] = 0.0 + _pairwise_sum(values[b], 0, values.shape[1])
    return out


@numba.njit(cache=True, inline="always")
def _norm3(x: float, y: float, z: float) -> float:
    """‖(x, y, z)‖ as np.linalg.norm sums it (squares x, y, z in order)."""
    return np.sqrt(x * x + y * y + z * z)


SQUARE_MARGIN = 1e-9  # relative margin of the squared-distance prefilter, far above the rounding of sqrt and r²


@numba.njit(cache=True, inline="always")
def _square_bounds(radius: float) -> tuple[float, float]:
    """(low, high) with s <= low ⇒ sqrt(s) <= radius and s > high ⇒ sqrt(s) > radius for a radius > 0 (both
    well outside the rounding of sqrt and of radius²); between them the distance is taken exactly. A radius <= 0
    or NaN gives bounds that decide nothing (every test exact)."""
    if not radius > 0.0 or radius == np.inf:
        return -1.0, np.inf
    square = radius * radius
    return square * (1.0 - SQUARE_MARGIN), square * (1.0 + SQUARE_MARGIN)


@numba.njit(cache=True, inline="always")
def _within(squared: float, radius: float, low: float, high: float) -> bool:
    """sqrt(squared) <= radius, exactly as np.linalg.norm's comparison, without the root when the square decides."""
    if squared <= low:
        return True
    if squared > high:
        return False
    return np.sqrt(squared) <= radius


@numba.njit(cache=True)
def _decide_kernel(rule: int, step: np.ndarray, mem_w_attacker: np.ndarray, mem_v_command: np.ndarray,
                   mem_w_food_noncoop: np.ndarray, mem_w_attacker_noncoop: np.ndarray,
                   position: np.ndarray, own_velocity: np.ndarray, food_direction: np.ndarray,
                   food_distance: np.ndarray, has_attacker: bool, attacker_direction: np.ndarray,
                   attacker_distance: np.ndarray, has_food_visible: bool, food_visible: np.ndarray,
                   has_attacker_visible: bool, attacker_visible: np.ndarray,
                   own_psi_food: np.ndarray, own_psi_attacker: np.ndarray, own_psi_velocity: np.ndarray,
                   own_degree: np.ndarray, nb_psi_food: np.ndarray, nb_psi_attacker: np.ndarray,
                   nb_psi_velocity: np.ndarray, nb_position: np.ndarray, nb_degree: np.ndarray,
                   nb_mask: np.ndarray, pool_ids: np.ndarray, pool_positions: np.ndarray,
                   pool_velocities: np.ndarray, sensed_rows: np.ndarray, sensed_mask: np.ndarray,
                   dt: float, step_size: float, attacker_radius: float, arrival_radius: float,
                   comm_range: float, sensing_range: float, ideal_distance: float, alpha: float, beta: float,
                   gamma: float, lambda_: float, v_max: float, separation: bool, safe_distance: float,
                   separation_gain: float, horizon: float) -> tuple:
    """SPEC §3.2–§4.5b for each row b (see the module docstring); returns the new memory's arrays, the command
    and the frame's e2 (for §8.2)."""
    batch = position.shape[0]
    slots = own_psi_attacker.shape[1]
    width = nb_mask.shape[1]
    w_food = np.empty((batch, 3))
    w_attacker = np.empty((batch, slots, 3))
    w_attacker_prev = np.empty((batch, slots, 3))
    v_attacker = np.empty((batch, slots, 3))
    v_global = np.empty((batch, 3))
    w_food_noncoop = np.empty((batch, 3))
    w_attacker_noncoop = np.empty((batch, slots, 3))
    zone_out = np.empty(batch, dtype=np.int64)
    command = np.empty((batch, 3))
    left_out = np.empty((batch, 3))
    neighbor_weight = np.empty(width)  # where(mask, a_lk, 0.0) of one row
    s_att = np.zeros((slots, 3))
    rho = np.empty(slots)
    va = np.empty(3)
    acc = np.empty(3)
    one_minus_mu = 1.0 - step_size
    sensed_at = np.empty(sensed_mask.shape[1], dtype=np.int64)
    predicted = np.empty(pool_positions.shape if separation else (0, 3))  # x̂_l = x_l + τ v_l per pool row
    if separation:
        for row in range(pool_positions.shape[0]):
            for c in range(3):
                predicted[row, c] = pool_positions[row, c] + horizon * pool_velocities[row, c]
    near_low, near_high = _square_bounds(comm_range)
    guard_high = _square_bounds(safe_distance)[1] if safe_distance > 0.0 else np.inf
    for b in range(batch):
        first = step[b] == 0
        px, py, pz = position[b, 0], position[b, 1], position[b, 2]
        # SPEC §3.4 weights (weights.*_weights): own a_kk, neighbours where(mask, a_lk, 0.0)
        present = 0
        for m in range(width):
            if nb_mask[b, m]:
                present += 1
        if rule == 1:  # uniform
            n_k = 1.0 + present
            a_own = 1.0 / n_k
            for m in range(width):
                neighbor_weight[m] = 1.0 / n_k if nb_mask[b, m] else 0.0
        else:
            n_k = own_degree[b]
            if not n_k >= 1.0 + present:  # np.maximum (NaN propagates)
                n_k = 1.0 + present if n_k == n_k else n_k
            if rule == 0:  # metropolis
                for m in range(width):
                    if nb_mask[b, m]:
                        n_l = nb_degree[b, m]
                        top = n_k if (n_k >= n_l or n_k != n_k) else n_l
                        if n_l != n_l:
                            top = n_l
                        neighbor_weight[m] = 1.0 / top
                    else:
                        neighbor_weight[m] = 0.0
                a_own = 1.0 - (0.0 + _pairwise_sum(neighbor_weight, 0, width))
            else:  # relative degree: [n_k, n_l...] / (n_k + Σ n_l)
                for m in range(width):
                    neighbor_weight[m] = nb_degree[b, m] if nb_mask[b, m] else 0.0
                total = n_k + (0.0 + _pairwise_sum(neighbor_weight, 0, width))
                a_own = n_k / total
                for m in range(width):
                    neighbor_weight[m] = neighbor_weight[m] / total
                    if not nb_mask[b, m]:
                        neighbor_weight[m] = 0.0
        # SPEC §3.2 combine (atc.combine_step / combine_many): own + Σ_l (masked 0.0 terms included)
        for c in range(3):
            total_f = 0.0
            total_v = 0.0
            for m in range(width):
                if nb_mask[b, m]:
                    total_f += neighbor_weight[m] * nb_psi_food[b, m, c]
                    total_v += neighbor_weight[m] * nb_psi_velocity[b, m, c]
                else:
                    total_f += 0.0
                    total_v += 0.0
            combined_f = a_own * own_psi_food[b, c] + total_f
            combined_v = a_own * own_psi_velocity[b, c] + total_v
            w_food[b, c] = own_psi_food[b, c] if first else combined_f
            v_global[b, c] = 0.0 if first else combined_v
        for j in range(slots):
            for c in range(3):
                total_a = 0.0
                for m in range(width):
                    if nb_mask[b, m]:
                        total_a += neighbor_weight[m] * nb_psi_attacker[b, m, j, c]
                    else:
                        total_a += 0.0
                combined_a = a_own * own_psi_attacker[b, j, c] + total_a
                w = own_psi_attacker[b, j, c] if first else combined_a
                w_attacker[b, j, c] = w
                prev = w if first else mem_w_attacker[b, j, c]
                w_attacker_prev[b, j, c] = prev
                v_attacker[b, j, c] = (w - prev) / dt
        # s = x + d u (§3.2) and the non-cooperative baseline (§6.5), held where the bearing was not seen
        food_seen = food_visible[b] if has_food_visible else True
        for c in range(3):
            s = (position[b, c] + food_distance[b] * food_direction[b, c])
            nc = one_minus_mu * mem_w_food_noncoop[b, c] + step_size * s
            if not food_seen:
                nc = mem_w_food_noncoop[b, c]
            w_food_noncoop[b, c] = s if first else nc
        for j in range(slots):
            seen = attacker_visible[b, j] if has_attacker_visible else True
            for c in range(3):
                if has_attacker:
                    s_att[j, c] = position[b, c] + attacker_distance[b, j] * attacker_direction[b, j, c]
                else:
                    s_att[j, c] = 0.0
                nc = one_minus_mu * mem_w_attacker_noncoop[b, j, c] + step_size * s_att[j, c]
                if not seen:
                    nc = mem_w_attacker_noncoop[b, j, c]
                w_attacker_noncoop[b, j, c] = s_att[j, c] if first else nc
        # SPEC §4.1 / §8.3 zones and v^a (zones.pack_avoidance)
        zone = ZONE_I
        if has_attacker:
            nearest = 0
            for j in range(slots):
                rho[j] = _norm3(px - w_attacker[b, j, 0], py - w_attacker[b, j, 1], pz - w_attacker[b, j, 2])
            if slots > 1:  # np.argmin (first NaN wins, ties: the lowest j)
                for j in range(1, slots):
                    if rho[nearest] != rho[nearest]:
                        break
                    if rho[j] != rho[j] or rho[j] < rho[nearest]:
                        nearest = j
            ax = px - w_attacker[b, nearest, 0]
            ay = py - w_attacker[b, nearest, 1]
            az = pz - w_attacker[b, nearest, 2]
            r = _norm3(ax, ay, az)
            vpx, vpy, vpz = v_attacker[b, nearest, 0], v_attacker[b, nearest, 1], v_attacker[b, nearest, 2]
            dot = ((0.0 + vpx * ax) + vpz * az) + vpy * ay  # einsum("bj,bj->b")'s order
            speed_p = _norm3(vpx, vpy, vpz)
            approaching = (dot > 0.0) or (speed_p <= ATTACKER_AT_REST_SPEED)
            if r > 2.0 * attacker_radius:
                zone = ZONE_I
            elif r < attacker_radius:
                zone = ZONE_IV
            elif approaching:
                zone = ZONE_II
            else:
                zone = ZONE_III
        if zone == ZONE_I:  # (4.9) with r_arr
            ox, oy, oz = w_food[b, 0] - px, w_food[b, 1] - py, w_food[b, 2] - pz
            scale = _norm3(ox, oy, oz)
            if not scale >= arrival_radius and scale == scale:  # np.maximum
                scale = arrival_radius
            if not scale > 0.0:
                scale = 1.0
            va[0], va[1], va[2] = ox / scale, oy / scale, oz / scale
        elif zone == ZONE_III:  # (4.11)
            divisor = speed_p if speed_p > 0.0 else 1.0
            va[0], va[1], va[2] = -vpx / divisor, -vpy / divisor, -vpz / divisor
        elif zone == ZONE_IV:
            if slots == 1:  # (4.12)
                gain = attacker_radius / (r if r > 0.0 else 1.0) - 1.0 if r > 0.0 else 0.0
                va[0], va[1], va[2] = gain * ax, gain * ay, gain * az
            else:  # §8.3: flee every attacker within r_p
                va[0] = va[1] = va[2] = 0.0
                for j in range(slots):
                    fx = px - w_attacker[b, j, 0]
                    fy = py - w_attacker[b, j, 1]
                    fz = pz - w_attacker[b, j, 2]
                    rj = rho[j]
                    gain = attacker_radius / (rj if rj > 0.0 else 1.0) - 1.0 if (rj > 0.0 and rj < attacker_radius) \
                        else 0.0
                    va[0] += gain * fx
                    va[1] += gain * fy
                    va[2] += gain * fz
        else:  # Zone II: hold
            va[0] = va[1] = va[2] = 0.0
        zone_out[b] = zone
        # SPEC §4.2 heading (frame.heading_vector) and frame e1, e2 (frame.local_frame)
        hx, hy, hz = 1.0, 0.0, 0.0
        for which in range(3):
            if which == 0:
                cx, cy, cz = mem_v_command[b, 0], mem_v_command[b, 1], mem_v_command[b, 2]
            elif which == 1:
                cx, cy, cz = v_global[b, 0], v_global[b, 1], v_global[b, 2]
            else:
                cx, cy, cz = w_food[b, 0] - px, w_food[b, 1] - py, w_food[b, 2] - pz
            if _norm3(cx, cy, cz) > MIN_NORM:
                hx, hy, hz = cx, cy, cz
                break
        hn = _norm3(hx, hy, hz)
        e1x, e1y, e1z = hx / hn, hy / hn, hz / hn
        zero, one = 0.0, 1.0
        lx = zero * e1z - one * e1y  # ẑ × e1
        ly = one * e1x - zero * e1z
        lz = zero * e1y - zero * e1x
        if not _norm3(lx, ly, lz) >= MIN_NORM:  # x̂ × e1
            lx = zero * e1z - zero * e1y
            ly = zero * e1x - one * e1z
            lz = one * e1y - zero * e1x
        ln = _norm3(lx, ly, lz)
        e2x, e2y, e2z = lx / ln, ly / ln, lz / ln
        left_out[b, 0], left_out[b, 1], left_out[b, 2] = e2x, e2y, e2z
        # SPEC §4.3 edges and v^b (edges._reunion_kernel)
        vbx = vby = vbz = 0.0
        front = on_left = on_right = True
        sensed_count = 0  # the pool rows of the sensed slots, in slot order
        for m in range(sensed_mask.shape[1]):
            if sensed_mask[b, m]:
                sensed_at[sensed_count] = sensed_rows[b, m]
                sensed_count += 1
        for m in range(sensed_count):
            row = sensed_at[m]
            ox = pool_positions[row, 0] - px
            oy = pool_positions[row, 1] - py
            oz = pool_positions[row, 2] - pz
            if _within(ox * ox + oy * oy + oz * oz, comm_range, near_low, near_high):
                ahead = e1x * ox + e1y * oy + e1z * oz
                side = e2x * ox + e2y * oy + e2z * oz
                if ahead > 0.0:
                    front = False
                if side > 0.0:
                    on_left = False
                if side < 0.0:
                    on_right = False
                if not (front or on_left or on_right):
                    break
        if front or on_left or on_right:
            best = -1
            best_distance = 0.0
            bx = by = bz = 0.0
            for m in range(sensed_count):
                row = sensed_at[m]
                ox = pool_positions[row, 0] - px
                oy = pool_positions[row, 1] - py
                oz = pool_positions[row, 2] - pz
                ahead = e1x * ox + e1y * oy + e1z * oz
                side = e2x * ox + e2y * oy + e2z * oz
                if not ((front and ahead > 0.0) or (on_left and side > 0.0) or (on_right and side < 0.0)):
                    continue
                squared = ox * ox + oy * oy + oz * oz
                if squared <= near_low:  # surely d <= R: not a candidate
                    continue
                d = np.sqrt(squared)
                if not (d > comm_range and d <= sensing_range):
                    continue
                if best < 0 or d < best_distance or (
                        d == best_distance and pool_ids[row] < pool_ids[sensed_at[best]]):
                    best, best_distance = m, d
                    bx, by, bz = ox, oy, oz
            if best >= 0:
                vbx, vby, vbz = bx / best_distance, by / best_distance, bz / best_distance
        # SPEC §4.4 cohesion δ (cohesion.cohesion_term), masked slots' 0·offset terms included
        acc[0] = acc[1] = acc[2] = 0.0
        for m in range(width):
            ox = nb_position[b, m, 0] - px
            oy = nb_position[b, m, 1] - py
            oz = nb_position[b, m, 2] - pz
            d = _norm3(ox, oy, oz)
            gain = 1.0 - ideal_distance / (d if d > 0.0 else 1.0) if (nb_mask[b, m] and d > 0.0) else 0.0
            acc[0] += gain * ox
            acc[1] += gain * oy
            acc[2] += gain * oz
        count = present if present > 1 else 1
        # SPEC §4.5 (4.24)/(4.25) and the v_max clip
        active = (va[0] != 0.0 or va[1] != 0.0 or va[2] != 0.0 or vbx != 0.0 or vby != 0.0 or vbz != 0.0)
        share = lambda_ * (1.0 if active else 0.0)
        rest = 1.0 - share
        vx = share * (alpha * va[0] + beta * vbx) + rest * v_global[b, 0] + gamma * (acc[0] / count)
        vy = share * (alpha * va[1] + beta * vby) + rest * v_global[b, 1] + gamma * (acc[1] / count)
        vz = share * (alpha * va[2] + beta * vbz) + rest * v_global[b, 2] + gamma * (acc[2] / count)
        speed = _norm3(vx, vy, vz)
        if speed > v_max:
            factor = v_max / (speed if speed > 0.0 else 1.0)
            vx, vy, vz = vx * factor, vy * factor, vz * factor
        # SPEC §4.5b separation guard (combination._separation_push_kernel, then the clip)
        if separation:
            sx = px + horizon * own_velocity[b, 0]
            sy = py + horizon * own_velocity[b, 1]
            sz = pz + horizon * own_velocity[b, 2]
            tx = ty = tz = 0.0
            for m in range(sensed_count):
                row = sensed_at[m]
                ax = sx - predicted[row, 0]
                ay = sy - predicted[row, 1]
                az = sz - predicted[row, 2]
                squared = ax * ax + ay * ay + az * az
                if squared > guard_high:  # surely d̂ >= r_safe: no push
                    continue
                distance = np.sqrt(squared)
                if distance < MIN_PREDICTED_DISTANCE:
                    distance = MIN_PREDICTED_DISTANCE
                if distance < safe_distance:
                    push = safe_distance / distance - 1.0
                    tx += push * ax
                    ty += push * ay
                    tz += push * az
            vx = vx + separation_gain * tx
            vy = vy + separation_gain * ty
            vz = vz + separation_gain * tz
            speed = _norm3(vx, vy, vz)
            if speed > v_max:
                factor = v_max / (speed if speed > 0.0 else 1.0)
                vx, vy, vz = vx * factor, vy * factor, vz * factor
        command[b, 0], command[b, 1], command[b, 2] = vx, vy, vz
    return (w_food, w_attacker, w_attacker_prev, v_attacker, v_global, w_food_noncoop, w_attacker_noncoop,
            zone_out, command, left_out)


_NO_FLAGS_1 = np.ones(0, dtype=np.bool_)
_NO_FLAGS_2 = np.ones((0, 0), dtype=np.bool_)
_NO_DIRECTIONS = np.zeros((0, 0, 3))
_NO_DISTANCES = np.zeros((0, 0))


def _shapes_match(pairs: list[tuple[object, tuple[int, ...]]]) -> bool:
    """Every array has exactly its expected shape (anything without a ``shape`` does not match)."""
    return all(getattr(array, "shape", None) == shape for array, shape in pairs)


def _observation_shapes(observation: Observation, batch: int, slots: int) -> list[tuple[object, tuple[int, ...]]]:
    pairs = [(observation.position, (batch, 3)), (observation.food_direction, (batch, 3)),
             (observation.food_distance, (batch,))]
    if observation.attacker_direction is not None:
        pairs += [(observation.attacker_direction, (batch, slots, 3)), (observation.attacker_distance, (batch, slots))]
    if observation.food_visible is not None:
        pairs.append((observation.food_visible, (batch,)))
    if observation.attacker_visible is not None:
        pairs.append((observation.attacker_visible, (batch, slots)))
    return pairs


def covers(params: SwarmParams, memory: AgentMemory, observation: Observation, own: ExchangePayload,
           neighbors: ExchangePayload, neighbor_mask: np.ndarray, sensed: SensedUAVs) -> bool:
    """Whether :func:`decide_rows` computes this decide phase (SPEC §4.7): plain combine (no resilient gate),
    the position estimator (§3.2), a known weight rule (§3.4), and every array of exactly its batched shape (the
    kernel reads rows without bounds checks; anything else, e.g. broadcasting, takes the NumPy path)."""
    if params.resilient_combine or params.target_estimator != "position" or params.combination_rule not in RULES:
        return False
    shape, mask_shape = getattr(own.psi_attacker, "shape", ()), getattr(neighbor_mask, "shape", ())
    sensed_shape = getattr(sensed.mask, "shape", ())
    if len(shape) != 3 or len(mask_shape) != 2 or len(sensed_shape) != 2:
        return False
    batch, slots = shape[0], shape[1]
    width = mask_shape[1]
    row, per_slot, per_neighbor = (batch, 3), (batch, slots, 3), (batch, width, 3)
    pairs = _observation_shapes(observation, batch, slots) + [
        (observation.velocity, row), (own.psi_food, row), (own.psi_attacker, per_slot), (own.psi_velocity, row),
        (own.degree, (batch,)), (memory.step, (batch,)), (memory.w_attacker, per_slot), (memory.v_command, row),
        (memory.w_food_noncoop, row), (memory.w_attacker_noncoop, per_slot), (neighbors.psi_food, per_neighbor),
        (neighbors.psi_attacker, (batch, width, slots, 3)), (neighbors.psi_velocity, per_neighbor),
        (neighbors.position, per_neighbor), (neighbors.degree, (batch, width)), (neighbor_mask, (batch, width)),
        (sensed.mask, (batch, sensed_shape[1]))]
    if sensed.rows is None:
        pairs += [(sensed.ids, sensed_shape), (sensed.positions, sensed_shape + (3,)),
                  (sensed.velocities, sensed_shape + (3,))]
    else:
        pool = getattr(sensed.positions, "shape", (0,))[0]
        pairs += [(sensed.rows, sensed_shape), (sensed.ids, (pool,)), (sensed.positions, (pool, 3)),
                  (sensed.velocities, (pool, 3))]
    return _shapes_match(pairs)


def _kernel_array(values: object, dtype: type) -> np.ndarray:
    """``values`` as a C-contiguous, writable array of ``dtype`` (no copy when it already is one).

    numba compiles one specialisation per argument type, and a read-only array is another type: the nodes' arrays
    decoded from CDR bytes are read-only views, the reference engine's are not. Copying the read-only ones keeps
    the nodes on the specialisations the reference engine (and the zygote's warm-up) compiled, instead of compiling
    new ones at a worker's first step (test/test_warm_up_covers_the_graph.py). The kernels never write to them.
    """
    array = np.ascontiguousarray(values, dtype=dtype)
    return array if array.flags.writeable else array.copy()


_f = functools.partial(_kernel_array, dtype=np.float64)
_i = functools.partial(_kernel_array, dtype=np.int64)
_b = functools.partial(_kernel_array, dtype=np.bool_)


def decide_rows(memory: AgentMemory, observation: Observation, own: ExchangePayload, neighbors: ExchangePayload,
                neighbor_mask: np.ndarray, sensed: SensedUAVs,
                params: SwarmParams) -> tuple[np.ndarray, ...]:
    """SPEC §3.2–§4.5b for B rows by :func:`_decide_kernel` (the configurations of :func:`covers`).

    Returns ``(w_food, w_attacker, w_attacker_prev, v_attacker, v_global, w_food_noncoop, w_attacker_noncoop,
    zone, command, e2)``: the new memory's arrays, the command v_{k,i+1} (B, 3) and the frame's left axis e2
    (B, 3) that the §8.2 obstacle avoidance takes.
    """
    ids, positions, velocities, rows, mask = sensed.pool()
    return _decide_kernel(
        RULES[params.combination_rule], _i(memory.step),
        _f(memory.w_attacker), _f(memory.v_command), _f(memory.w_food_noncoop), _f(memory.w_attacker_noncoop),
        _f(observation.position), _f(observation.velocity), _f(observation.food_direction),
        _f(observation.food_distance), *_sighting_args(observation),
        _f(own.psi_food), _f(own.psi_attacker), _f(own.psi_velocity), _f(own.degree),
        _f(neighbors.psi_food), _f(neighbors.psi_attacker), _f(neighbors.psi_velocity), _f(neighbors.position),
        _f(neighbors.degree), _b(neighbor_mask),
        _i(ids), _f(positions), _f(velocities),
        _i(rows), _b(mask),
        float(params.dt), float(params.step_size), float(params.attacker_radius), float(params.arrival_radius),
        float(params.comm_range), float(params.sensing_range), float(params.ideal_distance), float(params.alpha),
        float(params.beta), float(params.gamma), float(params.lambda_), float(params.v_max),
        bool(params.separation_guard), float(params.separation_radius), float(params.separation_gain),
        float(params.separation_horizon))


@numba.njit(cache=True)
def _adapt_kernel(step: np.ndarray, w_food: np.ndarray, w_attacker: np.ndarray, v_global: np.ndarray,
                  v_command: np.ndarray, position: np.ndarray, food_direction: np.ndarray, food_distance: np.ndarray,
                  has_attacker: bool, attacker_direction: np.ndarray, attacker_distance: np.ndarray,
                  has_food_visible: bool, food_visible: np.ndarray, has_attacker_visible: bool,
                  attacker_visible: np.ndarray, step_size: float, velocity_step: float) -> tuple:
    """SPEC §3.2 (4.30) ψ^f, ψ^p and §3.3 (4.33) ψ^v for each row (agent.adapt_phase, position estimator):
    s = x + d u, ψ = (1 − μ) w + μ s where seen (w where not), step 0: ψ = s and ψ^v = 0."""
    batch = position.shape[0]
    slots = w_attacker.shape[1]
    psi_food = np.empty((batch, 3))
    psi_attacker = np.empty((batch, slots, 3))
    psi_velocity = np.empty((batch, 3))
    position_out = np.empty((batch, 3))
    keep = 1.0 - step_size
    keep_v = 1.0 - velocity_step
    for b in range(batch):
        first = step[b] == 0
        seen = food_visible[b] if has_food_visible else True
        for c in range(3):
            s = position[b, c] + food_distance[b] * food_direction[b, c]
            psi = keep * w_food[b, c] + step_size * s
            if not seen:
                psi = w_food[b, c]
            psi_food[b, c] = s if first else psi
            psi_v = keep_v * v_global[b, c] + velocity_step * v_command[b, c]
            psi_velocity[b, c] = 0.0 if first else psi_v
            position_out[b, c] = position[b, c]
        for j in range(slots):
            seen_j = attacker_visible[b, j] if has_attacker_visible else True
            for c in range(3):
                s = position[b, c] + attacker_distance[b, j] * attacker_direction[b, j, c] if has_attacker else 0.0
                psi = keep * w_attacker[b, j, c] + step_size * s
                if not seen_j:
                    psi = w_attacker[b, j, c]
                psi_attacker[b, j, c] = s if first else psi
    return psi_food, psi_attacker, psi_velocity, position_out


def adapt_covers(params: SwarmParams, memory: AgentMemory, observation: Observation) -> bool:
    """Whether :func:`adapt_rows` computes this adapt phase (SPEC §4.7 steps 1, 3, 4): the position estimator
    and every array of exactly its batched (B, ·) shape."""
    shape = getattr(memory.w_attacker, "shape", ())
    if params.target_estimator != "position" or len(shape) != 3:
        return False
    batch, slots = shape[0], shape[1]
    return _shapes_match(_observation_shapes(observation, batch, slots) + [
        (memory.step, (batch,)), (memory.w_food, (batch, 3)), (memory.w_attacker, (batch, slots, 3)),
        (memory.v_global, (batch, 3)), (memory.v_command, (batch, 3))])


def adapt_rows(memory: AgentMemory, observation: Observation,
               params: SwarmParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ψ^f, ψ^p, ψ^v (SPEC §3.2, §3.3) and a copy of x for B rows by :func:`_adapt_kernel`."""
    return _adapt_kernel(
        _i(memory.step), _f(memory.w_food), _f(memory.w_attacker),
        _f(memory.v_global), _f(memory.v_command), _f(observation.position), _f(observation.food_direction),
        _f(observation.food_distance), *_sighting_args(observation),
        float(params.step_size), float(params.global_velocity_step))


def _sighting_args(observation) -> tuple:
    """The kernels' attacker-bearing and line-of-sight arguments of ``observation`` (placeholders when absent):
    has_attacker, directions, distances, has_food_flags, food_visible, has_attacker_flags, attacker_visible."""
    has_attacker = observation.attacker_direction is not None
    food_visible, attacker_visible = observation.food_visible, observation.attacker_visible
    return (has_attacker,
            _f(observation.attacker_direction) if has_attacker else _NO_DIRECTIONS,
            _f(observation.attacker_distance) if has_attacker else _NO_DISTANCES,
            food_visible is not None,
            _NO_FLAGS_1 if food_visible is None else _b(food_visible),
            attacker_visible is not None,
            _NO_FLAGS_2 if attacker_visible is None else _b(attacker_visible))


@numba.njit(cache=True)
def _bearings_kernel(position: np.ndarray, sources: np.ndarray, noise: np.ndarray, first_row: int,
                     sigma_direction: float, sigma_range: float) -> tuple[np.ndarray, np.ndarray]:
    """SPEC §3.1 (4.5)–(4.7) per (agent b, source j): u = (w⁰ − x)/d⁰ + σ_u n^u (0 where d⁰ = 0),
    d = d⁰ + σ_d n^d, with the noise of row ``first_row + j`` (measurement.noisy_bearing's operations)."""
    batch, count = position.shape[0], sources.shape[0]
    direction = np.empty((batch, count, 3))
    distance = np.empty((batch, count))
    for b in range(batch):
        for j in range(count):
            ox = sources[j, 0] - position[b, 0]
            oy = sources[j, 1] - position[b, 1]
            oz = sources[j, 2] - position[b, 2]
            d = _norm3(ox, oy, oz)
            row = first_row + j
            if d > 0.0:
                ux, uy, uz = ox / d, oy / d, oz / d
            else:
                ux = uy = uz = 0.0
            direction[b, j, 0] = ux + sigma_direction * noise[b, row, 0]
            direction[b, j, 1] = uy + sigma_direction * noise[b, row, 1]
            direction[b, j, 2] = uz + sigma_direction * noise[b, row, 2]
            distance[b, j] = d + sigma_range * noise[b, row, 3]
    return direction, distance


def noisy_bearings(position: np.ndarray, sources: np.ndarray, noise: np.ndarray, first_row: int,
                   sigma_direction: float, sigma_range: float) -> tuple[np.ndarray, np.ndarray]:
    """SPEC §3.1 (4.7) noisy bearings of S sources (S, 3) from B observers (B, 3) with the noise rows
    ``first_row ..`` of (B, R, 4): ``(direction (B, S, 3), distance (B, S))``, bit for bit
    :func:`fishuav_swarm.core.measurement.noisy_bearing`."""
    return _bearings_kernel(_f(position), _f(sources), _f(noise), int(first_row), float(sigma_direction),
                            float(sigma_range))
