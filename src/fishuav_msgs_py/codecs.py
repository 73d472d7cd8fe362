"""Pure conversions between the vehicle core's arrays and std ROS messages (REP-103 / REP-105).

Odometry (REP-105): ``pose`` is the body pose in ``header.frame_id`` (``world``, ENU) and
``twist`` is expressed in ``child_frame_id`` (``uav_<k>/base_link``, FLU). The core works with
world-frame velocity, so :func:`odometry_from_state` rotates it into the body and
:func:`state_from_odometry` rotates it back. Rotation math comes from
:mod:`fishuav_dynamics.core.frames`; the math lives in the array helpers at the top of this
module, the message functions below them only move numbers in and out of fields.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry

from fishuav_dynamics.core import fleet_frames, frames
from fishuav_msgs_py import cdr
from fishuav_msgs_py.names import WORLD_FRAME

# reasons returned by decode_cmd_vel / check_command
ACCEPTED = "ok"
CLIPPED = "clipped"
NON_FINITE = "non_finite"
WRONG_FRAME = "wrong_frame"

# a command this close above the envelope is rounding, not over-speed (a swarm clipping to v_max)
SPEED_TOLERANCE = 1e-9


MAX_POSITION = 1e6  # m: an odometry position beyond this is not a vehicle of ours (e.g. a hostile 1e308)
MAX_RATE = 1e3  # m/s or rad/s: the same for speeds and body rates


class CodecError(ValueError):
    """A message that cannot be decoded (wrong frame, non-finite or degenerate fields)."""


# ----------------------------------------------------------------------------------------------
# pure helpers (arrays in, arrays out)

def body_from_world(vec_world: np.ndarray, euler_flu: np.ndarray) -> np.ndarray:
    """Rotate a world-ENU vector into the FLU body with ZYX Euler ``euler_flu``: R^T v."""
    e = np.asarray(euler_flu, dtype=float)
    rotation = frames.rotation_zyx(e[..., 0], e[..., 1], e[..., 2])
    return np.einsum("...ji,...j->...i", rotation, np.asarray(vec_world, dtype=float))


def world_from_body(vec_body: np.ndarray, euler_flu: np.ndarray) -> np.ndarray:
    """Inverse of :func:`body_from_world`: R v."""
    e = np.asarray(euler_flu, dtype=float)
    rotation = frames.rotation_zyx(e[..., 0], e[..., 1], e[..., 2])
    return np.einsum("...ij,...j->...i", rotation, np.asarray(vec_body, dtype=float))


def euler_from_quaternion(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) -> ZYX Euler (roll, pitch, yaw); inverse of frames.quaternion_from_euler.

    The quaternion is normalised first; a zero quaternion raises :class:`CodecError`.
    """
    q = np.asarray(quaternion_xyzw, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norm < 1e-9):
        raise CodecError(f"orientation {q.tolist()} is not a rotation")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    rotation = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)
    return frames.euler_zyx(rotation)


def odometry_velocity(velocity_world: np.ndarray, euler_flu: np.ndarray) -> np.ndarray:
    """The world velocity a reader of :func:`odometry_from_state` gets back (rounding included), (..., 3).

    A fleet (N, 3) takes ``fleet_frames.odometry_velocity`` (NumPy's trigonometry once per array, the products
    compiled; bit for bit :func:`odometry_velocity_numpy`, its oracle), anything else the oracle itself.
    """
    return fleet_frames.odometry_velocity(velocity_world, euler_flu, odometry_velocity_numpy)


def odometry_velocity_numpy(velocity_world: np.ndarray, euler_flu: np.ndarray) -> np.ndarray:
    """:func:`odometry_velocity` in NumPy: the same operations as encode + decode, so the reference engine sees
    bit for bit what a node decoding ``/uav_<k>/odom`` sees. The oracle of the fleet path."""
    body = body_from_world(velocity_world, euler_flu)
    return world_from_body(body, euler_from_quaternion(frames.quaternion_from_euler(euler_flu)))


def clip_speed(v_world: np.ndarray, max_speed: float) -> tuple[np.ndarray, bool]:
    """Scale ``v_world`` down to ``max_speed`` if its norm exceeds it (SPEC §4.5). Returns (v, clipped)."""
    v = np.asarray(v_world, dtype=float)
    speed = float(np.linalg.norm(v))
    if speed <= max_speed * (1.0 + SPEED_TOLERANCE):
        return v.copy(), False
    return v * (max_speed / speed), True


def check_command(v_world: np.ndarray, frame_id: str, max_speed: float) -> tuple[np.ndarray | None, str]:
    """Validate a world velocity command: (v, "ok"), (clipped v, "clipped") or (None, reason)."""
    if frame_id != WORLD_FRAME:
        return None, WRONG_FRAME
    v = np.asarray(v_world, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        return None, NON_FINITE
    v, clipped = clip_speed(v, max_speed)
    return v, (CLIPPED if clipped else ACCEPTED)


# ----------------------------------------------------------------------------------------------
# one-vector fast paths (Python floats; the message functions' hot path)
#
# The same IEEE operations in the same order as the array helpers above, bit for bit (tested against them in
# test/test_msgs_codecs.py): trigonometry stays in NumPy (its SIMD sin/cos/arctan2 differ from libm's in the last
# bit), one call per function on a short vector; products and sums are plain floats. The summation orders are
# those of ``np.einsum`` on one (3, 3) matrix: ``...ji`` adds left to right, ``...ij`` adds terms 0 and 2 first.

Vec3 = tuple[float, float, float]


def _rotation_rows(euler: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """Rows of :func:`frames.rotation_zyx` for one Euler triple, as floats."""
    cf, ct, cp = np.cos(euler).tolist()
    sf, st, sp = np.sin(euler).tolist()
    return ((cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
            (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
            (-st, ct * sf, ct * cf))


def _body_from_world_1(vec: Vec3, euler: Vec3) -> Vec3:
    """:func:`body_from_world` of one vector: R^T v."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = _rotation_rows(euler)
    x, y, z = vec
    return (a0 * x + b0 * y + c0 * z, a1 * x + b1 * y + c1 * z, a2 * x + b2 * y + c2 * z)


def _world_from_body_1(vec: Vec3, euler: Vec3) -> Vec3:
    """:func:`world_from_body` of one vector: R v (einsum's order: (r0 x + r2 z) + r1 y)."""
    rows = _rotation_rows(euler)
    x, y, z = vec
    return tuple((r0 * x + r2 * z) + r1 * y for r0, r1, r2 in rows)


def _quaternion_from_euler_1(euler: Vec3) -> tuple[float, float, float, float]:
    """:func:`frames.quaternion_from_euler` of one Euler triple: (x, y, z, w)."""
    half = np.array(euler) / 2
    cr, cp, cy = np.cos(half).tolist()
    sr, sp, sy = np.sin(half).tolist()
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _euler_from_quaternion_1(x: float, y: float, z: float, w: float) -> Vec3:
    """:func:`euler_from_quaternion` of one quaternion (normalised first; a zero one raises CodecError)."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not all(math.isfinite(c) for c in (x, y, z, w)) or norm < 1e-9:
        raise CodecError(f"orientation {[x, y, z, w]} is not a rotation")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    r00, r10 = 1 - 2 * (y * y + z * z), 2 * (x * y + z * w)
    r20, r21, r22 = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    roll, yaw = np.arctan2((r21, r10), (r22, r00)).tolist()
    return roll, -float(np.arcsin(min(max(r20, -1.0), 1.0))), yaw


# ----------------------------------------------------------------------------------------------
# stamps

def stamp_from_seconds(t: float) -> Time:
    """Simulated time in seconds -> builtin_interfaces/Time (non-negative, nanosecond resolution)."""
    if not math.isfinite(t) or t < 0.0:
        raise ValueError(f"stamp must be finite and non-negative, got {t!r}")
    total_ns = int(round(t * 1e9))
    return Time(sec=total_ns // 1_000_000_000, nanosec=total_ns % 1_000_000_000)


def seconds_from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _as_stamp(stamp: Time | float) -> Time:
    return stamp if isinstance(stamp, Time) else stamp_from_seconds(float(stamp))


# ----------------------------------------------------------------------------------------------
# messages

@dataclasses.dataclass(frozen=True)
class OdometryState:
    """What an Odometry message carries, in the core's terms: world ENU / body FLU, SI units."""

    position: np.ndarray  # (3,) m, world ENU
    velocity: np.ndarray  # (3,) m/s, world ENU (rotated out of the child frame)
    euler: np.ndarray  # (3,) rad, ZYX roll pitch yaw of FLU in ENU
    body_rates: np.ndarray  # (3,) rad/s, FLU
    stamp: float  # s, simulated time
    frame_id: str
    child_frame_id: str


def odometry_from_state(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                        body_rates_flu: np.ndarray, stamp: Time | float, child_frame_id: str,
                        frame_id: str = WORLD_FRAME) -> Odometry:
    """Vehicle state -> nav_msgs/Odometry: pose in ``frame_id`` (world ENU), twist in the child (FLU).

    ``stamp`` is simulated time (builtin_interfaces/Time or seconds). Covariances stay zero
    (the simulator's state is exact). Bit for bit :func:`odometry_from_state_numpy` (the oracle).
    """
    position = np.asarray(position_enu, dtype=float).reshape(3).tolist()
    euler = tuple(np.asarray(euler_flu, dtype=float).reshape(3).tolist())
    v_body = _body_from_world_1(np.asarray(velocity_enu, dtype=float).reshape(3).tolist(), euler)
    rates = np.asarray(body_rates_flu, dtype=float).reshape(3).tolist()
    return _odometry_message(position, _quaternion_from_euler_1(euler), v_body, rates, stamp, child_frame_id,
                             frame_id)


def _odometry_message(position: Sequence[float], quaternion: Sequence[float], v_body: Sequence[float],
                      rates: Sequence[float], stamp: Time | float, child_frame_id: str, frame_id: str) -> Odometry:
    msg = Odometry()
    msg.header.stamp = _as_stamp(stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = (float(c) for c in position)
    qx, qy, qz, qw = quaternion
    pose.orientation.x, pose.orientation.y = float(qx), float(qy)
    pose.orientation.z, pose.orientation.w = float(qz), float(qw)
    twist = msg.twist.twist
    twist.linear.x, twist.linear.y, twist.linear.z = (float(c) for c in v_body)
    twist.angular.x, twist.angular.y, twist.angular.z = (float(c) for c in rates)
    return msg


def odometry_from_state_numpy(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                              body_rates_flu: np.ndarray, stamp: Time | float, child_frame_id: str,
                              frame_id: str = WORLD_FRAME) -> Odometry:
    """:func:`odometry_from_state` through the array helpers (the oracle of its fast path)."""
    position = np.asarray(position_enu, dtype=float).reshape(3)
    euler = np.asarray(euler_flu, dtype=float).reshape(3)
    v_body = body_from_world(np.asarray(velocity_enu, dtype=float).reshape(3), euler)
    rates = np.asarray(body_rates_flu, dtype=float).reshape(3)
    return _odometry_message(position, frames.quaternion_from_euler(euler), v_body, rates, stamp, child_frame_id,
                             frame_id)


def state_from_odometry(msg: Odometry | bytes, expected_frame: str = WORLD_FRAME) -> OdometryState:
    """nav_msgs/Odometry (or its CDR bytes, as a ``raw=True`` subscription takes them) -> :class:`OdometryState`
    with the velocity rotated back into the world.

    Raises :class:`CodecError` if ``header.frame_id`` is not ``expected_frame``, a field is not finite or the
    bytes are not an Odometry. Bit for bit :func:`state_from_odometry_numpy` (the oracle).
    """
    if isinstance(msg, bytes | bytearray | memoryview):
        return _state_from_cdr(bytes(msg), expected_frame)
    pose, twist = msg.pose.pose, msg.twist.twist
    p, o, lin, ang = pose.position, pose.orientation, twist.linear, twist.angular
    return _state_from_values(msg.header.frame_id, msg.child_frame_id, msg.header.stamp.sec,
                              msg.header.stamp.nanosec, (p.x, p.y, p.z), (o.x, o.y, o.z, o.w),
                              (lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z), expected_frame)


_RECENT_ODOMETRY = 256  # odometry remembered by its bytes (the world, the attacker and the agent read each one)
_recent_odometry: dict[tuple[bytes, str], OdometryState] = {}


def _state_from_cdr(raw: bytes, expected_frame: str) -> OdometryState:
    """:func:`state_from_odometry` of CDR bytes; the same bytes again get the remembered state (fresh arrays)."""
    known = _recent_odometry.get((raw, expected_frame))
    if known is None:
        known = _state_from_values(*_odometry_values_from_cdr(raw), expected_frame)
        if len(_recent_odometry) >= _RECENT_ODOMETRY:
            _recent_odometry.clear()
        _recent_odometry[raw, expected_frame] = known
    return OdometryState(position=known.position.copy(), velocity=known.velocity.copy(), euler=known.euler.copy(),
                         body_rates=known.body_rates.copy(), stamp=known.stamp, frame_id=known.frame_id,
                         child_frame_id=known.child_frame_id)


def _state_from_values(frame_id: str, child_frame_id: str, sec: int, nanosec: int, position: Vec3,
                       quaternion: tuple[float, float, float, float], v_body: Vec3, rates: Vec3,
                       expected_frame: str) -> OdometryState:
    """The checks and the rotation of :func:`state_from_odometry` on an Odometry's values."""
    if frame_id != expected_frame:
        raise CodecError(f"odometry frame_id {frame_id!r}, expected {expected_frame!r}")
    values = position + quaternion + v_body + rates
    if not all(math.isfinite(c) for c in values):
        raise CodecError("odometry has a non-finite field")
    if (max(abs(c) for c in position) > MAX_POSITION
            or max(abs(c) for c in v_body + rates) > MAX_RATE):
        raise CodecError(f"odometry beyond the plausible envelope (|p| <= {MAX_POSITION:g} m, "
                         f"|v|, |omega| <= {MAX_RATE:g})")
    euler = _euler_from_quaternion_1(*quaternion)
    return OdometryState(position=np.array(position), velocity=np.array(_world_from_body_1(v_body, euler)),
                         euler=np.array(euler), body_rates=np.array(rates), stamp=sec + nanosec * 1e-9,
                         frame_id=frame_id, child_frame_id=child_frame_id)


# ----------------------------------------------------------------------------------------------
# CDR bytes of the graph's hot messages (``raw=True`` subscriptions, ``publish(bytes)``)
#
# Plain little-endian CDR as Fast DDS writes it for ROS 2 (see :mod:`fishuav_msgs_py.cdr`): building and taking
# a Python Odometry costs far more than the few numbers it carries (~10 nested message objects and two NumPy
# covariance arrays). Anything that is not this encapsulation goes through rclpy's own deserialiser.

_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_POSE = struct.Struct("<7d")  # position, orientation xyzw
_TWIST = struct.Struct("<6d")  # linear, angular
_COVARIANCE_BYTES = 36 * 8
_ZERO_COVARIANCE = bytes(_COVARIANCE_BYTES)
_ODOMETRY_TAIL_BYTES = _POSE.size + _COVARIANCE_BYTES + _TWIST.size + _COVARIANCE_BYTES


def read_cdr_string(raw: bytes, offset: int) -> tuple[str, int]:
    """A CDR string at ``offset`` (aligned to 4 after the encapsulation header): (text, offset after it).

    Raises ``ValueError`` (``UnicodeDecodeError``) or ``struct.error`` for a truncated or unterminated string."""
    offset += -(offset - cdr.HEADER_SIZE) % 4
    (length,) = _U32.unpack_from(raw, offset)
    start, end = offset + 4, offset + 4 + length
    if length == 0 or end > len(raw) or raw[end - 1] != 0:
        raise ValueError(f"a CDR string of {length} bytes at {offset} does not fit or is not terminated")
    return raw[start:end - 1].decode("utf-8"), end


def _odometry_values_from_cdr(raw: bytes) -> tuple:
    """(frame_id, child_frame_id, sec, nanosec, position, quaternion, v_body, rates) of Odometry CDR bytes."""
    if raw[:cdr.HEADER_SIZE] != cdr.ENCAPSULATION:
        return _odometry_values_from_message(raw)
    try:
        sec, nanosec = _STAMP.unpack_from(raw, cdr.HEADER_SIZE)
        frame_id, offset = read_cdr_string(raw, cdr.HEADER_SIZE + _STAMP.size)
        child_frame_id, offset = read_cdr_string(raw, offset)
        offset += -(offset - cdr.HEADER_SIZE) % 8
        if offset + _ODOMETRY_TAIL_BYTES > len(raw):
            raise ValueError(f"{len(raw)} bytes, the doubles need {offset + _ODOMETRY_TAIL_BYTES}")
        pose = _POSE.unpack_from(raw, offset)
        twist = _TWIST.unpack_from(raw, offset + _POSE.size + _COVARIANCE_BYTES)
    except (ValueError, struct.error) as exc:  # UnicodeDecodeError is a ValueError
        raise CodecError(f"not an Odometry message ({len(raw)} bytes): {exc}") from exc
    return frame_id, child_frame_id, sec, nanosec, pose[:3], pose[3:], twist[:3], twist[3:]


def _odometry_values_from_message(raw: bytes) -> tuple:
    """Another encapsulation (big-endian, XCDR2): rclpy's deserialiser, then the message's values."""
    from rclpy.serialization import deserialize_message  # noqa: PLC0415 (rare path)

    try:
        msg = deserialize_message(raw, Odometry)
    except Exception as exc:  # noqa: BLE001 (rclpy raises its own error types for bad bytes)
        raise CodecError(f"not an Odometry message ({len(raw)} bytes): {exc}") from exc
    pose, twist = msg.pose.pose, msg.twist.twist
    p, o, lin, ang = pose.position, pose.orientation, twist.linear, twist.angular
    return (msg.header.frame_id, msg.child_frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec,
            (p.x, p.y, p.z), (o.x, o.y, o.z, o.w), (lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z))


def odometry_cdr(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                 body_rates_flu: np.ndarray, stamp: Time | float, child_frame_id: str,
                 frame_id: str = WORLD_FRAME) -> bytes:
    """:func:`odometry_from_state` as CDR bytes, ready for ``publish`` (no message object): the same doubles,
    bytes equal to :func:`fishuav_msgs_py.cdr.odometry` (``serialize_message`` with zeroed padding)."""
    position = np.asarray(position_enu, dtype=float).reshape(3).tolist()
    euler = tuple(np.asarray(euler_flu, dtype=float).reshape(3).tolist())
    v_body = _body_from_world_1(np.asarray(velocity_enu, dtype=float).reshape(3).tolist(), euler)
    rates = np.asarray(body_rates_flu, dtype=float).reshape(3).tolist()
    return b"".join((cdr._header_prefix(cdr.stamp_bytes(stamp), (frame_id, child_frame_id)),
                     _POSE.pack(*position, *_quaternion_from_euler_1(euler)), _ZERO_COVARIANCE,
                     _TWIST.pack(*v_body, *rates), _ZERO_COVARIANCE))


def state_from_odometry_numpy(msg: Odometry, expected_frame: str = WORLD_FRAME) -> OdometryState:
    """:func:`state_from_odometry` through the array helpers (the oracle of its fast path)."""
    if msg.header.frame_id != expected_frame:
        raise CodecError(f"odometry frame_id {msg.header.frame_id!r}, expected {expected_frame!r}")
    pose, twist = msg.pose.pose, msg.twist.twist
    position = np.array([pose.position.x, pose.position.y, pose.position.z])
    quaternion = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z,
                           pose.orientation.w])
    v_body = np.array([twist.linear.x, twist.linear.y, twist.linear.z])
    rates = np.array([twist.angular.x, twist.angular.y, twist.angular.z])
    if not all(np.all(np.isfinite(a)) for a in (position, quaternion, v_body, rates)):
        raise CodecError("odometry has a non-finite field")
    if np.abs(position).max() > MAX_POSITION or max(np.abs(v_body).max(), np.abs(rates).max()) > MAX_RATE:
        raise CodecError(f"odometry beyond the plausible envelope (|p| <= {MAX_POSITION:g} m, "
                         f"|v|, |omega| <= {MAX_RATE:g})")
    euler = euler_from_quaternion(quaternion)
    return OdometryState(position=position, velocity=world_from_body(v_body, euler), euler=euler,
                         body_rates=rates, stamp=seconds_from_stamp(msg.header.stamp),
                         frame_id=msg.header.frame_id, child_frame_id=msg.child_frame_id)


def twist_stamped(v_world: np.ndarray, stamp: Time | float, frame_id: str = WORLD_FRAME) -> TwistStamped:
    """World ENU velocity command (m/s) -> geometry_msgs/TwistStamped in ``world``; angular = 0."""
    v = np.asarray(v_world, dtype=float).reshape(3)
    msg = TwistStamped()
    msg.header.stamp = _as_stamp(stamp)
    msg.header.frame_id = frame_id
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(c) for c in v)
    return msg


def twist_stamped_cdr(v_world: np.ndarray, stamp: Time | float, frame_id: str = WORLD_FRAME) -> bytes:
    """:func:`twist_stamped` as CDR bytes (no message object), equal to :func:`fishuav_msgs_py.cdr.twist_stamped`."""
    linear = np.asarray(v_world, dtype=float).reshape(3).tolist()
    return cdr._header_prefix(cdr.stamp_bytes(stamp), (frame_id,)) + _TWIST.pack(*linear, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Command:
    """What a geometry_msgs/TwistStamped velocity command carries for a vehicle: its stamp, frame and linear part
    (the angular part is ignored, SPEC §2.2)."""

    stamp_ns: int  # header.stamp in nanoseconds
    frame_id: str
    linear: Vec3  # m/s, in frame_id


def command_from_twist(msg: TwistStamped | Command | bytes) -> Command:
    """A TwistStamped (or its CDR bytes, as a ``raw=True`` subscription takes them) -> :class:`Command` (a Command
    is returned as it is); bytes that are not a TwistStamped raise :class:`CodecError`."""
    if isinstance(msg, Command):
        return msg
    if not isinstance(msg, bytes | bytearray | memoryview):
        lin = msg.twist.linear
        return Command(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, msg.header.frame_id,
                       (lin.x, lin.y, lin.z))
    raw = bytes(msg)
    if raw[:cdr.HEADER_SIZE] != cdr.ENCAPSULATION:
        from rclpy.serialization import deserialize_message  # noqa: PLC0415 (rare path)

        try:
            return command_from_twist(deserialize_message(raw, TwistStamped))
        except Exception as exc:  # noqa: BLE001 (rclpy raises its own error types for bad bytes)
            raise CodecError(f"not a TwistStamped message ({len(raw)} bytes): {exc}") from exc
    try:
        sec, nanosec = _STAMP.unpack_from(raw, cdr.HEADER_SIZE)
        frame_id, offset = read_cdr_string(raw, cdr.HEADER_SIZE + _STAMP.size)
        offset += -(offset - cdr.HEADER_SIZE) % 8
        twist = _TWIST.unpack_from(raw, offset)
    except (ValueError, struct.error) as exc:  # UnicodeDecodeError is a ValueError
        raise CodecError(f"not a TwistStamped message ({len(raw)} bytes): {exc}") from exc
    return Command(sec * 1_000_000_000 + nanosec, frame_id, twist[:3])


def decode_cmd_vel(msg: TwistStamped | Command | bytes, max_speed: float) -> tuple[np.ndarray | None, str]:
    """geometry_msgs/TwistStamped (a message, its bytes or its :class:`Command`) -> (v_world, reason) with the
    checks of :func:`check_command`.

    Rejected (v is None): ``header.frame_id`` other than ``world`` ("wrong_frame"), a NaN/Inf
    component ("non_finite"). Accepted: "ok", or "clipped" when ‖v‖ > ``max_speed`` (v scaled down,
    direction kept). The angular part is ignored: the vehicle chooses its own heading (SPEC §2.2).
    Bytes that are not a TwistStamped raise :class:`CodecError`.
    """
    command = command_from_twist(msg)
    return check_command(np.array(command.linear, dtype=float), command.frame_id, max_speed)
