"""Quadrotor parameters, thesis Table 5.1 and SPEC §1–§2 (frozen, validated, YAML-loadable)."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import ClassVar

import numpy as np

from fishuav_dynamics.core.paramspec import ConfigBlock, ConfigError, param

MODES = ("reduced", "full", "thesis_full")
CONTROLLERS = ("thesis", "thesis_pi", "geometric")


@dataclasses.dataclass(frozen=True)
class QuadrotorParams(ConfigBlock):
    """Physical constants, limits and gains of one quadrotor (defaults: Table 5.1, SPEC §2)."""

    BLOCK: ClassVar[str] = "vehicle"

    mass: float = param(0.5, unit="kg", doc="vehicle mass m", low=0.0, low_open=True)
    arm_length: float = param(0.2, unit="m", doc="lever L, centre to rotor", low=0.0, low_open=True)
    inertia_x: float = param(4.85e-3, unit="kg m^2", doc="I_x", low=0.0, low_open=True)
    inertia_y: float = param(4.85e-3, unit="kg m^2", doc="I_y", low=0.0, low_open=True)
    inertia_z: float = param(8.81e-3, unit="kg m^2", doc="I_z", low=0.0, low_open=True)
    rotor_inertia: float = param(3.36e-5, unit="kg m^2", doc="I_R, rotor inertia", low=0.0)
    thrust_factor: float = param(2.92e-6, unit="N s^2", doc="b, F_i = b w_i^2", low=0.0, low_open=True)
    drag_factor: float = param(1.12e-7, unit="N m s^2", doc="d, yaw torque factor", low=0.0, low_open=True)
    gravity: float = param(9.81, unit="m/s^2", doc="g", low=0.0, low_open=True)
    rotor_speed_min: float = param(0.0, unit="rad/s", doc="omega_min", low=0.0)
    rotor_speed_max: float = param(1000.0, unit="rad/s", doc="omega_max", low=0.0, low_open=True)
    tilt_max: float = param(math.radians(30.0), unit="rad", doc="theta_max, tilt limit of the outer loop",
                            low=0.0, high=1.4, low_open=True)
    velocity_gain: tuple[float, float, float] = param((5.0, 5.0, 5.0), unit="1/s", doc="k1, k2, k3 (3.21)",
                                                      low=0.0, low_open=True, length=3)
    pid_kp: float = param(0.5, unit="N m/rad", doc="attitude PID k_p (3.18)", low=0.0)
    pid_ki: float = param(0.1, unit="N m/(rad s)", doc="attitude PID k_i", low=0.0)
    pid_kd: float = param(0.3, unit="N m s/rad", doc="attitude PID k_d", low=0.0)
    vertical_accel_limit: float = param(0.5 * 9.81, unit="m/s^2", doc="|u~3| bound (SPEC §2.1), < g",
                                        low=0.0, low_open=True)
    azimuth_deadband: float = param(0.05, unit="m/s^2", doc="below this |u~_h| psi_d is held", low=0.0)
    mode: str = param("reduced", doc="reduced (3.13, roll = 0), full (exact rigid body, SPEC §1 Mode B) or "
                      "thesis_full (the printed 3.12, to reproduce the thesis)", choices=MODES)
    controller: str = param("thesis", doc="velocity controller (SPEC §8.5): thesis (§2), thesis_pi (§2 + integral "
                            "on the velocity error, anti-windup) or geometric (SO(3), full mode only)",
                            choices=CONTROLLERS)
    velocity_integral_gain: tuple[float, float, float] = param(
        (1.0, 1.0, 1.0), unit="1/s^2", doc="K_i of thesis_pi and geometric (SPEC §8.5), NED axes", low=0.0, length=3)
    attitude_bandwidth: float = param(14.0, unit="rad/s", doc="omega_n of the geometric attitude loop: "
                                      "k_R = omega_n^2 J, k_Omega = 2 zeta omega_n J", low=0.0, high=200.0,
                                      low_open=True)
    attitude_damping: float = param(0.7, doc="zeta of the geometric attitude loop", low=0.0, high=5.0, low_open=True)
    linear_drag: float = param(0.0, unit="N s/m", doc="k_D, drag force -k_D (v - wind) (SPEC §8.4; 0 = thesis)",
                               low=0.0, high=10.0)
    motor_time_constant: float = param(0.0, unit="s", doc="tau_m of first-order motors (SPEC §8.4; 0 = thesis, "
                                       "instant rotors)", low=0.0, high=1.0)
    integrator_step: float = param(1e-3, unit="s", doc="RK4 step h; controllers run every h",
                                   low=0.0, high=0.01, low_open=True)

    def __post_init__(self) -> None:
        if self.rotor_speed_min >= self.rotor_speed_max:
            raise ConfigError("vehicle.rotor_speed_min", "must be below rotor_speed_max")
        if self.vertical_accel_limit >= self.gravity:
            raise ConfigError("vehicle.vertical_accel_limit", "must be below gravity so thrust points up")
        if self.controller == "geometric" and self.mode != "full":
            raise ConfigError("vehicle.controller", f"geometric needs vehicle.mode full (the rigid body's rotation "
                              f"matrix and body rates), not {self.mode!r}")

    @property
    def hover_rotor_speed(self) -> float:
        """sqrt(m g / 4 b): every rotor's speed in hover, rad/s (SPEC §6.1)."""
        return math.sqrt(self.mass * self.gravity / (4.0 * self.thrust_factor))

    def as_array(self) -> np.ndarray:
        """Flat float64 vector for the compiled kernels; index names in :mod:`.kernels` (P_*). Built once
        per (frozen) instance: every hold interval of every vehicle passes it."""
        return self._kernel_array

    @functools.cached_property
    def _kernel_array(self) -> np.ndarray:
        k1, k2, k3 = self.velocity_gain
        return np.array([
            self.mass, self.arm_length, self.inertia_x, self.inertia_y, self.inertia_z,
            self.rotor_inertia, self.thrust_factor, self.drag_factor, self.gravity,
            self.rotor_speed_min, self.rotor_speed_max, self.tilt_max, k1, k2, k3,
            self.pid_kp, self.pid_ki, self.pid_kd, self.vertical_accel_limit, self.azimuth_deadband,
            self.integrator_step, float(CONTROLLERS.index(self.controller)), *self.velocity_integral_gain,
            self.attitude_bandwidth, self.attitude_damping, self.linear_drag, self.motor_time_constant,
        ], dtype=np.float64)

    @property
    def mode_index(self) -> int:
        return MODES.index(self.mode)


