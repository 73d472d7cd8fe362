"""An independent check of our rigid body against RotorPy: the same open-loop rotor speeds in both simulators.

RotorPy 3.0.0 (``pip install rotorpy==3.0.0``, a bench-only extra) is an independent multirotor simulator
(ENU world / FLU body, quaternion scalar last, scipy ``solve_ivp`` per step). Its ``Multirotor`` is
configured with OUR vehicle (``QuadrotorParams``): mass, inertia, the '+' rotor layout written in FLU
(rotor 1 front (+L, 0, 0), 2 left (0, +L, 0), 3 rear, 4 right (0, -L, 0)), thrust k_eta = b, yaw moment
k_m = d (RotorPy's k_m is the moment coefficient itself, N m s^2: M_z = dir_i k_m w_i^2; only its
allocator uses the ratio k_m / k_eta), reaction-torque directions (-1, +1, -1, +1) (rotors 1, 3 spin
counter-clockwise seen from above, so their drag torque on the body is clockwise: -z in FLU), rotor
speeds 0..1000 rad/s, ``aero=False`` (no parasitic drag, rotor drag, flapping or translational lift),
``enable_ground=False``, no motor noise, control abstraction ``cmd_motor_speeds``.

Model differences and how they are handled:

- RotorPy always has first-order motors (its ``tau_m`` divides, 0 is not allowed). Instantaneous rotors (our
  default, ``motor_time_constant = 0``) are obtained exactly by writing the commanded speeds into RotorPy's
  rotor-speed state before every step: ω̇ = (ω_cmd − ω)/τ_m is then 0 throughout the step. One row flies
  both with the same motor lag (τ_m = 20 ms) instead, RotorPy integrating it inside solve_ivp.
- RotorPy has no rotor gyroscopic torque. The plain comparison therefore flies ours with I_R = 0; a second
  one adds the torque to RotorPy (``GyroMultirotor``, derived here in FLU: rotor spin s_i = −dir_i, rotor
  momentum h_R = I_R Σ s_i w_i e_z, body torque −Ω × h_R) and flies ours with its I_R.
- RotorPy integrates each command interval with solve_ivp: here DOP853 at rtol 1e-11, atol 1e-12, so the
  difference is our fixed-step RK4 (h = 1 ms); one row shows RotorPy's default RK45 tolerances (1e-3, 1e-6).

Both start at rest in hover at the origin facing north (ENU yaw 90°); commands are piecewise constant per
COMMAND_DT and the trajectories are compared at those instants: max position difference, max attitude
difference (the angle of R_oursᵀ R_RotorPy, both FLU to ENU) and max body-rate difference (FLU). ``reduced``
(roll ≡ 0) is compared only where it is meant to be exact (no roll); ``thesis_full`` (the thesis's printed
Euler-angle equations) is exact only about one axis from level and shows it on the combined manoeuvre.

    .venv/bin/python bench/rotorpy_check.py
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import time
from collections.abc import Callable

import numpy as np

from fishuav_dynamics import QuadrotorParams, VehicleBatch, simulate
from fishuav_dynamics.core import frames

COMMAND_DT = 0.01  # s, rotor commands held piecewise constant; also the comparison instants
DURATION = 2.0  # s per manoeuvre
YAW0_ENU = math.pi / 2  # facing north, VehicleBatch.hover's default
ROTORPY_TIGHT = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-12}
ROTORPY_DEFAULT: dict = {"method": "RK45"}  # solve_ivp's defaults: rtol 1e-3, atol 1e-6
LAG_TAU = 0.02  # s, the motor time constant of the lag row
# RotorPy's reaction-torque direction per rotor (M_z = dir_i k_m w_i^2, FLU): rotors 1, 3 counter-clockwise
ROTOR_DIRECTIONS = np.array([-1.0, 1.0, -1.0, 1.0])


def rotor_speeds_for(params: QuadrotorParams, u1, u2, u3, u4) -> np.ndarray:
    """Our (3.10)/(3.11) inverted: rotor speeds (..., 4) giving thrust u1 and torques u2, u3, u4 (FRD)."""
    b, d = params.thrust_factor, params.drag_factor
    s13, s24 = 0.5 * (u1 / b + u4 / d), 0.5 * (u1 / b - u4 / d)
    sq = np.stack([0.5 * (s13 + u3 / b), 0.5 * (s24 + u2 / b), 0.5 * (s13 - u3 / b), 0.5 * (s24 - u2 / b)], axis=-1)
    return np.sqrt(sq)


def _pulses(t: np.ndarray, *edges: tuple[float, float, float]) -> np.ndarray:
    """Sum of rectangular pulses (start, end, value) on the command grid ``t``."""
    out = np.zeros_like(t)
    for start, end, value in edges:
        out += np.where((t >= start - 1e-9) & (t < end - 1e-9), value, 0.0)
    return out


def manoeuvres(params: QuadrotorParams) -> dict[str, np.ndarray]:
    """Name -> (DURATION / COMMAND_DT, 4) rotor speed commands (rad/s), each starting from hover."""
    t = np.arange(int(round(DURATION / COMMAND_DT))) * COMMAND_DT
    weight = params.mass * params.gravity
    bw2 = weight / 4.0  # b w_h^2: one rotor's hover thrust
    dw2 = params.drag_factor / params.thrust_factor * bw2  # d w_h^2
    zero = np.zeros_like(t)
    # torques as fractions of the hover terms: a rotor's w^2 moves by about 2x that fraction
    doublet = _pulses(t, (0.2, 0.45, 1.0), (0.45, 0.7, -1.0))
    return {
        "hover": rotor_speeds_for(params, weight + zero, zero, zero, zero),
        "pitch doublet": rotor_speeds_for(params, weight + zero, zero, 0.08 * bw2 * doublet, zero),
        "roll doublet": rotor_speeds_for(params, weight + zero, 0.08 * bw2 * doublet, zero, zero),
        "yaw": rotor_speeds_for(params, weight + zero, zero, zero,
                                0.4 * dw2 * _pulses(t, (0.1, 0.6, 1.0), (0.6, 1.1, -1.0))),
        "combined roll/pitch/yaw": rotor_speeds_for(
            params, weight * (1.0 + 0.003 * np.sin(2 * math.pi * 0.5 * t)),
            0.03 * bw2 * np.cos(2 * math.pi * 0.8 * t), 0.03 * bw2 * np.cos(2 * math.pi * 1.1 * t + 0.3),
            0.09 * dw2 * np.cos(2 * math.pi * 0.35 * t)),
        "climb": rotor_speeds_for(params, weight * (1.0 + _pulses(t, (0.2, 0.7, 0.15), (1.2, 1.5, -0.15))),
                                  zero, zero, zero),
    }


@dataclasses.dataclass(frozen=True)
class Flight:
    """Samples at the command instants (S = n_commands + 1): ENU position, FLU-to-ENU rotation, FLU rates."""

    position: np.ndarray  # (S, 3)
    rotation: np.ndarray  # (S, 3, 3)
    body_rates: np.ndarray  # (S, 3)


def fly_ours(params: QuadrotorParams, commands: np.ndarray, mode: str) -> Flight:
    params = dataclasses.replace(params, mode=mode)
    state0 = VehicleBatch.hover(params, np.zeros((1, 3)), yaw_enu=YAW0_ENU)
    last = len(commands) - 1

    def command(t: float) -> np.ndarray:
        return commands[min(int(t / COMMAND_DT + 1e-9), last)]

    tr = simulate(params, rotor_speeds=command, duration=len(commands) * COMMAND_DT, state0=state0,
                  sample_dt=COMMAND_DT)
    e = tr.euler
    return Flight(tr.position, frames.rotation_zyx(e[:, 0], e[:, 1], e[:, 2]), tr.body_rates)


def rotorpy_params(params: QuadrotorParams, tau_m: float) -> dict:
    """RotorPy's parameter dictionary for our vehicle (see the module docstring)."""
    L = params.arm_length
    return {
        "mass": params.mass, "Ixx": params.inertia_x, "Iyy": params.inertia_y, "Izz": params.inertia_z,
        "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {"r1": np.array([L, 0.0, 0.0]), "r2": np.array([0.0, L, 0.0]),
                      "r3": np.array([-L, 0.0, 0.0]), "r4": np.array([0.0, -L, 0.0])},
        "rotor_directions": ROTOR_DIRECTIONS.copy(),
        "rI": np.zeros(3),
        "c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0,
        "k_eta": params.thrust_factor, "k_m": params.drag_factor,
        "k_d": 0.0, "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0,
        "tau_m": tau_m, "rotor_speed_min": params.rotor_speed_min, "rotor_speed_max": params.rotor_speed_max,
        "motor_noise_std": 0.0,
    }


def make_multirotor(params: QuadrotorParams, tau_m: float, rotor_inertia: float, integrator_kwargs: dict):
    """A RotorPy ``Multirotor`` for our vehicle; with ``rotor_inertia`` > 0 it also feels the rotors'
    gyroscopic torque, which RotorPy itself does not model."""
    from rotorpy.vehicles.multirotor import Multirotor

    class GyroMultirotor(Multirotor):
        def compute_body_wrench(self, body_rates, rotor_speeds, body_airspeed_vector):
            force, moment = super().compute_body_wrench(body_rates, rotor_speeds, body_airspeed_vector)
            spin = -ROTOR_DIRECTIONS  # +1: counter-clockwise seen from above (+z FLU)
            h_rotors = np.array([0.0, 0.0, rotor_inertia * float(spin @ rotor_speeds)])
            return force, moment - np.cross(body_rates, h_rotors)

    w_hover = params.hover_rotor_speed
    initial = {"x": np.zeros(3), "v": np.zeros(3), "w": np.zeros(3), "wind": np.zeros(3),
               "q": np.array([0.0, 0.0, math.sin(YAW0_ENU / 2), math.cos(YAW0_ENU / 2)]),  # [i, j, k, w]
               "rotor_speeds": np.full(4, w_hover)}
    cls = GyroMultirotor if rotor_inertia > 0.0 else Multirotor
    return cls(rotorpy_params(params, tau_m), initial_state=initial, control_abstraction="cmd_motor_speeds",
               aero=False, enable_ground=False, integrator_kwargs=dict(integrator_kwargs))


def fly_rotorpy(params: QuadrotorParams, commands: np.ndarray, *, tau_m: float = 0.0, rotor_inertia: float = 0.0,
                integrator_kwargs: dict | None = None) -> Flight:
    """RotorPy flying ``commands``; ``tau_m`` = 0: instantaneous rotors (rotor state set to each command)."""
    from scipy.spatial.transform import Rotation

    vehicle = make_multirotor(params, tau_m if tau_m > 0.0 else 1.0, rotor_inertia,
                              ROTORPY_TIGHT if integrator_kwargs is None else integrator_kwargs)
    state = {key: np.array(value, dtype=float) for key, value in vehicle.initial_state.items()}
    positions, quaternions, rates = [state["x"].copy()], [state["q"].copy()], [state["w"].copy()]
    for cmd in commands:
        cmd = np.clip(cmd, params.rotor_speed_min, params.rotor_speed_max)
        if tau_m <= 0.0:
            state["rotor_speeds"] = cmd.copy()  # instantaneous motors: ω̇ = 0 over the step
        state = vehicle.step(state, {"cmd_motor_speeds": cmd}, COMMAND_DT)
        positions.append(state["x"].copy())
        quaternions.append(state["q"].copy())
        rates.append(state["w"].copy())
    return Flight(np.array(positions), Rotation.from_quat(np.array(quaternions)).as_matrix(), np.array(rates))


def attitude_angle(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of R_aᵀ R_b, accurate near 0 (atan2 of the skew and symmetric parts)."""
    rel = np.swapaxes(r_a, -1, -2) @ r_b
    skew = np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                     rel[..., 1, 0] - rel[..., 0, 1]], axis=-1)
    return np.arctan2(0.5 * np.linalg.norm(skew, axis=-1), 0.5 * (np.trace(rel, axis1=-2, axis2=-1) - 1.0))


def differences(ours: Flight, theirs: Flight) -> dict[str, float]:
    """Max over the flight of the position (m), attitude (deg) and body-rate (rad/s) differences."""
    return {
        "position_m": float(np.max(np.linalg.norm(ours.position - theirs.position, axis=-1))),
        "attitude_deg": float(np.degrees(np.max(attitude_angle(ours.rotation, theirs.rotation)))),
        "rate_rad_s": float(np.max(np.linalg.norm(ours.body_rates - theirs.body_rates, axis=-1))),
    }


def excursion(flight: Flight) -> dict[str, float]:
    """How far the manoeuvre went: max distance from the start, max tilt, max |Ω| and the final heading change."""
    up = flight.rotation[:, :, 2]
    heading = np.unwrap(np.arctan2(flight.rotation[:, 1, 0], flight.rotation[:, 0, 0]))
    return {"distance_m": float(np.max(np.linalg.norm(flight.position, axis=-1))),
            "tilt_deg": float(np.degrees(np.max(np.arccos(np.clip(up[:, 2], -1.0, 1.0))))),
            "yaw_deg": float(np.degrees(np.max(np.abs(heading - heading[0])))),
            "rate_rad_s": float(np.max(np.linalg.norm(flight.body_rates, axis=-1)))}


# manoeuvres where roll stays 0, so `reduced` (3.13) is meant to be exact
REDUCED_EXACT = ("hover", "pitch doublet", "yaw", "climb")
COMBINED = "combined roll/pitch/yaw"


def comparisons(params: QuadrotorParams, names: list[str] | None = None
                ) -> list[tuple[str, str, Callable[[], Flight], Callable[[], Flight]]]:
    """(manoeuvre, what is compared, our flight, RotorPy's flight) for the table; RotorPy flights are shared
    between rows (each is flown once)."""
    no_gyro = dataclasses.replace(params, rotor_inertia=0.0)
    lag = dataclasses.replace(no_gyro, motor_time_constant=LAG_TAU)
    I_R = f"I_R = {params.rotor_inertia:g}"
    rows = []
    for name, commands in manoeuvres(params).items():
        if names is not None and name not in names:
            continue
        plain = functools.cache(lambda c=commands: fly_rotorpy(no_gyro, c))

        def ours(mode, vehicle=no_gyro, c=commands):
            return lambda: fly_ours(vehicle, c, mode)

        rows.append((name, "full, I_R = 0 vs RotorPy", ours("full"), plain))
        rows.append((name, f"full, {I_R} vs RotorPy + rotor gyroscopic torque", ours("full", params),
                     lambda c=commands: fly_rotorpy(params, c, rotor_inertia=params.rotor_inertia)))
        rows.append((name, "thesis_full, I_R = 0 vs RotorPy", ours("thesis_full"), plain))
        if name in REDUCED_EXACT:
            rows.append((name, "reduced, I_R = 0 vs RotorPy", ours("reduced"), plain))
        if name == COMBINED:
            rows.append((name, f"full, {I_R} vs RotorPy (no gyroscopic torque)", ours("full", params), plain))
            rows.append((name, "full, I_R = 0 vs RotorPy at solve_ivp's default RK45 tolerances", ours("full"),
                         lambda c=commands: fly_rotorpy(no_gyro, c, integrator_kwargs=ROTORPY_DEFAULT)))
            rows.append((name, f"full, I_R = 0, both with motor lag τ_m = {LAG_TAU * 1e3:g} ms", ours("full", lag),
                         lambda c=commands: fly_rotorpy(lag, c, tau_m=LAG_TAU)))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.parse_args()
    params = QuadrotorParams()
    w_hover = params.hover_rotor_speed
    t0 = time.perf_counter()
    print(f"{DURATION:g} s per manoeuvre, rotor commands held {COMMAND_DT * 1e3:g} ms, our RK4 h = "
          f"{params.integrator_step * 1e3:g} ms, RotorPy solve_ivp {ROTORPY_TIGHT}; hover {w_hover:.2f} rad/s\n")
    rows = comparisons(params)
    print("| manoeuvre | rotor speeds vs hover | max distance | max tilt | max heading change | max body rate |")
    print("|---|---|---|---|---|---|")
    for name, commands in manoeuvres(params).items():
        plain = next(theirs for row_name, _, _, theirs in rows if row_name == name)
        ex = excursion(plain())
        spread = np.max(np.abs(commands / w_hover - 1.0)) * 100.0
        print(f"| {name} | ±{spread:.1f} % | {ex['distance_m']:.2f} m | {ex['tilt_deg']:.1f}° | "
              f"{ex['yaw_deg']:.1f}° | {ex['rate_rad_s']:.2f} rad/s |")
    print()
    print("| manoeuvre | compared | max Δ position (m) | max Δ attitude (deg) | max Δ body rate (rad/s) |")
    print("|---|---|---|---|---|")
    for name, label, ours, theirs in rows:
        d = differences(ours(), theirs())
        print(f"| {name} | {label} | {d['position_m']:.1e} | {d['attitude_deg']:.1e} | {d['rate_rad_s']:.1e} |")
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
