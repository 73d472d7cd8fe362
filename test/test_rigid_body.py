"""The exact rigid body of SPEC §1 Mode B from first principles: conservation laws, an independent
integrator (scipy DOP853 on a rotation-matrix form of the same equations), the gyroscopic sign, the
printed (3.12) as an approximation, and the motor lag / drag / wind terms of SPEC §8.4."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fishuav_dynamics import QuadrotorParams, VehicleBatch, simulate
from fishuav_dynamics.core import frames, kernels

PARAMS = QuadrotorParams(mode="full")
P = PARAMS.as_array()
J = np.diag([PARAMS.inertia_x, PARAMS.inertia_y, PARAMS.inertia_z])
E3 = np.array([0.0, 0.0, 1.0])


def inputs(u1: float, u2: float, u3: float, u4: float, q: float) -> np.ndarray:
    return np.tile(np.array([u1, u2, u3, u4, q], dtype=float), (kernels.INPUT_ROWS, 1))


def rigid_state(rates_frd, euler=(0.0, 0.0, 0.0)) -> np.ndarray:
    x = np.zeros(kernels.PLANT_SIZE)
    x[6:10] = frames.quaternion_wxyz_from_euler(np.asarray(euler, dtype=float))
    x[10:13] = rates_frd
    return x


def world_momentum(x: np.ndarray, q_rotor: float) -> np.ndarray:
    """Angular momentum of body + rotors in the (inertial) NED frame: R (J Ω + h_R), h_R = −I_R q e3."""
    rotation = frames.rotation_from_quaternion(x[6:10])
    return rotation @ (J @ x[10:13] - PARAMS.rotor_inertia * q_rotor * E3)


def fly_torque_free(x: np.ndarray, q_rotor: float, seconds: float) -> list[np.ndarray]:
    """Thrust = weight, no net torque, rotors spinning with net speed ``q_rotor``; states every 0.1 s."""
    scratch = [np.empty(kernels.PLANT_SIZE) for _ in range(5)]
    u = inputs(PARAMS.mass * PARAMS.gravity, 0.0, 0.0, 0.0, q_rotor)
    still = np.zeros(3)
    states = [x.copy()]
    for step in range(int(round(seconds / PARAMS.integrator_step))):
        kernels.rk4_step(x, u, still, kernels.MODE_FULL, P, *scratch)
        if (step + 1) % 100 == 0:
            states.append(x.copy())
    return states


@pytest.mark.parametrize("rates", [(0.05, 0.0, 0.0), (0.8, -0.5, 1.2), (3.0, 0.2, -2.0)])
@pytest.mark.parametrize("q_rotor", [0.0, 217.0])
def test_torque_free_angular_momentum_is_conserved_over_10_s(rates, q_rotor):
    states = fly_torque_free(rigid_state(rates, euler=(0.1, -0.2, 0.3)), q_rotor, 10.0)
    h0 = world_momentum(states[0], q_rotor)
    drift = max(np.linalg.norm(world_momentum(x, q_rotor) - h0) for x in states)
    assert drift <= 1e-9 * np.linalg.norm(h0)
    assert max(abs(np.linalg.norm(x[6:10]) - 1.0) for x in states) < 1e-14


@pytest.mark.parametrize("q_rotor", [0.0, 217.0])
def test_kinetic_energy_is_conserved_in_a_torque_free_spin(q_rotor):
    # the gyroscopic torque I_R q (Ω×e3) is perpendicular to Ω: it does no work either
    states = fly_torque_free(rigid_state((1.5, -0.7, 2.5)), q_rotor, 10.0)
    energy = [0.5 * x[10:13] @ J @ x[10:13] for x in states]
    assert max(abs(e - energy[0]) for e in energy) <= 1e-9 * energy[0]


def test_the_printed_gyroscopic_sign_would_create_angular_momentum():
    """SPEC §1 (3.9): integrate the same body with −I_R q (Ω×e3) (the thesis's sign) independently: the
    world momentum changes by more than the body's own; the kernel's sign conserves it (previous test)."""
    q_rotor, h = 217.0, 1e-3

    def derivative(state, sign):
        rotation, omega = state[:9].reshape(3, 3), state[9:]
        torque = sign * PARAMS.rotor_inertia * q_rotor * np.cross(omega, E3) - np.cross(omega, J @ omega)
        skew = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        return np.concatenate([(rotation @ skew).ravel(), np.linalg.solve(J, torque)])

    def grow(sign):
        state = np.concatenate([np.eye(3).ravel(), [0.05, 0.0, 0.0]])
        h_body = J @ state[9:]
        def momentum(s):
            return s[:9].reshape(3, 3) @ (J @ s[9:] - PARAMS.rotor_inertia * q_rotor * E3)
        h0 = momentum(state)
        for _ in range(1000):  # 1 s of RK4
            k1 = derivative(state, sign)
            k2 = derivative(state + 0.5 * h * k1, sign)
            k3 = derivative(state + 0.5 * h * k2, sign)
            k4 = derivative(state + h * k3, sign)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.linalg.norm(momentum(state) - h0) / np.linalg.norm(h_body)

    assert grow(+1.0) < 1e-9
    assert grow(-1.0) > 1.0  # measured 2.7x the body's own momentum after 1 s


class IndependentQuadrotor:
    """The same physics written apart from the kernels: rotation-matrix attitude, explicit rotor geometry
    (forces and torques summed rotor by rotor), optional motor states; integrated by scipy's DOP853."""

    def __init__(self, params: QuadrotorParams, wind_ned=(0.0, 0.0, 0.0)) -> None:
        self.p = params
        arm = params.arm_length
        self.rotor_positions = np.array([[arm, 0, 0], [0, -arm, 0], [-arm, 0, 0], [0, arm, 0]], dtype=float)
        self.spin_up = np.array([1.0, -1.0, 1.0, -1.0])  # +1: counter-clockwise seen from above
        self.wind = np.asarray(wind_ned, dtype=float)

    def derivative(self, _t, s, w_cmd):
        p = self.p
        v, rotation, omega = s[3:6], s[6:15].reshape(3, 3), s[15:18]
        lag = p.motor_time_constant > 0
        w = s[18:22] if lag else w_cmd
        thrusts = p.thrust_factor * w ** 2  # along body up = −e3 (FRD)
        torque = np.zeros(3)
        for i in range(4):
            torque += np.cross(self.rotor_positions[i], -thrusts[i] * E3)
            # rotor drag torque opposes the rotor's spin: a counter-clockwise rotor (spin up = −e3) pushes +e3
            torque += self.spin_up[i] * p.drag_factor * w[i] ** 2 * E3
        rotor_momentum = -p.rotor_inertia * np.sum(self.spin_up * w) * E3
        omega_dot = np.linalg.solve(J, torque - np.cross(omega, J @ omega + rotor_momentum))
        force = p.mass * p.gravity * E3 - thrusts.sum() * (rotation @ E3) - p.linear_drag * (v - self.wind)
        skew = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        out = [v, force / p.mass, (rotation @ skew).ravel(), omega_dot]
        if lag:
            out.append((w_cmd - w) / p.motor_time_constant)
        return np.concatenate(out)

    def fly(self, segments: np.ndarray, segment_s: float) -> np.ndarray:
        """Positions (NED) after each constant-command segment, from hover at rest."""
        s = np.concatenate([np.zeros(6), np.eye(3).ravel(), np.zeros(3)])
        if self.p.motor_time_constant > 0:
            s = np.concatenate([s, np.full(4, self.p.hover_rotor_speed)])
        out = []
        for w_cmd in segments:
            sol = solve_ivp(self.derivative, (0.0, segment_s), s, method="DOP853", rtol=1e-12, atol=1e-13,
                            args=(w_cmd,))
            s = sol.y[:, -1]
            out.append(s[0:3].copy())
        return np.array(out)


def fly_kernel(params: QuadrotorParams, segments: np.ndarray, segment_s: float, wind_ned=None) -> np.ndarray:
    vehicle = VehicleBatch.hover(params, np.zeros((1, 3)), yaw_enu=math.pi / 2)
    x, w = vehicle.plant[0], vehicle.rotor_speeds[0]
    per = int(round(segment_s / params.integrator_step))
    air = np.zeros((0, 3)) if wind_ned is None else np.tile(np.asarray(wind_ned, dtype=float), (per, 1))
    out = []
    for w_cmd in segments:
        kernels.advance_open_loop(x, w, np.tile(w_cmd, (per, 1)), air, params.mode_index, params.as_array())
        out.append(x[0:3].copy())
    return np.array(out)


def arbitrary_rotor_commands(seed: int, n: int, spread: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return PARAMS.hover_rotor_speed * (1.0 + rng.uniform(-spread, spread, size=(n, 4)))


@pytest.mark.parametrize("extras", [{}, {"linear_drag": 0.15, "motor_time_constant": 0.03}])
def test_rigid_body_agrees_with_an_independent_dop853_integrator_over_2_s(extras):
    params = QuadrotorParams(mode="full", **extras)
    wind = (1.5, -2.0, 0.3) if extras else None
    segments = arbitrary_rotor_commands(11, 200, 0.02)  # a new command every 10 ms for 2 s, within 2 % of hover
    ours = fly_kernel(params, segments, 0.01, wind)
    theirs = IndependentQuadrotor(params, wind or (0.0, 0.0, 0.0)).fly(segments, 0.01)
    assert np.abs(theirs).max() > 0.05  # the manoeuvre goes somewhere
    assert np.abs(ours - theirs).max() < 1e-6


def test_printed_3_12_is_exact_on_one_axis_and_off_on_a_combined_manoeuvre():
    h = PARAMS.hover_rotor_speed
    # rotors 1/3 only, w1^2 + w3^2 = 2 h^2: a pure pitch torque, no yaw torque; without rotor inertia no
    # gyroscopic roll either, so the rotation stays about one body axis
    pitch = (h * math.sqrt(1.008), h, h * math.sqrt(0.992), h)
    no_gyro = QuadrotorParams(rotor_inertia=0.0)
    exact = simulate(no_gyro, rotor_speeds=pitch, duration=1.0, mode="full")
    printed = simulate(no_gyro, rotor_speeds=pitch, duration=1.0, mode="thesis_full")
    assert np.abs(exact.position - printed.position).max() < 1e-12
    assert np.abs(exact.euler - printed.euler).max() < 1e-12

    def combined(t):  # roll, pitch and yaw together, within ~1.1 % of hover
        return h * (1.0 + 0.011 * np.array([math.sin(3 * t), math.cos(2 * t), -math.sin(3 * t), -math.cos(2.5 * t)]))

    exact = simulate(PARAMS, rotor_speeds=combined, duration=2.0, mode="full")
    printed = simulate(PARAMS, rotor_speeds=combined, duration=2.0, mode="thesis_full")
    assert np.abs(exact.position - printed.position).max() > 0.01


def test_open_loop_flip_through_vertical_pitch_stays_finite():
    """ZYX Euler rates are singular at θ = ±90°; the quaternion state is not."""
    h = PARAMS.hover_rotor_speed
    traj = simulate(PARAMS, rotor_speeds=(h * math.sqrt(1.1), h, h * math.sqrt(0.9), h), duration=1.5, mode="full")
    assert np.all(np.isfinite(traj.position)) and np.all(np.isfinite(traj.euler))
    assert np.abs(traj.euler[:, 1]).max() > math.radians(85)  # it did pass (near) the vertical
    assert np.abs(traj.body_rates[:, 1]).max() > 5.0


def test_motor_lag_is_the_first_order_response():
    params = QuadrotorParams(mode="full", motor_time_constant=0.05)
    h = params.hover_rotor_speed
    traj = simulate(params, rotor_speeds=(h + 50, h + 50, h + 50, h + 50), duration=0.2, sample_dt=0.01)
    expected = h + 50 * (1 - np.exp(-traj.t / 0.05))
    assert np.abs(traj.rotor_speeds - expected[:, None]).max() < 1e-9


def test_drag_gives_the_terminal_velocity_in_a_steady_wind():
    params = QuadrotorParams(mode="full", linear_drag=0.2)
    h = params.hover_rotor_speed
    traj = simulate(params, rotor_speeds=(h, h, h, h), duration=60.0, wind=(3.0, -1.0, 0.0), sample_dt=1.0)
    assert traj.velocity[-1] == pytest.approx([3.0, -1.0, 0.0], abs=1e-6)  # carried along at the wind's speed


def test_gust_recursion_equals_its_textbook_loop_and_has_the_stationary_spread():
    from fishuav_dynamics.core import wind

    rng = np.random.default_rng(3)
    noise = rng.standard_normal((5000, 3))
    state = np.array([0.3, -0.2, 0.1])
    expected, value = np.empty_like(noise), state.copy()
    decay = math.exp(-1e-3 / 0.05)
    for j in range(noise.shape[0]):  # the SPEC §8.4 recursion written out
        value = decay * value + 0.8 * math.sqrt(1 - decay ** 2) * noise[j]
        expected[j] = value
    got = wind.gauss_markov_sequence(state, noise, 1e-3, 0.05, 0.8)
    assert np.abs(got - expected).max() < 1e-12 and np.array_equal(state, got[-1])
    model = wind.WindModel(wind.WindParams(gust_std=0.8, gust_time_constant=0.05), 4, 1e-3, 0.2)
    samples = np.concatenate([model.fleet_interval(i) for i in range(500)])  # 100 s = 2000 correlation times
    assert samples.std(axis=0) == pytest.approx([0.8, 0.8, 0.8], rel=0.08)
    assert np.abs(samples.mean(axis=0)).max() < 0.1
