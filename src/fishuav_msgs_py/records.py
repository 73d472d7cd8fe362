"""Self-describing records on ``std_msgs/Float64MultiArray`` (no custom IDL: no rosidl build here).

Layout convention: ``layout.data_offset = 0`` and one ``layout.dim`` entry per field, in order, with
``label`` = field name, ``size`` = number of values, ``stride`` = offset of the field in ``data``.
A :class:`RecordSchema` lists the expected fields; :func:`decode` checks labels, order, sizes, offsets,
total length and finiteness and raises :class:`RecordError` (with a short ``reason`` code used by the
nodes' rejection counters) on any mismatch. ``ros2 topic echo`` shows the labels next to the numbers.

Records of the graph (sizes in values; K neighbours, M sensed UAVs):

- ``/uav_<k>/diffusion`` :data:`EXCHANGE` — ATC exchange of agent k at step i (SPEC §3.2–§3.4, §4.4):
  step 1, sender 1, degree 1, position 3, velocity 3, psi_food 3, psi_attacker 3, psi_velocity 3.
- ``/uav_<k>/sensing`` :data:`SENSING` — what the world's sensors and radio give agent k at step i:
  step 1, agent 1, food_direction 3, food_distance 1, attacker_direction 0|3, attacker_distance 0|1,
  degree 1, neighbors K, sensed_ids M, sensed_positions 3M, sensed_velocities 3M.
- ``/uav_<k>/estimate`` :data:`ESTIMATE` — agent k's estimates after step i (for metrics and the CSV):
  step 1, agent 1, zone 1, w_food 3, w_attacker 3, w_food_noncoop 3, w_attacker_noncoop 3, command 3.
- ``/swarm/status`` :data:`STATUS` — the world's tick: step 1, alive N_alive, done 1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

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


def encode(schema: RecordSchema, values: Mapping[str, object]) -> Float64MultiArray:
    """Pack ``values`` (one array-like per field of ``schema``, in schema order) into a record."""
    msg = Float64MultiArray()
    chunks, offset = [], 0
    for label, _ in schema.fields:
        if label not in values:
            continue  # optional fields (size rule allows 0) may be left out
        arr = np.asarray(values[label], dtype=np.float64).reshape(-1)
        msg.layout.dim.append(MultiArrayDimension(label=label, size=int(arr.size), stride=offset))
        chunks.append(arr)
        offset += arr.size
    msg.layout.data_offset = 0
    msg.data = np.concatenate(chunks).tolist() if chunks else []
    return msg


def _expected_size(rule: object, label: str, got: int, fields: dict[str, np.ndarray]) -> bool:
    if isinstance(rule, int):
        return got == rule
    if rule == "optional3":
        return got in (0, 3)
    if rule == "optional1":
        return got in (0, 1)
    if rule == "list":
        return True
    if isinstance(rule, tuple) and rule[0] == "times":  # ("times", other_label, factor)
        other = fields.get(rule[1])
        return other is not None and got == rule[2] * other.size
    raise AssertionError(f"unknown size rule {rule!r} for {label}")


def decode(schema: RecordSchema, msg: Float64MultiArray) -> dict[str, np.ndarray]:
    """Unpack and validate a record against ``schema``; raises :class:`RecordError`."""
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    if msg.layout.data_offset != 0:
        raise RecordError("wrong_layout", f"{schema.name}: data_offset {msg.layout.data_offset} != 0")
    present = [d.label for d in dims]
    expected = [label for label, rule in schema.fields
                if label in present or rule not in ("optional3", "optional1")]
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
    number = float(np.asarray(value).reshape(-1)[0])
    if not number.is_integer() or not low <= number < high:
        raise RecordError("bad_value", f"{label}={number!r} is not an integer in [{low}, {high})")
    return int(number)


def integers(values: np.ndarray, label: str, low: int = 0, high: int = 2**31) -> np.ndarray:
    """A field of whole numbers within [low, high)."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size and (not np.all(arr == np.round(arr)) or arr.min() < low or arr.max() >= high):
        raise RecordError("bad_value", f"{label} holds values that are not integers in [{low}, {high})")
    return arr.astype(np.int64)


EXCHANGE = RecordSchema("diffusion", (
    ("step", 1), ("sender", 1), ("degree", 1), ("position", 3), ("velocity", 3),
    ("psi_food", 3), ("psi_attacker", 3), ("psi_velocity", 3),
))
SENSING = RecordSchema("sensing", (
    ("step", 1), ("agent", 1), ("food_direction", 3), ("food_distance", 1),
    ("attacker_direction", "optional3"), ("attacker_distance", "optional1"), ("degree", 1),
    ("neighbors", "list"), ("sensed_ids", "list"), ("sensed_positions", ("times", "sensed_ids", 3)),
    ("sensed_velocities", ("times", "sensed_ids", 3)),
))
ESTIMATE = RecordSchema("estimate", (
    ("step", 1), ("agent", 1), ("zone", 1), ("w_food", 3), ("w_attacker", 3), ("w_food_noncoop", 3),
    ("w_attacker_noncoop", 3), ("command", 3),
))
STATUS = RecordSchema("status", (("step", 1), ("alive", "list"), ("done", 1)))
