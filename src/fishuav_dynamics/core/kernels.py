"""Compiled vehicle kernels: plant, cascade controller and mixer, one SPEC equation per function.

All math here is in the thesis's vehicle frame, NED world / FRD body (SPEC §1). Nothing here knows
about ENU: :mod:`fishuav_dynamics.core.frames` is the one conversion point.

State layouts (float64 vectors, so a batch is a 2-D array):

- plant ``x`` (12): p_ned[0:3], v_ned[3:6], euler (phi, theta, psi)[6:9], euler rates[9:12]
- controller ``c`` (8): PID integrals (roll, pitch, yaw)[0:3], previous errors[3:6], held psi_d[6],
  has-previous-error flag[7]
- applied rotor speeds ``w`` (4), rad/s

Rotor geometry (FRD body; thesis Fig 3.1, fixed by (3.10)/(3.11)): rotor 1 at (+L, 0, 0) front,
rotor 2 at (0, -L, 0) left, rotor 3 at (-L, 0, 0) rear, rotor 4 at (0, +L, 0) right; rotors 1 and 3
spin counter-clockwise seen from above, 2 and 4 clockwise. Then u2 = b(w2^2 - w4^2) rolls right,
u3 = b(w1^2 - w3^2) pitches nose up and u4 = d(w1^2 + w3^2 - w2^2 - w4^2) yaws clockwise seen from
above (positive psi in NED).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# indices into QuadrotorParams.as_array()
P_MASS, P_ARM, P_IX, P_IY, P_IZ, P_IR, P_B, P_D, P_G = 0, 1, 2, 3, 4, 5, 6, 7, 8
P_WMIN, P_WMAX, P_TILT, P_K1, P_K2, P_K3 = 9, 10, 11, 12, 13, 14
P_KP, P_KI, P_KD, P_UZMAX, P_DEADBAND, P_H = 15, 16, 17, 18, 19, 20

MODE_REDUCED, MODE_FULL = 0, 1
PLANT_SIZE, CONTROL_SIZE = 12, 8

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


@jit
def plant_derivative(x, u1, u2, u3, u4, q, mode, p, dx):
    """Rigid-body derivative: full 6-DOF (3.12) or, in the reduced mode, (3.13) with phi = 0.

    ``q`` = w1 - w2 + w3 - w4 feeds the gyroscopic terms (3.9) (full mode only).
    """
    plant_derivative_trig(x, math.sin(x[6]), math.cos(x[6]), math.sin(x[7]), math.cos(x[7]),
                          math.sin(x[8]), math.cos(x[8]), u1, u2, u3, u4, q, mode, p, dx)


@jit_inline
def plant_derivative_trig(x, sf, cf, st, ct, sp, cp, u1, u2, u3, u4, q, mode, p, dx):
    """(3.12)/(3.13) as :func:`plant_derivative`, given sin/cos of the Euler angles of ``x``."""
    m, L = p[P_MASS], p[P_ARM]
    Ix, Iy, Iz, IR = p[P_IX], p[P_IY], p[P_IZ], p[P_IR]
    dx[0], dx[1], dx[2] = x[3], x[4], x[5]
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
        return
    dphi, dtheta, dpsi = x[9], x[10], x[11]
    dx[3] = -(cf * st * cp + sf * sp) * u1 / m
    dx[4] = -(cf * st * sp - sf * cp) * u1 / m
    dx[5] = p[P_G] - cf * ct * u1 / m
    dx[6], dx[7], dx[8] = dphi, dtheta, dpsi
    dx[9] = dtheta * dpsi * (Iy - Iz) / Ix - IR / Ix * dtheta * q + L / Ix * u2
    dx[10] = dphi * dpsi * (Iz - Ix) / Iy + IR / Iy * dphi * q + L / Iy * u3
    dx[11] = dphi * dtheta * (Ix - Iy) / Iz + u4 / Iz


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
def rk4_step(x, u1, u2, u3, u4, q, mode, p, k1, k2, k3, k4, tmp):
    """One classical RK4 step of length h with inputs held (zero-order hold), in place on ``x``."""
    rk4_step_trig(x, math.sin(x[6]), math.cos(x[6]), math.sin(x[7]), math.cos(x[7]),
                  math.sin(x[8]), math.cos(x[8]), u1, u2, u3, u4, q, mode, p, k1, k2, k3, k4, tmp)


@jit_inline
def _stage(x, sf, cf, st, ct, sp, cp, k, scale, u1, u2, u3, u4, q, mode, p, tmp, out):
    """RK4 stage: derivative at x + scale * k, its Euler-angle trig by :func:`shifted_sin_cos`."""
    for i in range(x.shape[0]):
        tmp[i] = x[i] + scale * k[i]
    sf2, cf2 = (0.0, 1.0) if mode == MODE_REDUCED else shifted_sin_cos(x[6], sf, cf, scale * k[6])
    st2, ct2 = shifted_sin_cos(x[7], st, ct, scale * k[7])
    sp2, cp2 = shifted_sin_cos(x[8], sp, cp, scale * k[8])
    plant_derivative_trig(tmp, sf2, cf2, st2, ct2, sp2, cp2, u1, u2, u3, u4, q, mode, p, out)


@jit_inline
def rk4_step_trig(x, sf, cf, st, ct, sp, cp, u1, u2, u3, u4, q, mode, p, k1, k2, k3, k4, tmp):
    """:func:`rk4_step` given sin/cos of the Euler angles of ``x`` (e.g. shared with the controller)."""
    h = p[P_H]
    n = x.shape[0]
    plant_derivative_trig(x, sf, cf, st, ct, sp, cp, u1, u2, u3, u4, q, mode, p, k1)
    _stage(x, sf, cf, st, ct, sp, cp, k1, 0.5 * h, u1, u2, u3, u4, q, mode, p, tmp, k2)
    _stage(x, sf, cf, st, ct, sp, cp, k2, 0.5 * h, u1, u2, u3, u4, q, mode, p, tmp, k3)
    _stage(x, sf, cf, st, ct, sp, cp, k3, h, u1, u2, u3, u4, q, mode, p, tmp, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if mode == MODE_REDUCED:
        x[6] = 0.0
        x[9] = 0.0


@jit_inline
def cascade_step(x, c, v_des, mode, p, w_sq, sin_psi, cos_psi, tan_tilt):
    """Controller at one instant: velocity loop, inversion, PID, mixer (SPEC §2).

    ``sin_psi``/``cos_psi`` of the heading x[8] and ``tan_tilt`` = tan(theta_max) are passed in so the
    step computes each once. Updates the controller state ``c`` and writes applied squared rotor
    speeds to ``w_sq``. Returns True when the rotors saturated.
    """
    a1, a2, a3, fz = velocity_loop(v_des, x[3:6], tan_tilt, p)
    phi, theta, psi = x[6], x[7], x[8]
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


@jit
def advance(x, c, w, v_des_seq, mode, p):
    """Fly ``len(v_des_seq)`` steps of h, closed loop: controller then RK4 each step (reference).

    ``v_des_seq`` is (n, 3) NED velocity commands, one per step. Returns the number of saturated steps.
    """
    k1, k2, k3, k4, tmp = (np.empty(PLANT_SIZE), np.empty(PLANT_SIZE), np.empty(PLANT_SIZE),
                           np.empty(PLANT_SIZE), np.empty(PLANT_SIZE))
    w_sq = np.empty(4)
    saturated = 0
    tan_tilt = math.tan(p[P_TILT])
    for step in range(v_des_seq.shape[0]):
        # the Euler angles' sin/cos, once per step: shared by the controller and RK4's first stage
        sf, cf = math.sin(x[6]), math.cos(x[6])
        st, ct = math.sin(x[7]), math.cos(x[7])
        sp, cp = math.sin(x[8]), math.cos(x[8])
        if cascade_step(x, c, v_des_seq[step], mode, p, w_sq, sp, cp, tan_tilt):
            saturated += 1
        for i in range(4):
            w[i] = math.sqrt(w_sq[i])
        u1, u2, u3, u4 = rotor_inputs(w_sq, p)
        rk4_step_trig(x, sf, cf, st, ct, sp, cp, u1, u2, u3, u4, w[0] - w[1] + w[2] - w[3], mode, p,
                      k1, k2, k3, k4, tmp)
    return saturated


@jit
def advance_open_loop(x, w, w_seq, mode, p):
    """Fly ``len(w_seq)`` steps of h with given rotor speeds (clipped to the limits). Returns clips."""
    k1, k2, k3, k4, tmp = (np.empty(PLANT_SIZE), np.empty(PLANT_SIZE), np.empty(PLANT_SIZE),
                           np.empty(PLANT_SIZE), np.empty(PLANT_SIZE))
    w_sq = np.empty(4)
    clipped = 0
    for step in range(w_seq.shape[0]):
        hit = False
        for i in range(4):
            wi = w_seq[step, i]
            if wi < p[P_WMIN] or wi > p[P_WMAX]:
                hit = True
            w[i] = min(max(wi, p[P_WMIN]), p[P_WMAX])
            w_sq[i] = w[i] * w[i]
        clipped += hit
        u1, u2, u3, u4 = rotor_inputs(w_sq, p)
        rk4_step(x, u1, u2, u3, u4, w[0] - w[1] + w[2] - w[3], mode, p, k1, k2, k3, k4, tmp)
    return clipped


@jit
def advance_hold_batch(X, C, W, v_des_ned, n_steps, mode, p, saturated_steps):
    """Hold each vehicle's command for ``n_steps`` (one network step Δt), batch over vehicles.

    X (N, 12), C (N, 8), W (N, 4), v_des_ned (N, 3); adds each vehicle's saturated-step count to
    ``saturated_steps`` (N). The node calls this with N = 1, the reference engine with the fleet.
    """
    seq = np.empty((n_steps, 3))
    for k in range(X.shape[0]):
        for s in range(n_steps):
            seq[s, 0], seq[s, 1], seq[s, 2] = v_des_ned[k, 0], v_des_ned[k, 1], v_des_ned[k, 2]
        saturated_steps[k] += advance(X[k], C[k], W[k], seq, mode, p)


@numba.njit(cache=True, nogil=True, parallel=True)
def advance_hold_batch_parallel(X, C, W, v_des_ned, n_steps, mode, p, saturated_steps):
    """:func:`advance_hold_batch` with vehicles spread over the cores; results are bit-identical."""
    for k in numba.prange(X.shape[0]):
        seq = np.empty((n_steps, 3))
        for s in range(n_steps):
            seq[s, 0], seq[s, 1], seq[s, 2] = v_des_ned[k, 0], v_des_ned[k, 1], v_des_ned[k, 2]
        saturated_steps[k] += advance(X[k], C[k], W[k], seq, mode, p)
