"""The one conversion point between the vehicle's NED/FRD math and the ENU/FLU world (SPEC §1).

p_NED = T p_W, v_NED = T v_W with T = [[0,1,0],[1,0,0],[0,0,-1]] (a proper rotation, T = T^-1).
Bodies: FLU = F FRD with F = diag(1, -1, -1). Every interface (ROS topics, CSV, the swarm cores)
sees only the ENU/FLU side; nothing outside this module converts.
"""

from __future__ import annotations

import numpy as np

T_WORLD_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F_FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(vec_enu: np.ndarray) -> np.ndarray:
    """Position or velocity, world ENU -> vehicle NED; works on (..., 3) arrays."""
    vec_enu = np.asarray(vec_enu, dtype=float)
    return np.stack([vec_enu[..., 1], vec_enu[..., 0], -vec_enu[..., 2]], axis=-1)


def ned_to_enu(vec_ned: np.ndarray) -> np.ndarray:
    """Position or velocity, vehicle NED -> world ENU (T is its own inverse)."""
    return enu_to_ned(vec_ned)


def frd_to_flu(vec_frd: np.ndarray) -> np.ndarray:
    """Body vector (e.g. angular rate), FRD -> FLU; its own inverse."""
    vec_frd = np.asarray(vec_frd, dtype=float)
    return np.stack([vec_frd[..., 0], -vec_frd[..., 1], -vec_frd[..., 2]], axis=-1)


flu_to_frd = frd_to_flu


def rotation_zyx(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), body to world, (..., 3, 3) (thesis (3.5))."""
    cf, sf = np.cos(roll), np.sin(roll)
    ct, st = np.cos(pitch), np.sin(pitch)
    cp, sp = np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], axis=-1),
        np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], axis=-1),
        np.stack([-st, ct * sf, ct * cf], axis=-1),
    ], axis=-2)


def euler_zyx(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_zyx`: (..., 3) roll, pitch, yaw."""
    r = np.asarray(rotation, dtype=float)
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def attitude_ned_to_enu(euler_ned_frd: np.ndarray) -> np.ndarray:
    """Euler (roll, pitch, yaw) of FRD in NED -> Euler of FLU in ENU, both ZYX; (..., 3)."""
    e = np.asarray(euler_ned_frd, dtype=float)
    r_world = T_WORLD_TO_NED @ rotation_zyx(e[..., 0], e[..., 1], e[..., 2]) @ F_FRD_TO_FLU
    return euler_zyx(r_world)


def attitude_enu_to_ned(euler_enu_flu: np.ndarray) -> np.ndarray:
    """Inverse of :func:`attitude_ned_to_enu`."""
    e = np.asarray(euler_enu_flu, dtype=float)
    r_ned = T_WORLD_TO_NED @ rotation_zyx(e[..., 0], e[..., 1], e[..., 2]) @ F_FRD_TO_FLU
    return euler_zyx(r_ned)


def body_rates_frd(euler: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """Body angular rates (p, q, r) in FRD from ZYX Euler angles and their rates; (..., 3)."""
    e, de = np.asarray(euler, dtype=float), np.asarray(euler_rates, dtype=float)
    phi, theta = e[..., 0], e[..., 1]
    dphi, dtheta, dpsi = de[..., 0], de[..., 1], de[..., 2]
    p = dphi - dpsi * np.sin(theta)
    q = dtheta * np.cos(phi) + dpsi * np.cos(theta) * np.sin(phi)
    r = -dtheta * np.sin(phi) + dpsi * np.cos(theta) * np.cos(phi)
    return np.stack([p, q, r], axis=-1)


def quaternion_from_euler(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler (roll, pitch, yaw) -> quaternion (x, y, z, w), as ROS messages order it."""
    e = np.asarray(euler, dtype=float)
    cr, sr = np.cos(e[..., 0] / 2), np.sin(e[..., 0] / 2)
    cp, sp = np.cos(e[..., 1] / 2), np.sin(e[..., 1] / 2)
    cy, sy = np.cos(e[..., 2] / 2), np.sin(e[..., 2] / 2)
    return np.stack([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ], axis=-1)


def rotation_from_quaternion(quaternion_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of unit quaternion(s) (w, x, y, z), body to world."""
    q = np.asarray(quaternion_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def quaternion_wxyz_from_euler(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler (roll, pitch, yaw) -> unit quaternion (w, x, y, z), the order the rigid-body state keeps."""
    xyzw = quaternion_from_euler(euler)
    return np.concatenate([xyzw[..., 3:4], xyzw[..., 0:3]], axis=-1)


RIGID_BODY_MODE = "full"  # the mode whose plant state holds a quaternion and body rates (kernels)


def world_state(plant: np.ndarray, mode: str = "reduced", body_rates: bool = True) -> dict[str, np.ndarray]:
    """Plant state(s) (..., 13) NED/FRD -> ENU position, velocity, FLU Euler and FLU body rates.

    ``mode`` picks the layout (kernels): Euler angles and rates (reduced, thesis_full) or quaternion and
    body rates (full). ``body_rates=False`` leaves the rates out (a reader that needs only the pose and velocity).
    """
    x = np.asarray(plant, dtype=float)
    state = {"position": ned_to_enu(x[..., 0:3]), "velocity": ned_to_enu(x[..., 3:6])}
    if mode == RIGID_BODY_MODE:
        r_world = T_WORLD_TO_NED @ rotation_from_quaternion(x[..., 6:10]) @ F_FRD_TO_FLU
        state["euler"] = euler_zyx(r_world)
        if body_rates:
            state["body_rates"] = frd_to_flu(x[..., 10:13])
    else:
        euler_ned = x[..., 6:9]
        state["euler"] = attitude_ned_to_enu(euler_ned)
        if body_rates:
            state["body_rates"] = frd_to_flu(body_rates_frd(euler_ned, x[..., 9:12]))
    return state
