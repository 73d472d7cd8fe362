"""The record decoders side by side (test_graph_bytes, test_msgs_codecs): a good exchange record, hostile
variants of it, and each decoder's verdict in a comparable form."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fishuav_msgs_py import records

GOOD_EXCHANGE = {"step": 4, "sender": 1, "degree": 2, "position": [1, 2, 3], "velocity": [0, 0, 1],
                 "psi_food": [1, 2, 3], "psi_attacker": [0, 0, 0], "psi_velocity": [0, 1, 0]}
BAD_EXCHANGE_VALUES = (("psi_food", [np.nan, 0, 0]), ("position", [1e308, 0, 0]), ("velocity", [np.inf, 0, 0]),
                       ("position", [1, 2]), ("step", []))  # (field, value) pairs a decoder must refuse


def decode_outcome(decode: Callable[..., dict[str, np.ndarray]], schema: records.RecordSchema,
                   msg: Any) -> dict[str, list] | str:
    """``decode(schema, msg)`` as {field: list}, or the reason of its RecordError."""
    try:
        return {k: v.tolist() for k, v in decode(schema, msg).items()}
    except records.RecordError as exc:
        return exc.reason


def forged_layouts(schema: records.RecordSchema, fields: Mapping[str, Any]) -> list[Float64MultiArray]:
    """``fields`` encoded three times with a broken layout: every stride one too large, data_offset 1, and the
    data one value short."""
    shifted = records.encode(schema, fields)
    shifted.layout.dim = [MultiArrayDimension(label=d.label, size=d.size, stride=d.stride + 1)
                          for d in shifted.layout.dim]
    offset = records.encode(schema, fields)
    offset.layout.data_offset = 1
    short = records.encode(schema, fields)
    short.data = short.data[:-1]
    return [shifted, offset, short]
