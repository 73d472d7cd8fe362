"""Vehicle core: SPEC §6 items 1–3, the oracle, mixer, frames, open-loop physics (SPEC §1–§2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from vehicle_oracle import OracleVehicle

from fishuav_dynamics import QuadrotorParams, VehicleBatch, simulate
from fishuav_dynamics.core import frames, kernels

PARAMS = QuadrotorParams()
P = PARAMS.as_array()


def test_hover_rotor_speed_and_zero_acceleration():
    assert PARAMS.hover_rotor_speed == pytest.approx(648.03, abs=0.01)
    w_sq = np.full(4, PARAMS.hover_rotor_speed ** 2)
    u1, u2, u3, u4 = kernels.rotor_inputs(w_sq, P)
    for mode in (kernels.MODE_REDUCED, kernels.MODE_FULL, kernels.MODE_THESIS_FULL):
        x = np.zeros(kernels.PLANT_SIZE)
        if mode == kernels.MODE_FULL:
            x[6] = 1.0  # identity quaternion
        dx = np.zeros(kernels.PLANT_SIZE)
        kernels.plant_derivative(x, u1, u2, u3, u4, 0.0, mode, P, dx)
        assert np.abs(dx).max() < 1e-12
    traj = simulate(PARAMS, v_cmd=(0.0, 0.0, 0.0), duration=2.0)
    assert np.abs(traj.position).max() < 1e-9
    assert np.allclose(traj.rotor_speeds, PARAMS.hover_rotor_speed, atol=1e-6)


def test_mixer_round_trip_inside_limits():
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = np.array([rng.uniform(3, 7), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-5e-3, 5e-3)])
        w_sq = np.empty(4)
        saturated = kernels.mix(*u, w_sq, P)
        assert not saturated
        assert np.allclose(kernels.rotor_inputs(w_sq, P), u, rtol=1e-12, atol=1e-15)


def test_mixer_gives_yaw_lowest_priority_under_saturation():
    hover_share = PARAMS.mass * PARAMS.gravity
    u = (hover_share * 1.9, 0.0, 0.3, 0.1)  # near full thrust + pitch + a large yaw demand
    w_sq = np.empty(4)
    kernels.mix(*u, w_sq, P)
    applied = kernels.rotor_inputs(w_sq, P)
    assert w_sq.max() <= PARAMS.rotor_speed_max ** 2 + 1e-6
    assert applied[0] == pytest.approx(u[0], rel=1e-12)  # thrust kept
    assert applied[2] == pytest.approx(u[2], rel=1e-12)  # pitch kept
    assert 0.0 < applied[3] < u[3]  # yaw cut to what fits
    assert w_sq.max() == pytest.approx(PARAMS.rotor_speed_max ** 2)


def test_mixer_flags_saturation_when_thrust_and_pitch_do_not_fit():
    w_sq = np.empty(4)
    assert kernels.mix(11.0, 0.0, 3.0, 0.0, w_sq, P)
    assert w_sq.max() == pytest.approx(PARAMS.rotor_speed_max ** 2)
    assert w_sq.min() >= 0.0


def test_heading_error_of_350_degrees_wraps_to_minus_10():
    assert math.degrees(kernels.wrap_angle(math.radians(350.0))) == pytest.approx(-10.0)
    assert kernels.wrap_angle(math.pi) == pytest.approx(math.pi)
    assert kernels.wrap_angle(-math.pi) == pytest.approx(math.pi)


@pytest.mark.parametrize("mode", ["reduced", "full", "thesis_full"])
def test_thesis_step_response_to_0_4_on_every_axis(mode):
    traj = simulate(PARAMS, v_cmd=(0.4, 0.4, 0.4), duration=20.0, mode=mode)
    after2, after10 = traj.t >= 2.0, traj.t >= 10.0
    assert np.abs(traj.velocity[after2, 2] - 0.4).max() < 0.005
    assert np.abs(traj.velocity[after2, :2] - 0.4).max() < 0.05
    assert np.abs(traj.velocity[after10, :2] - 0.4).max() < 0.01
    assert np.abs(traj.body_rates[-1]).max() < 1e-3
    assert np.abs(traj.body_rates).max() < 5.0
    assert not traj.saturated.any()


@pytest.mark.parametrize("direction", [(2, 0, 0), (0, -2, 0), (-1.4, 1.4, 0), (0, 0, -2), (1.2, -1.6, 0)])
@pytest.mark.parametrize("mode", ["reduced", "full", "thesis_full"])
def test_two_metre_per_second_step_in_any_direction_settles(mode, direction):
    # SPEC §2.2 N: within 10 % in about 1 s; the slow PID pole leaves a few-percent tail for ~4 s
    traj = simulate(PARAMS, v_cmd=direction, duration=10.0, mode=mode, sample_dt=0.05)
    error = np.linalg.norm(traj.velocity - np.array(direction, dtype=float), axis=1)
    assert error[traj.t >= 1.5].max() < 0.1 * 2.0
    assert error[-1] < 0.03


ORACLE_CASES = [("reduced", "thesis", {}), ("full", "thesis", {}), ("thesis_full", "thesis", {}),
                ("reduced", "thesis_pi", {}), ("full", "thesis_pi", {}), ("full", "geometric", {}),
                ("reduced", "thesis", {"linear_drag": 0.1, "motor_time_constant": 0.02}),
                ("full", "geometric", {"linear_drag": 0.1, "motor_time_constant": 0.02}),
                ("thesis_full", "thesis_pi", {"linear_drag": 0.3})]


@pytest.mark.parametrize(("mode", "controller", "extras"), ORACLE_CASES)
def test_compiled_cascade_matches_plain_python_oracle(mode, controller, extras):
    rng = np.random.default_rng(7)
    params = QuadrotorParams(mode=mode, controller=controller, **extras)
    windy = bool(extras)
    for trial in range(4):
        batch = VehicleBatch.hover(params, rng.normal(size=(1, 3)), yaw_enu=rng.uniform(-math.pi, math.pi))
        batch.plant[0, 3:6] = rng.normal(scale=0.5, size=3)
        tilt = rng.normal(scale=0.05, size=3)
        if mode == "full":
            euler_ned = np.array([tilt[0], tilt[1], rng.uniform(-3.0, 3.0)])
            batch.plant[0, 6:10] = frames.quaternion_wxyz_from_euler(euler_ned)
            batch.plant[0, 10:13] = rng.normal(scale=0.2, size=3)
        else:
            if mode == "thesis_full":
                batch.plant[0, 6] = tilt[0]
            batch.plant[0, 7] = tilt[1]
        oracle = OracleVehicle(params, mode, batch.plant[0], batch.control[0], batch.rotor_speeds[0])
        commands = rng.uniform(-2, 2, size=(4, 3))
        for v_world in commands:
            wind = rng.normal(scale=2.0, size=(1, 50, 3)) if windy else None
            batch.hold(v_world[None, :], 0.05, wind)
            for j in range(50):
                oracle.step(frames.enu_to_ned(v_world), None if wind is None else frames.enu_to_ned(wind[0, j]))
        assert np.abs(batch.plant[0] - oracle.x).max() < 1e-9, f"trial {trial}"
        assert np.abs(batch.rotor_speeds[0] - oracle.w).max() < 1e-7
        assert np.abs(batch.control[0, 8:11] - oracle.v_integral).max() < 1e-9
        assert batch.saturated_steps[0] == oracle.saturated_steps


def test_batch_of_vehicles_equals_each_vehicle_flown_alone():
    rng = np.random.default_rng(3)
    positions = rng.normal(scale=5, size=(5, 3))
    commands = rng.uniform(-2, 2, size=(5, 3))
    fleet = VehicleBatch.hover(PARAMS, positions)
    fleet.hold(commands, 0.2)
    for k in range(5):
        alone = VehicleBatch.hover(PARAMS, positions[k:k + 1])
        alone.hold(commands[k:k + 1], 0.2)
        assert np.array_equal(alone.plant[0], fleet.plant[k])


@pytest.mark.parametrize("mode", ["reduced", "full", "thesis_full"])
def test_every_mode_and_controller_in_a_fleet_equals_each_vehicle_flown_alone(mode):
    rng = np.random.default_rng(4)
    positions = rng.normal(scale=5, size=(20, 3))  # above PARALLEL_MIN_VEHICLES: the thread pool
    commands = rng.uniform(-2, 2, size=(20, 3))
    for controller in ("thesis", "thesis_pi", "geometric"):
        if controller == "geometric" and mode != "full":
            continue
        params = QuadrotorParams(mode=mode, controller=controller, linear_drag=0.1, motor_time_constant=0.02)
        wind = rng.normal(size=(20, 200, 3))
        fleet = VehicleBatch.hover(params, positions)
        fleet.hold(commands, 0.2, wind)
        for k in (0, 7, 19):
            alone = VehicleBatch.hover(params, positions[k:k + 1])
            alone.hold(commands[k:k + 1], 0.2, wind[k:k + 1])
            assert np.array_equal(alone.plant[0], fleet.plant[k])
            assert np.array_equal(alone.rotor_speeds[0], fleet.rotor_speeds[k])


def test_geometric_controller_needs_the_rigid_body():
    from fishuav_dynamics import ConfigError

    with pytest.raises(ConfigError, match="vehicle.controller"):
        QuadrotorParams(mode="reduced", controller="geometric")
    with pytest.raises(ConfigError, match="vehicle.controller"):
        QuadrotorParams.from_mapping({"controller": "pid"})


def test_reduced_and_full_modes_agree_when_roll_stays_zero():
    # a northward command at psi_NED = 0 needs no roll; only the small gyroscopic roll differs
    reduced = simulate(PARAMS, v_cmd=(0.0, 1.0, 0.3), duration=5.0, mode="reduced")
    full = simulate(PARAMS, v_cmd=(0.0, 1.0, 0.3), duration=5.0, mode="full")
    assert np.abs(full.euler[:, 0]).max() < 1e-3
    assert np.abs(reduced.position - full.position).max() < 2e-3
    vertical_r = simulate(PARAMS, v_cmd=(0.0, 0.0, 1.0), duration=3.0, mode="reduced")
    vertical_f = simulate(PARAMS, v_cmd=(0.0, 0.0, 1.0), duration=3.0, mode="full")
    assert np.abs(vertical_r.position - vertical_f.position).max() < 1e-12


def test_frame_conversions_round_trip():
    rng = np.random.default_rng(5)
    vec = rng.normal(size=(50, 3))
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(vec)), vec)
    assert np.allclose(frames.flu_to_frd(frames.frd_to_flu(vec)), vec)
    assert np.linalg.det(frames.T_WORLD_TO_NED) == pytest.approx(1.0)
    euler = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1.2, 1.2, 50), rng.uniform(-3, 3, 50)])
    back = frames.attitude_enu_to_ned(frames.attitude_ned_to_enu(euler))
    assert np.allclose(back, euler, atol=1e-12)
    # heading north in NED (psi = 0) is yaw +90 deg in ENU; nose-up FRD pitch is negative FLU pitch
    assert frames.attitude_ned_to_enu(np.array([0.0, 0.2, 0.0])) == pytest.approx([0.0, -0.2, math.pi / 2])
    q = frames.quaternion_from_euler(euler)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)


def test_equal_rotor_speeds_above_hover_climb_straight_up():
    w = PARAMS.hover_rotor_speed * 1.05
    traj = simulate(PARAMS, rotor_speeds=(w, w, w, w), duration=1.0, mode="full")
    expected_acc = 4 * PARAMS.thrust_factor * w ** 2 / PARAMS.mass - PARAMS.gravity
    assert traj.position[-1, 2] == pytest.approx(0.5 * expected_acc * 1.0 ** 2, rel=1e-9)
    assert np.abs(traj.position[:, :2]).max() < 1e-12
    assert np.abs(traj.euler).max() < 1e-12 + math.pi / 2 and np.abs(traj.body_rates).max() < 1e-12


def test_differential_rotor_speeds_give_documented_torque_signs():
    h = PARAMS.hover_rotor_speed
    # rotor 1 (front) faster than rotor 3 (rear): nose up = negative FLU pitch rate
    pitch = simulate(PARAMS, rotor_speeds=(h + 5, h, h - 5, h), duration=0.2, mode="full")
    assert pitch.body_rates[-1, 1] < 0 and abs(pitch.body_rates[-1, 0]) < 1e-3 * abs(pitch.body_rates[-1, 1])
    # rotor 2 (left) faster than rotor 4 (right): right side down = positive FLU roll rate
    roll = simulate(PARAMS, rotor_speeds=(h, h + 5, h, h - 5), duration=0.2, mode="full")
    assert roll.body_rates[-1, 0] > 0 and abs(roll.body_rates[-1, 1]) < 1e-3 * roll.body_rates[-1, 0]
    # rotors 1 and 3 (counter-clockwise seen from above) faster: the body yaws clockwise, FLU yaw rate < 0
    yaw = simulate(PARAMS, rotor_speeds=(h + 5, h - 5, h + 5, h - 5), duration=0.2, mode="full")
    assert yaw.body_rates[-1, 2] < 0
    assert np.abs(yaw.position[-1]).max() < 1e-3


def test_simulate_rejects_ambiguous_or_bad_inputs():
    with pytest.raises(ValueError):
        simulate(PARAMS, duration=1.0)
    with pytest.raises(ValueError):
        simulate(PARAMS, v_cmd=(0, 0, 0), rotor_speeds=(0, 0, 0, 0), duration=1.0)
    with pytest.raises(ValueError):
        simulate(PARAMS, v_cmd=(math.nan, 0, 0), duration=1.0)


def test_callable_command_is_followed():
    traj = simulate(PARAMS, v_cmd=lambda t: (0.0, 0.5 if t > 1.0 else 0.0, 0.0), duration=12.0)
    assert abs(traj.velocity[traj.t <= 1.0, 1]).max() < 1e-12
    assert traj.velocity[-1, 1] == pytest.approx(0.5, abs=0.01)


def test_shifted_sin_cos_equals_sin_cos_of_the_sum_on_both_branches():
    """The RK4 stages' angle-addition shortcut: series branch (|delta| < 0.03) and direct branch."""
    rng = np.random.default_rng(5)
    angles = rng.uniform(-math.pi, math.pi, 400)
    for delta_scale in (1e-6, 1e-3, 0.029, 0.2, 2.0):
        for angle, delta in zip(angles, rng.uniform(-delta_scale, delta_scale, angles.size), strict=True):
            s, c = kernels.shifted_sin_cos(angle, math.sin(angle), math.cos(angle), delta)
            assert abs(s - math.sin(angle + delta)) < 1e-15
            assert abs(c - math.cos(angle + delta)) < 1e-15


def test_rk4_stage_trig_shortcut_matches_textbook_rk4():
    """rk4_step (stage sin/cos by angle addition) vs textbook RK4 with sin/cos of every stage state."""
    rng = np.random.default_rng(6)
    scratch = [np.empty(kernels.PLANT_SIZE) for _ in range(5)]
    h = PARAMS.integrator_step

    def f(x, u, mode):
        dx = np.empty(kernels.PLANT_SIZE)
        kernels.plant_derivative(x, *u, 10.0, mode, P, dx)
        return dx

    for mode in (kernels.MODE_REDUCED, kernels.MODE_THESIS_FULL):
        for _ in range(100):
            x = rng.normal(0.0, 1.0, kernels.PLANT_SIZE)
            x[12] = 0.0
            x[9:12] *= 20.0  # Euler rates up to ~60 rad/s: stages on the direct branch too
            if mode == kernels.MODE_REDUCED:
                x[6] = x[9] = 0.0
            u = (rng.uniform(3, 7), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-5e-3, 5e-3))
            k1 = f(x, u, mode)
            k2 = f(x + 0.5 * h * k1, u, mode)
            k3 = f(x + 0.5 * h * k2, u, mode)
            k4 = f(x + h * k3, u, mode)
            expected = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            got = x.copy()
            inputs = np.tile(np.array([*u, 10.0]), (kernels.INPUT_ROWS, 1))
            kernels.rk4_step(got, inputs, np.zeros(3), mode, P, *scratch)
            assert np.abs(got - expected).max() < 1e-13


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal values and equal signs of zero (np.array_equal alone takes -0.0 == 0.0)."""
    return np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("mode", ["reduced", "thesis_full", "full"])
def test_fleet_hold_kernel_equals_the_per_vehicle_oracle(mode):
    """kernels.hold_fleet (scalars in registers) flies bit for bit as advance_hold_batch (the per-vehicle oracle)
    for every controller, with and without motor lag, drag and wind, through many holds and saturations."""
    rng = np.random.default_rng(11)
    for controller in ("thesis", "thesis_pi", "geometric"):
        if controller == "geometric" and mode != "full":
            continue
        for lag, drag, windy in ((0.0, 0.0, False), (0.02, 0.0, False), (0.0, 0.1, True), (0.02, 0.1, True)):
            params = QuadrotorParams(mode=mode, controller=controller, linear_drag=drag, motor_time_constant=lag)
            n = 5
            oracle = VehicleBatch.hover(params, rng.normal(scale=5, size=(n, 3)), rng.uniform(-3, 3, n))
            fleet, pooled = oracle.copy(), oracle.copy()
            p = params.as_array()
            for _ in range(12):
                commands = rng.uniform(-6, 6, size=(n, 3))  # beyond the tilt limit: saturations happen
                wind = rng.normal(size=(n, 200, 3)) if windy else np.zeros((n, 0, 3))
                kernels.advance_hold_batch(oracle.plant, oracle.control, oracle.rotor_speeds, commands, wind, 200,
                                           params.mode_index, p, oracle.saturated_steps)
                kernels.hold_fleet(fleet.plant, fleet.control, fleet.rotor_speeds, commands, wind, 200,
                                   params.mode_index, p, fleet.saturated_steps)
                kernels.hold_fleet_parallel(pooled.plant, pooled.control, pooled.rotor_speeds, commands, wind, 200,
                                            params.mode_index, p, pooled.saturated_steps)
            assert oracle.saturated_steps.sum() > 0
            for batch in (fleet, pooled):
                assert _same_bits(batch.plant, oracle.plant), (controller, lag, drag, windy)
                assert _same_bits(batch.control, oracle.control)
                assert _same_bits(batch.rotor_speeds, oracle.rotor_speeds)
                assert np.array_equal(batch.saturated_steps, oracle.saturated_steps)


def test_scalar_mixer_equals_the_array_mixer():
    rng = np.random.default_rng(12)
    p = PARAMS.as_array()
    hover = PARAMS.mass * PARAMS.gravity
    for u in rng.normal(scale=[hover, 0.5, 0.5, 0.02], size=(2000, 4)) + [hover, 0, 0, 0]:
        w_sq = np.empty(4)
        saturated = kernels.mix(*u, w_sq, p)
        scalar = kernels.mix_scalar(*u, p)
        assert scalar[0] == saturated and _same_bits(np.array(scalar[1:]), w_sq)
