"""The protobuf wire format of Foxglove payloads, just enough for the tests to read them (no protobuf package).

Shared by test_foxglove_view (a live client) and test_pack_viz (the SDK's encoder directly); the field numbers
are checked against the SDK's own encoder in test_foxglove_view.
"""

from __future__ import annotations

import struct

# field numbers of the foxglove message schemas
UPDATE_DELETIONS, UPDATE_ENTITIES = 1, 2
ENTITY_FRAME_ID, ENTITY_ID, ENTITY_CUBES, ENTITY_SPHERES, ENTITY_LINES = 2, 3, 8, 9, 11
DELETION_ID = 3
PRIMITIVE_SIZE, PRIMITIVE_COLOR = 2, 3
LINE_POINTS = 5


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, i


def fields(data: bytes) -> dict[int, list]:
    """field number -> values (int for varints, bytes for length-delimited, float for fixed64 doubles)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value, i = struct.unpack_from("<d", data, i)[0], i + 8
        elif wire == 2:
            length, i = _varint(data, i)
            value, i = data[i:i + length], i + length
        elif wire == 5:
            value, i = struct.unpack_from("<f", data, i)[0], i + 4
        else:
            raise ValueError(f"wire type {wire}")
        out.setdefault(number, []).append(value)
    return out


def vector(data: bytes) -> tuple[float, float, float]:
    """A Vector3 payload -> (x, y, z)."""
    f = fields(data)
    return tuple(f.get(n, [0.0])[0] for n in (1, 2, 3))


def color(data: bytes) -> tuple[float, float, float, float]:
    """A Color payload -> (r, g, b, a)."""
    f = fields(data)
    return tuple(f.get(n, [0.0])[0] for n in (1, 2, 3, 4))


def decode_scene(payload: bytes) -> tuple[dict[str, dict[int, list]], list[str]]:
    """SceneUpdate payload -> ({entity id: entity fields}, [deleted ids])."""
    update = fields(payload)
    entities = {}
    for raw in update.get(UPDATE_ENTITIES, []):
        entity = fields(raw)
        entities[entity[ENTITY_ID][0].decode()] = entity
    deleted = [fields(raw)[DELETION_ID][0].decode() for raw in update.get(UPDATE_DELETIONS, [])]
    return entities, deleted
