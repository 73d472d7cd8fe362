"""Bulk CDR encoding with NumPy: N messages of a fixed layout at once, byte for byte what rclpy serialises.

``rclpy.serialization.serialize_message`` needs one Python message object per message (building it costs more
than serialising it); for the reference engine's bag (:mod:`fishuav_swarm.engine.bag`) that was three times the
engine's own step. The functions here take arrays and return the serialised messages (``bytes``, ready for
:meth:`fishuav_msgs_py.recording.BagWriter.write`):

- :func:`clock` / :func:`clocks` — ``rosgraph_msgs/msg/Clock``;
- :func:`odometry` — ``nav_msgs/msg/Odometry`` of N vehicle states, the field values of
  :func:`fishuav_msgs_py.codecs.odometry_from_state` bit for bit (the same IEEE operations in the same order,
  vectorised over the rows);
- :func:`twist_stamped` — ``geometry_msgs/msg/TwistStamped`` of N world velocity commands
  (:func:`fishuav_msgs_py.codecs.twist_stamped`);
- :func:`odometry_packed` / :func:`twist_stamped_packed` — the same N messages end to end in one ``bytes`` with
  their lengths (for :meth:`fishuav_msgs_py.recording.BagWriter.write_packed`), built as byte matrices with no
  Python per message; the list functions are their oracles. The Odometry doubles (:func:`odometry_fields`) come
  from a compiled row pass (:mod:`fishuav_msgs_py.cdr_kernels`, imported at the first call with 64 rows or
  more) between NumPy's own sines and cosines, :func:`odometry_fields_oracle` being the NumPy columns it
  replaced;
- :class:`CdrBuffer` with :meth:`~CdrBuffer.marker` and :meth:`~CdrBuffer.marker_block` — a
  ``visualization_msgs/msg/MarkerArray`` written marker by marker, or a block of M markers without points
  (spheres, cubes) at once.

The encoding is plain little-endian CDR (XCDR1) as Fast-CDR writes it for ROS 2: the 4-byte encapsulation
header ``00 01 00 00``, then every primitive aligned to its size (at most 8) relative to the byte after the
header; a string is a ``uint32`` length counting its terminating NUL, then the UTF-8 bytes and the NUL; a sequence
is a ``uint32`` count then the elements (an empty sequence of structs aligns nothing). Unlike rclpy's serializer,
which leaves alignment padding uninitialised (two serialisations of one message may differ there), every padding
byte written here is zero, so equal inputs always give equal bytes.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import threading
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from fishuav_msgs_py.names import WORLD_FRAME

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, options 0
HEADER_SIZE = len(ENCAPSULATION)
_ENCAPSULATION_ROW = np.frombuffer(ENCAPSULATION, dtype=np.uint8)

CLOCK = "rosgraph_msgs/msg/Clock"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

ODOMETRY_DOUBLES = 3 + 4 + 36 + 3 + 3 + 36  # pose (position, orientation), covariance, twist, covariance
TWIST_DOUBLES = 6

_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_INT32_MIN, _INT32_MAX, _UINT32_MAX = -(2**31), 2**31 - 1, 2**32 - 1


# ----------------------------------------------------------------------------------------------
# stamps and strings

def stamp_parts(stamp: Any) -> tuple[int, int]:
    """(sec, nanosec) of a stamp: seconds (as :func:`fishuav_msgs_py.codecs.stamp_from_seconds` rounds them)
    or anything with ``sec`` / ``nanosec`` (a ``builtin_interfaces/Time``)."""
    if not isinstance(stamp, float | int | np.floating | np.integer):
        return int(stamp.sec), int(stamp.nanosec)
    t = float(stamp)
    if not math.isfinite(t) or t < 0.0:
        raise ValueError(f"stamp must be finite and non-negative, got {stamp!r}")
    total_ns = int(round(t * 1e9))
    sec, nanosec = total_ns // 1_000_000_000, total_ns % 1_000_000_000
    if sec > _INT32_MAX:
        raise ValueError(f"stamp {stamp!r} s does not fit builtin_interfaces/Time (int32 seconds)")
    return sec, nanosec


def stamp_bytes(stamp: Any) -> bytes:
    """The 8 bytes of a ``builtin_interfaces/Time`` (always at an aligned offset in the messages here)."""
    return _STAMP.pack(*stamp_parts(stamp))


def _pad(offset: int, alignment: int) -> int:
    return -offset % alignment


@lru_cache(maxsize=1 << 16)  # a header per frame id: UAVs by the thousand
def _strings(offset: int, strings: tuple[str, ...], align_after: int) -> bytes:
    """CDR of consecutive strings starting at data ``offset``, then padding to ``align_after``."""
    out = bytearray()
    for s in strings:
        raw = s.encode("utf-8")
        if b"\x00" in raw:
            raise ValueError(f"a CDR string cannot hold a NUL character: {s!r}")
        out += bytes(_pad(offset + len(out), 4))
        out += _U32.pack(len(raw) + 1) + raw + b"\x00"
    out += bytes(_pad(offset + len(out), align_after))
    return bytes(out)


def _header_prefix(stamp: bytes, strings: tuple[str, ...]) -> bytes:
    """Encapsulation + stamp + ``strings`` + padding to 8: what precedes the doubles of a stamped message."""
    return ENCAPSULATION + stamp + _strings(len(stamp), strings, 8)


def _row_stamps(stamp: Any, n: int) -> list[bytes]:
    """One stamp for every row (a scalar / Time) or one per row (a sequence of N)."""
    if isinstance(stamp, float | int | np.floating | np.integer) or hasattr(stamp, "sec"):
        return [stamp_bytes(stamp)] * n
    stamps = list(stamp)
    if len(stamps) != n:
        raise ValueError(f"{len(stamps)} stamps for {n} messages")
    return [stamp_bytes(s) for s in stamps]


def _stamp_rows(stamp: Any, n: int) -> np.ndarray:
    """:func:`_row_stamps` as bytes in an array: (8,) uint8 for one stamp (a scalar / Time), (N, 8) for one per
    row. Numbers are converted as whole arrays (``stamp_parts``' rounding: ``rint`` is Python's round half to
    even, and every float of a valid stamp times 1e9 is below 2^62, so exact in int64); a sequence of anything
    else (Times) goes through :func:`stamp_bytes` row by row."""
    if isinstance(stamp, float | int | np.floating | np.integer) or hasattr(stamp, "sec"):
        return np.frombuffer(stamp_bytes(stamp), dtype=np.uint8)
    values = stamp if isinstance(stamp, np.ndarray) else list(stamp)
    if len(values) != n:
        raise ValueError(f"{len(values)} stamps for {n} messages")
    numbers = np.asarray(values) if n else np.zeros(0)
    if numbers.ndim != 1 or numbers.dtype.kind not in "biuf":
        return np.frombuffer(b"".join(stamp_bytes(s) for s in values), dtype=np.uint8).reshape(n, 8)
    t = numbers.astype(np.float64)
    bad = ~(np.isfinite(t) & (t >= 0.0))
    if bad.any():
        raise ValueError(f"stamp must be finite and non-negative, got {numbers[bad][0]!r}")
    with np.errstate(over="ignore"):  # beyond 2^62 ns is refused below
        scaled = t * 1e9
    too_late = scaled >= 2.0**62
    total_ns = np.rint(np.where(too_late, 0.0, scaled)).astype(np.int64)
    sec, nanosec = np.divmod(total_ns, 1_000_000_000)
    too_late |= sec > _INT32_MAX
    if too_late.any():
        raise ValueError(f"stamp {numbers[too_late][0]!r} s does not fit builtin_interfaces/Time (int32 seconds)")
    parts = np.empty((n, 2), dtype="<u4")
    parts[:, 0], parts[:, 1] = sec, nanosec
    return parts.view(np.uint8).reshape(n, 8)


def _frames(frame_ids: str | Sequence[str], n: int, name: str) -> list[str]:
    if isinstance(frame_ids, str):
        return [frame_ids] * n
    frames = [str(f) for f in frame_ids]
    if len(frames) != n:
        raise ValueError(f"{len(frames)} {name} for {n} messages")
    return frames


def _rows(value: Any, n: int | None, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        raise ValueError(f"{name} must have shape (N, 3){'' if n is None else f' with N = {n}'}, got {arr.shape}")
    return arr


# ----------------------------------------------------------------------------------------------
# Clock, TwistStamped, Odometry

def clock(stamp: Any) -> bytes:
    """``rosgraph_msgs/msg/Clock`` of one stamp (seconds or a Time)."""
    return ENCAPSULATION + stamp_bytes(stamp)


def clocks(stamps: Sequence[Any]) -> list[bytes]:
    """``rosgraph_msgs/msg/Clock`` of every stamp."""
    return [clock(s) for s in stamps]


def twist_stamped(v_world: np.ndarray, stamp: Any, frame_id: str = WORLD_FRAME) -> list[bytes]:
    """N ``geometry_msgs/msg/TwistStamped`` (:func:`fishuav_msgs_py.codecs.twist_stamped`): ``linear`` = row
    of ``v_world`` (N, 3), ``angular`` = 0, header ``frame_id``; ``stamp`` one for all or (N,)."""
    v = _rows(v_world, None, "v_world")
    n = len(v)
    body = np.zeros((n, TWIST_DOUBLES), dtype="<f8")
    body[:, :3] = v
    data = body.tobytes()
    size = TWIST_DOUBLES * 8
    stamps = _row_stamps(stamp, n)
    tail = _strings(8, (frame_id,), 8)
    return [b"".join((ENCAPSULATION, stamps[i], tail, data[i * size:(i + 1) * size])) for i in range(n)]


def twist_stamped_packed(v_world: np.ndarray, stamp: Any, frame_id: str = WORLD_FRAME) -> tuple[bytes, np.ndarray]:
    """:func:`twist_stamped`'s N messages end to end, and their lengths (int64, all equal): one (N, L) byte
    matrix filled by columns (encapsulation, stamps, the frame id, the six doubles), with no Python per message."""
    v = _rows(v_world, None, "v_world")
    n = len(v)
    stamps = _stamp_rows(stamp, n)
    tail = _strings(8, (frame_id,), 8)
    at_doubles = HEADER_SIZE + 8 + len(tail)
    size = at_doubles + TWIST_DOUBLES * 8
    matrix = np.zeros((n, size), dtype=np.uint8)
    matrix[:, :HEADER_SIZE] = _ENCAPSULATION_ROW
    matrix[:, HEADER_SIZE:HEADER_SIZE + 8] = stamps
    matrix[:, HEADER_SIZE + 8:at_doubles] = np.frombuffer(tail, dtype=np.uint8)
    matrix[:, at_doubles:at_doubles + 24] = np.ascontiguousarray(v, dtype="<f8").view(np.uint8).reshape(n, 24)
    return matrix.tobytes(), np.full(n, size, dtype=np.int64)


def _state_rows(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                body_rates_flu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The four (N, 3) state columns of N Odometry messages, checked (:func:`_rows`: one N for all)."""
    position = _rows(position_enu, None, "position_enu")
    n = len(position)
    velocity, euler, rates = (_rows(a, n, name) for a, name in ((velocity_enu, "velocity_enu"),
                                                                (euler_flu, "euler_flu"),
                                                                (body_rates_flu, "body_rates_flu")))
    return position, velocity, euler, rates


def odometry_fields(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                    body_rates_flu: np.ndarray) -> np.ndarray:
    """(N, 85) the doubles of N Odometry messages after the header strings, in CDR order: position (3),
    orientation xyzw (4), pose covariance (36, zero), twist linear = the velocity in the body (3), angular =
    the body rates (3), twist covariance (36, zero).

    :func:`odometry_fields_oracle`'s doubles, bit for bit: NumPy's sines and cosines, then one compiled pass
    per row (:func:`fishuav_msgs_py.cdr_kernels.odometry_rows`) instead of some forty column temporaries.
    """
    position, velocity, euler, rates = _state_rows(position_enu, velocity_enu, euler_flu, body_rates_flu)
    n = len(position)
    out = np.zeros((n, ODOMETRY_DOUBLES), dtype="<f8")
    _fill_odometry(out, 0, position, velocity, euler, rates)
    return out


COMPILED_ODOMETRY_MIN_ROWS = 64  # rows from which the compiled pass is used (below: the NumPy oracle)
# Below that the pass saves microseconds, and it would cost a process that has not run numba yet (the forked bag
# child of an N = 27 run, a UAV node) about 0.75 s of CPU for numba's first dispatch.


def _fill_odometry(out: np.ndarray, column: int, position: np.ndarray, velocity: np.ndarray, euler: np.ndarray,
                   rates: np.ndarray) -> None:
    """Write the Odometry doubles of the (N, 3) rows into ``out[:, column:column + 85]`` (float64, its covariance
    columns already zero): the compiled pass from :data:`COMPILED_ODOMETRY_MIN_ROWS` rows, else (or if anything
    is not finite) the oracle's values."""
    if not len(position):
        return
    if len(position) < COMPILED_ODOMETRY_MIN_ROWS:
        out[:, column:column + ODOMETRY_DOUBLES] = odometry_fields_oracle(position, velocity, euler, rates)
        return
    from fishuav_msgs_py.cdr_kernels import odometry_rows  # noqa: PLC0415 (numba: only where odometry is encoded)

    halves = np.empty((len(euler), 6))  # the angles and their halves: one cos and one sin over both
    halves[:, :3] = euler
    np.divide(euler, 2, out=halves[:, 3:])
    cos_h, sin_h = _cos_sin(halves)
    contiguous = (np.ascontiguousarray(a) for a in (position, velocity, rates))  # one compiled signature
    if not odometry_rows(*contiguous, cos_h, sin_h, out, column):
        out[:, column:column + ODOMETRY_DOUBLES] = odometry_fields_oracle(position, velocity, euler, rates)


def _cos_sin(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.cos(angles)``, ``np.sin(angles)`` (N, K), value for value, without evaluating the columns that are all
    (signed) zero: cos(±0) = 1 and sin(±0) = ±0 exactly (IEEE; ``test_cdr`` checks NumPy's), and a kinematic
    fleet's Euler angles are all zero. An element's NumPy result does not depend on the array's shape, so the
    other columns are taken together."""
    live = np.flatnonzero(angles.any(axis=0))  # NaN counts as non-zero
    if len(live) == angles.shape[1]:
        return np.cos(angles), np.sin(angles)
    cos, sin = np.ones_like(angles), angles.copy()
    if len(live):
        some = angles[:, live]
        cos[:, live], sin[:, live] = np.cos(some), np.sin(some)
    return cos, sin


def odometry_fields_oracle(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                    body_rates_flu: np.ndarray) -> np.ndarray:
    """:func:`odometry_fields` with NumPy on columns (the oracle of its compiled pass): (N, 85) the doubles of N
    Odometry messages after the header strings, in CDR order: position (3),
    orientation xyzw (4), pose covariance (36, zero), twist linear = the velocity in the body (3), angular =
    the body rates (3), twist covariance (36, zero).

    The operations of :func:`fishuav_msgs_py.codecs.odometry_from_state`'s one-vector path (``_rotation_rows``,
    ``_body_from_world_1``, ``_quaternion_from_euler_1``) in the same order, on columns, so every value is the
    same double.
    """
    position, velocity, euler, rates = _state_rows(position_enu, velocity_enu, euler_flu, body_rates_flu)
    n = len(position)
    out = np.zeros((n, ODOMETRY_DOUBLES), dtype="<f8")
    out[:, 0:3] = position
    cos, sin = np.cos(euler), np.sin(euler)
    cf, ct, cp = cos[:, 0], cos[:, 1], cos[:, 2]
    sf, st, sp = sin[:, 0], sin[:, 1], sin[:, 2]
    half = euler / 2
    hcos, hsin = np.cos(half), np.sin(half)
    cr, cq, cy = hcos[:, 0], hcos[:, 1], hcos[:, 2]
    sr, sq, sy = hsin[:, 0], hsin[:, 1], hsin[:, 2]
    out[:, 3] = sr * cq * cy - cr * sq * sy
    out[:, 4] = cr * sq * cy + sr * cq * sy
    out[:, 5] = cr * cq * sy - sr * sq * cy
    out[:, 6] = cr * cq * cy + sr * sq * sy
    # rows of frames.rotation_zyx: (a0 a1 a2), (b0 b1 b2), (c0 c1 c2); the body velocity is R^T v
    a0, a1, a2 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    b0, b1, b2 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    c0, c1, c2 = -st, ct * sf, ct * cf
    x, y, z = velocity[:, 0], velocity[:, 1], velocity[:, 2]
    twist = 3 + 4 + 36
    out[:, twist + 0] = a0 * x + b0 * y + c0 * z
    out[:, twist + 1] = a1 * x + b1 * y + c1 * z
    out[:, twist + 2] = a2 * x + b2 * y + c2 * z
    out[:, twist + 3:twist + 6] = rates
    return out


def odometry(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
             body_rates_flu: np.ndarray, stamp: Any, child_frame_ids: str | Sequence[str],
             frame_id: str = WORLD_FRAME) -> list[bytes]:
    """N ``nav_msgs/msg/Odometry`` of (N, 3) states, as :func:`fishuav_msgs_py.codecs.odometry_from_state`
    builds them (pose in ``frame_id``, twist in the child frame, covariances zero); ``stamp`` one for all or
    (N,); ``child_frame_ids`` one for all or one per row."""
    fields = odometry_fields(position_enu, velocity_enu, euler_flu, body_rates_flu)
    n = len(fields)
    stamps = _row_stamps(stamp, n)
    children = _frames(child_frame_ids, n, "child_frame_ids")
    data = fields.tobytes()
    size = ODOMETRY_DOUBLES * 8
    return [b"".join((ENCAPSULATION, stamps[i], _strings(8, (frame_id, children[i]), 8),
                      data[i * size:(i + 1) * size])) for i in range(n)]


def odometry_packed(position_enu: np.ndarray, velocity_enu: np.ndarray, euler_flu: np.ndarray,
                    body_rates_flu: np.ndarray, stamp: Any, child_frame_ids: str | Sequence[str],
                    frame_id: str = WORLD_FRAME) -> tuple[bytes, np.ndarray]:
    """:func:`odometry`'s N messages end to end, and their lengths (int64), with no Python per message.

    The messages differ in length with their child frame ids ("uav_7/base_link", "uav_123/base_link"), so each
    is built right-aligned in a row of one (N, W) byte matrix: the doubles fill the same 8-aligned columns of
    every row (written through a float64 view by :func:`odometry_fields`' pass), the header (encapsulation,
    stamp, frame ids) ends where they begin, and the messages are copied out run by run (rows of one header
    length; or, for many short runs, by one boolean mask). The matrix with its strings, the stamp positions and
    the runs are built once per (frame id, child frame ids) (:func:`_odometry_layout`; the bag's fleet is the
    same step after step), and each call writes only the stamps and the 13 non-zero doubles of every row into
    the layout's own matrix and copies the messages into its own output buffer: fresh arrays of N × 700 bytes
    every step cost more in page faults than the encoding (on this project's machines: 1.5 ms against 0.15 at
    N = 1000)."""
    position, velocity, euler, rates = _state_rows(position_enu, velocity_enu, euler_flu, body_rates_flu)
    n = len(position)
    if isinstance(child_frame_ids, str):
        children: str | tuple[str, ...] = child_frame_ids
    else:
        children = tuple(child_frame_ids)  # str() of each when the layout is built
        if len(children) != n:
            raise ValueError(f"{len(children)} child_frame_ids for {n} messages")
    stamps = _stamp_rows(stamp, n)
    layout = _odometry_layout(str(frame_id), children, n)
    with layout.lock:  # the matrix and the output buffer are the layout's, reused call after call
        matrix, out = layout.matrix, layout.out
        flat = matrix.reshape(-1)
        flat[layout.stamp_at] = stamps
        _fill_odometry(matrix.view("<f8"), layout.doubles_at // 8, position, velocity, euler, rates)
        if layout.runs is None:
            return flat[layout.keep].tobytes(), layout.lengths
        for first, end, start, offset in layout.runs:
            out[offset:offset + (end - first) * (layout.width - start)].reshape(end - first, -1)[:] = \
                matrix[first:end, start:]
        return out.tobytes(), layout.lengths


@dataclasses.dataclass(frozen=True)
class _OdometryLayout:
    """Where N Odometry messages of given frame ids sit in :func:`odometry_packed`'s (N, W) byte matrix."""

    matrix: np.ndarray  # (N, W) uint8: encapsulation and frame-id strings in place; stamps, doubles per call
    out: np.ndarray  # (sum of lengths,) uint8: the messages end to end, per call
    lock: threading.Lock  # held while a call writes matrix and out
    doubles_at: int  # the column of every row's first double (a multiple of 8; W = doubles_at + 680)
    width: int  # W
    stamp_at: np.ndarray  # (N, 8) flat indices of the stamps' bytes
    keep: np.ndarray | None  # (N W,) bool: the messages' bytes (only without runs)
    lengths: np.ndarray  # (N,) int64, read-only
    runs: tuple[tuple[int, int, int, int], ...] | None  # (first row, end row, start column, blob offset) of each
    # maximal run of rows with one header length, copied as one block; None: too many runs, ``keep`` is used


MAX_BLOCK_RUNS = 64  # runs of equal-length messages from which odometry_packed masks instead of copying runs


@lru_cache(maxsize=8)
def _odometry_layout(frame_id: str, children: str | tuple[str, ...], n: int) -> _OdometryLayout:
    """:class:`_OdometryLayout` of N messages (``children`` one frame for all, or N); rows grouped by their
    header length."""
    rows = [children] * n if isinstance(children, str) else [str(child) for child in children]
    heads = [_strings(8, (frame_id, child), 8) for child in rows]  # after the stamp, to the 8-aligned doubles
    sizes = np.array([len(h) for h in heads], dtype=np.int64).reshape(n)
    lead = HEADER_SIZE + 8  # encapsulation and stamp
    doubles_at = -(-(lead + int(sizes.max(initial=0))) // 8) * 8
    width = doubles_at + ODOMETRY_DOUBLES * 8
    template = np.zeros((n, width), dtype=np.uint8)
    starts = doubles_at - sizes - lead  # each message's first column
    for size in np.unique(sizes).tolist():
        group = np.flatnonzero(sizes == size)
        start = doubles_at - size - lead
        template[group, start:start + HEADER_SIZE] = _ENCAPSULATION_ROW
        joined = b"".join(heads[row] for row in group.tolist())
        template[group, doubles_at - size:doubles_at] = np.frombuffer(joined, dtype=np.uint8).reshape(-1, size)
    stamp_at = (np.arange(n, dtype=np.int64) * width + starts + HEADER_SIZE)[:, None] + np.arange(8)
    lengths = width - starts
    firsts = np.flatnonzero(np.diff(starts, prepend=-1)) if n else np.zeros(0, dtype=np.int64)
    runs, keep = None, None
    if len(firsts) <= MAX_BLOCK_RUNS:
        ends = [*firsts[1:].tolist(), n][:len(firsts)]
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)[firsts]
        runs = tuple(zip(firsts.tolist(), ends, starts[firsts].tolist(), offsets.tolist(), strict=True))
    else:
        keep = (np.arange(width)[None, :] >= starts[:, None]).reshape(-1)
        keep.flags.writeable = False
    for array in (stamp_at, lengths):
        array.flags.writeable = False
    out = np.zeros(int(lengths.sum()), dtype=np.uint8)
    return _OdometryLayout(template, out, threading.Lock(), doubles_at, width, stamp_at, keep, lengths, runs)


# ----------------------------------------------------------------------------------------------
# MarkerArray

# visualization_msgs/Marker after ``frame_locked``: points, colors, texture_resource, texture (CompressedImage:
# header, format, data), uv_coordinates, text, mesh_resource, mesh_file (filename, data),
# mesh_use_embedded_materials; the 4-byte-aligned part is written by _marker_tail
_ARROW, _CUBE, _SPHERE = 0, 1, 2
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


@lru_cache(maxsize=64)
def _marker_tail(offset: int) -> bytes:
    """From the (empty) ``colors`` sequence to the end of a Marker whose ``colors`` count starts at data
    ``offset`` (unaligned); every field empty / zero / false."""
    out = bytearray()

    def u32(value: int) -> None:
        out.extend(bytes(_pad(offset + len(out), 4)))
        out.extend(_U32.pack(value))

    def empty_string() -> None:
        u32(1)
        out.extend(b"\x00")

    u32(0)  # colors
    empty_string()  # texture_resource
    u32(0)  # texture.header.stamp.sec
    u32(0)  # texture.header.stamp.nanosec
    empty_string()  # texture.header.frame_id
    empty_string()  # texture.format
    u32(0)  # texture.data
    u32(0)  # uv_coordinates
    empty_string()  # text
    empty_string()  # mesh_resource
    empty_string()  # mesh_file.filename
    u32(0)  # mesh_file.data
    out.extend(b"\x00")  # mesh_use_embedded_materials
    return bytes(out)


_MARKER_INTS = struct.Struct("<iii")
_MARKER_POSE = struct.Struct("<10d")
_MARKER_COLOR = struct.Struct("<4f")
_MARKER_LIFETIME_LOCKED = struct.Struct("<iI?")
_MARKER_POSE_TO_LOCKED = struct.Struct("<10d4fiI?")  # pose, scale, colour, lifetime, frame_locked: 105 bytes
_COUNT_PAD = bytes(3)  # after frame_locked (8-aligned pose + 105) to the 4-aligned points count
_TAIL_AT_0 = _marker_tail(0)  # the points end 8-aligned (the count at 4 mod 8, then 24-byte points)


class CdrBuffer:
    """A CDR message written field by field (offsets relative to the byte after the encapsulation header)."""

    def __init__(self) -> None:
        self._parts: list[bytes] = [ENCAPSULATION]
        self.offset = 0  # bytes of data so far

    def raw(self, data: bytes) -> None:
        self._parts.append(data)
        self.offset += len(data)

    def align(self, alignment: int) -> None:
        pad = _pad(self.offset, alignment)
        if pad:
            self.raw(bytes(pad))

    def u32(self, value: int) -> None:
        self.align(4)
        self.raw(_U32.pack(value))

    def strings(self, *strings: str) -> None:
        self.raw(_strings(self.offset % 8, strings, 1))

    def getvalue(self) -> bytes:
        return b"".join(self._parts)

    def marker(self, stamp: bytes, frame_id: str, ns: str, marker_id: int, marker_type: int, action: int,
               position: Sequence[float] = (0.0, 0.0, 0.0), scale: Sequence[float] = (0.0, 0.0, 0.0),
               color: Sequence[float] = (0.0, 0.0, 0.0, 0.0), points: np.ndarray | None = None,
               orientation: Sequence[float] = _IDENTITY) -> None:
        """One ``visualization_msgs/Marker``: header (``stamp`` from :func:`stamp_bytes`, ``frame_id``), ``ns``,
        ``id``, ``type``, ``action``, pose (``position``, ``orientation``), ``scale``, ``color`` (written as
        float32), lifetime 0, not frame-locked, ``points`` (P, 3) (None: none), every other field empty.

        The bytes of :meth:`marker_by_fields`, in one join: the header's padding and strings come from
        :func:`_marker_head` (cached per start residue), and from the 8-aligned pose on the layout is fixed
        (pose, colour, lifetime, 3 bytes of padding, the points' count, the points, :func:`_marker_tail` (0)).
        """
        if len(stamp) != 8:  # not a builtin_interfaces/Time from stamp_bytes: the general writer
            self.marker_by_fields(stamp, frame_id, ns, marker_id, marker_type, action, position, scale, color,
                                  points, orientation)
            return
        lead, mid, pose_pad = _marker_head(self.offset % 8, frame_id, ns)
        count = 0 if points is None else len(points)
        parts = [lead, stamp, mid, _MARKER_INTS.pack(marker_id, marker_type, action), pose_pad,
                 _MARKER_POSE_TO_LOCKED.pack(*position, *orientation, *scale, *color, 0, 0, False),
                 _COUNT_PAD, _U32.pack(count)]
        if count:
            parts.append(np.ascontiguousarray(points, dtype="<f8").reshape(count, 3).tobytes())
        parts.append(_TAIL_AT_0)
        self.raw(b"".join(parts))

    def marker_block(self, stamp: bytes, frame_id: str, ns: str, ids: np.ndarray, marker_type: int | np.ndarray,
                     action: int, positions: np.ndarray, scales: np.ndarray, colors: np.ndarray) -> None:
        """M markers without points (:meth:`marker` each, in row order) at once: ``ids`` (M,), ``marker_type``
        one or (M,), ``positions`` (M, 3), ``scales`` (3,) or (M, 3), ``colors`` (4,) or (M, 4).

        A point-less marker ends at the same residue modulo 8 wherever it starts after the first
        (:func:`_block_plan`), so the block is the first marker's template and M - 1 rows of one template:
        :func:`_block_template` builds it once per start residue, frame id, namespace, ids, types and scales,
        and each call writes only the stamps, positions and colours into a copy, by index
        (:meth:`marker_block_by_cycles` is the general writer, and the oracle).
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        m = len(ids)
        if not m:
            return
        plan = _block_plan(self.offset % 8, frame_id, ns) if len(stamp) == 8 else None
        if plan is None:
            self.marker_block_by_cycles(stamp, frame_id, ns, ids, marker_type, action, positions, scales, colors)
            return
        if ids.min() < _INT32_MIN or ids.max() > _INT32_MAX:
            raise ValueError("marker ids must fit int32")
        types = np.ascontiguousarray(marker_type, dtype="<i4")
        scales = np.ascontiguousarray(scales, dtype="<f8")
        template, at_stamp, at_position, at_color = _block_template(
            self.offset % 8, frame_id, ns, ids.tobytes(), types.tobytes(), types.shape, int(action),
            scales.tobytes(), scales.shape)
        data = template.copy()
        data[at_stamp] = np.frombuffer(stamp, dtype=np.uint8)
        data[at_position] = np.ascontiguousarray(positions, dtype="<f8").reshape(m, 3).view(np.uint8)
        rgba = np.ascontiguousarray(colors, dtype="<f4")  # (4,) for all, or one row each: broadcast by index
        data[at_color] = rgba.view(np.uint8).reshape(*rgba.shape[:-1], 16)
        self.raw(data.tobytes())

    def marker_by_fields(self, stamp: bytes, frame_id: str, ns: str, marker_id: int, marker_type: int,
                         action: int, position: Sequence[float] = (0.0, 0.0, 0.0),
                         scale: Sequence[float] = (0.0, 0.0, 0.0), color: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
                         points: np.ndarray | None = None, orientation: Sequence[float] = _IDENTITY) -> None:
        """:meth:`marker` field by field (the oracle of its templates; any stamp bytes): one
        ``visualization_msgs/Marker``, as :meth:`marker` describes it."""
        self.align(4)
        self.raw(stamp)
        self.strings(frame_id, ns)
        self.align(4)
        self.raw(_MARKER_INTS.pack(marker_id, marker_type, action))
        self.align(8)
        self.raw(_MARKER_POSE.pack(*position, *orientation, *scale))
        self.raw(_MARKER_COLOR.pack(*color))
        self.raw(_MARKER_LIFETIME_LOCKED.pack(0, 0, False))
        count = 0 if points is None else len(points)
        self.u32(count)
        if count:
            self.align(8)
            self.raw(np.ascontiguousarray(points, dtype="<f8").reshape(count, 3).tobytes())
        self.raw(_marker_tail(self.offset % 8))

    def marker_block_by_cycles(self, stamp: bytes, frame_id: str, ns: str, ids: np.ndarray,
                               marker_type: int | np.ndarray, action: int, positions: np.ndarray,
                               scales: np.ndarray, colors: np.ndarray) -> None:
        """:meth:`marker_block` by residue cycles (the oracle of the one-template path): M markers without points
        (:meth:`marker_by_fields` each, in row order) at once: ``ids`` (M,), ``marker_type``
        one or (M,), ``positions`` (M, 3), ``scales`` (3,) or (M, 3), ``colors`` (4,) or (M, 4)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        m = len(ids)
        if not m:
            return
        if ids.min() < _INT32_MIN or ids.max() > _INT32_MAX:
            raise ValueError("marker ids must fit int32")
        ints = np.empty((m, 3), dtype="<i4")
        ints[:, 0], ints[:, 1], ints[:, 2] = ids, marker_type, action
        doubles = np.zeros((m, 10), dtype="<f8")  # pose (position, orientation) and scale
        doubles[:, 0:3] = np.asarray(positions, dtype=float).reshape(m, 3)
        doubles[:, 6] = 1.0  # orientation w
        doubles[:, 7:10] = scales
        rgba = np.empty((m, 4), dtype="<f4")
        rgba[:] = np.asarray(colors, dtype=np.float32)
        fields = ((ints.view(np.uint8).reshape(m, 12), 1), (doubles.view(np.uint8).reshape(m, 80), 2),
                  (rgba.view(np.uint8).reshape(m, 16), 3))
        # the markers have the same fields, so one's bytes depend on where it starts only modulo 8: a cycle of
        # start residues (one residue, usually) repeats, and the block is rows of one such cycle each
        done = 0
        while done < m:
            cycle, length = self._residue_cycle(stamp, frame_id, ns)
            period = len(cycle)
            if period and m - done >= period:
                repeats = (m - done) // period
            else:  # not (yet) periodic, or the tail: one marker
                cycle, period, repeats = [_block_layout(self.offset % 8, stamp, frame_id, ns)], 1, 1
                length = len(cycle[0][0])
            block = np.empty((repeats, length), dtype=np.uint8)
            column = 0
            for j, layout in enumerate(cycle):
                template, at = layout[0], layout[1:]
                width = len(template)
                block[:, column:column + width] = np.frombuffer(template, dtype=np.uint8)
                rows = slice(done + j, done + j + period * repeats, period)
                for values, which in fields:
                    start = column + at[which - 1]
                    block[:, start:start + values.shape[1]] = values[rows]
                column += width
            self.raw(block.tobytes())
            done += period * repeats

    def _residue_cycle(self, stamp: bytes, frame_id: str, ns: str) -> tuple[list[tuple[bytes, int, int, int]], int]:
        """The layouts of point-less markers from the current offset on, if their start residues cycle back to
        the current one within 8 markers (with the cycle's byte length); else ([], 0)."""
        first = self.offset % 8
        cycle, length = [], 0
        for _ in range(8):
            layout = _block_layout((self.offset + length) % 8, stamp, frame_id, ns)
            cycle.append(layout)
            length += len(layout[0])
            if (self.offset + length) % 8 == first:
                return cycle, length
        return [], 0


@lru_cache(maxsize=256)
def _block_layout(residue: int, stamp: bytes, frame_id: str, ns: str) -> tuple[bytes, int, int, int]:
    """A point-less marker starting at data offset ``residue`` (mod 8): its bytes (leading padding included,
    placeholder id / type / action / pose / scale / colour) and the offsets of the ints, the pose and the
    colour."""
    probe = CdrBuffer()
    probe.offset = residue
    probe.align(4)
    probe.raw(stamp)
    probe.strings(frame_id, ns)
    probe.align(4)
    at_ints = probe.offset - residue
    probe.raw(bytes(12))
    probe.align(8)
    at_pose = probe.offset - residue
    probe.raw(bytes(80 + 16))
    probe.raw(_MARKER_LIFETIME_LOCKED.pack(0, 0, False))
    probe.u32(0)
    probe.raw(_marker_tail(probe.offset % 8))
    return b"".join(probe._parts[1:]), at_ints, at_pose, at_pose + 80


@lru_cache(maxsize=1024)
def _marker_head(residue: int, frame_id: str, ns: str) -> tuple[bytes, bytes, bytes]:
    """The header of a marker starting at data offset ``residue`` (mod 8), around its 8-byte stamp: the padding
    before the stamp; the frame id and namespace strings with the padding to the 4-aligned ints; the padding
    from the ints to the 8-aligned pose."""
    offset = residue
    lead = bytes(_pad(offset, 4))
    offset += len(lead) + 8
    strings = _strings(offset % 8, (frame_id, ns), 1)
    offset += len(strings)
    mid = strings + bytes(_pad(offset, 4))
    offset += _pad(offset, 4) + 12
    return lead, mid, bytes(_pad(offset, 8))


@lru_cache(maxsize=256)
def _block_plan(residue: int, frame_id: str, ns: str) -> tuple[tuple[np.ndarray, int, int, int], ...] | None:
    """The templates of a block of point-less markers from data offset ``residue`` (mod 8): the first marker's
    and the one every later marker repeats (each: its bytes with a zero stamp, and the offsets of the stamp,
    the ints and the pose in it); None if the later markers do not start at one residue (never, as the layout
    is; then :meth:`CdrBuffer.marker_block_by_cycles` writes the block)."""
    plan = []
    for _ in range(2):
        template, at_ints, at_pose, _ = _block_layout(residue, bytes(8), frame_id, ns)
        array = np.frombuffer(template, dtype=np.uint8).copy()
        array[at_pose + 48:at_pose + 56] = np.frombuffer(struct.pack("<d", 1.0), dtype=np.uint8)  # orientation w
        array.flags.writeable = False
        plan.append((array, _pad(residue, 4), at_ints, at_pose))
        residue = (residue + len(template)) % 8
    if (residue + len(plan[1][0])) % 8 != residue:
        return None
    return tuple(plan)


@lru_cache(maxsize=64)
def _block_template(residue: int, frame_id: str, ns: str, ids: bytes, types: bytes, types_shape: tuple[int, ...],
                    action: int, scales: bytes,
                    scales_shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A whole block of point-less markers from data offset ``residue`` (mod 8) with these ids (int64 bytes),
    types (int32, one or (M,)), action and scales (float64, (3,) or (M, 3)): its bytes with zero stamps,
    positions and colours (the orientation the identity), and the (M, 8), (M, 24), (M, 16) byte indices of
    every marker's stamp, position and colour. Built column by column from :func:`_block_plan`'s two
    templates; what changes from step to step (stamp, positions, colours) is then written in by index
    (:meth:`CdrBuffer.marker_block`)."""
    ids_array = np.frombuffer(ids, dtype=np.int64)
    m = len(ids_array)
    types_array = np.broadcast_to(np.frombuffer(types, dtype="<i4").reshape(types_shape), (m,))
    scales_array = np.ascontiguousarray(np.broadcast_to(np.frombuffer(scales, dtype="<f8").reshape(scales_shape),
                                                        (m, 3)))
    (first, at_stamp0, at_ints0, at_pose0), (rest, at_stamp1, at_ints1, at_pose1) = _block_plan(residue, frame_id, ns)
    data = np.empty(len(first) + (m - 1) * len(rest), dtype=np.uint8)
    data[:len(first)] = first
    starts = np.concatenate([[0], len(first) + len(rest) * np.arange(m - 1)]).astype(np.int64)
    at_stamp = np.where(np.arange(m) == 0, at_stamp0, at_stamp1)
    at_ints = np.where(np.arange(m) == 0, at_ints0, at_ints1)
    at_pose = np.where(np.arange(m) == 0, at_pose0, at_pose1)
    if m > 1:
        data[len(first):].reshape(m - 1, len(rest))[:] = rest
    ints = np.empty((m, 3), dtype="<i4")
    ints[:, 0], ints[:, 1], ints[:, 2] = ids_array, types_array, action
    data[(starts + at_ints)[:, None] + np.arange(12)] = ints.view(np.uint8).reshape(m, 12)
    data[(starts + at_pose + 56)[:, None] + np.arange(24)] = scales_array.view(np.uint8).reshape(m, 24)
    indices = ((starts + at_stamp)[:, None] + np.arange(8), (starts + at_pose)[:, None] + np.arange(24),
               (starts + at_pose + 80)[:, None] + np.arange(16))
    for array in (data, *indices):
        array.flags.writeable = False
    return (data, *indices)
