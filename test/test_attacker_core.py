"""Attacker core: target choice, noisy filtered chase and capture tests (SPEC §4.6)."""

from __future__ import annotations

import numpy as np
import pytest

from fishuav_attacker.core import chase
from fishuav_swarm.core import rng
from fishuav_swarm.core.params import AttackerParams, SwarmParams

SWARM = SwarmParams()
ATTACKER = AttackerParams()
NO_NOISE = np.zeros(4)


def test_nearest_uav_and_ties_to_the_lowest_id():
    uavs = np.array([[10.0, 0, 0], [0.0, 3.0, 0], [0.0, 0, -3.0], [5.0, 5, 5]])
    assert chase.nearest_uav(np.zeros(3), uavs, np.array([4, 9, 2, 1])) == 2  # rows 1, 2 tie; id 2 < 9
    assert chase.nearest_uav(np.zeros(3), uavs, np.array([4, 1, 2, 0])) == 1
    assert chase.nearest_uav(np.zeros(3), np.zeros((0, 3)), np.zeros(0, int)) == chase.NO_TARGET


def test_noise_free_measurement_is_the_uav_position():
    s = chase.target_measurement(np.array([1.0, 2.0, 3.0]), np.array([-4.0, 6.0, 0.5]), NO_NOISE, 0.05, 0.5)
    np.testing.assert_allclose(s, [-4.0, 6.0, 0.5], atol=1e-12)


def test_measurement_noise_follows_the_spec_model():
    # direction noise (1, 0, 0)·σ_u and range noise 2·σ_d for a UAV 20 m north
    s = chase.target_measurement(np.zeros(3), np.array([0.0, 20.0, 0.0]), np.array([1.0, 0, 0, 2.0]), 0.05, 0.5)
    np.testing.assert_allclose(s, 21.0 * np.array([0.05, 1.0, 0.0]))


def test_target_filter_and_chase_velocity():
    estimate = chase.target_estimate_update(np.array([0.0, 0, 0]), np.array([4.0, 2.0, 0]), 0.5)
    np.testing.assert_allclose(estimate, [2.0, 1.0, 0.0])
    v = chase.chase_velocity(np.array([3.0, 4.0, 0.0]), np.zeros(3), 0.8, 2.0)
    np.testing.assert_allclose(v, [0.96, 1.28, 0.0])  # 1.6 m/s towards the estimate
    np.testing.assert_array_equal(chase.chase_velocity(np.ones(3), np.ones(3), 0.8, 2.0), 0.0)
    np.testing.assert_allclose(chase.advance_position(np.zeros(3), v, 0.2), [0.192, 0.256, 0.0])


def test_attacker_step_sequence_noise_free():
    state = chase.AttackerState.initial((0.0, 0.0, 0.0))
    uavs = np.array([[10.0, 0, 0], [0.0, 30.0, 0]])
    state = chase.attacker_step(state, uavs, np.array([0, 1]), NO_NOISE, ATTACKER, SWARM)
    assert state.target_id == 0 and state.step == 1
    np.testing.assert_allclose(state.target_estimate, [10.0, 0, 0])  # w^n_0 = s^n_0
    np.testing.assert_allclose(state.velocity, [1.6, 0, 0])
    np.testing.assert_allclose(state.position, [0.32, 0, 0])
    uavs = np.array([[12.0, 0, 0], [0.0, 30.0, 0]])  # the UAV moved 2 m: the estimate lags by ν
    state = chase.attacker_step(state, uavs, np.array([0, 1]), NO_NOISE, ATTACKER, SWARM)
    np.testing.assert_allclose(state.target_estimate, [11.0, 0, 0])
    np.testing.assert_allclose(state.position, [0.64, 0, 0])


def test_attacker_hovers_with_no_uav_left():
    state = chase.AttackerState.initial((1.0, 2.0, 3.0))
    state = chase.attacker_step(state, np.zeros((0, 3)), np.zeros(0, int), NO_NOISE, ATTACKER, SWARM)
    np.testing.assert_array_equal(state.position, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(state.velocity, 0.0)
    assert state.target_id == chase.NO_TARGET


def test_noisy_chase_still_closes_on_a_static_uav():
    generator = rng.agent_generator(7, rng.ATTACKER_ID, rng.SENSOR)
    state = chase.AttackerState.initial((-20.0, -20.0, -20.0))
    uav = np.array([[10.0, 10.0, 10.0]])
    for _ in range(150):
        state = chase.attacker_step(state, uav, np.array([0]), rng.draw_bearing_noise(generator), ATTACKER, SWARM)
        assert np.linalg.norm(state.velocity) == pytest.approx(1.6)
    # 52 m at 0.32 m per step: arrives after ~162 steps; after 150 it is 48 m closer, within 2 m of straight
    assert np.linalg.norm(state.position - uav[0]) == pytest.approx(np.sqrt(3) * 30.0 - 48.0, abs=2.0)


def test_capture_at_the_end_of_the_step_is_strict():
    uavs = np.array([[0.999, 0, 0], [1.0, 0, 0], [0.0, 0.5, 0.5]])
    np.testing.assert_array_equal(chase.captured_at_end(uavs, np.zeros(3), 1.0), [True, False, True])


def test_segment_closest_approach_catches_a_fly_through_the_endpoint_test_misses():
    # relative path at 0.95 m offset, −0.36 -> +0.36 m along x in one step: both ends are 1.016 m away
    uav_start, uav_end = np.array([[-0.20, 0.95, 0.0]]), np.array([[0.20, 0.95, 0.0]])
    attacker_start, attacker_end = np.array([0.16, 0.0, 0.0]), np.array([-0.16, 0.0, 0.0])
    assert not chase.captured(uav_start, uav_end, attacker_start, attacker_end, 1.0, by_segment=False)[0]
    assert chase.captured(uav_start, uav_end, attacker_start, attacker_end, 1.0, by_segment=True)[0]


def test_segment_test_is_synchronous_not_a_crossing_of_paths():
    # the paths cross at the origin, but the UAV is there at the start and the attacker at the end
    uav_start, uav_end = np.array([[0.0, 0.0, 0.0]]), np.array([[3.0, 0.0, 0.0]])
    attacker_start, attacker_end = np.array([0.0, -3.0, 0.0]), np.array([0.0, 0.0, 0.0])
    assert not chase.captured_during_step(uav_start, uav_end, attacker_start, attacker_end, 1.0)[0]


def test_segment_test_includes_both_endpoints_and_stationary_pairs():
    start = np.array([[0.5, 0, 0], [5.0, 0, 0], [3.0, 0, 0]])
    end = np.array([[5.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]])
    np.testing.assert_array_equal(chase.captured_during_step(start, end, np.zeros(3), np.zeros(3), 1.0),
                                  [True, True, False])
