"""Self-describing records on ``std_msgs/Float64MultiArray`` (no custom IDL: no rosidl build here).

Layout convention: ``layout.data_offset = 0`` and one ``layout.dim`` entry per field, in order, with
``label`` = field name, ``size`` = number of values, ``stride`` = offset of the field in ``data``.
A :class:`RecordSchema` lists the expected fields; :func:`decode` checks labels, order, sizes, offsets,
total length and finiteness and raises :class:`RecordError` (with a short ``reason`` code used by the
nodes' rejection counters) on any mismatch. ``ros2 topic echo`` shows the labels next to the numbers.

Records of the graph (sizes in values; L neighbours, M sensed UAVs, A = max(1, K) attacker slots for K
attackers, SPEC §8.3; attacker j's values are the j-th triple):

- ``/uav_<k>/diffusion`` :data:`EXCHANGE` — ATC exchange of agent k at step i (SPEC §3.2–§3.4, §4.4):
  step 1, sender 1, degree 1, position 3, velocity 3, psi_food 3, psi_attacker 3A, psi_velocity 3,
  psi_food_velocity 0|3 (ψ^u, present exactly when ``swarm.target_estimator`` is constant_velocity, SPEC §8.1).
- ``/uav_<k>/sensing`` :data:`SENSING` — what the world's sensors and radio give agent k at step i:
  step 1, agent 1, food_direction 3, food_distance 1, attacker_direction 0|3K, attacker_distance 0|K,
  degree 1, neighbors L, sensed_ids M, sensed_positions 3M, sensed_velocities 3M, food_visible 0|1,
  attacker_visible 0|K (1/0 line of sight, present exactly when ``world.occlusion`` is on, SPEC §8.2).
- ``/uav_<k>/estimate`` :data:`ESTIMATE` — agent k's estimates after step i (for metrics and the CSV):
  step 1, agent 1, zone 1, w_food 3, w_attacker 3A, w_food_noncoop 3, w_attacker_noncoop 3A, command 3.

The schemas admit any multiple of 3 for the attacker fields; a node checks the sizes against its K.
- ``/swarm/status`` :data:`STATUS` — the world's tick: step 1, alive N_alive, done 1.
"""

from __future__ import annotations

import array
import dataclasses
import math
import struct
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fishuav_msgs_py import cdr
from fishuav_msgs_py.codecs import read_cdr_string as codecs_read_string

MAX_MAGNITUDE = 1e9  # no field of a record (metres, m/s, ids, steps) is plausibly larger: 1e308 is hostile


class RecordError(ValueError):
    """A malformed record; ``reason`` is a short code (wrong_layout, non_finite, wrong_length, ...)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


SizeRule = int | str | Callable[[dict[str, np.ndarray]], Sequence[int]]


@dataclasses.dataclass(frozen=True)
class RecordSchema:
    """Ordered fields; a size is an int, or the name of a variable-length kind ('list', 'list3')."""

    name: str
    fields: tuple[tuple[str, object], ...]

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(label for label, _ in self.fields)


_LAYOUT_CACHE_SIZE = 4096  # distinct layouts remembered by encode and decode (sensing varies with K and M)
_encoded_layouts: dict[tuple, tuple[tuple[str, int, int], ...]] = {}  # (label, size, stride) per dim


def _chunks(schema: RecordSchema, values: Mapping[str, object]) -> tuple[list[str], list[np.ndarray]]:
    """The present fields' labels and values (float64, flat), in schema order."""
    labels, chunks = [], []
    for label, _ in schema.fields:
        if label not in values:
            continue  # optional fields (size rule allows 0) may be left out
        labels.append(label)
        chunks.append(np.asarray(values[label], dtype=np.float64).reshape(-1))
    return labels, chunks


def _layout_dims(schema: RecordSchema, labels: list[str], chunks: list[np.ndarray]) -> tuple[tuple, tuple]:
    """(cache key, (label, size, stride) per field) of a record's layout; offsets computed once per layout."""
    key = (schema.name, *labels, *(arr.size for arr in chunks))
    dims = _encoded_layouts.get(key)
    if dims is None:
        offsets = np.cumsum([0] + [arr.size for arr in chunks]).tolist()
        dims = tuple((label, int(arr.size), int(offset)) for label, arr, offset in zip(labels, chunks, offsets,
                                                                                       strict=False))
        if len(_encoded_layouts) >= _LAYOUT_CACHE_SIZE:
            _encoded_layouts.clear()
        _encoded_layouts[key] = dims
    return key, dims


def encode(schema: RecordSchema, values: Mapping[str, object]) -> Float64MultiArray:
    """Pack ``values`` (one array-like per field of ``schema``, in schema order) into a record."""
    msg = Float64MultiArray()
    labels, chunks = _chunks(schema, values)
    _, dims = _layout_dims(schema, labels, chunks)
    # never shared between messages: a caller that edits one message's layout (a test forging a bad label)
    # must not change the next genuine message of the same layout
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
    msg.layout.data_offset = 0
    msg.data = array.array("d", np.concatenate(chunks).tobytes()) if chunks else []
    return msg


# ---------------------------------------------------------------------------------------------- CDR bytes
#
# The nodes publish and take records as CDR bytes (``publish(bytes)``, ``raw=True`` subscriptions): building a
# Float64MultiArray costs a Python object per field label, and rclpy's conversion between message objects and
# bytes costs more than the record's checks. Plain little-endian CDR as Fast DDS writes it for ROS 2
# (:mod:`fishuav_msgs_py.cdr`): uint32 count of dims; per dim the label (uint32 length with the NUL, the bytes,
# the NUL), uint32 size, uint32 stride; uint32 data_offset; uint32 count of data, padding to 8, the doubles.

_U32 = struct.Struct("<I")
_U32_PAIR = struct.Struct("<II")
_encoded_prefixes: dict[tuple, bytes] = {}  # layout key -> the bytes before the doubles


def _cdr_prefix(dims: tuple[tuple[str, int, int], ...], count: int) -> bytes:
    """The CDR of a record's layout and data count, padded so that the doubles follow aligned."""
    out = bytearray(cdr.ENCAPSULATION)
    out += _U32.pack(len(dims))
    for label, size, stride in dims:
        out += cdr._strings(len(out) - cdr.HEADER_SIZE, (label,), 4)
        out += _U32_PAIR.pack(size, stride)
    out += _U32_PAIR.pack(0, count)  # data_offset, then the data's count
    out += bytes(-(len(out) - cdr.HEADER_SIZE) % 8)
    return bytes(out)


def encode_cdr_numpy(schema: RecordSchema, values: Mapping[str, object]) -> bytes:
    """:func:`encode_cdr` through one float64 array per field and one concatenation (its oracle)."""
    labels, chunks = _chunks(schema, values)
    key, dims = _layout_dims(schema, labels, chunks)
    return _prefix(key, dims) + np.concatenate(chunks).tobytes() if chunks else _prefix(key, dims)


def _prefix(key: tuple, dims: tuple[tuple[str, int, int], ...]) -> bytes:
    """The remembered CDR bytes before the doubles of the layout ``key``."""
    prefix = _encoded_prefixes.get(key)
    if prefix is None:
        if len(_encoded_prefixes) >= _LAYOUT_CACHE_SIZE:
            _encoded_prefixes.clear()
        prefix = _encoded_prefixes[key] = _cdr_prefix(dims, sum(size for _, size, _ in dims))
    return prefix


_F64 = struct.Struct("<d")
_NUMBERS = (float, int, np.float64, np.int64)  # one value, packed as float(v): the bits np.asarray(v, float64) has
_FLOAT64 = np.dtype(np.float64)


def encode_cdr(schema: RecordSchema, values: Mapping[str, object]) -> bytes:
    """:func:`encode` as CDR bytes, ready for ``publish`` (no message object); ``deserialize_message`` of them
    equals :func:`encode`'s message. Each field's bytes are taken as they are (``tobytes`` of a float64 array,
    ``struct`` of one number) and joined once: the bytes of :func:`encode_cdr_numpy`, its oracle."""
    labels: list[str] = []
    sizes: list[int] = []
    parts: list[bytes] = []
    for label, _ in schema.fields:
        if label not in values:
            continue  # optional fields (size rule allows 0) may be left out
        value = values[label]
        if type(value) in _NUMBERS:
            parts.append(_F64.pack(float(value)))
            sizes.append(1)
        else:
            if type(value) is not np.ndarray or value.dtype != _FLOAT64:
                value = np.asarray(value, dtype=np.float64)
            parts.append(value.tobytes())
            sizes.append(value.size)
        labels.append(label)
    key = (schema.name, *labels, *sizes)
    prefix = _encoded_prefixes.get(key)
    if prefix is None:
        offsets = np.cumsum([0, *sizes]).tolist()
        prefix = _prefix(key, tuple((label, int(size), int(offset))
                                    for label, size, offset in zip(labels, sizes, offsets, strict=False)))
    return prefix + b"".join(parts)


@dataclasses.dataclass(frozen=True)
class _Dimension:
    label: str
    size: int
    stride: int


@dataclasses.dataclass(frozen=True)
class _Layout:
    dim: tuple[_Dimension, ...]
    data_offset: int


@dataclasses.dataclass(frozen=True)
class ParsedRecord:
    """A Float64MultiArray read from CDR bytes, with the attributes :func:`decode` reads (``layout.dim``,
    ``layout.data_offset``, ``data``)."""

    layout: _Layout
    data: np.ndarray
    data_start: int  # the byte offset of the first double


def parse_cdr(raw: bytes) -> ParsedRecord:
    """CDR bytes of a Float64MultiArray -> :class:`ParsedRecord`; raises :class:`RecordError` ("malformed")."""
    if raw[:cdr.HEADER_SIZE] != cdr.ENCAPSULATION:
        return _parse_other_encapsulation(raw)
    try:
        (count,) = _U32.unpack_from(raw, cdr.HEADER_SIZE)
        offset = cdr.HEADER_SIZE + 4
        dims = []
        for _ in range(count):
            label, offset = codecs_read_string(raw, offset)
            offset += -(offset - cdr.HEADER_SIZE) % 4
            size, stride = _U32_PAIR.unpack_from(raw, offset)
            dims.append(_Dimension(label, size, stride))
            offset += 8
        offset += -(offset - cdr.HEADER_SIZE) % 4
        data_offset, values = _U32_PAIR.unpack_from(raw, offset)
        offset += 8
        offset += -(offset - cdr.HEADER_SIZE) % 8 if values else 0
        if offset + 8 * values > len(raw):
            raise ValueError(f"{values} doubles at {offset} run past {len(raw)} bytes")
    except (ValueError, struct.error) as exc:  # UnicodeDecodeError is a ValueError
        raise RecordError("malformed", f"not a Float64MultiArray ({len(raw)} bytes): {exc}") from exc
    return ParsedRecord(_Layout(tuple(dims), data_offset), np.frombuffer(raw, np.float64, values, offset), offset)


def _parse_other_encapsulation(raw: bytes) -> ParsedRecord:
    """Big-endian or XCDR2 bytes: rclpy's deserialiser (a rare path)."""
    from rclpy.serialization import deserialize_message  # noqa: PLC0415

    try:
        msg = deserialize_message(raw, Float64MultiArray)
    except Exception as exc:  # noqa: BLE001 (rclpy raises its own error types for bad bytes)
        raise RecordError("malformed", f"not a Float64MultiArray ({len(raw)} bytes): {exc}") from exc
    dims = tuple(_Dimension(d.label, d.size, d.stride) for d in msg.layout.dim)
    return ParsedRecord(_Layout(dims, msg.layout.data_offset), np.asarray(msg.data, dtype=np.float64), -1)


_PREFIXES_PER_LENGTH = 8
_valid_prefixes: dict[tuple[str, int], list[tuple[bytes, int, int, tuple]]] = {}  # (schema, bytes) -> layouts


def decode_cdr(schema: RecordSchema, raw: bytes) -> dict[str, np.ndarray]:
    """:func:`decode` of a record's CDR bytes (what a ``raw=True`` subscription takes); raises RecordError.

    Bytes whose length and every byte before the doubles equal those of a record already decoded valid have
    that record's layout (the prefix holds every label, size, stride, the data offset and the count): only
    the data checks run. Anything else is parsed (:func:`parse_cdr`) and goes through :func:`decode`.
    The fields are read-only views of ``raw``. The same bytes again (one status read by every node of a
    process, one exchange by each neighbour in it) get the remembered fields (a new dict of the same views)."""
    raw = bytes(raw)
    recent = _recent_records.get((schema.name, raw))
    if recent is not None:
        return dict(recent)
    fields = _decode_cdr(schema, raw)
    if len(_recent_records) >= _RECENT_RECORDS:
        _recent_records.clear()
    _recent_records[schema.name, raw] = fields
    return dict(fields)


_RECENT_RECORDS = 512  # records remembered by their bytes (a tick of N = 27 has ~300 distinct ones)
_recent_records: dict[tuple[str, bytes], dict[str, np.ndarray]] = {}


def _decode_cdr(schema: RecordSchema, raw: bytes) -> dict[str, np.ndarray]:
    """:func:`decode_cdr` without the memory of recent bytes."""
    known = _valid_prefixes.get((schema.name, len(raw)))
    if known:
        for prefix, start, count, slices in known:
            if raw.startswith(prefix):
                data = np.frombuffer(raw, np.float64, count, start)
                _check_data(schema, data)
                return {label: data[begin:end] for label, begin, end in slices}
    parsed = parse_cdr(raw)
    fields = decode(schema, parsed)
    if parsed.data_start >= 0:
        if len(_valid_prefixes) >= _LAYOUT_CACHE_SIZE:
            _valid_prefixes.clear()
        entries = _valid_prefixes.setdefault((schema.name, len(raw)), [])
        if len(entries) >= _PREFIXES_PER_LENGTH:
            entries.pop(0)
        entries.append((raw[:parsed.data_start], parsed.data_start, parsed.data.size,
                        tuple((label, d.stride, d.stride + d.size)
                              for label, d in zip(fields, parsed.layout.dim, strict=True))))
    return fields


def _expected_size(rule: object, label: str, got: int, fields: dict[str, np.ndarray]) -> bool:
    if isinstance(rule, int):
        return got == rule
    if rule == "optional3":
        return got in (0, 3)
    if rule == "optional1":
        return got in (0, 1)
    if rule == "triples":  # one triple per attacker slot, at least one
        return got >= 3 and got % 3 == 0
    if rule == "optional_triples":
        return got % 3 == 0
    if rule == "optional_list":
        return True
    if rule == "list":
        return True
    if isinstance(rule, tuple) and rule[0] == "times":  # ("times", other_label, factor)
        other = fields.get(rule[1])
        return other is not None and got == rule[2] * other.size
    raise AssertionError(f"unknown size rule {rule!r} for {label}")


_valid_layouts: dict[tuple, tuple[tuple[str, int, int], ...]] = {}


def decode(schema: RecordSchema, msg: Float64MultiArray | ParsedRecord | bytes) -> dict[str, np.ndarray]:
    """Unpack and validate a record against ``schema``; raises :class:`RecordError`. CDR bytes (a ``raw=True``
    subscription's message) go through :func:`decode_cdr`.

    A layout already seen valid (schema, data length, every dim's label, size and stride) skips the layout
    checks; anything else goes through :func:`decode_checked` (the oracle), which remembers it if valid.
    """
    if isinstance(msg, bytes | bytearray | memoryview):
        return decode_cdr(schema, msg)
    raw = msg.data
    if isinstance(raw, np.ndarray):  # a ParsedRecord's
        data = raw
    elif isinstance(raw, array.array) and raw.typecode == "d":
        data = np.frombuffer(raw, dtype=np.float64)
    else:
        data = np.asarray(raw, dtype=np.float64)
    key = (schema.name, msg.layout.data_offset, data.size, *((d.label, d.size, d.stride) for d in msg.layout.dim))
    slices = _valid_layouts.get(key)
    if slices is None:
        fields = decode_checked(schema, msg)
        if len(_valid_layouts) >= _LAYOUT_CACHE_SIZE:
            _valid_layouts.clear()
        _valid_layouts[key] = tuple((label, d.stride, d.stride + d.size)
                                    for label, d in zip(fields, msg.layout.dim, strict=True))
        return fields
    _check_data(schema, data)
    return {label: data[start:stop] for label, start, stop in slices}


def _check_data(schema: RecordSchema, data: np.ndarray) -> None:
    """The data checks of a record whose layout is known valid: finite, within ±MAX_MAGNITUDE (up to
    ``SMALL_DATA`` values as Python floats: the verdicts and reasons of :func:`_check_data_numpy`, its oracle)."""
    if data.size > SMALL_DATA:
        _check_data_numpy(schema, data)
        return
    numbers = data.tolist()
    if not all(map(math.isfinite, numbers)):
        raise RecordError("non_finite", f"{schema.name}: NaN or Inf in the data")
    if numbers and max(map(abs, numbers)) > MAX_MAGNITUDE:
        raise RecordError("out_of_range", f"{schema.name}: a value beyond ±{MAX_MAGNITUDE:g}")


SMALL_DATA = 24  # values: beyond this NumPy's two reductions are the faster check (measured)


def _check_data_numpy(schema: RecordSchema, data: np.ndarray) -> None:
    """:func:`_check_data` with NumPy reductions (its oracle and its path for long records)."""
    if data.size:
        largest = np.abs(data).max()
        if not math.isfinite(largest):
            raise RecordError("non_finite", f"{schema.name}: NaN or Inf in the data")
        if largest > MAX_MAGNITUDE:
            raise RecordError("out_of_range", f"{schema.name}: a value beyond ±{MAX_MAGNITUDE:g}")


def decode_checked(schema: RecordSchema, msg: Float64MultiArray) -> dict[str, np.ndarray]:
    """:func:`decode` with every check, every time (its oracle and its path for a new layout)."""
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    if msg.layout.data_offset != 0:
        raise RecordError("wrong_layout", f"{schema.name}: data_offset {msg.layout.data_offset} != 0")
    present = [d.label for d in dims]
    expected = [label for label, rule in schema.fields
                if label in present or rule not in OPTIONAL_RULES]
    if present != expected:
        raise RecordError("wrong_labels", f"{schema.name}: fields {present}, expected {expected}")
    fields: dict[str, np.ndarray] = {}
    offset = 0
    rules = dict(schema.fields)
    for dim in dims:
        if dim.stride != offset:
            raise RecordError("wrong_layout", f"{schema.name}.{dim.label}: offset {dim.stride} != {offset}")
        if offset + dim.size > data.size:
            raise RecordError("wrong_length", f"{schema.name}.{dim.label}: runs past the data ({data.size})")
        value = data[offset:offset + dim.size]
        if not _expected_size(rules[dim.label], dim.label, dim.size, fields):
            raise RecordError("wrong_length", f"{schema.name}.{dim.label}: size {dim.size}")
        fields[dim.label] = value
        offset += dim.size
    if offset != data.size:
        raise RecordError("wrong_length", f"{schema.name}: {data.size} values, layout covers {offset}")
    if not np.all(np.isfinite(data)):
        raise RecordError("non_finite", f"{schema.name}: NaN or Inf in the data")
    if data.size and np.abs(data).max() > MAX_MAGNITUDE:
        raise RecordError("out_of_range", f"{schema.name}: a value beyond ±{MAX_MAGNITUDE:g}")
    return fields


def integer(value: np.ndarray, label: str, low: int = 0, high: int = 2**31) -> int:
    """A field that must hold one whole number within [low, high)."""
    if type(value) is np.ndarray and value.ndim == 1 and value.size:  # a decoded field: no reshape
        number = float(value[0])
    else:
        number = float(np.asarray(value).reshape(-1)[0])
    if not number.is_integer() or not low <= number < high:
        raise RecordError("bad_value", f"{label}={number!r} is not an integer in [{low}, {high})")
    return int(number)


def integers(values: np.ndarray, label: str, low: int = 0, high: int = 2**31) -> np.ndarray:
    """A field of whole numbers within [low, high) (up to ``SMALL_FIELD`` values checked as Python floats:
    the same verdicts as :func:`integers_numpy`, its oracle, without five NumPy calls)."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size > SMALL_FIELD:
        return integers_numpy(arr, label, low, high)
    numbers = arr.tolist()
    if numbers and (not all(x.is_integer() for x in numbers) or min(numbers) < low or max(numbers) >= high):
        raise RecordError("bad_value", f"{label} holds values that are not integers in [{low}, {high})")
    return arr.astype(np.int64)


SMALL_FIELD = 64


def integers_numpy(values: np.ndarray, label: str, low: int = 0, high: int = 2**31) -> np.ndarray:
    """:func:`integers` with NumPy reductions (its oracle and its path for long fields)."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size and (not np.all(arr == np.round(arr)) or arr.min() < low or arr.max() >= high):
        raise RecordError("bad_value", f"{label} holds values that are not integers in [{low}, {high})")
    return arr.astype(np.int64)


OPTIONAL_RULES = ("optional3", "optional1", "optional_triples", "optional_list")  # fields that may be left out

EXCHANGE = RecordSchema("diffusion", (
    ("step", 1), ("sender", 1), ("degree", 1), ("position", 3), ("velocity", 3),
    ("psi_food", 3), ("psi_attacker", "triples"), ("psi_velocity", 3), ("psi_food_velocity", "optional3"),
))
SENSING = RecordSchema("sensing", (
    ("step", 1), ("agent", 1), ("food_direction", 3), ("food_distance", 1),
    ("attacker_direction", "optional_triples"), ("attacker_distance", "optional_list"), ("degree", 1),
    ("neighbors", "list"), ("sensed_ids", "list"), ("sensed_positions", ("times", "sensed_ids", 3)),
    ("sensed_velocities", ("times", "sensed_ids", 3)), ("food_visible", "optional1"),
    ("attacker_visible", "optional_list"),
))
ESTIMATE = RecordSchema("estimate", (
    ("step", 1), ("agent", 1), ("zone", 1), ("w_food", 3), ("w_attacker", "triples"), ("w_food_noncoop", 3),
    ("w_attacker_noncoop", "triples"), ("command", 3),
))
STATUS = RecordSchema("status", (("step", 1), ("alive", "list"), ("done", 1)))
