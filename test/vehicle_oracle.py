"""Slow, plain-Python oracle of the vehicle (SPEC §1–§2), written independently of the kernels.

Vector math with NumPy, no numba, no shared helpers: the compiled kernels must agree with it.
"""

from __future__ import annotations

import math

import numpy as np


def wrap(a: float) -> float:
    """Angle to (-pi, pi]."""
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return math.pi if w == -math.pi else w


class OracleVehicle:
    """One vehicle: NED state [p, v, euler, euler_rates], PID memory, mixer and RK4, all explicit."""

    def __init__(self, params, mode: str, state: np.ndarray, control: np.ndarray) -> None:
        self.p = params
        self.full = mode == "full"
        self.x = np.array(state, dtype=float)
        self.integral = np.array(control[0:3], dtype=float)
        self.prev_error = np.array(control[3:6], dtype=float)
        self.psi_hold = float(control[6])
        self.has_prev = bool(control[7] > 0.5)
        self.saturated_steps = 0

    def deriv(self, x: np.ndarray, u: np.ndarray, q: float) -> np.ndarray:
        p = self.p
        phi, theta, psi = x[6:9]
        dphi, dtheta, dpsi = x[9:12]
        if not self.full:
            phi, dphi = 0.0, 0.0
        r_e3 = np.array([
            math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
            math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
            math.cos(phi) * math.cos(theta),
        ])
        acc = np.array([0.0, 0.0, p.gravity]) - u[0] / p.mass * r_e3
        if self.full:
            ix, iy, iz, ir = p.inertia_x, p.inertia_y, p.inertia_z, p.rotor_inertia
            ang = np.array([
                dtheta * dpsi * (iy - iz) / ix - ir / ix * dtheta * q + p.arm_length / ix * u[1],
                dphi * dpsi * (iz - ix) / iy + ir / iy * dphi * q + p.arm_length / iy * u[2],
                dphi * dtheta * (ix - iy) / iz + u[3] / iz,
            ])
        else:
            ang = np.array([0.0, p.arm_length / p.inertia_y * u[2], u[3] / p.inertia_z])
        return np.concatenate([x[3:6], acc, x[9:12], ang])

    def controller(self, v_des: np.ndarray) -> tuple[np.ndarray, bool]:
        p = self.p
        h = p.integrator_step
        g = p.gravity
        a = np.array(p.velocity_gain) * (v_des - self.x[3:6])
        a[2] = np.clip(a[2], -p.vertical_accel_limit, p.vertical_accel_limit)
        fz = g - a[2]
        lim = fz * math.tan(p.tilt_max)
        nh = math.hypot(a[0], a[1])
        if nh > lim:
            a[:2] *= lim / nh
        phi, theta, psi = self.x[6:9]
        if self.full:
            ax = math.cos(psi) * a[0] + math.sin(psi) * a[1]
            ay = -math.sin(psi) * a[0] + math.cos(psi) * a[1]
            u1 = p.mass * math.sqrt(a[0] ** 2 + a[1] ** 2 + (a[2] - g) ** 2)
            theta_d = math.atan2(-ax, fz)
            phi_d = math.asin(max(-1.0, min(1.0, p.mass * ay / u1)))
            psi_d = 0.0
        else:
            if math.hypot(a[0], a[1]) > p.azimuth_deadband:
                az = math.atan2(-a[1], -a[0])
                self.psi_hold = az if abs(wrap(az - psi)) <= math.pi / 2 else wrap(az + math.pi)
            psi_d = self.psi_hold
            theta_d = math.atan2(-(a[0] * math.cos(psi) + a[1] * math.sin(psi)), fz)
            u1 = p.mass * fz / math.cos(theta_d)
            phi_d = 0.0
        self.psi_hold = psi_d
        err = np.array([phi_d - phi if self.full else 0.0, theta_d - theta, wrap(psi_d - psi)])
        self.integral = self.integral + err * h
        diff = err - self.prev_error
        diff[2] = wrap(diff[2])
        deriv = diff / h if self.has_prev else np.zeros(3)
        out = p.pid_kp * err + p.pid_ki * self.integral + p.pid_kd * deriv
        if not self.full:
            out[0] = 0.0
            self.integral[0] = 0.0
        self.prev_error = err
        self.has_prev = True
        u = np.array([u1, out[0], out[1], out[2]])
        return self.mixer(u)

    def mixer(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        p = self.p
        b, d = p.thrust_factor, p.drag_factor
        lo, hi = p.rotor_speed_min ** 2, p.rotor_speed_max ** 2
        base = np.array([u[0] / (4 * b) + u[2] / (2 * b), u[0] / (4 * b) + u[1] / (2 * b),
                         u[0] / (4 * b) - u[2] / (2 * b), u[0] / (4 * b) - u[1] / (2 * b)])
        sign = np.array([1.0, -1.0, 1.0, -1.0])
        # feasible yaw share y with lo <= base + sign*y <= hi for every rotor
        bounds_lo = np.where(sign > 0, lo - base, base - hi)
        bounds_hi = np.where(sign > 0, hi - base, base - lo)
        y_lo, y_hi = bounds_lo.max(), bounds_hi.min()
        y = u[3] / (4 * d)
        y = min(max(y, y_lo), y_hi) if y_lo <= y_hi else 0.5 * (y_lo + y_hi)
        raw = base + sign * y
        clipped = np.clip(raw, lo, hi)
        return clipped, bool(np.any(clipped != raw))

    def step(self, v_des_ned: np.ndarray) -> None:
        w_sq, sat = self.controller(np.asarray(v_des_ned, dtype=float))
        self.saturated_steps += sat
        b, d = self.p.thrust_factor, self.p.drag_factor
        mix = np.array([[b, b, b, b], [0, b, 0, -b], [b, 0, -b, 0], [d, -d, d, -d]])
        u = mix @ w_sq
        w = np.sqrt(w_sq)
        q = w[0] - w[1] + w[2] - w[3]
        h = self.p.integrator_step
        x = self.x
        k1 = self.deriv(x, u, q)
        k2 = self.deriv(x + h / 2 * k1, u, q)
        k3 = self.deriv(x + h / 2 * k2, u, q)
        k4 = self.deriv(x + h * k3, u, q)
        self.x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not self.full:
            self.x[6] = 0.0
            self.x[9] = 0.0
