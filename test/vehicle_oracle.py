"""Slow, plain-Python oracle of the vehicle (SPEC §1–§2, §8.4, §8.5), written independently of the kernels.

Vector math with NumPy, no numba, no shared helpers: the compiled kernels must agree with it.
Layouts as the kernels' (13-vector plant, 11-vector controller): Euler modes p, v, euler, euler rates;
``full`` p, v, quaternion (w, x, y, z), body rates.
"""

from __future__ import annotations

import math

import numpy as np


def wrap(a: float) -> float:
    """Angle to (-pi, pi]."""
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return math.pi if w == -math.pi else w


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_to_euler(r: np.ndarray) -> tuple[float, float, float]:
    return (math.atan2(r[2, 1], r[2, 2]), -math.asin(max(-1.0, min(1.0, r[2, 0]))), math.atan2(r[1, 0], r[0, 0]))


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


class OracleVehicle:
    """One vehicle: NED state, PID and velocity-integral memory, controllers, mixer, motors and RK4."""

    def __init__(self, params, mode: str, state: np.ndarray, control: np.ndarray,
                 rotor_speeds: np.ndarray | None = None) -> None:
        self.p = params
        self.mode = mode
        self.six_dof = mode in ("full", "thesis_full")
        self.x = np.array(state, dtype=float)
        self.integral = np.array(control[0:3], dtype=float)
        self.prev_error = np.array(control[3:6], dtype=float)
        self.psi_hold = float(control[6])
        self.has_prev = bool(control[7] > 0.5)
        self.v_integral = np.array(control[8:11], dtype=float)
        self.w = (np.full(4, params.hover_rotor_speed) if rotor_speeds is None
                  else np.array(rotor_speeds, dtype=float))
        self.saturated_steps = 0

    # ------------------------------------------------------------------ plant
    def deriv(self, x: np.ndarray, u: np.ndarray, q: float, wind: np.ndarray) -> np.ndarray:
        p = self.p
        drag = -p.linear_drag / p.mass * (x[3:6] - wind)
        if self.mode == "full":
            rot = quat_to_matrix(x[6:10])
            omega = x[10:13]
            inertia = np.diag([p.inertia_x, p.inertia_y, p.inertia_z])
            torque = np.array([p.arm_length * u[1], p.arm_length * u[2], u[3]])
            torque += p.rotor_inertia * q * np.cross(omega, [0.0, 0.0, 1.0]) - np.cross(omega, inertia @ omega)
            w, qx, qy, qz = x[6:10]
            quat_dot = 0.5 * np.array([-qx * omega[0] - qy * omega[1] - qz * omega[2],
                                       w * omega[0] + qy * omega[2] - qz * omega[1],
                                       w * omega[1] + qz * omega[0] - qx * omega[2],
                                       w * omega[2] + qx * omega[1] - qy * omega[0]])
            acc = np.array([0.0, 0.0, p.gravity]) - u[0] / p.mass * rot[:, 2] + drag
            return np.concatenate([x[3:6], acc, quat_dot, np.linalg.solve(inertia, torque)])
        phi, theta, psi = x[6:9]
        dphi, dtheta, dpsi = x[9:12]
        if not self.six_dof:
            phi, dphi = 0.0, 0.0
        r_e3 = np.array([
            math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
            math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
            math.cos(phi) * math.cos(theta),
        ])
        acc = np.array([0.0, 0.0, p.gravity]) - u[0] / p.mass * r_e3 + drag
        if self.six_dof:
            ix, iy, iz, ir = p.inertia_x, p.inertia_y, p.inertia_z, p.rotor_inertia
            ang = np.array([
                dtheta * dpsi * (iy - iz) / ix + ir / ix * dtheta * q + p.arm_length / ix * u[1],
                dphi * dpsi * (iz - ix) / iy - ir / iy * dphi * q + p.arm_length / iy * u[2],
                dphi * dtheta * (ix - iy) / iz + u[3] / iz,
            ])
        else:
            ang = np.array([0.0, p.arm_length / p.inertia_y * u[2], u[3] / p.inertia_z])
        return np.concatenate([x[3:6], acc, x[9:12], ang, [0.0]])

    def attitude(self) -> tuple[float, float, float]:
        if self.mode == "full":
            return matrix_to_euler(quat_to_matrix(self.x[6:10]))
        return tuple(self.x[6:9])

    # ------------------------------------------------------------------ control
    def outer_loop(self, v_des: np.ndarray) -> np.ndarray:
        p = self.p
        e = v_des - self.x[3:6]
        integral = p.controller in ("thesis_pi", "geometric")
        a = np.array(p.velocity_gain) * e
        if integral:
            a = a + np.array(p.velocity_integral_gain) * self.v_integral
        vertical_clip = abs(a[2]) > p.vertical_accel_limit
        a[2] = np.clip(a[2], -p.vertical_accel_limit, p.vertical_accel_limit)
        fz = p.gravity - a[2]
        lim = fz * math.tan(p.tilt_max)
        nh = math.hypot(a[0], a[1])
        if nh > lim:
            a[:2] *= lim / nh
        if integral:
            if nh <= lim:
                self.v_integral[:2] += e[:2] * p.integrator_step
            if not vertical_clip:
                self.v_integral[2] += e[2] * p.integrator_step
        return a

    def geometric(self, v_des: np.ndarray) -> tuple[np.ndarray, bool]:
        p = self.p
        a = self.outer_loop(v_des)
        force = a - np.array([0.0, 0.0, p.gravity])  # desired thrust acceleration, NED
        rot = quat_to_matrix(self.x[6:10])
        b3 = -force / np.linalg.norm(force)
        b1c = np.array([math.cos(self.psi_hold), math.sin(self.psi_hold), 0.0])
        b2 = np.cross(b3, b1c)
        b2 /= np.linalg.norm(b2)
        rot_d = np.column_stack([np.cross(b2, b3), b2, b3])
        u1 = max(-p.mass * force @ rot[:, 2], 0.0)
        err = rot_d.T @ rot - rot.T @ rot_d
        e_r = 0.5 * np.array([err[2, 1], err[0, 2], err[1, 0]])
        inertia = np.diag([p.inertia_x, p.inertia_y, p.inertia_z])
        omega = self.x[10:13]
        wn, zeta = p.attitude_bandwidth, p.attitude_damping
        moment = inertia @ (-wn * wn * e_r - 2 * zeta * wn * omega) + np.cross(omega, inertia @ omega)
        self.has_prev = True
        return self.mixer(np.array([u1, moment[0] / p.arm_length, moment[1] / p.arm_length, moment[2]]))

    def controller(self, v_des: np.ndarray) -> tuple[np.ndarray, bool]:
        if self.p.controller == "geometric":
            return self.geometric(v_des)
        p = self.p
        h = p.integrator_step
        g = p.gravity
        a = self.outer_loop(v_des)
        fz = g - a[2]
        phi, theta, psi = self.attitude()
        if self.six_dof:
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
        err = np.array([phi_d - phi if self.six_dof else 0.0, theta_d - theta, wrap(psi_d - psi)])
        self.integral = self.integral + err * h
        diff = err - self.prev_error
        diff[2] = wrap(diff[2])
        deriv = diff / h if self.has_prev else np.zeros(3)
        out = p.pid_kp * err + p.pid_ki * self.integral + p.pid_kd * deriv
        if not self.six_dof:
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

    def inputs(self, w: np.ndarray) -> tuple[np.ndarray, float]:
        b, d = self.p.thrust_factor, self.p.drag_factor
        mix = np.array([[b, b, b, b], [0, b, 0, -b], [b, 0, -b, 0], [d, -d, d, -d]])
        return mix @ (w * w), float(w[0] - w[1] + w[2] - w[3])

    def step(self, v_des_ned: np.ndarray, wind_ned: np.ndarray | None = None) -> None:
        wind = np.zeros(3) if wind_ned is None else np.asarray(wind_ned, dtype=float)
        w_sq, sat = self.controller(np.asarray(v_des_ned, dtype=float))
        self.saturated_steps += sat
        h = self.p.integrator_step
        w_cmd = np.sqrt(w_sq)
        tau = self.p.motor_time_constant
        if tau > 0:  # exact first-order response over the step
            w_mid = w_cmd + (self.w - w_cmd) * math.exp(-h / (2 * tau))
            w_end = w_cmd + (self.w - w_cmd) * math.exp(-h / tau)
            stages = [self.inputs(self.w), self.inputs(w_mid), self.inputs(w_end)]
            self.w = w_end
        else:
            stages = [self.inputs(w_cmd)] * 3
            self.w = w_cmd
        x = self.x
        k1 = self.deriv(x, *stages[0], wind)
        k2 = self.deriv(x + h / 2 * k1, *stages[1], wind)
        k3 = self.deriv(x + h / 2 * k2, *stages[1], wind)
        k4 = self.deriv(x + h * k3, *stages[2], wind)
        self.x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if self.mode == "full":
            self.x[6:10] /= np.linalg.norm(self.x[6:10])
        elif not self.six_dof:
            self.x[6] = 0.0
            self.x[9] = 0.0
