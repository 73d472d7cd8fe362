"""Motion rules: zones, local frame, edges and reunion, cohesion, combination, guard (SPEC §4.1–§4.5b)."""

from __future__ import annotations

import numpy as np
import pytest

from fishuav_swarm.core import cohesion, combination, edges, frame, zones

R_P = 10.0
ORIGIN = np.zeros((1, 3))


def _zone(rho: float, attacker_velocity=(0.0, 0.0, 0.0)) -> int:
    """Zone of a UAV at the origin with the attacker estimated at (rho, 0, 0)."""
    return int(zones.attacker_zone(ORIGIN, np.array([[rho, 0.0, 0.0]]), np.array([attacker_velocity]), R_P)[0])


# --- §4.1 zones ------------------------------------------------------------------------------------------

def test_zone_one_is_strictly_beyond_twice_the_attacker_radius():
    assert _zone(20.0 + 1e-9) == zones.ZONE_I
    # exactly 2 r_p belongs to the band between: Zone II (at rest = approaching), not Zone I
    assert _zone(20.0) == zones.ZONE_II


def test_zone_four_is_strictly_inside_the_attacker_radius():
    assert _zone(10.0 - 1e-9) == zones.ZONE_IV
    assert _zone(10.0) == zones.ZONE_II
    v_a = zones.fleeing_velocity(ORIGIN, np.array([[10.0, 0.0, 0.0]]), R_P)
    np.testing.assert_allclose(v_a, 0.0, atol=1e-15)  # (r_p/ρ − 1) = 0: continuous at the boundary


def test_attacker_at_rest_is_treated_as_approaching():
    assert _zone(15.0, (0.0, 0.0, 0.0)) == zones.ZONE_II
    assert _zone(15.0, (0.0009, 0.0, 0.0)) == zones.ZONE_II  # ‖v^p‖ <= 1e-3: still conservative


def test_approaching_and_receding_attacker_in_the_band():
    # attacker at (15,0,0); moving towards the UAV at the origin (−x) is approaching
    assert _zone(15.0, (-1.0, 0.0, 0.0)) == zones.ZONE_II
    assert _zone(15.0, (1.0, 0.0, 0.0)) == zones.ZONE_III
    assert _zone(15.0, (0.0, 1.0, 0.0)) == zones.ZONE_III  # side-on: not ahead of it, so receding


def test_avoidance_velocity_per_zone():
    position = np.zeros((4, 3))
    food = np.tile([30.0, 40.0, 0.0], (4, 1))
    attacker = np.array([[30.0, 0, 0], [15.0, 0, 0], [15.0, 0, 0], [4.0, 0, 0]])
    attacker_velocity = np.array([[0.0, 0, 0], [-1.0, 0, 0], [0.0, 2.0, 0], [0.0, 0, 0]])
    zone = zones.attacker_zone(position, attacker, attacker_velocity, R_P)
    np.testing.assert_array_equal(zone, [1, 2, 3, 4])
    v_a = zones.avoidance_velocity(zone, position, food, attacker, attacker_velocity, R_P, 5.0)
    np.testing.assert_allclose(v_a[0], [0.6, 0.8, 0.0])  # unit vector to the food
    np.testing.assert_array_equal(v_a[1], 0.0)  # Zone II: hold
    np.testing.assert_allclose(v_a[2], [0.0, -1.0, 0.0])  # Zone III: against the attacker's velocity
    np.testing.assert_allclose(v_a[3], [-6.0, 0.0, 0.0])  # Zone IV: (10/4 − 1)(−4, 0, 0)


def test_without_attacker_everyone_forages():
    position = np.array([[0.0, 0, 0], [1.0, 1, 1]])
    zone = zones.attacker_zone(position, None, None, R_P)
    np.testing.assert_array_equal(zone, [zones.ZONE_I, zones.ZONE_I])


def test_foraging_velocity_slows_inside_arrival_radius():
    food = np.array([[10.0, 0, 0]])
    far = zones.foraging_velocity(np.array([[-10.0, 0, 0]]), food, 5.0)
    near = zones.foraging_velocity(np.array([[8.0, 0, 0]]), food, 5.0)
    at = zones.foraging_velocity(food, food, 5.0)
    thesis = zones.foraging_velocity(np.array([[8.0, 0, 0]]), food, 0.0)
    np.testing.assert_allclose(far, [[1.0, 0, 0]])
    np.testing.assert_allclose(near, [[0.4, 0, 0]])
    np.testing.assert_array_equal(at, [[0.0, 0, 0]])
    np.testing.assert_allclose(thesis, [[1.0, 0, 0]])


# --- §4.2 local frame -----------------------------------------------------------------------------------

def test_frame_is_a_proper_rotation_for_random_headings():
    # SPEC §6.13
    headings = np.random.default_rng(0).normal(size=(200, 3))
    headings = np.vstack([headings, [[0, 0, 1.0]], [[0, 0, -3.0]], [[1e-5, 0, 1.0]]])  # include vertical
    w = frame.local_frame(headings)
    np.testing.assert_allclose(np.einsum("bji,bjk->bik", w, w), np.broadcast_to(np.eye(3), w.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(w), 1.0, atol=1e-12)
    np.testing.assert_allclose(w[:, :, 0], headings / np.linalg.norm(headings, axis=1, keepdims=True), atol=1e-12)


def test_east_heading_has_north_on_the_left_and_up_on_top():
    w = frame.local_frame(np.array([[2.0, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(w, np.eye(3), atol=1e-15)  # columns: east, north, up


@pytest.mark.parametrize("heading_angle_deg", [-180.0, -179.0, -90.0, 0.0, 45.0, 135.0, 179.0, 180.0])
def test_left_is_heading_turned_ninety_degrees_counterclockwise_with_wrap_around(heading_angle_deg):
    angle = np.radians(heading_angle_deg)
    w = frame.local_frame(np.array([[np.cos(angle), np.sin(angle), 0.2]]))[0]
    left_angle = np.degrees(np.arctan2(w[1, 1], w[0, 1]))
    expected = (heading_angle_deg + 90.0 + 180.0) % 360.0 - 180.0  # wrapped to [−180, 180)
    assert abs((left_angle - expected + 180.0) % 360.0 - 180.0) < 1e-9
    assert w[2, 1] == pytest.approx(0.0, abs=1e-15)  # left stays horizontal


def test_heading_fallback_chain():
    position = np.zeros((4, 3))
    own = np.array([[1.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [0.0005, 0, 0]])
    global_velocity = np.array([[0.0, 5, 0], [0.0, 5, 0], [0.0, 0, 0], [0.0, 0, 0]])
    food = np.array([[0.0, 0, 9], [0.0, 0, 9], [0.0, 0, 9], [0.0, 0, 0]])
    heading = frame.heading_vector(own, global_velocity, position, food)
    np.testing.assert_allclose(heading, [[1.0, 0, 0], [0.0, 5, 0], [0.0, 0, 9], [1.0, 0, 0]])


def test_local_offsets_keep_distances_and_put_ahead_first():
    w = frame.local_frame(np.array([[0.0, 1.0, 0.0]]))  # heading north: left is west
    others = np.array([[[1.0, 5.0, 2.0], [-3.0, 1.0, 0.0]]])
    offsets = frame.local_offsets(w, np.array([[1.0, 1.0, 0.0]]), others)
    np.testing.assert_allclose(offsets[0], [[4.0, 0.0, 2.0], [0.0, 4.0, 0.0]], atol=1e-12)


# --- §4.3 edges and reunion -------------------------------------------------------------------------------

EAST = frame.local_frame(np.array([[1.0, 0.0, 0.0]]))


def _reunion(others: list[list[float]], ids: list[int] | None = None) -> np.ndarray:
    others_array = np.array([others], dtype=float).reshape(1, -1, 3)
    ids_array = np.array([ids if ids is not None else list(range(others_array.shape[1]))])
    mask = np.ones(ids_array.shape, dtype=bool)
    return edges.reunion_velocity(ORIGIN, EAST, others_array, ids_array, mask, 9.0, 30.0)[0]


def test_edge_flags_over_the_near_set():
    offsets = np.array([[[5.0, 0.0, 0.0], [-2.0, 3.0, 0.0], [0.0, -3.0, 0.0]]])
    front, left, right = edges.edge_flags(offsets, np.array([[True, False, False]]))
    assert (bool(front[0]), bool(left[0]), bool(right[0])) == (False, True, True)
    front, left, right = edges.edge_flags(offsets, np.ones((1, 3), bool))
    assert (bool(front[0]), bool(left[0]), bool(right[0])) == (False, False, False)
    front, left, right = edges.edge_flags(offsets, np.array([[False, True, False]]))
    assert (bool(front[0]), bool(left[0]), bool(right[0])) == (True, False, True)
    front, left, right = edges.edge_flags(offsets, np.zeros((1, 3), bool))
    assert (bool(front[0]), bool(left[0]), bool(right[0])) == (True, True, True)  # alone: every edge


def test_left_edge_node_joins_the_nearest_fragment_on_its_left():
    # near set: one UAV behind-right; far UAVs: left at 20 m and left-ahead at 25 m, and one behind
    v_b = _reunion([[-5.0, -2.0, 0.0], [0.0, 20.0, 0.0], [15.0, 20.0, 0.0], [-12.0, 0.0, 0.0]])
    np.testing.assert_allclose(v_b, [0.0, 1.0, 0.0])


def test_right_edge_node_ignores_a_closer_fragment_on_its_covered_left():
    # near: one UAV ahead-left, so k is only a right edge; far: left at 12 m (covered side), right at 20 m
    v_b = _reunion([[4.0, 3.0, 0.0], [0.0, 12.0, 0.0], [0.0, -20.0, 0.0]])
    np.testing.assert_allclose(v_b, [0.0, -1.0, 0.0])


def test_empty_reunion_set_gives_zero():
    # k is not on any edge (near UAVs ahead, left and right); the far UAV cannot qualify
    v_b = _reunion([[5.0, 0, 0], [0.0, 5, 0], [0.0, -5, 0], [20.0, 5, 0]])
    np.testing.assert_array_equal(v_b, 0.0)
    # a front edge with the only far UAV behind and exactly level: not in any edge half-space
    v_b = _reunion([[0.0, 5, 0], [0.0, -5, 0], [-20.0, 0, 3]])
    np.testing.assert_array_equal(v_b, 0.0)


def test_lone_node_with_nobody_sensed_has_zero_reunion_velocity():
    empty = np.zeros((1, 0, 3))
    v_b = edges.reunion_velocity(ORIGIN, EAST, empty, np.zeros((1, 0), int), np.zeros((1, 0), bool), 9.0, 30.0)
    np.testing.assert_array_equal(v_b, [[0.0, 0.0, 0.0]])


def test_uavs_beyond_sensing_range_or_masked_are_ignored():
    others = np.array([[[31.0, 0, 0], [12.0, 0, 0]]])
    v_b = edges.reunion_velocity(ORIGIN, EAST, others, np.array([[0, 1]]), np.array([[True, False]]), 9.0, 30.0)
    np.testing.assert_array_equal(v_b, 0.0)


def test_reunion_tie_goes_to_the_lowest_id():
    v_b = _reunion([[12.0, 0.0, 0.0], [0.0, 12.0, 0.0]], ids=[7, 3])
    np.testing.assert_allclose(v_b, [0.0, 1.0, 0.0])


# --- §4.4 cohesion ---------------------------------------------------------------------------------------

def test_neighbor_exactly_at_ideal_distance_gives_zero_cohesion():
    delta = cohesion.cohesion_term(ORIGIN, np.array([[[6.0, 0, 0], [0.0, 0, 0]]]), np.array([[True, False]]), 6.0)
    np.testing.assert_array_equal(delta, [[0.0, 0.0, 0.0]])


def test_cohesion_attracts_beyond_and_repels_inside_ideal_distance():
    neighbors = np.array([[[9.0, 0, 0], [0.0, 3.0, 0]]])
    delta = cohesion.cohesion_term(ORIGIN, neighbors, np.array([[True, True]]), 6.0)
    # mean of (1 − 6/9)(9, 0, 0) = (3, 0, 0) and (1 − 6/3)(0, 3, 0) = (0, −3, 0)
    np.testing.assert_allclose(delta, [[1.5, -1.5, 0.0]])


def test_lone_node_has_zero_cohesion():
    delta = cohesion.cohesion_term(ORIGIN, np.full((1, 3, 3), 7.0), np.zeros((1, 3), bool), 6.0)
    np.testing.assert_array_equal(delta, [[0.0, 0.0, 0.0]])


def test_pair_spacing_error_contracts_by_one_minus_two_gamma_dt():
    # SPEC §4.4: two nodes with v^g = 0 and I = 0 move by γδΔt each; error e -> (1 − 2γΔt) e = 0.2 e
    gamma, dt, r = 2.0, 0.2, 6.0
    x = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0]])
    neighbors = x[::-1][:, None, :]
    delta = cohesion.cohesion_term(x, neighbors, np.ones((2, 1), bool), r)
    x_next = x + dt * gamma * delta
    assert np.linalg.norm(x_next[1] - x_next[0]) - r == pytest.approx(0.2 * 2.0)


# --- §4.5 combination and §4.5b separation guard ----------------------------------------------------------

def test_switch_is_off_only_when_both_avoidance_and_reunion_vanish():
    zero, one = np.zeros((1, 3)), np.array([[0.0, 1e-12, 0.0]])
    assert combination.switching_indicator(zero, zero)[0] == 0.0
    assert combination.switching_indicator(one, zero)[0] == 1.0
    assert combination.switching_indicator(zero, one)[0] == 1.0


def test_combined_velocity_formula():
    v_a, v_b = np.array([[1.0, 0, 0]]), np.array([[0.0, 1.0, 0]])
    v_g, delta = np.array([[0.0, 0, 2.0]]), np.array([[0.1, 0.2, 0.3]])
    v = combination.combined_velocity(v_a, v_b, v_g, delta, alpha=1.0, beta=2.0, gamma=2.0, lambda_=0.5)
    np.testing.assert_allclose(v, [[0.5 + 0.2, 1.0 + 0.4, 1.0 + 0.6]])
    held = combination.combined_velocity(np.zeros((1, 3)), np.zeros((1, 3)), v_g, delta, 1.0, 2.0, 2.0, 0.5)
    np.testing.assert_allclose(held, v_g + 2.0 * delta)  # I = 0: follow v^g


def test_zone_one_fixed_point_is_alpha_times_avoidance():
    v_a = np.array([[0.6, 0.8, 0.0]])
    v = np.zeros((1, 3))
    for _ in range(60):  # v^g tracks the fleet's (here: own) velocity
        v = combination.combined_velocity(v_a, np.zeros((1, 3)), v, np.zeros((1, 3)), 1.0, 2.0, 2.0, 0.5)
    np.testing.assert_allclose(v, 1.0 * v_a, atol=1e-12)


def test_clip_speed_scales_only_above_the_limit():
    v = combination.clip_speed(np.array([[3.0, 4.0, 0.0], [0.3, 0.4, 0.0], [0.0, 0.0, 0.0]]), 2.0)
    np.testing.assert_allclose(v, [[1.2, 1.6, 0.0], [0.3, 0.4, 0.0], [0.0, 0.0, 0.0]])


def _guard(velocity, sensed_positions, gain=1.5, own_velocity=(0.0, 0.0, 0.0), sensed_velocities=None):
    sensed_positions = np.array([sensed_positions], dtype=float)
    if sensed_velocities is None:
        sensed_velocities = np.zeros_like(sensed_positions)
    return combination.separation_guard(np.array([velocity], dtype=float), ORIGIN, np.array([own_velocity]),
                                        sensed_positions, np.array(sensed_velocities, dtype=float),
                                        np.ones(sensed_positions.shape[:2], bool), 4.0, gain, 1.0, 2.0)[0]


def test_guard_is_silent_at_the_ideal_spacing():
    np.testing.assert_array_equal(_guard([0.5, 0.0, 0.0], [[6.0, 0, 0], [0.0, -6.0, 0]]), [0.5, 0.0, 0.0])


def test_guard_pushes_apart_predicted_close_pairs():
    # l at 3 m east: push = 1.5 (4/3 − 1)(−3, 0, 0) = (−1.5, 0, 0)
    np.testing.assert_allclose(_guard([0.2, 0.0, 0.0], [[3.0, 0, 0]]), [-1.3, 0.0, 0.0])
    # same geometry now, but l flies away at 2 m/s: predicted 5 m apart, no push
    np.testing.assert_allclose(_guard([0.2, 0.0, 0.0], [[3.0, 0, 0]], sensed_velocities=[[[2.0, 0, 0]]]),
                               [0.2, 0.0, 0.0])


def test_guard_output_is_clipped_to_v_max():
    v = _guard([0.0, 0.0, 0.0], [[0.5, 0, 0], [0.0, 0.5, 0]])
    assert np.linalg.norm(v) == pytest.approx(2.0)
    assert v[0] < 0 and v[1] < 0


def test_guard_with_zero_gain_returns_the_clipped_input():
    np.testing.assert_allclose(_guard([3.0, 0.0, 0.0], [[1.0, 0, 0]], gain=0.0), [2.0, 0.0, 0.0])
