"""Compiled vehicle kernels: plant, velocity controllers and mixer, one SPEC equation per function.

All math here is in the thesis's vehicle frame, NED world / FRD body (SPEC §1). Nothing here knows
about ENU: :mod:`fishuav_dynamics.core.frames` is the one conversion point.

Modes (``QuadrotorParams.mode``):

- ``reduced`` (MODE_REDUCED, default): thesis (3.13), roll ≡ 0, Euler-angle state.
- ``full`` (MODE_FULL): the exact rigid body of SPEC §1 Mode B: body rates Ω, J Ω̇ = −Ω×JΩ +
  I_R q (Ω×e3) + M, attitude a unit quaternion (renormalised every step; no singularity at θ = ±90°).
- ``thesis_full`` (MODE_THESIS_FULL): the thesis's printed (3.12), Euler-angle accelerations taken as
  body torque over inertia (exact only for rotation about one axis from level), gyroscopic sign corrected.
  Kept to reproduce the thesis's 6-DOF figures; never the rigid body.

State layouts (float64 vectors, so a batch is a 2-D array; PLANT_SIZE = 13):

- ``reduced`` / ``thesis_full``: p_ned[0:3], v_ned[3:6], euler (phi, theta, psi)[6:9], euler rates[9:12],
  [12] unused (0)
- ``full``: p_ned[0:3], v_ned[3:6], quaternion (w, x, y, z) of FRD in NED[6:10], body rates (p, q, r)
  FRD[10:13]
- controller ``c`` (CONTROL_SIZE = 11): PID integrals (roll, pitch, yaw)[0:3], previous errors[3:6], held
  psi_d[6], has-previous-error flag[7], velocity-error integral (NED)[8:11] (thesis_pi, geometric)
- rotor speeds ``w`` (4), rad/s: the applied speeds, or with a motor lag the motors' state

Rotor geometry (FRD body; thesis Fig 3.1, fixed by (3.10)/(3.11)): rotor 1 at (+L, 0, 0) front,
rotor 2 at (0, -L, 0) left, rotor 3 at (-L, 0, 0) rear, rotor 4 at (0, +L, 0) right; rotors 1 and 3
spin counter-clockwise seen from above, 2 and 4 clockwise. Then u2 = b(w2^2 - w4^2) rolls right,
u3 = b(w1^2 - w3^2) pitches nose up and u4 = d(w1^2 + w3^2 - w2^2 - w4^2) yaws clockwise seen from
above (positive psi in NED). The rotors' angular momentum is h_R = -I_R q e3 (FRD), q = w1 - w2 + w3 - w4.

Inputs of one RK4 step are a (3, 5) array ``U``: rows = the inputs at the step's start, middle and end
(u1, u2, u3, u4, q); without a motor lag the three rows are equal (zero-order hold).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# indices into QuadrotorParams.as_array()
P_MASS, P_ARM, P_IX, P_IY, P_IZ, P_IR, P_B, P_D, P_G = 0, 1, 2, 3, 4, 5, 6, 7, 8
P_WMIN, P_WMAX, P_TILT, P_K1, P_K2, P_K3 = 9, 10, 11, 12, 13, 14
P_KP, P_KI, P_KD, P_UZMAX, P_DEADBAND, P_H = 15, 16, 17, 18, 19, 20
P_CONTROLLER, P_KI1, P_KI2, P_KI3, P_WN, P_ZETA, P_DRAG, P_TAU_M = 21, 22, 23, 24, 25, 26, 27, 28
PARAM_SIZE = 29

MODE_REDUCED, MODE_FULL, MODE_THESIS_FULL = 0, 1, 2
CONTROLLER_THESIS, CONTROLLER_THESIS_PI, CONTROLLER_GEOMETRIC = 0, 1, 2
PLANT_SIZE, CONTROL_SIZE = 13, 11
INPUT_ROWS, INPUT_SIZE = 3, 5

jit = numba.njit(cache=True, fastmath=False, nogil=True)
# small per-step helpers are inlined at numba IR level: no call, no array reference counting per call
jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


@jit_inline
def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi], SPEC §2.3."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) / (2.0 * math.pi))


@jit_inline
def velocity_loop(v_des, v, tan_tilt, p):
    """Outer feedback-linearising velocity loop with saturations, SPEC §2.1 (3.21).

    ``tan_tilt`` = tan(theta_max). Returns (u~1, u~2, u~3, f_z) with u~3 in [-a_z, a_z] and
    |u~_h| <= f_z tan(theta_max).
    """
    a1 = p[P_K1] * (v_des[0] - v[0])
    a2 = p[P_K2] * (v_des[1] - v[1])
    a3 = p[P_K3] * (v_des[2] - v[2])
    a3 = min(max(a3, -p[P_UZMAX]), p[P_UZMAX])
    fz = p[P_G] - a3
    limit = fz * tan_tilt
    norm_h = math.hypot(a1, a2)
    if norm_h > limit:
        a1 *= limit / norm_h
        a2 *= limit / norm_h
    return a1, a2, a3, fz


@jit_inline
def velocity_loop_integral(v_des, v, tan_tilt, c, p):
    """SPEC §8.5 thesis_pi / geometric outer loop: ũ = K e + K_i ∫e, the §2.1 saturations, anti-windup.

    The integral (``c[8:11]``, NED) is used, then advanced by e h only on the axes whose limit is not
    active (conditional integration: horizontal while the tilt limit clips, vertical while |ũ3| is
    clipped). Returns (u~1, u~2, u~3, f_z) as :func:`velocity_loop`.
    """
    h = p[P_H]
    e1, e2, e3 = v_des[0] - v[0], v_des[1] - v[1], v_des[2] - v[2]
    a1 = p[P_K1] * e1 + p[P_KI1] * c[8]
    a2 = p[P_K2] * e2 + p[P_KI2] * c[9]
    a3 = p[P_K3] * e3 + p[P_KI3] * c[10]
    vertical_clipped = abs(a3) > p[P_UZMAX]
    a3 = min(max(a3, -p[P_UZMAX]), p[P_UZMAX])
    fz = p[P_G] - a3
    limit = fz * tan_tilt
    norm_h = math.hypot(a1, a2)
    horizontal_clipped = norm_h > limit
    if horizontal_clipped:
        a1 *= limit / norm_h
        a2 *= limit / norm_h
    else:
        c[8] += e1 * h
        c[9] += e2 * h
    if not vertical_clipped:
        c[10] += e3 * h
    return a1, a2, a3, fz


@jit_inline
def invert_reduced(a1, a2, fz, psi, sin_psi, cos_psi, psi_held, p):
    """Mode A inversion with atan2 and the yaw-branch choice, SPEC §2.2 (replaces (3.22)–(3.26)).

    ``sin_psi``, ``cos_psi`` are sin/cos of the heading ``psi``. Returns (u1, theta_d, psi_d).
    """
    psi_d = psi_held
    if math.hypot(a1, a2) > p[P_DEADBAND]:
        azimuth = math.atan2(-a2, -a1)
        if abs(wrap_angle(azimuth - psi)) <= 0.5 * math.pi:
            psi_d = azimuth
        else:
            psi_d = wrap_angle(azimuth + math.pi)
    theta_d = math.atan2(-(a1 * cos_psi + a2 * sin_psi), fz)
    u1 = p[P_MASS] * fz / math.cos(theta_d)
    return u1, theta_d, psi_d


@jit_inline
def invert_full(a1, a2, a3, fz, sin_psi, cos_psi, p):
    """Mode B (Voos-style) inversion with known psi (given as sin/cos), SPEC §2.2.

    Returns (u1, phi_d, theta_d, psi_d).
    """
    c, s = cos_psi, sin_psi
    ax = c * a1 + s * a2
    ay = -s * a1 + c * a2
    u1 = p[P_MASS] * math.sqrt(a1 * a1 + a2 * a2 + (a3 - p[P_G]) ** 2)
    theta_d = math.atan2(-ax, fz)
    phi_d = math.asin(min(max(p[P_MASS] * ay / u1, -1.0), 1.0))
    return u1, phi_d, theta_d, 0.0


@jit_inline
def pid_step(error, integral, previous_error, has_previous, p):
    """Discrete PID (3.18): rectangular integral, backward-difference derivative of the error.

    Returns (output, new_integral).
    """
    h = p[P_H]
    integral = integral + error * h
    derivative = (error - previous_error) / h if has_previous else 0.0
    return p[P_KP] * error + p[P_KI] * integral + p[P_KD] * derivative, integral


@jit_inline
def rotor_inputs(w_sq, p):
    """Virtual inputs from squared rotor speeds, (3.10)/(3.11): u = M w^2."""
    b, d = p[P_B], p[P_D]
    u1 = b * (w_sq[0] + w_sq[1] + w_sq[2] + w_sq[3])
    u2 = b * (w_sq[1] - w_sq[3])
    u3 = b * (w_sq[0] - w_sq[2])
    u4 = d * (w_sq[0] + w_sq[2] - w_sq[1] - w_sq[3])
    return u1, u2, u3, u4


@jit_inline
def mix(u1, u2, u3, u4, w_sq_out, p):
    """Mixer, (3.11) inverted, yaw lowest priority and rotor limits, SPEC §2.4.

    Writes the *applied* squared rotor speeds into ``w_sq_out`` and returns True when a rotor had to
    be clipped beyond what limiting u4 could absorb (the vehicle's saturation flag).
    """
    b, d = p[P_B], p[P_D]
    lo, hi = p[P_WMIN] ** 2, p[P_WMAX] ** 2
    base = u1 / (4.0 * b)
    c1 = base + u3 / (2.0 * b)
    c2 = base + u2 / (2.0 * b)
    c3 = base - u3 / (2.0 * b)
    c4 = base - u2 / (2.0 * b)
    # y = u4/(4d) is added to rotors 1, 3 and subtracted from 2, 4: the interval keeping all in [lo, hi]
    y_lo = max(lo - c1, lo - c3, c2 - hi, c4 - hi)
    y_hi = min(hi - c1, hi - c3, c2 - lo, c4 - lo)
    y = u4 / (4.0 * d)
    if y_lo <= y_hi:
        y = min(max(y, y_lo), y_hi)
    else:
        y = 0.5 * (y_lo + y_hi)
    raw = (c1 + y, c2 - y, c3 + y, c4 - y)
    saturated = False
    for i in range(4):
        v = raw[i]
        if v < lo:
            v = lo
            saturated = True
        elif v > hi:
            v = hi
            saturated = True
        w_sq_out[i] = v
    return saturated


@jit_inline
def set_inputs(U, row, w, p):
    """Row ``row`` of the step inputs ``U`` from rotor speeds ``w``: (3.10)/(3.11) and q of (3.9)."""
    b, d = p[P_B], p[P_D]
    s0, s1, s2, s3 = w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3]
    U[row, 0] = b * (s0 + s1 + s2 + s3)
    U[row, 1] = b * (s1 - s3)
    U[row, 2] = b * (s0 - s2)
    U[row, 3] = d * (s0 + s2 - s1 - s3)
    U[row, 4] = w[0] - w[1] + w[2] - w[3]


@jit_inline
def motor_lag(w, w_cmd, tau, h, U, p, w_mid):
    """SPEC §8.4 first-order motors ω̇ = (ω_cmd − ω)/τ_m, solved exactly over one step with ω_cmd held.

    Writes the inputs at the step's start, middle and end into ``U`` and leaves the end speeds in ``w``.
    """
    set_inputs(U, 0, w, p)
    decay_mid, decay_end = math.exp(-0.5 * h / tau), math.exp(-h / tau)
    for i in range(4):
        w_mid[i] = w_cmd[i] + (w[i] - w_cmd[i]) * decay_mid
        w[i] = w_cmd[i] + (w[i] - w_cmd[i]) * decay_end
    set_inputs(U, 1, w_mid, p)
    set_inputs(U, 2, w, p)


@jit
def plant_derivative(x, u1, u2, u3, u4, q, mode, p, dx):
    """The plant's derivative for one constant input (no wind): see :func:`plant_derivative_inputs`."""
    U = np.empty((1, INPUT_SIZE))
    U[0, 0], U[0, 1], U[0, 2], U[0, 3], U[0, 4] = u1, u2, u3, u4, q
    plant_derivative_inputs(x, U, 0, np.zeros(3), mode, p, dx)


@jit
def plant_derivative_inputs(x, U, row, wind, mode, p, dx):
    """Derivative of any mode's state with inputs ``U[row]`` and NED wind ``wind`` (SPEC §1, §8.4)."""
    if mode == MODE_FULL:
        rigid_body_derivative(x, U, row, wind, p, dx)
    else:
        euler_derivative(x, math.sin(x[6]), math.cos(x[6]), math.sin(x[7]), math.cos(x[7]),
                         math.sin(x[8]), math.cos(x[8]), U, row, wind, mode, p, dx)


@jit_inline
def add_drag(x, wind, p, dx):
    """SPEC §8.4 linear drag −k_D (v − w)/m on the translational acceleration (NED)."""
    k = p[P_DRAG] / p[P_MASS]
    dx[3] -= k * (x[3] - wind[0])
    dx[4] -= k * (x[4] - wind[1])
    dx[5] -= k * (x[5] - wind[2])


@jit_inline
def euler_derivative(x, sf, cf, st, ct, sp, cp, U, row, wind, mode, p, dx):
    """(3.13) (reduced, phi = 0) or the printed (3.12) (thesis_full), given sin/cos of the Euler angles.

    thesis_full's gyroscopic term has the sign that the declared spin directions require (SPEC §1 (3.9)):
    the body feels +I_R q (Ω×e3), Ω taken as the Euler rates as (3.12) does.
    """
    u1, u2, u3, u4, q = U[row, 0], U[row, 1], U[row, 2], U[row, 3], U[row, 4]
    m, L = p[P_MASS], p[P_ARM]
    Ix, Iy, Iz, IR = p[P_IX], p[P_IY], p[P_IZ], p[P_IR]
    dx[0], dx[1], dx[2] = x[3], x[4], x[5]
    dx[12] = 0.0
    if mode == MODE_REDUCED:
        dx[3] = -st * cp * u1 / m
        dx[4] = -st * sp * u1 / m
        dx[5] = p[P_G] - ct * u1 / m
        dx[6] = 0.0
        dx[7] = x[10]
        dx[8] = x[11]
        dx[9] = 0.0
        dx[10] = L / Iy * u3
        dx[11] = u4 / Iz
    else:
        dphi, dtheta, dpsi = x[9], x[10], x[11]
        dx[3] = -(cf * st * cp + sf * sp) * u1 / m
        dx[4] = -(cf * st * sp - sf * cp) * u1 / m
        dx[5] = p[P_G] - cf * ct * u1 / m
        dx[6], dx[7], dx[8] = dphi, dtheta, dpsi
        dx[9] = dtheta * dpsi * (Iy - Iz) / Ix + IR / Ix * dtheta * q + L / Ix * u2
        dx[10] = dphi * dpsi * (Iz - Ix) / Iy - IR / Iy * dphi * q + L / Iy * u3
        dx[11] = dphi * dtheta * (Ix - Iy) / Iz + u4 / Iz
    if p[P_DRAG] > 0.0:
        add_drag(x, wind, p, dx)


@jit_inline
def rigid_body_derivative(x, U, row, wind, p, dx):
    """SPEC §1 Mode B, the exact rigid body (NED/FRD, quaternion attitude, body rates).

    m v̇ = m g e3 − u1 R e3 (− k_D (v − w)); q̇ = ½ q ⊗ (0, Ω);
    J Ω̇ = −Ω×(JΩ) + I_R q (Ω×e3) + (L u2, L u3, u4).
    """
    u1, u2, u3, u4, q = U[row, 0], U[row, 1], U[row, 2], U[row, 3], U[row, 4]
    m, L = p[P_MASS], p[P_ARM]
    Ix, Iy, Iz, IR = p[P_IX], p[P_IY], p[P_IZ], p[P_IR]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    dx[0], dx[1], dx[2] = x[3], x[4], x[5]
    # R e3: the body's down axis in NED
    r13 = 2.0 * (qx * qz + qw * qy)
    r23 = 2.0 * (qy * qz - qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    dx[3] = -r13 * u1 / m
    dx[4] = -r23 * u1 / m
    dx[5] = p[P_G] - r33 * u1 / m
    dx[6] = -0.5 * (qx * wx + qy * wy + qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy + qz * wx - qx * wz)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # Ω×e3 = (wy, -wx, 0)
    dx[10] = ((Iy - Iz) * wy * wz + IR * q * wy + L * u2) / Ix
    dx[11] = ((Iz - Ix) * wz * wx - IR * q * wx + L * u3) / Iy
    dx[12] = ((Ix - Iy) * wx * wy + u4) / Iz
    if p[P_DRAG] > 0.0:
        add_drag(x, wind, p, dx)


SHIFT_SERIES_MAX = 0.03  # rad: below this the angle-addition series is exact to < 1e-19
_S3, _S5, _S7 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0  # Taylor coefficients of sin
_C2, _C4, _C6, _C8 = -0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0  # and of cos


@jit_inline
def shifted_sin_cos(angle, s, c, delta):
    """sin and cos of ``angle + delta`` from s = sin(angle), c = cos(angle): angle addition.

    For |delta| < SHIFT_SERIES_MAX (an RK4 stage moves an Euler angle by h times its rate) sin delta and
    cos delta come from their Taylor series to delta^7 / delta^8 (truncation < 6e-20), which saves two
    libm calls; otherwise sin/cos of the sum directly. Agrees with sin/cos of the sum to a few ulp.
    """
    if abs(delta) < SHIFT_SERIES_MAX:
        d2 = delta * delta
        sd = delta * (1.0 + d2 * (_S3 + d2 * (_S5 + d2 * _S7)))
        cd = 1.0 + d2 * (_C2 + d2 * (_C4 + d2 * (_C6 + d2 * _C8)))
        return s * cd + c * sd, c * cd - s * sd
    return math.sin(angle + delta), math.cos(angle + delta)


@jit
def rk4_step(x, U, wind, mode, p, k1, k2, k3, k4, tmp):
    """One classical RK4 step of length h, in place on ``x``; inputs ``U`` (3, 5), NED ``wind`` (3)."""
    if mode == MODE_FULL:
        rk4_step_rigid(x, U, wind, p, k1, k2, k3, k4, tmp)
    else:
        rk4_step_trig(x, math.sin(x[6]), math.cos(x[6]), math.sin(x[7]), math.cos(x[7]),
                      math.sin(x[8]), math.cos(x[8]), U, wind, mode, p, k1, k2, k3, k4, tmp)


@jit_inline
def _stage(x, sf, cf, st, ct, sp, cp, k, scale, U, row, wind, mode, p, tmp, out):
    """RK4 stage: derivative at x + scale * k, its Euler-angle trig by :func:`shifted_sin_cos`."""
    for i in range(x.shape[0]):
        tmp[i] = x[i] + scale * k[i]
    sf2, cf2 = (0.0, 1.0) if mode == MODE_REDUCED else shifted_sin_cos(x[6], sf, cf, scale * k[6])
    st2, ct2 = shifted_sin_cos(x[7], st, ct, scale * k[7])
    sp2, cp2 = shifted_sin_cos(x[8], sp, cp, scale * k[8])
    euler_derivative(tmp, sf2, cf2, st2, ct2, sp2, cp2, U, row, wind, mode, p, out)


@jit_inline
def rk4_step_trig(x, sf, cf, st, ct, sp, cp, U, wind, mode, p, k1, k2, k3, k4, tmp):
    """RK4 of the Euler-angle modes given sin/cos of the Euler angles of ``x`` (shared with the controller)."""
    h = p[P_H]
    n = x.shape[0]
    euler_derivative(x, sf, cf, st, ct, sp, cp, U, 0, wind, mode, p, k1)
    _stage(x, sf, cf, st, ct, sp, cp, k1, 0.5 * h, U, 1, wind, mode, p, tmp, k2)
    _stage(x, sf, cf, st, ct, sp, cp, k2, 0.5 * h, U, 1, wind, mode, p, tmp, k3)
    _stage(x, sf, cf, st, ct, sp, cp, k3, h, U, 2, wind, mode, p, tmp, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if mode == MODE_REDUCED:
        x[6] = 0.0
        x[9] = 0.0


@jit_inline
def rk4_step_rigid(x, U, wind, p, k1, k2, k3, k4, tmp):
    """RK4 of the rigid body (SPEC §1 Mode B), then the quaternion renormalised."""
    h = p[P_H]
    n = x.shape[0]
    rigid_body_derivative(x, U, 0, wind, p, k1)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * h * k1[i]
    rigid_body_derivative(tmp, U, 1, wind, p, k2)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * h * k2[i]
    rigid_body_derivative(tmp, U, 1, wind, p, k3)
    for i in range(n):
        tmp[i] = x[i] + h * k3[i]
    rigid_body_derivative(tmp, U, 2, wind, p, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    norm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= norm


@jit_inline
def euler_from_quaternion(qw, qx, qy, qz):
    """ZYX Euler angles (phi, theta, psi) of R = Rz(psi) Ry(theta) Rx(phi) from a unit quaternion."""
    phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    theta = math.asin(min(max(2.0 * (qw * qy - qz * qx), -1.0), 1.0))
    psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return phi, theta, psi


@jit_inline
def cascade_step(x, c, v_des, phi, theta, psi, mode, p, w_sq, sin_psi, cos_psi, tan_tilt):
    """Controller ``thesis`` / ``thesis_pi`` at one instant: velocity loop, inversion, PID, mixer (SPEC §2).

    ``phi, theta, psi`` are the vehicle's ZYX Euler angles (NED/FRD), ``sin_psi``/``cos_psi`` of its heading
    and ``tan_tilt`` = tan(theta_max), passed in so the step computes each once. Mode reduced uses the
    SPEC §2.2 Mode A inversion, the 6-DOF modes Mode B. Updates the controller state ``c`` and writes
    applied squared rotor speeds to ``w_sq``. Returns True when the rotors saturated.
    """
    if p[P_CONTROLLER] == CONTROLLER_THESIS_PI:
        a1, a2, a3, fz = velocity_loop_integral(v_des, x[3:6], tan_tilt, c, p)
    else:
        a1, a2, a3, fz = velocity_loop(v_des, x[3:6], tan_tilt, p)
    has_prev = c[7] > 0.5
    if mode == MODE_REDUCED:
        u1, theta_d, psi_d = invert_reduced(a1, a2, fz, psi, sin_psi, cos_psi, c[6], p)
        phi_d = 0.0
    else:
        u1, phi_d, theta_d, psi_d = invert_full(a1, a2, a3, fz, sin_psi, cos_psi, p)
    c[6] = psi_d
    e_pitch = theta_d - theta
    u3, c[1] = pid_step(e_pitch, c[1], c[4], has_prev, p)
    e_yaw = wrap_angle(psi_d - psi)
    # the yaw error is wrapped, so its difference is too (no 2 pi derivative kick)
    u4, c[2] = pid_step(e_yaw, c[2], e_yaw - wrap_angle(e_yaw - c[5]), has_prev, p)
    if mode == MODE_REDUCED:
        u2 = 0.0
        e_roll = 0.0
    else:
        e_roll = phi_d - phi
        u2, c[0] = pid_step(e_roll, c[0], c[3], has_prev, p)
    c[3], c[4], c[5] = e_roll, e_pitch, e_yaw
    c[7] = 1.0
    return mix(u1, u2, u3, u4, w_sq, p)


@jit_inline
def geometric_step(x, c, v_des, p, w_sq, tan_tilt):
    """SPEC §8.5 ``geometric``: Lee, Leok & McClamroch (CDC 2010) attitude control on SO(3), full mode.

    ũ from :func:`velocity_loop_integral` (thesis gains, tilt-limited); thrust direction b3_d = −(ũ − g e3)/‖·‖
    (NED, body z down), b1_c = (cos ψ_d, sin ψ_d, 0) with ψ_d held, b2_d = unit(b3_d × b1_c),
    R_d = [b2_d × b3_d, b2_d, b3_d]; u1 = −m (ũ − g e3)·R e3; e_R = ½ vee(R_dᵀR − RᵀR_d), e_Ω = Ω;
    M = −k_R e_R − k_Ω e_Ω + Ω×JΩ with k_R = ω_n² J, k_Ω = 2 ζ ω_n J; then the §2.4 mixer.
    """
    a1, a2, a3, fz = velocity_loop_integral(v_des, x[3:6], tan_tilt, c, p)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    r11 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r12 = 2.0 * (qx * qy - qw * qz)
    r13 = 2.0 * (qx * qz + qw * qy)
    r21 = 2.0 * (qx * qy + qw * qz)
    r22 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r23 = 2.0 * (qy * qz - qw * qx)
    r31 = 2.0 * (qx * qz - qw * qy)
    r32 = 2.0 * (qy * qz + qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    norm = math.sqrt(a1 * a1 + a2 * a2 + fz * fz)
    b31, b32, b33 = -a1 / norm, -a2 / norm, fz / norm
    c1, c2 = math.cos(c[6]), math.sin(c[6])
    # b2_d = unit(b3_d x b1_c), b1_c = (c1, c2, 0)
    y1, y2, y3 = -b33 * c2, b33 * c1, b31 * c2 - b32 * c1
    ny = math.sqrt(y1 * y1 + y2 * y2 + y3 * y3)
    y1, y2, y3 = y1 / ny, y2 / ny, y3 / ny
    # b1_d = b2_d x b3_d
    x1, x2, x3 = y2 * b33 - y3 * b32, y3 * b31 - y1 * b33, y1 * b32 - y2 * b31
    u1 = max(p[P_MASS] * (-a1 * r13 - a2 * r23 + fz * r33), 0.0)
    # E = R_dᵀR: e_R = ½ vee(E − Eᵀ)
    e12 = x1 * r12 + x2 * r22 + x3 * r32
    e21 = y1 * r11 + y2 * r21 + y3 * r31
    e13 = x1 * r13 + x2 * r23 + x3 * r33
    e31 = b31 * r11 + b32 * r21 + b33 * r31
    e23 = y1 * r13 + y2 * r23 + y3 * r33
    e32 = b31 * r12 + b32 * r22 + b33 * r32
    er1, er2, er3 = 0.5 * (e32 - e23), 0.5 * (e13 - e31), 0.5 * (e21 - e12)
    Ix, Iy, Iz = p[P_IX], p[P_IY], p[P_IZ]
    kr, kw = p[P_WN] * p[P_WN], 2.0 * p[P_ZETA] * p[P_WN]
    m1 = Ix * (-kr * er1 - kw * wx) + (Iz - Iy) * wy * wz
    m2 = Iy * (-kr * er2 - kw * wy) + (Ix - Iz) * wz * wx
    m3 = Iz * (-kr * er3 - kw * wz) + (Iy - Ix) * wx * wy
    c[7] = 1.0
    return mix(u1, m1 / p[P_ARM], m2 / p[P_ARM], m3, w_sq, p)


@jit_inline
def control_step(x, c, v_des, mode, p, w_sq, tan_tilt):
    """One controller evaluation for any mode and controller; returns (saturated, sin/cos of the Euler
    angles of ``x`` for the Euler-angle modes' RK4: sf, cf, st, ct, sp, cp)."""
    if mode == MODE_FULL:
        if p[P_CONTROLLER] == CONTROLLER_GEOMETRIC:
            return geometric_step(x, c, v_des, p, w_sq, tan_tilt), 0.0, 1.0, 0.0, 1.0, 0.0, 1.0
        phi, theta, psi = euler_from_quaternion(x[6], x[7], x[8], x[9])
        sat = cascade_step(x, c, v_des, phi, theta, psi, mode, p, w_sq, math.sin(psi), math.cos(psi), tan_tilt)
        return sat, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0
    # the Euler angles' sin/cos, once per step: shared by the controller and RK4's first stage
    sf, cf = math.sin(x[6]), math.cos(x[6])
    st, ct = math.sin(x[7]), math.cos(x[7])
    sp, cp = math.sin(x[8]), math.cos(x[8])
    sat = cascade_step(x, c, v_des, x[6], x[7], x[8], mode, p, w_sq, sp, cp, tan_tilt)
    return sat, sf, cf, st, ct, sp, cp


@jit
def advance(x, c, w, v_des_seq, wind_seq, mode, p):
    """Fly ``len(v_des_seq)`` steps of h, closed loop: controller then RK4 each step (reference).

    ``v_des_seq`` is (n, 3) NED velocity commands, one per step; ``wind_seq`` (n, 3) NED wind per step, or
    (0, 3) for still air. Returns the number of saturated steps.
    """
    k1, k2, k3, k4, tmp = (np.empty(PLANT_SIZE), np.empty(PLANT_SIZE), np.empty(PLANT_SIZE),
                           np.empty(PLANT_SIZE), np.empty(PLANT_SIZE))
    w_sq, w_cmd, w_mid = np.empty(4), np.empty(4), np.empty(4)
    U = np.empty((INPUT_ROWS, INPUT_SIZE))
    still = np.zeros(3)
    has_wind = wind_seq.shape[0] > 0
    tau, h = p[P_TAU_M], p[P_H]
    saturated = 0
    tan_tilt = math.tan(p[P_TILT])
    for step in range(v_des_seq.shape[0]):
        hit, sf, cf, st, ct, sp, cp = control_step(x, c, v_des_seq[step], mode, p, w_sq, tan_tilt)
        if hit:
            saturated += 1
        if tau > 0.0:
            for i in range(4):
                w_cmd[i] = math.sqrt(w_sq[i])
            motor_lag(w, w_cmd, tau, h, U, p, w_mid)
        else:
            for i in range(4):
                w[i] = math.sqrt(w_sq[i])
            u1, u2, u3, u4 = rotor_inputs(w_sq, p)
            q = w[0] - w[1] + w[2] - w[3]
            for row in range(INPUT_ROWS):
                U[row, 0], U[row, 1], U[row, 2], U[row, 3], U[row, 4] = u1, u2, u3, u4, q
        wind = wind_seq[step] if has_wind else still
        if mode == MODE_FULL:
            rk4_step_rigid(x, U, wind, p, k1, k2, k3, k4, tmp)
        else:
            rk4_step_trig(x, sf, cf, st, ct, sp, cp, U, wind, mode, p, k1, k2, k3, k4, tmp)
    return saturated


@jit
def advance_open_loop(x, w, w_seq, wind_seq, mode, p):
    """Fly ``len(w_seq)`` steps of h with given rotor speed commands (clipped to the limits; through the
    motor lag when it is on). ``wind_seq`` as in :func:`advance`. Returns the number of clipped steps."""
    k1, k2, k3, k4, tmp = (np.empty(PLANT_SIZE), np.empty(PLANT_SIZE), np.empty(PLANT_SIZE),
                           np.empty(PLANT_SIZE), np.empty(PLANT_SIZE))
    w_cmd, w_mid = np.empty(4), np.empty(4)
    U = np.empty((INPUT_ROWS, INPUT_SIZE))
    still = np.zeros(3)
    has_wind = wind_seq.shape[0] > 0
    tau, h = p[P_TAU_M], p[P_H]
    clipped = 0
    for step in range(w_seq.shape[0]):
        hit = False
        for i in range(4):
            wi = w_seq[step, i]
            if wi < p[P_WMIN] or wi > p[P_WMAX]:
                hit = True
            w_cmd[i] = min(max(wi, p[P_WMIN]), p[P_WMAX])
        clipped += hit
        if tau > 0.0:
            motor_lag(w, w_cmd, tau, h, U, p, w_mid)
        else:
            for i in range(4):
                w[i] = w_cmd[i]
            for row in range(INPUT_ROWS):
                set_inputs(U, row, w, p)
        rk4_step(x, U, wind_seq[step] if has_wind else still, mode, p, k1, k2, k3, k4, tmp)
    return clipped


@jit
def advance_hold_batch(X, C, W, v_des_ned, wind_ned, n_steps, mode, p, saturated_steps):
    """Hold each vehicle's command for ``n_steps`` (one network step Δt), batch over vehicles.

    X (N, 13), C (N, 11), W (N, 4), v_des_ned (N, 3), wind_ned (N, n_steps, 3) or (N, 0, 3) for still
    air; adds each vehicle's saturated-step count to ``saturated_steps`` (N). The per-vehicle oracle of
    :func:`hold_fleet`, which the node (N = 1) and the reference engine (the fleet) call.
    """
    seq = np.empty((n_steps, 3))
    for k in range(X.shape[0]):
        for s in range(n_steps):
            seq[s, 0], seq[s, 1], seq[s, 2] = v_des_ned[k, 0], v_des_ned[k, 1], v_des_ned[k, 2]
        saturated_steps[k] += advance(X[k], C[k], W[k], seq, wind_ned[k], mode, p)


@numba.njit(cache=True, nogil=True, parallel=True)
def advance_hold_batch_parallel(X, C, W, v_des_ned, wind_ned, n_steps, mode, p, saturated_steps):
    """:func:`advance_hold_batch` with vehicles spread over the cores; results are bit-identical."""
    for k in numba.prange(X.shape[0]):
        seq = np.empty((n_steps, 3))
        for s in range(n_steps):
            seq[s, 0], seq[s, 1], seq[s, 2] = v_des_ned[k, 0], v_des_ned[k, 1], v_des_ned[k, 2]
        saturated_steps[k] += advance(X[k], C[k], W[k], seq, wind_ned[k], mode, p)


# ---------------------------------------------------------------------------------------------- fleet kernel
# The hold of the whole fleet on scalars: each vehicle's plant, controller and rotor state lives in registers for
# the hold interval (no per-stage arrays, no views), the same floating-point operations in the same order as
# :func:`advance` (its oracle; test/test_vehicle.py compares them with np.array_equal for every mode, controller,
# motor lag, drag and wind). The Euler-angle modes run on scalars; the rigid body keeps :func:`advance`.


@jit_inline
def outer_loop_scalar(vd0, vd1, vd2, v0, v1, v2, i0, i1, i2, with_integral, tan_tilt, p):
    """SPEC §2.1 (3.21) / §8.5 outer velocity loop on scalars: :func:`velocity_loop` or, ``with_integral``,
    :func:`velocity_loop_integral` (integrals ``i0..i2``). Returns (u~1, u~2, u~3, f_z, i0, i1, i2)."""
    h = p[P_H]
    e1, e2, e3 = vd0 - v0, vd1 - v1, vd2 - v2
    if with_integral:
        a1 = p[P_K1] * e1 + p[P_KI1] * i0
        a2 = p[P_K2] * e2 + p[P_KI2] * i1
        a3 = p[P_K3] * e3 + p[P_KI3] * i2
        vertical_clipped = abs(a3) > p[P_UZMAX]
    else:
        a1 = p[P_K1] * e1
        a2 = p[P_K2] * e2
        a3 = p[P_K3] * e3
        vertical_clipped = True  # no integral to advance
    a3 = min(max(a3, -p[P_UZMAX]), p[P_UZMAX])
    fz = p[P_G] - a3
    limit = fz * tan_tilt
    norm_h = math.hypot(a1, a2)
    if norm_h > limit:
        a1 *= limit / norm_h
        a2 *= limit / norm_h
    elif with_integral:
        i0 += e1 * h
        i1 += e2 * h
    if not vertical_clipped:
        i2 += e3 * h
    return a1, a2, a3, fz, i0, i1, i2


@jit_inline
def mix_scalar(u1, u2, u3, u4, p):
    """SPEC §2.4 mixer on scalars (:func:`mix`): (saturated, applied squared rotor speeds s1..s4)."""
    b, d = p[P_B], p[P_D]
    lo, hi = p[P_WMIN] ** 2, p[P_WMAX] ** 2
    base = u1 / (4.0 * b)
    c1 = base + u3 / (2.0 * b)
    c2 = base + u2 / (2.0 * b)
    c3 = base - u3 / (2.0 * b)
    c4 = base - u2 / (2.0 * b)
    y_lo = max(lo - c1, lo - c3, c2 - hi, c4 - hi)
    y_hi = min(hi - c1, hi - c3, c2 - lo, c4 - lo)
    y = u4 / (4.0 * d)
    if y_lo <= y_hi:
        y = min(max(y, y_lo), y_hi)
    else:
        y = 0.5 * (y_lo + y_hi)
    s1, hit1 = clip_rotor(c1 + y, lo, hi)
    s2, hit2 = clip_rotor(c2 - y, lo, hi)
    s3, hit3 = clip_rotor(c3 + y, lo, hi)
    s4, hit4 = clip_rotor(c4 - y, lo, hi)
    return hit1 or hit2 or hit3 or hit4, s1, s2, s3, s4


@jit_inline
def clip_rotor(v, lo, hi):
    """One squared rotor speed into [lo, hi] as :func:`mix` clips it: (clipped value, whether it was clipped)."""
    if v < lo:
        return lo, True
    if v > hi:
        return hi, True
    return v, False


@jit_inline
def inputs_from_speeds(w0, w1, w2, w3, p):
    """(3.10)/(3.11) and q of (3.9) from rotor speeds on scalars (:func:`set_inputs`): (u1, u2, u3, u4, q)."""
    b, d = p[P_B], p[P_D]
    s0, s1, s2, s3 = w0 * w0, w1 * w1, w2 * w2, w3 * w3
    return b * (s0 + s1 + s2 + s3), b * (s1 - s3), b * (s0 - s2), d * (s0 + s2 - s1 - s3), w0 - w1 + w2 - w3


@jit_inline
def euler_rates_scalar(t3, t4, t5, t9, t10, t11, sf, cf, st, ct, sp, cp, u1, u2, u3, u4, q, wind0, wind1, wind2,
                       reduced, drag, p):
    """(3.13) / printed (3.12) on scalars (:func:`euler_derivative`) at the stage state's velocities ``t3..t5``
    and Euler rates ``t9..t11``: returns the derivatives of components 3..11 (0..2 are t3..t5, 12 is 0)."""
    m, L = p[P_MASS], p[P_ARM]
    Ix, Iy, Iz, IR = p[P_IX], p[P_IY], p[P_IZ], p[P_IR]
    if reduced:
        d3 = -st * cp * u1 / m
        d4 = -st * sp * u1 / m
        d5 = p[P_G] - ct * u1 / m
        d6, d7, d8, d9 = 0.0, t10, t11, 0.0
        d10 = L / Iy * u3
        d11 = u4 / Iz
    else:
        d3 = -(cf * st * cp + sf * sp) * u1 / m
        d4 = -(cf * st * sp - sf * cp) * u1 / m
        d5 = p[P_G] - cf * ct * u1 / m
        d6, d7, d8 = t9, t10, t11
        d9 = t10 * t11 * (Iy - Iz) / Ix + IR / Ix * t10 * q + L / Ix * u2
        d10 = t9 * t11 * (Iz - Ix) / Iy - IR / Iy * t9 * q + L / Iy * u3
        d11 = t9 * t10 * (Ix - Iy) / Iz + u4 / Iz
    if drag:
        k = p[P_DRAG] / p[P_MASS]
        d3 -= k * (t3 - wind0)
        d4 -= k * (t4 - wind1)
        d5 -= k * (t5 - wind2)
    return d3, d4, d5, d6, d7, d8, d9, d10, d11


@jit
def hold_euler_vehicle(x, c, w, v_des, wind_seq, n_steps, mode, p, thesis_vehicle):
    """One vehicle of an Euler-angle mode (reduced, thesis_full) through ``n_steps`` of h with the NED command
    ``v_des`` (3) held: :func:`advance` on scalars (bit-identical). Returns the number of saturated steps.

    ``thesis_vehicle`` (a compile-time constant: one machine code per value) promises the thesis's vehicle:
    mode reduced, controller thesis, no motor lag, no drag, still air; its copy has no other branch.
    """
    numba.literally(thesis_vehicle)
    h = p[P_H]
    h6 = h / 6.0
    half = 0.5 * h
    tan_tilt = math.tan(p[P_TILT])
    reduced = thesis_vehicle or mode == MODE_REDUCED
    with_integral = (not thesis_vehicle) and p[P_CONTROLLER] == CONTROLLER_THESIS_PI
    tau = p[P_TAU_M]
    lag = (not thesis_vehicle) and tau > 0.0
    drag = (not thesis_vehicle) and p[P_DRAG] > 0.0
    decay_mid, decay_end = (math.exp(-0.5 * h / tau), math.exp(-h / tau)) if lag else (0.0, 0.0)
    has_wind = (not thesis_vehicle) and wind_seq.shape[0] > 0
    vd0, vd1, vd2 = v_des[0], v_des[1], v_des[2]
    x0, x1, x2, x3, x4, x5, x6 = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    x7, x8, x9, x10, x11, x12 = x[7], x[8], x[9], x[10], x[11], x[12]
    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10]
    w0, w1, w2, w3 = w[0], w[1], w[2], w[3]
    wind0 = wind1 = wind2 = 0.0
    saturated = 0
    for step in range(n_steps):
        # controller (cascade_step): the Euler angles' sin/cos, shared with RK4's first stage
        sf, cf = (0.0, 1.0) if reduced else (math.sin(x6), math.cos(x6))
        st, ct = math.sin(x7), math.cos(x7)
        sp, cp = math.sin(x8), math.cos(x8)
        a1, a2, a3, fz, c8, c9, c10 = outer_loop_scalar(vd0, vd1, vd2, x3, x4, x5, c8, c9, c10, with_integral,
                                                        tan_tilt, p)
        has_prev = c7 > 0.5
        if reduced:
            u1, theta_d, psi_d = invert_reduced(a1, a2, fz, x8, sp, cp, c6, p)
            phi_d = 0.0
        else:
            u1, phi_d, theta_d, psi_d = invert_full(a1, a2, a3, fz, sp, cp, p)
        c6 = psi_d
        e_pitch = theta_d - x7
        u3, c1 = pid_step(e_pitch, c1, c4, has_prev, p)
        e_yaw = wrap_angle(psi_d - x8)
        u4, c2 = pid_step(e_yaw, c2, e_yaw - wrap_angle(e_yaw - c5), has_prev, p)
        if reduced:
            u2 = 0.0
            e_roll = 0.0
        else:
            e_roll = phi_d - x6
            u2, c0 = pid_step(e_roll, c0, c3, has_prev, p)
        c3, c4, c5 = e_roll, e_pitch, e_yaw
        c7 = 1.0
        hit, s0, s1, s2, s3 = mix_scalar(u1, u2, u3, u4, p)
        if hit:
            saturated += 1
        # rotors: the inputs at the step's start (a), middle (b) and end (e)
        if lag:
            ua1, ua2, ua3, ua4, qa = inputs_from_speeds(w0, w1, w2, w3, p)
            m0, m1, m2, m3 = math.sqrt(s0), math.sqrt(s1), math.sqrt(s2), math.sqrt(s3)
            wm0 = m0 + (w0 - m0) * decay_mid
            wm1 = m1 + (w1 - m1) * decay_mid
            wm2 = m2 + (w2 - m2) * decay_mid
            wm3 = m3 + (w3 - m3) * decay_mid
            w0 = m0 + (w0 - m0) * decay_end
            w1 = m1 + (w1 - m1) * decay_end
            w2 = m2 + (w2 - m2) * decay_end
            w3 = m3 + (w3 - m3) * decay_end
            ub1, ub2, ub3, ub4, qb = inputs_from_speeds(wm0, wm1, wm2, wm3, p)
            ue1, ue2, ue3, ue4, qe = inputs_from_speeds(w0, w1, w2, w3, p)
        else:
            w0, w1, w2, w3 = math.sqrt(s0), math.sqrt(s1), math.sqrt(s2), math.sqrt(s3)
            b, d = p[P_B], p[P_D]
            ua1 = b * (s0 + s1 + s2 + s3)
            ua2 = b * (s1 - s3)
            ua3 = b * (s0 - s2)
            ua4 = d * (s0 + s2 - s1 - s3)
            qa = w0 - w1 + w2 - w3
            ub1, ub2, ub3, ub4, qb = ua1, ua2, ua3, ua4, qa
            ue1, ue2, ue3, ue4, qe = ua1, ua2, ua3, ua4, qa
        if has_wind:
            wind0, wind1, wind2 = wind_seq[step, 0], wind_seq[step, 1], wind_seq[step, 2]
        # RK4 (rk4_step_trig): stage 1 at x
        k1_3, k1_4, k1_5, k1_6, k1_7, k1_8, k1_9, k1_10, k1_11 = euler_rates_scalar(
            x3, x4, x5, x9, x10, x11, sf, cf, st, ct, sp, cp, ua1, ua2, ua3, ua4, qa, wind0, wind1, wind2,
            reduced, drag, p)
        # stage 2 at x + h/2 k1
        t3, t4, t5 = x3 + half * k1_3, x4 + half * k1_4, x5 + half * k1_5
        t9, t10, t11 = x9 + half * k1_9, x10 + half * k1_10, x11 + half * k1_11
        sf2, cf2 = (0.0, 1.0) if reduced else shifted_sin_cos(x6, sf, cf, half * k1_6)
        st2, ct2 = shifted_sin_cos(x7, st, ct, half * k1_7)
        sp2, cp2 = shifted_sin_cos(x8, sp, cp, half * k1_8)
        k2_3, k2_4, k2_5, k2_6, k2_7, k2_8, k2_9, k2_10, k2_11 = euler_rates_scalar(
            t3, t4, t5, t9, t10, t11, sf2, cf2, st2, ct2, sp2, cp2, ub1, ub2, ub3, ub4, qb, wind0, wind1, wind2,
            reduced, drag, p)
        k2_0, k2_1, k2_2 = t3, t4, t5
        # stage 3 at x + h/2 k2
        t3, t4, t5 = x3 + half * k2_3, x4 + half * k2_4, x5 + half * k2_5
        t9, t10, t11 = x9 + half * k2_9, x10 + half * k2_10, x11 + half * k2_11
        sf2, cf2 = (0.0, 1.0) if reduced else shifted_sin_cos(x6, sf, cf, half * k2_6)
        st2, ct2 = shifted_sin_cos(x7, st, ct, half * k2_7)
        sp2, cp2 = shifted_sin_cos(x8, sp, cp, half * k2_8)
        k3_3, k3_4, k3_5, k3_6, k3_7, k3_8, k3_9, k3_10, k3_11 = euler_rates_scalar(
            t3, t4, t5, t9, t10, t11, sf2, cf2, st2, ct2, sp2, cp2, ub1, ub2, ub3, ub4, qb, wind0, wind1, wind2,
            reduced, drag, p)
        k3_0, k3_1, k3_2 = t3, t4, t5
        # stage 4 at x + h k3
        t3, t4, t5 = x3 + h * k3_3, x4 + h * k3_4, x5 + h * k3_5
        t9, t10, t11 = x9 + h * k3_9, x10 + h * k3_10, x11 + h * k3_11
        sf2, cf2 = (0.0, 1.0) if reduced else shifted_sin_cos(x6, sf, cf, h * k3_6)
        st2, ct2 = shifted_sin_cos(x7, st, ct, h * k3_7)
        sp2, cp2 = shifted_sin_cos(x8, sp, cp, h * k3_8)
        k4_3, k4_4, k4_5, k4_6, k4_7, k4_8, k4_9, k4_10, k4_11 = euler_rates_scalar(
            t3, t4, t5, t9, t10, t11, sf2, cf2, st2, ct2, sp2, cp2, ue1, ue2, ue3, ue4, qe, wind0, wind1, wind2,
            reduced, drag, p)
        k4_0, k4_1, k4_2 = t3, t4, t5
        x0 += h6 * (x3 + 2.0 * k2_0 + 2.0 * k3_0 + k4_0)
        x1 += h6 * (x4 + 2.0 * k2_1 + 2.0 * k3_1 + k4_1)
        x2 += h6 * (x5 + 2.0 * k2_2 + 2.0 * k3_2 + k4_2)
        x3 += h6 * (k1_3 + 2.0 * k2_3 + 2.0 * k3_3 + k4_3)
        x4 += h6 * (k1_4 + 2.0 * k2_4 + 2.0 * k3_4 + k4_4)
        x5 += h6 * (k1_5 + 2.0 * k2_5 + 2.0 * k3_5 + k4_5)
        x6 += h6 * (k1_6 + 2.0 * k2_6 + 2.0 * k3_6 + k4_6)
        x7 += h6 * (k1_7 + 2.0 * k2_7 + 2.0 * k3_7 + k4_7)
        x8 += h6 * (k1_8 + 2.0 * k2_8 + 2.0 * k3_8 + k4_8)
        x9 += h6 * (k1_9 + 2.0 * k2_9 + 2.0 * k3_9 + k4_9)
        x10 += h6 * (k1_10 + 2.0 * k2_10 + 2.0 * k3_10 + k4_10)
        x11 += h6 * (k1_11 + 2.0 * k2_11 + 2.0 * k3_11 + k4_11)
        x12 += h6 * (0.0 + 2.0 * 0.0 + 2.0 * 0.0 + 0.0)
        if reduced:
            x6 = 0.0
            x9 = 0.0
    x[0], x[1], x[2], x[3], x[4], x[5], x[6] = x0, x1, x2, x3, x4, x5, x6
    x[7], x[8], x[9], x[10], x[11], x[12] = x7, x8, x9, x10, x11, x12
    c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10] = c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10
    w[0], w[1], w[2], w[3] = w0, w1, w2, w3
    return saturated


@jit
def hold_vehicle(x, c, w, v_des, wind_seq, n_steps, mode, p):
    """One vehicle of any mode through one hold: :func:`hold_euler_vehicle` (its thesis-vehicle copy when the
    parameters are the thesis's), or for the rigid body (SPEC §1 Mode B) :func:`advance` with the command
    repeated. Returns the number of saturated steps."""
    if mode != MODE_FULL:
        if (mode == MODE_REDUCED and p[P_CONTROLLER] == CONTROLLER_THESIS and p[P_TAU_M] == 0.0
                and p[P_DRAG] == 0.0 and wind_seq.shape[0] == 0):
            return hold_euler_vehicle(x, c, w, v_des, wind_seq, n_steps, mode, p, True)
        return hold_euler_vehicle(x, c, w, v_des, wind_seq, n_steps, mode, p, False)
    seq = np.empty((n_steps, 3))
    for s in range(n_steps):
        seq[s, 0], seq[s, 1], seq[s, 2] = v_des[0], v_des[1], v_des[2]
    return advance(x, c, w, seq, wind_seq, mode, p)


@jit
def hold_fleet(X, C, W, v_des_ned, wind_ned, n_steps, mode, p, saturated_steps):
    """SPEC §1–§2 hold of the fleet, one network step Δt: as :func:`advance_hold_batch` (its oracle,
    bit-identical), each vehicle by :func:`hold_vehicle`. Arguments as there; N = 1 in the UAV node."""
    for k in range(X.shape[0]):
        saturated_steps[k] += hold_vehicle(X[k], C[k], W[k], v_des_ned[k], wind_ned[k], n_steps, mode, p)


@numba.njit(cache=True, nogil=True, parallel=True)
def hold_fleet_parallel(X, C, W, v_des_ned, wind_ned, n_steps, mode, p, saturated_steps):
    """:func:`hold_fleet` with vehicles spread over the cores; results are bit-identical."""
    for k in numba.prange(X.shape[0]):
        saturated_steps[k] += hold_vehicle(X[k], C[k], W[k], v_des_ned[k], wind_ned[k], n_steps, mode, p)
