"""The fleet's world pose and the velocity its odometry reports, in bulk (issue 16): bit for bit the NumPy paths.

:func:`world_pose` is :func:`frames.world_state` without body rates, :func:`world_state` with them, and
:func:`odometry_velocity` is ``fishuav_msgs_py.codecs.odometry_velocity`` (the world velocity a reader of
``/uav_<k>/odom`` decodes), for a whole fleet, with the same IEEE operations in the same order; those NumPy
functions stay the oracles (``test/test_fleet_frames.py`` compares them with ``np.array_equal`` and equal signs of
zero).

The transcendentals are NumPy's own ufuncs, called once per array (its AVX-512 ``arctan2``/``arcsin`` differ from
libm's in the last bit, so a compiled kernel could not reproduce them; an element's result does not depend on the
array's length or strides); everything between them, the products and sums of the rotations, runs in compiled row
passes. What NumPy does there, measured on this NumPy (2.4) and checked by the tests:

- ``T @ R @ F`` (a permutation with signs on both sides): every element is ±R[k, j] exactly, and a zero comes out
  as +0 (the matmul sums from +0), hence ``±R[k, j] + 0.0``;
- ``einsum("...ji,...j->...i")`` sums ((0 + t0) + t1) + t2, ``einsum("...ij,...j->...i")`` ((0 + t0) + t2) + t1;
- ``norm(q, axis=-1)`` is sqrt(((q0² + q1²) + q2²) + q3²).

A state with a non-finite value (NaN, inf) or a degenerate quaternion takes the NumPy path (its NaN pattern and
its :class:`CodecError` are the oracle's).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from fishuav_dynamics.core import frames

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def _pose_rows(plant, cos_e, sin_e, rigid, position, velocity, y, x, s):
    """Position and velocity ENU of every row, and the arguments of ``frames.euler_zyx`` of T R F: atan2's
    (roll, yaw) numerators ``y`` (2, N) and denominators ``x``, arcsin's ``s`` (N). False: a non-finite value."""
    finite = True
    for n in range(plant.shape[0]):
        position[n, 0], position[n, 1], position[n, 2] = plant[n, 1], plant[n, 0], -plant[n, 2]
        velocity[n, 0], velocity[n, 1], velocity[n, 2] = plant[n, 4], plant[n, 3], -plant[n, 5]
        if rigid:  # frames.rotation_from_quaternion of (w, x, y, z)
            qw, qx, qy, qz = plant[n, 6], plant[n, 7], plant[n, 8], plant[n, 9]
            r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
            r10 = 2.0 * (qx * qy + qw * qz)
            m20 = -(2.0 * (qx * qz - qw * qy)) + 0.0
            r21 = 2.0 * (qy * qz + qw * qx)
            r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        else:  # frames.rotation_zyx of the NED Euler angles
            cf, ct, cp = cos_e[n, 0], cos_e[n, 1], cos_e[n, 2]
            sf, st, sp = sin_e[n, 0], sin_e[n, 1], sin_e[n, 2]
            r00 = cp * ct
            r10 = sp * ct
            m20 = st + 0.0  # -(-st)
            r21 = ct * sf
            r22 = ct * cf
        # (T R F)[2,1] = R21, [2,2] = R22, [2,0] = -R20, [1,0] = R00, [0,0] = R10, zeros as +0
        y[0, n], x[0, n] = r21 + 0.0, r22 + 0.0
        y[1, n], x[1, n] = r00 + 0.0, r10 + 0.0
        s[n] = min(max(m20, -1.0), 1.0)
        for v in (plant[n, 0], plant[n, 1], plant[n, 2], plant[n, 3], plant[n, 4], plant[n, 5], y[0, n], x[0, n],
                  y[1, n], x[1, n]):
            if not math.isfinite(v):
                finite = False
    return finite


@jit
def _rates_rows(plant, cos_e, sin_e, rigid, rates):
    """FLU body rates of every row: ``frd_to_flu(body_rates_frd(euler, euler_rates))`` (Euler layouts) or
    ``frd_to_flu`` of the stored FRD rates (rigid body), the oracle's products and sums in its order. False: a
    non-finite rate (the caller then takes the NumPy path, whose NaN signs are the oracle's)."""
    finite = True
    for n in range(plant.shape[0]):
        if rigid:
            p, q, r = plant[n, 10], plant[n, 11], plant[n, 12]
        else:
            cf, ct, sf, st = cos_e[n, 0], cos_e[n, 1], sin_e[n, 0], sin_e[n, 1]
            dphi, dtheta, dpsi = plant[n, 9], plant[n, 10], plant[n, 11]
            p = dphi - dpsi * st
            q = dtheta * cf + dpsi * ct * sf
            r = -dtheta * sf + dpsi * ct * cf
        rates[n, 0], rates[n, 1], rates[n, 2] = p, -q, -r
        if not (math.isfinite(p) and math.isfinite(q) and math.isfinite(r)):
            finite = False
    return finite


@jit
def _euler_rows(atan, asin, euler):
    """ZYX Euler (roll, pitch, yaw) = (atan[0], −asin, atan[1]) per row (``frames.euler_zyx``'s stack)."""
    for n in range(euler.shape[0]):
        euler[n, 0], euler[n, 1], euler[n, 2] = atan[0, n], -asin[n], atan[1, n]


@jit
def _halves_rows(euler, halves):
    """The Euler angles and their halves side by side, (N, 6)."""
    for n in range(euler.shape[0]):
        halves[n, 0], halves[n, 1], halves[n, 2] = euler[n, 0], euler[n, 1], euler[n, 2]
        halves[n, 3], halves[n, 4], halves[n, 5] = euler[n, 0] / 2.0, euler[n, 1] / 2.0, euler[n, 2] / 2.0


@jit
def _encode_rows(velocity, cos_h, sin_h, body, y, x, s):
    """Odometry encode + the decode up to its arctan2/arcsin: the body velocity R(e)^T v (``codecs.body_from_world``)
    and ``euler_from_quaternion``'s atan2/arcsin arguments of ``quaternion_from_euler(e)``. False: a quaternion
    the oracle refuses (non-finite, norm < 1e-9) or a non-finite value."""
    ok = True
    for n in range(velocity.shape[0]):
        cf, ct, cp = cos_h[n, 0], cos_h[n, 1], cos_h[n, 2]
        sf, st, sp = sin_h[n, 0], sin_h[n, 1], sin_h[n, 2]
        r00, r01, r02 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
        r10, r11, r12 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
        r20, r21, r22 = -st, ct * sf, ct * cf
        v0, v1, v2 = velocity[n, 0], velocity[n, 1], velocity[n, 2]
        body[n, 0] = ((0.0 + r00 * v0) + r10 * v1) + r20 * v2
        body[n, 1] = ((0.0 + r01 * v0) + r11 * v1) + r21 * v2
        body[n, 2] = ((0.0 + r02 * v0) + r12 * v1) + r22 * v2
        cr, cq, cy = cos_h[n, 3], cos_h[n, 4], cos_h[n, 5]
        sr, sq, sy = sin_h[n, 3], sin_h[n, 4], sin_h[n, 5]
        qx = sr * cq * cy - cr * sq * sy
        qy = cr * sq * cy + sr * cq * sy
        qz = cr * cq * sy - sr * sq * cy
        qw = cr * cq * cy + sr * sq * sy
        norm = math.sqrt(((qx * qx + qy * qy) + qz * qz) + qw * qw)
        if not (math.isfinite(qx) and math.isfinite(qy) and math.isfinite(qz) and math.isfinite(qw)) or norm < 1e-9:
            ok = False
            continue
        qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
        y[0, n], x[0, n] = 2.0 * (qy * qz + qx * qw), 1.0 - 2.0 * (qx * qx + qy * qy)
        y[1, n], x[1, n] = 2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qy * qy + qz * qz)
        s[n] = min(max(2.0 * (qx * qz - qy * qw), -1.0), 1.0)
        for v in (body[n, 0], body[n, 1], body[n, 2]):
            if not math.isfinite(v):
                ok = False
    return ok


@jit
def _decode_rows(body, cos_e, sin_e, out):
    """The world velocity R(e) v_body of the decoded Euler angles (``codecs.world_from_body``)."""
    for n in range(body.shape[0]):
        cf, ct, cp = cos_e[n, 0], cos_e[n, 1], cos_e[n, 2]
        sf, st, sp = sin_e[n, 0], sin_e[n, 1], sin_e[n, 2]
        b0, b1, b2 = body[n, 0], body[n, 1], body[n, 2]
        out[n, 0] = ((0.0 + (cp * ct) * b0) + (cp * st * cf + sp * sf) * b2) + (cp * st * sf - sp * cf) * b1
        out[n, 1] = ((0.0 + (sp * ct) * b0) + (sp * st * cf - cp * sf) * b2) + (sp * st * sf + cp * cf) * b1
        out[n, 2] = ((0.0 + (-st) * b0) + (ct * cf) * b2) + (ct * sf) * b1


def _is_fleet(array: np.ndarray, width: int) -> bool:
    return isinstance(array, np.ndarray) and array.dtype == np.float64 and array.ndim == 2 and array.shape[1] >= width


def world_pose(plant: np.ndarray, mode: str = "reduced") -> dict[str, np.ndarray]:
    """ENU position, velocity and FLU Euler of plant states (N, 13): ``frames.world_state(plant, mode,
    body_rates=False)`` bit for bit (its oracle); any other shape or a non-finite state takes that path."""
    pose = _pose(plant, mode)
    return frames.world_state(plant, mode, body_rates=False) if pose is None else pose[0]


def world_state(plant: np.ndarray, mode: str = "reduced") -> dict[str, np.ndarray]:
    """:func:`world_pose` and the FLU body rates (N, 3): ``frames.world_state(plant, mode)`` bit for bit (its
    oracle, what the bag's odometry encodes); any other shape or a non-finite state takes that path."""
    pose = _pose(plant, mode)
    if pose is None:
        return frames.world_state(plant, mode)
    state, cos_e, sin_e = pose
    rates = np.empty((plant.shape[0], 3))
    if not _rates_rows(plant, cos_e, sin_e, mode == frames.RIGID_BODY_MODE, rates):
        return frames.world_state(plant, mode)
    state["body_rates"] = rates
    return state


def _pose(plant: np.ndarray, mode: str) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray] | None:
    """:func:`world_pose`'s state and the cosines and sines of the Euler angles (Euler layouts); None: not a
    finite fleet of plant rows (the caller takes the NumPy path)."""
    if not _is_fleet(plant, 13):
        return None
    n = plant.shape[0]
    rigid = mode == frames.RIGID_BODY_MODE
    if rigid:
        cos_e = sin_e = np.empty((0, 3))
    else:
        angles = plant[:, 6:9]
        cos_e, sin_e = np.cos(angles), np.sin(angles)
    position, velocity = np.empty((n, 3)), np.empty((n, 3))
    y, x, s = np.empty((2, n)), np.empty((2, n)), np.empty(n)
    if not _pose_rows(plant, cos_e, sin_e, rigid, position, velocity, y, x, s):
        return None
    euler = np.empty((n, 3))
    _euler_rows(np.arctan2(y, x), np.arcsin(s), euler)
    return {"position": position, "velocity": velocity, "euler": euler}, cos_e, sin_e


def odometry_velocity(velocity_world: np.ndarray, euler_flu: np.ndarray,
                      oracle: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """The world velocity a reader of the fleet's odometry decodes, (N, 3): ``codecs.odometry_velocity`` bit for
    bit. ``oracle`` (that function) is called for any other shape, a non-finite value or a degenerate quaternion."""
    if not (_is_fleet(velocity_world, 3) and _is_fleet(euler_flu, 3) and velocity_world.shape == euler_flu.shape
            and velocity_world.shape[1] == 3):
        return oracle(velocity_world, euler_flu)
    n = velocity_world.shape[0]
    halves = np.empty((n, 6))
    _halves_rows(euler_flu, halves)
    body = np.empty((n, 3))
    y, x, s = np.empty((2, n)), np.empty((2, n)), np.empty(n)
    if not _encode_rows(velocity_world, np.cos(halves), np.sin(halves), body, y, x, s):
        return oracle(velocity_world, euler_flu)
    decoded = np.empty((n, 3))
    _euler_rows(np.arctan2(y, x), np.arcsin(s), decoded)
    out = np.empty((n, 3))
    _decode_rows(body, np.cos(decoded), np.sin(decoded), out)
    return out
