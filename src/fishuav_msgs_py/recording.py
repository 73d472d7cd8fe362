"""rosbag2-compatible MCAP recording (ROS 2 Jazzy bag layout, metadata version 9) without rosbag2.

A bag is a directory ``<path>/`` holding ``metadata.yaml`` and one MCAP file ``<path>/<name>_0.mcap``
(``name`` defaults to the directory name), the layout ``ros2 bag record -s mcap`` writes. The MCAP
file is written with the ``mcap`` library (profile ``ros2``):

- one Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the full
  concatenated ``.msg`` text the way rosbag2's ``LocalMessageDefinitionSource`` builds it (the
  main ``.msg`` file verbatim, then every nested type depth-first, each introduced by a line of
  80 ``=`` and ``MSG: pkg/Type``), read from ``share/<pkg>/msg/*.msg`` (see :func:`message_definition`);
- one Channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (a YAML string:
  the version-9 list of QoS dicts, policies as lower-case names, durations as ``{sec, nsec}``) and
  ``topic_type_hash`` (RIHS01, as rosbag2 Jazzy writes it);
- Message records: the CDR bytes exactly as received (``raw=True`` subscriptions) or as
  ``rclpy.serialization.serialize_message`` made them, ``log_time`` = the simulated stamp;
- at close a Metadata record ``rosbag2`` with ``serialized_metadata`` (what rosbag2 Jazzy stores
  in the file), then the summary and footer; then ``metadata.yaml``.

The RIHS01 type hash comes from the ``share/<pkg>/msg/<Type>.json`` type descriptions that
rosidl generates next to the ``.msg`` files (the same value ``rclpy`` reports as an endpoint's
``topic_type_hash``); it is an empty string when that file is missing.

:class:`BagWriter` never blocks its caller on disk: messages go through a bounded queue to one
writer thread; when the queue is full the message is dropped and counted (``dropped``).
:meth:`BagWriter.write_many` queues a step's messages of one type as one item, and the thread adds them with
:meth:`BulkMcapWriter.add_messages` (NumPy record headers and message indexes; the bytes ``mcap``'s writer
makes one message at a time), so a fleet of a thousand topics costs microseconds, not tens of them, a message.
:meth:`BagWriter.write_packed` takes such a step as one blob of messages laid end to end and their lengths, and
the thread writes it with :meth:`BulkMcapWriter.add_packed`: the records are built by NumPy straight into the
chunk's buffer, and a topic list seen before costs one lookup (its channel ids and sequence counters are arrays),
so the thread does no Python work a message.
:meth:`BagWriter.close` is idempotent, is registered with :mod:`atexit`, and is safe to call from a
signal handler (it only enqueues a stop marker and joins the writer thread, which finalises the
file); :meth:`BagWriter.close_on_signals` installs such handlers.

:class:`Recorder` subscribes (``raw=True``) to topics of a node and feeds a :class:`BagWriter`,
stamping each message with its simulated time (header stamp, ``/clock`` value, or the node clock).
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import importlib
import io
import json
import logging
import os
import queue
import re
import signal
import struct
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType
from mcap.writer import Writer as McapWriter

LOG = logging.getLogger(__name__)

ROS_DISTRO = "jazzy"
METADATA_VERSION = 9  # rosbag2 metadata version of Jazzy
STORAGE_IDENTIFIER = "mcap"
SERIALIZATION_FORMAT = "cdr"
SCHEMA_ENCODING = "ros2msg"
DEFINITION_SEPARATOR = "=" * 80 + "\n"

# .msg primitive types (rosbag2's list plus wstring); anything else is a nested message type
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)

_RMW_DURATION_INFINITE_NS = 9223372036854775807  # RMW_DURATION_INFINITE: {sec 9223372036, nsec 854775807}


class DefinitionNotFoundError(LookupError):
    """No ``.msg`` file for a type in any share directory searched."""


# ----------------------------------------------------------------------------------------------
# type names, message definitions, type hashes


def type_name_of(msg_class: type) -> str:
    """``pkg/msg/Type`` of a generated rclpy message class (e.g. ``nav_msgs/msg/Odometry``)."""
    pkg = msg_class.__module__.split(".")[0]
    return f"{pkg}/msg/{msg_class.__name__}"


@cache
def normalize_type_name(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``; raises ValueError on anything else (cached: the
    writer asks once per message)."""
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"not a ROS message type name: {type_name!r}")
    return "/".join(parts)


def import_message_class(type_name: str) -> type:
    """The rclpy message class of ``pkg/msg/Type`` (imports ``pkg.msg``)."""
    pkg, ns, name = normalize_type_name(type_name).split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def share_directories() -> list[Path]:
    """Prefixes' ``share`` directories searched for interface files: ``AMENT_PREFIX_PATH``, then the venv."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if share.is_dir() and share not in seen:
            seen.append(share)
    return seen


def _interface_file(pkg: str, ns: str, name: str, suffix: str) -> Path | None:
    for share in share_directories():
        candidate = share / pkg / ns / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


@cache
def _msg_text(type_name: str) -> str:
    pkg, ns, name = normalize_type_name(type_name).split("/")
    path = _interface_file(pkg, ns, name, ".msg")
    if path is None:
        raise DefinitionNotFoundError(type_name)
    return path.read_text(encoding="utf-8")


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Nested types of one ``.msg`` text as ``pkg/Type`` (sorted, like rosbag2's std::set)."""
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = re.sub(r"\[[^\]]*\]$", "", line.split()[0])  # arrays: T[], T[3], T[<=3]
        token = token.split("<", 1)[0]  # bounded strings: string<=10
        if token in PRIMITIVE_TYPES or not re.fullmatch(r"[A-Za-z0-9_/]+", token):
            continue
        if "/" not in token:
            token = f"{package}/{token}"
        parts = token.split("/")
        if len(parts) == 3:  # pkg/msg/Type written in full
            token = f"{parts[0]}/{parts[2]}"
        deps.add(token)
    return sorted(deps)


@cache
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition of ``type_name`` as rosbag2 writes it into the MCAP schema.

    The main type's ``.msg`` text verbatim, then each nested type once, depth-first in sorted order,
    as ``\\n`` + 80 ``=`` + ``\\nMSG: pkg/Type\\n`` + its ``.msg`` text. Raises
    :class:`DefinitionNotFoundError` when a ``.msg`` file is missing.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"message definition of {type_name} nests too deep")
        text = _msg_text(name)
        out = [text]
        for dep in _msg_dependencies(text, name.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out.append("\n" + DEFINITION_SEPARATOR + f"MSG: {dep}\n" + append(dep, depth - 1))
        return "".join(out)

    return append(normalize_type_name(type_name), 50)


@cache
def type_description_hash(type_name: str) -> str:
    """RIHS01 hash of ``type_name`` from ``share/<pkg>/msg/<Type>.json``; ``""`` if unavailable."""
    full = normalize_type_name(type_name)
    pkg, ns, name = full.split("/")
    path = _interface_file(pkg, ns, name, ".json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    for entry in hashes:
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


# ----------------------------------------------------------------------------------------------
# QoS profiles in rosbag2's version-9 form


def _duration_dict(duration: Any) -> dict[str, int]:
    ns = int(getattr(duration, "nanoseconds", duration))
    if ns < 0 or ns >= _RMW_DURATION_INFINITE_NS:
        ns = _RMW_DURATION_INFINITE_NS
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy_name(policy: Any) -> str:
    name = getattr(policy, "name", None)
    return name.lower() if isinstance(name, str) else str(policy).lower()


def qos_profile_dict(qos: Any) -> dict[str, Any]:
    """One rclpy ``QoSProfile`` as the mapping rosbag2 (metadata version 9) writes."""
    return {
        "history": _policy_name(qos.history),
        "depth": int(qos.depth),
        "reliability": _policy_name(qos.reliability),
        "durability": _policy_name(qos.durability),
        "deadline": _duration_dict(qos.deadline),
        "lifespan": _duration_dict(qos.lifespan),
        "liveliness": _policy_name(qos.liveliness),
        "liveliness_lease_duration": _duration_dict(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def _qos_list(qos: Any) -> list[dict[str, Any]]:
    if qos is None:
        return []
    if isinstance(qos, Mapping):
        return [dict(qos)]
    if isinstance(qos, Sequence) and not isinstance(qos, str | bytes):
        return [dict(q) if isinstance(q, Mapping) else qos_profile_dict(q) for q in qos]
    return [qos_profile_dict(qos)]


class _Dumper(yaml.SafeDumper):
    """Block YAML like yaml-cpp's: sequences indented under their key, ``~`` for null."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)


_Dumper.add_representer(type(None), lambda dumper, _: dumper.represent_scalar("tag:yaml.org,2002:null", "~"))


def _dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True)


def qos_profiles_yaml(qos: Any) -> str:
    """``offered_qos_profiles`` channel-metadata string (YAML list; ``""`` for no profile).

    Cached by the profiles' ``repr``: a bag declares thousands of topics with a handful of distinct profiles, and
    PyYAML's pure-Python emitter takes about a millisecond a list.
    """
    profiles = _qos_list(qos)
    if not profiles:
        return ""
    key = repr(profiles)
    text = _PROFILES_YAML.get(key)
    if text is None:
        text = _PROFILES_YAML[key] = _dump_yaml(profiles).rstrip("\n")
    return text


_PROFILES_YAML: dict[str, str] = {}

_TOPICS_PLACEHOLDER = "fishuav-topics-placeholder"
_NAME_PLACEHOLDER = "/fishuav-name-placeholder"
_COUNT_PLACEHOLDER = "fishuav-count-placeholder"
_PLAIN_TOPIC = re.compile(r"/[A-Za-z0-9_/]*")  # emitted as themselves, a plain scalar
_ENTRY_TEMPLATES: dict[tuple[str, str], str] = {}


def dump_bag_information(info: Mapping[str, Any], key: str | None = None) -> str:
    """``_dump_yaml(info)`` (``key``: of ``{key: info}``), the bag's metadata document, with the
    ``topics_with_message_count`` entries filled into templates: the same text, without PyYAML's emitter
    walking thousands of topics (what :func:`_dump_yaml` of the whole document gives is the oracle).

    A topic entry is dumped once per distinct metadata (type, QoS, hash) with placeholders for the name and the
    count, then indented to where the list sits; names that are not plain ROS names are dumped one by one.
    """
    topics = info["topics_with_message_count"]
    if not topics:
        return _dump_yaml(info if key is None else {key: info})
    skeleton = dict(info, topics_with_message_count=[_TOPICS_PLACEHOLDER])
    text = _dump_yaml(skeleton if key is None else {key: skeleton})
    marker = f"- {_TOPICS_PLACEHOLDER}\n"
    at = text.index(marker)
    line_start = text.rfind("\n", 0, at) + 1
    indent = text[line_start:at]
    entries = "".join(_topic_entry_yaml(entry, indent) for entry in topics)
    return text[:line_start] + entries + text[at + len(marker):]


def _topic_entry_yaml(entry: Mapping[str, Any], indent: str) -> str:
    meta, count = entry["topic_metadata"], entry["message_count"]
    name = meta["name"]
    if (list(entry) != ["topic_metadata", "message_count"] or type(count) is not int
            or not _PLAIN_TOPIC.fullmatch(name)):
        return _indent(_dump_yaml([dict(entry)]), indent)
    template_meta = dict(meta, name=_NAME_PLACEHOLDER)
    key = (repr(template_meta), indent)
    template = _ENTRY_TEMPLATES.get(key)
    if template is None:
        template = _ENTRY_TEMPLATES[key] = _indent(
            _dump_yaml([{"topic_metadata": template_meta, "message_count": _COUNT_PLACEHOLDER}]), indent)
    return template.replace(_NAME_PLACEHOLDER, name, 1).replace(_COUNT_PLACEHOLDER, str(count), 1)


def _indent(text: str, prefix: str) -> str:
    return "".join(prefix + line for line in text.splitlines(keepends=True))


# ----------------------------------------------------------------------------------------------
# the writer

_STOP = object()
_COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


@dataclasses.dataclass
class _Topic:
    name: str
    type_name: str
    qos: list[dict[str, Any]]
    type_hash: str
    channel_id: int = -1
    slot: int = -1  # where its message count is in BagWriter's count array


@dataclasses.dataclass(frozen=True)
class _Batch:
    """Messages of one type and one time on several topics (:meth:`BagWriter.write_many`): one queue item."""

    topics: Sequence[str]
    type_name: str
    data: Sequence[bytes]
    log_time: int
    publish_time: int


@dataclasses.dataclass(frozen=True)
class _PackedBatch:
    """Messages of one type and one time laid end to end (:meth:`BagWriter.write_packed`): one queue item."""

    topics: Sequence[str]
    type_name: str
    blob: bytes
    lengths: np.ndarray
    log_time: int
    publish_time: int


_MESSAGE_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                            ("log_time", "<u8"), ("publish_time", "<u8")])  # a Message record before its data
_INDEX_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("records", "<u4")])
_INDEX_RECORD = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


_CHUNK_INDEX_OFFSET = np.dtype([("channel", "<u2"), ("offset", "<u8")])


class _ChunkIndex(ChunkIndex):
    """``mcap.records.ChunkIndex`` that writes itself in one piece (the same bytes): in a bag of thousands of
    topics every chunk index lists thousands of message-index offsets, which ``ChunkIndex.write`` writes two
    ``struct.pack`` calls each."""

    def write(self, stream: Any) -> None:
        pairs = np.empty(len(self.message_index_offsets), dtype=_CHUNK_INDEX_OFFSET)
        pairs["channel"] = list(self.message_index_offsets)
        pairs["offset"] = list(self.message_index_offsets.values())
        compression = self.compression.encode()
        body = b"".join((struct.pack("<QQQQI", self.message_start_time, self.message_end_time,
                                     self.chunk_start_offset, self.chunk_length, 10 * len(pairs)),
                         pairs.tobytes(), struct.pack("<QI", self.message_index_length, len(compression)),
                         compression, struct.pack("<QQ", self.compressed_size, self.uncompressed_size)))
        stream.write(struct.pack("<BQ", int(Opcode.CHUNK_INDEX), len(body)) + body)


def _prefixed(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


class _Channel(Channel):
    """``mcap.records.Channel`` that writes itself in one piece (the same bytes), once built: a fleet's bag
    declares thousands of channels, each written into a chunk and again into the summary, and
    ``Channel.write`` makes a dozen small writes of it."""

    def write(self, stream: Any) -> None:
        record = self.__dict__.get("_record")
        if record is None:
            meta = b"".join(_prefixed(key) + _prefixed(value) for key, value in self.metadata.items())
            body = b"".join((struct.pack("<HH", self.id, self.schema_id), _prefixed(self.topic),
                             _prefixed(self.message_encoding), struct.pack("<I", len(meta)), meta))
            record = self.__dict__["_record"] = struct.pack("<BQ", int(Opcode.CHANNEL), len(body)) + body
        stream.write(record)


class BulkMcapWriter(McapWriter):
    """``mcap.writer.Writer`` with :meth:`add_messages`: a batch of messages written into the chunk with NumPy.

    The file is byte for byte what ``Writer.add_message`` called once per message writes (the same records,
    message indexes, chunk boundaries, chunk indexes and statistics; ``mcap``'s own writer is the oracle of the
    tests). The batch's Message record headers are one structured array, the chunk's message indexes are kept
    as arrays (channel, log time, offset) and written at the chunk's end as one block, grouped by channel in
    order of first appearance as ``ChunkBuilder`` groups them; ``add_message`` goes the same way; the chunk
    indexes of the summary are written in one piece each (:class:`_ChunkIndex`). This uses the
    ``mcap`` 1.x writer's internals (its chunk builder, statistics and ``__finalize_chunk``); a writer without
    chunks uses ``Writer.add_message`` as it is.
    """

    PACK_FROM = 16  # add_messages of this many messages or more: through add_packed

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._index_parts: list[tuple[np.ndarray, int, np.ndarray]] = []  # the chunk's (channels, log time, offsets)
        # messages per channel id not yet added into the statistics' channel_message_counts (which holds every
        # channel that has a message, in order of its first message, as Writer.add_message inserts them)
        self._pending_counts = np.zeros(64, dtype=np.int64)
        self._counted = np.zeros(64, dtype=bool)  # channels already keys of channel_message_counts

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        """``Writer.register_channel``, the record written by :class:`_Channel`."""
        channels = self._Writer__channels
        channel_id = len(channels) + 1
        channel = _Channel(id=channel_id, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                           metadata=dict(metadata or {}))
        channels[channel_id] = channel
        self._Writer__statistics.channel_count += 1
        builder = self._Writer__chunk_builder
        if builder:
            builder.add_channel(channel)
            self._Writer__maybe_finalize_chunk()
        else:
            channel.write(self._Writer__record_builder)
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """``Writer.add_message`` (through :meth:`add_messages`, so the chunk's message index stays whole)."""
        self.add_messages([channel_id], log_time, [data], [sequence], publish_time)

    def add_messages(self, channel_ids: Sequence[int], log_time: int, data: Sequence[bytes],
                     sequences: Sequence[int], publish_time: int | None = None) -> None:
        """Add ``data[i]`` on ``channel_ids[i]`` with ``sequences[i]``, all at ``log_time`` (and
        ``publish_time``, default ``log_time``), as ``Writer.add_message`` in order would.

        From ``PACK_FROM`` messages on, the messages are joined and go through :meth:`add_packed` (a copy of
        the data, against Python work a message); fewer (a single large one, say) are written piece by piece."""
        publish_time = log_time if publish_time is None else publish_time
        n = len(data)
        if not (len(channel_ids) == len(sequences) == n):
            raise ValueError("channel_ids, data and sequences must have the same length")
        builder = self._Writer__chunk_builder
        if builder is None:
            for channel, message, sequence in zip(channel_ids, data, sequences, strict=True):
                McapWriter.add_message(self, channel, log_time, message, publish_time, sequence)
            return
        if not n:
            return
        if n >= self.PACK_FROM:
            lengths = np.fromiter(map(len, data), dtype=np.int64, count=n)
            self.add_packed(channel_ids, log_time, b"".join(data), lengths, sequences, publish_time)
            return
        stats = self._Writer__statistics
        stats.message_start_time = log_time if stats.message_count == 0 else min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        stats.message_count += n
        channels = np.asarray(channel_ids, dtype=np.int64)
        self._count_channels(channels)
        header = np.empty(n, dtype=_MESSAGE_HEADER)
        header["opcode"] = int(Opcode.MESSAGE)
        lengths = np.fromiter(map(len, data), dtype=np.int64, count=n)
        header["length"] = 22 + lengths
        header["channel"] = channels
        header["sequence"] = np.asarray(sequences, dtype=np.int64)
        header["log_time"] = log_time
        header["publish_time"] = publish_time
        raw = header.tobytes()
        size = _MESSAGE_HEADER.itemsize
        limit = self._Writer__chunk_size
        done = 0
        while done < n:
            buffer = builder.record_writer._buffer
            start = buffer.tell()
            ends = start + np.cumsum(31 + lengths[done:])
            # Writer.add_message finalises the chunk after the message that overfills it
            stop = done + min(int(np.searchsorted(ends, limit, side="right")) + 1, n - done)
            if builder.num_messages == 0:
                builder.message_start_time = log_time
            else:
                builder.message_start_time = min(builder.message_start_time, log_time)
            builder.message_end_time = max(builder.message_end_time, log_time)
            parts: list[bytes] = [b""] * (2 * (stop - done))
            parts[0::2] = [raw[i * size:(i + 1) * size] for i in range(done, stop)]
            parts[1::2] = data[done:stop]
            buffer.writelines(parts)  # each piece copied once, no joined copy of them all
            offsets = np.concatenate([[start], ends[:stop - done - 1]])
            self._index_parts.append((channels[done:stop], log_time, offsets))
            builder.num_messages += stop - done
            done = stop
            if buffer.tell() > limit:
                self._Writer__finalize_chunk()

    def add_packed(self, channel_ids: np.ndarray, log_time: int, blob: Any, lengths: np.ndarray,
                   sequences: np.ndarray, publish_time: int | None = None) -> None:
        """:meth:`add_messages` of messages laid end to end in ``blob`` (message i: the ``lengths[i]`` bytes after
        the first ``lengths[:i].sum()``): the same bytes, with the records of a chunk's share of the batch built
        in one buffer by NumPy (headers and bodies copied by rows of equal length), no Python work a message."""
        publish_time = log_time if publish_time is None else publish_time
        lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
        n = len(lengths)
        channels = np.asarray(channel_ids, dtype=np.int64).reshape(-1)
        sequences = np.asarray(sequences, dtype=np.int64).reshape(-1)
        if not (len(channels) == len(sequences) == n):
            raise ValueError("channel_ids, lengths and sequences must have the same length")
        body = np.frombuffer(blob, dtype=np.uint8)
        if int(lengths.sum()) != len(body) or (lengths < 0).any():
            raise ValueError(f"message lengths add up to {int(lengths.sum())} bytes, the blob has {len(body)}")
        body_ends = np.cumsum(lengths)
        builder = self._Writer__chunk_builder
        if builder is None:
            starts = (body_ends - lengths).tolist()
            data = bytes(blob)
            for channel, start, end, sequence in zip(channels.tolist(), starts, body_ends.tolist(),
                                                     sequences.tolist(), strict=True):
                McapWriter.add_message(self, channel, log_time, data[start:end], publish_time, sequence)
            return
        if not n:
            return
        stats = self._Writer__statistics
        stats.message_start_time = log_time if stats.message_count == 0 else min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        stats.message_count += n
        self._count_channels(channels)
        header = np.empty(n, dtype=_MESSAGE_HEADER)
        header["opcode"] = int(Opcode.MESSAGE)
        header["length"] = 22 + lengths
        header["channel"] = channels
        header["sequence"] = sequences
        header["log_time"] = log_time
        header["publish_time"] = publish_time
        header_bytes = header.view(np.uint8).reshape(n, _MESSAGE_HEADER.itemsize)
        record_ends = np.cumsum(31 + lengths)  # from the batch's first record
        limit = self._Writer__chunk_size
        done = 0
        while done < n:
            buffer = builder.record_writer._buffer
            start = buffer.tell()
            base = int(record_ends[done - 1]) if done else 0
            ends = start + record_ends[done:] - base
            # Writer.add_message finalises the chunk after the message that overfills it
            stop = done + min(int(np.searchsorted(ends, limit, side="right")) + 1, n - done)
            if builder.num_messages == 0:
                builder.message_start_time = log_time
            else:
                builder.message_start_time = min(builder.message_start_time, log_time)
            builder.message_end_time = max(builder.message_end_time, log_time)
            body_start = int(body_ends[done - 1]) if done else 0
            _write_records(buffer, header_bytes[done:stop], body[body_start:int(body_ends[stop - 1])],
                           lengths[done:stop])
            offsets = np.concatenate([[start], ends[:stop - done - 1]])
            self._index_parts.append((channels[done:stop], log_time, offsets))
            builder.num_messages += stop - done
            done = stop
            if buffer.tell() > limit:
                self._Writer__finalize_chunk()

    def _count_channels(self, channels: np.ndarray) -> None:
        """Count a batch's messages per channel: new channels become keys of the statistics' counts now (in order
        of first message), the numbers are added at :meth:`finish` (:meth:`_settle_counts`). A few messages
        (single writes) are counted into the statistics straight away, as ``Writer.add_message`` counts them
        (``_counted`` only spares the arrays' path keys it already has: a key inserted either way stays put)."""
        if len(channels) < 8:
            counts = self._Writer__statistics.channel_message_counts
            for channel in channels.tolist():
                counts[channel] += 1
            return
        top = int(channels.max()) + 1
        if top > len(self._pending_counts):
            size = max(top, 2 * len(self._pending_counts))
            self._pending_counts = np.concatenate([self._pending_counts,
                                                   np.zeros(size - len(self._pending_counts), dtype=np.int64)])
            self._counted = np.concatenate([self._counted, np.zeros(size - len(self._counted), dtype=bool)])
        fresh = channels[~self._counted[channels]]
        if len(fresh):
            counts = self._Writer__statistics.channel_message_counts
            _, first = np.unique(fresh, return_index=True)
            for channel in fresh[np.sort(first)].tolist():
                counts[channel] += 0  # the key, where Writer.add_message would insert it
            self._counted[fresh] = True
        self._pending_counts[:top] += np.bincount(channels, minlength=top)

    def _settle_counts(self) -> None:
        """Add the counted messages into the statistics' ``channel_message_counts``."""
        counts = self._Writer__statistics.channel_message_counts
        for channel in np.flatnonzero(self._pending_counts).tolist():
            counts[channel] += int(self._pending_counts[channel])
        self._pending_counts[:] = 0

    def finish(self) -> None:
        """``Writer.finish``, the per-channel message counts settled first."""
        self._settle_counts()
        super().finish()

    def _Writer__finalize_chunk(self) -> None:  # noqa: N802 (overrides Writer.__finalize_chunk)
        """``Writer.__finalize_chunk``: the chunk record, then its message indexes (from the arrays, one block),
        then its chunk index.

        The chunk's bytes are read in place, through a view of the chunk builder's buffer, which is then
        rewound and kept for the next chunk rather than replaced by a new one (``ChunkBuilder.reset``): a chunk
        of a megabyte no longer allocates, faults in and frees a megabyte. What lies past the buffer's position
        is left over from earlier chunks and never read (every read stops at ``tell()``)."""
        builder = self._Writer__chunk_builder
        if not builder or builder.num_messages == 0:
            return
        buffer = builder.record_writer._buffer
        whole = buffer.getbuffer()
        chunk_data = whole[:buffer.tell()]
        try:
            self._write_chunk(builder, chunk_data)
        finally:
            chunk_data.release()
            whole.release()
        builder.message_end_time = 0  # ChunkBuilder.reset, the buffer kept
        builder.message_indices.clear()
        builder.message_start_time = 0
        builder.num_messages = 0
        buffer.seek(0)

    def _write_chunk(self, builder: Any, chunk_data: memoryview) -> None:
        """The Chunk record of ``chunk_data``, its message indexes and its chunk index."""
        self._Writer__statistics.chunk_count += 1
        compression_type = self._Writer__compression
        if compression_type == CompressionType.LZ4:
            import lz4.frame  # noqa: PLC0415

            compression, compressed = "lz4", lz4.frame.compress(chunk_data)
        elif compression_type == CompressionType.ZSTD:
            import zstandard  # noqa: PLC0415

            compression, compressed = "zstd", zstandard.compress(chunk_data)
        else:
            compression, compressed = "", chunk_data
        crc = zlib.crc32(chunk_data) if self._Writer__enable_crcs else 0
        name = compression.encode()
        head = struct.pack(f"<QQQII{len(name)}sQ", builder.message_start_time, builder.message_end_time,
                           len(chunk_data), crc, len(name), name, len(compressed))
        records = self._Writer__record_builder
        stream = self._Writer__stream
        self._Writer__flush()
        chunk_start_offset = stream.tell()
        # Chunk.write's record, straight to the stream (no copy of the data through the record builder)
        head = struct.pack("<BQ", int(Opcode.CHUNK), len(head) + len(compressed)) + head
        stream.write(head)
        stream.write(compressed)
        if self._Writer__enable_data_crcs:  # what Writer.__flush adds up for the data section
            self._Writer__data_section_crc = zlib.crc32(compressed, zlib.crc32(head, self._Writer__data_section_crc))
        chunk_index = _ChunkIndex(message_start_time=builder.message_start_time,
                                  message_end_time=builder.message_end_time, chunk_start_offset=chunk_start_offset,
                                  chunk_length=len(head) + len(compressed), message_index_offsets={},
                                  message_index_length=0, compression=compression, compressed_size=len(compressed),
                                  uncompressed_size=len(chunk_data))
        if self._Writer__index_types & IndexType.MESSAGE:
            block, order, starts = _message_indexes(self._index_parts)
            chunk_index.message_index_offsets = dict(zip(order.tolist(), (stream.tell() + starts).tolist(),
                                                         strict=True))
            records.write(block)
        self._index_parts = []
        chunk_index.message_index_length = records.count
        self._Writer__flush()
        self._Writer__chunk_indices.append(chunk_index)


def _message_records(headers: np.ndarray, body: np.ndarray, lengths: np.ndarray,
                     out: np.ndarray | None = None) -> np.ndarray:
    """Message records, each ``headers[i]`` (31 bytes) then its ``lengths[i]`` bytes of ``body``, end to end, as
    one uint8 array (``out``, of ``31 * len(lengths) + len(body)`` bytes, if given): run by run of equal lengths,
    a run copied as the two column blocks of a 2-D view (few runs in a fleet's messages), else by one scatter of
    the headers and one of the bodies (:func:`_message_records_oracle` is the join of the pieces)."""
    n = len(lengths)
    size = _MESSAGE_HEADER.itemsize
    if out is None:
        out = np.empty(size * n + len(body), dtype=np.uint8)
    elif out.shape != (size * n + len(body),):
        raise ValueError(f"out has {out.shape} bytes for {size * n + len(body)}")
    if not n:
        return out
    cuts = np.flatnonzero(np.diff(lengths)) + 1
    if len(cuts) < 32 or len(cuts) * 8 < n:
        bounds = [0, *cuts.tolist(), n]
        run_lengths = lengths[bounds[:-1]]
        run_sizes = np.diff(bounds)
        body_at = [0, *np.cumsum(run_sizes * run_lengths).tolist()]
        record_at = [0, *np.cumsum(run_sizes * (size + run_lengths)).tolist()]
        for r, length in enumerate(run_lengths.tolist()):
            a, b = bounds[r], bounds[r + 1]
            rows = out[record_at[r]:record_at[r + 1]].reshape(b - a, size + length)
            rows[:, :size] = headers[a:b]
            rows[:, size:] = body[body_at[r]:body_at[r + 1]].reshape(b - a, length)
        return out
    record_starts = np.concatenate([[0], np.cumsum(size + lengths)[:-1]])
    is_header = np.zeros(len(out), dtype=bool)
    header_at = (record_starts[:, None] + np.arange(size)).reshape(-1)
    is_header[header_at] = True
    out[header_at] = headers.reshape(-1)
    out[~is_header] = body
    return out


def _write_records(buffer: io.BytesIO, headers: np.ndarray, body: np.ndarray, lengths: np.ndarray) -> None:
    """Append :func:`_message_records` to ``buffer`` (at its end), built in the buffer's own memory: the buffer
    grows by the records' size first (zero-filled), then they are written into it through ``getbuffer``, with
    no array of their own to allocate and copy over."""
    start = buffer.tell()
    total = _MESSAGE_HEADER.itemsize * len(lengths) + len(body)
    if not total:
        return
    buffer.seek(start + total - 1)
    buffer.write(b"\0")
    view = buffer.getbuffer()
    try:
        target = np.frombuffer(view, dtype=np.uint8, count=total, offset=start)
        _message_records(headers, body, lengths, out=target)
    finally:
        target = None  # noqa: F841 (the array's hold on the view goes before the view is released)
        view.release()


def _message_records_oracle(headers: np.ndarray, body: np.ndarray, lengths: np.ndarray) -> bytes:
    """:func:`_message_records` one message at a time."""
    parts, at = [], 0
    for header, length in zip(headers, lengths.tolist(), strict=True):
        parts += [header.tobytes(), body[at:at + length].tobytes()]
        at += length
    return b"".join(parts)


_SINGLE_INDEX = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("records", "<u4"),
                          ("log_time", "<u8"), ("offset", "<u8")])  # a MessageIndex record of one message


def _message_indexes(parts: list[tuple[np.ndarray, int, np.ndarray]]) -> tuple[bytes, np.ndarray, np.ndarray]:
    """A chunk's MessageIndex records as ``ChunkBuilder`` makes them: one per channel, in order of the channel's
    first message, each with its messages' (log time, offset) in order. Returns the bytes, the channels in
    order and where each record starts in the bytes.

    The common case of a fleet's chunk, every channel with one message in it, is one structured array of
    one-message records in message order; any other goes to :func:`_message_indexes_general` (which gives the
    same for that case too: the tests compare them)."""
    channels = np.concatenate([c for c, _, _ in parts])
    if len(channels) == 0 or int(np.bincount(channels).max()) > 1:
        return _message_indexes_general(parts)
    records = np.empty(len(channels), dtype=_SINGLE_INDEX)
    records["opcode"] = int(Opcode.MESSAGE_INDEX)
    records["length"] = 6 + 16
    records["channel"] = channels
    records["records"] = 16
    records["log_time"] = np.concatenate([np.full(len(c), t, dtype=np.int64) for c, t, _ in parts])
    records["offset"] = np.concatenate([o for _, _, o in parts])
    return records.tobytes(), channels, _SINGLE_INDEX.itemsize * np.arange(len(channels), dtype=np.int64)


def _message_indexes_general(parts: list[tuple[np.ndarray, int, np.ndarray]]) -> tuple[bytes, np.ndarray,
                                                                                         np.ndarray]:
    """:func:`_message_indexes` of any chunk (channels with several messages, in any order)."""
    channels = np.concatenate([c for c, _, _ in parts])
    times = np.concatenate([np.full(len(c), t, dtype=np.int64) for c, t, _ in parts])
    offsets = np.concatenate([o for _, _, o in parts])
    unique, first, inverse, counts = np.unique(channels, return_index=True, return_inverse=True, return_counts=True)
    by_first = np.argsort(first, kind="stable")
    order = unique[by_first]  # channels in order of first appearance
    rank = np.empty(len(unique), dtype=np.int64)
    rank[by_first] = np.arange(len(unique))
    message_rank = rank[inverse.reshape(-1)]
    sorted_messages = np.argsort(message_rank, kind="stable")  # grouped by channel, in order within a channel
    counts = counts[by_first]
    sizes = 15 + 16 * counts
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    out = np.zeros(int(sizes.sum()), dtype=np.uint8)
    header = np.empty(len(order), dtype=_INDEX_HEADER)
    header["opcode"] = int(Opcode.MESSAGE_INDEX)
    header["length"] = 6 + 16 * counts
    header["channel"] = order
    header["records"] = 16 * counts
    out[(starts[:, None] + np.arange(15)).reshape(-1)] = header.view(np.uint8).reshape(-1)
    record = np.empty(len(channels), dtype=_INDEX_RECORD)
    record["log_time"] = times[sorted_messages]
    record["offset"] = offsets[sorted_messages]
    group_start = np.repeat(starts + 15, counts)
    within = np.arange(len(channels)) - np.repeat(np.cumsum(counts) - counts, counts)
    at = group_start + 16 * within
    out[(at[:, None] + np.arange(16)).reshape(-1)] = record.view(np.uint8).reshape(-1)
    return out.tobytes(), order, starts


@dataclasses.dataclass(frozen=True)
class _Group:
    """Queue items held by the caller (``BagWriter(hold_items=K)``), handed over as one."""

    items: list[Any]


@dataclasses.dataclass(frozen=True)
class _Register:
    topic: str
    type_name: str
    qos: Any
    type_hash: str | None


class BagWriter:
    """A rosbag2 bag directory (MCAP storage) written by a background thread.

    ``write`` only enqueues (bounded by ``queue_size`` messages); a message that finds the queue full
    is dropped and counted in :attr:`dropped`. :meth:`close` flushes, finalises the MCAP file (summary,
    footer) and writes ``metadata.yaml``; it is idempotent, runs at interpreter exit if not called, and
    may be called from a signal handler. ``flush_interval_s`` bounds how long a written message waits in
    memory before its chunk goes to the file. ``compression`` is the MCAP chunk compression:
    ``"none"`` (rosbag2's default), ``"zstd"`` or ``"lz4"``.

    ``hold_items`` K > 1: the caller keeps its queue items (declarations, messages, batches) and hands them
    to the thread K at a time (:meth:`hand_over` hands over what is held, :meth:`close` does too): one wake-up
    of the writer thread, and one hand-over of the GIL, per K items instead of per item. The bag is the same.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        queue_size: int = 10_000,
        compression: str = "none",
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float | None = 1.0,
        custom_data: Mapping[str, str] | None = None,
        hold_items: int = 1,
    ) -> None:
        if queue_size < 1:
            raise ValueError("queue_size must be >= 1")
        if hold_items < 1:
            raise ValueError("hold_items must be >= 1")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(f"bag directory exists and is not empty: {self.path}")
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.metadata_path = self.path / "metadata.yaml"
        self.queue_size = int(queue_size)
        self.flush_interval_s = flush_interval_s
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.error: BaseException | None = None  # first failure of the writer thread, if any

        self._stream = open(self.mcap_path, "wb")  # closed by _finalize
        self._mcap = BulkMcapWriter(self._stream, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._mcap.start(profile="ros2", library=f"fishuav_msgs_py.recording; {LIBRARY_IDENTIFIER}")

        self._queue: queue.SimpleQueue = queue.SimpleQueue()  # put() is reentrant: safe in signal handlers
        self.hold_items = int(hold_items)
        self._held: list[Any] = []
        self._known_topics: set[str] = set()  # topics announced to the thread (caller side)
        self._topics: dict[tuple[str, str], _Topic] = {}  # writer-thread side
        self._message_counts = np.zeros(64, dtype=np.int64)  # per _Topic.slot: its messages (= its last sequence)
        self._batch_topics: dict[tuple[str, tuple[str, ...]], tuple[list[_Topic], np.ndarray, np.ndarray, bool]] = {}
        self._declared_lists: set[tuple[str, ...]] = set()  # topic lists of write_many/write_packed all declared
        self._schemas: dict[str, int] = {}
        self._dropped: dict[str, int] = {}
        self._drop_lock = threading.Lock()
        self._min_time: int | None = None
        self._max_time: int | None = None
        self._closing = False
        self._closer: int | None = None  # ident of the thread inside close(), to spot re-entry
        self._finalized = threading.Event()
        self._finalize_lock = threading.Lock()
        self._failed = False
        self._written = 0  # messages in the bag so far (writer thread)
        self._thread = threading.Thread(target=self._run, name=f"BagWriter[{self.path.name}]", daemon=True)
        self._thread.start()
        atexit.register(self._atexit_close)

    # -- caller side ---------------------------------------------------------------------------

    def add_topic(self, topic: str, type_name: str, qos: Any = None, *, type_hash: str | None = None) -> None:
        """Declare ``topic`` (so it is in the bag even with no message) with its offered QoS profile(s).

        ``qos`` is an rclpy ``QoSProfile``, a list of them (one per publisher) or None. The first
        declaration of a topic wins; ``write`` declares undeclared topics itself. ``type_hash`` overrides
        the RIHS01 hash looked up from the interface files.
        """
        if self._closing or topic in self._known_topics:
            return
        self._known_topics.add(topic)
        self._put(_Register(topic, normalize_type_name(type_name), qos, type_hash))

    def write(
        self,
        topic: str,
        type_name: str,
        cdr_bytes: bytes,
        log_time_ns: int | None = None,
        qos: Any = None,
        *,
        publish_time_ns: int | None = None,
    ) -> bool:
        """Queue one CDR-serialised message; never blocks. False if it was dropped (queue full or closed).

        ``log_time_ns`` is the message's (simulated) time; None means now (wall clock).
        ``publish_time_ns`` defaults to ``log_time_ns``. ``qos`` is used only when this call declares the
        topic (see :meth:`add_topic`).
        """
        if self._closing:  # closed (or closing): the run is over, nothing more goes in
            return False
        if self._failed:
            self._count_drop(topic)
            return False
        if topic not in self._known_topics:
            self.add_topic(topic, type_name, qos)
        if self._queue.qsize() >= self.queue_size:
            self._count_drop(topic)
            return False
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        publish_time = log_time if publish_time_ns is None else int(publish_time_ns)
        data = cdr_bytes if isinstance(cdr_bytes, bytes) else bytes(cdr_bytes)
        self._put((topic, normalize_type_name(type_name), data, log_time, publish_time))
        return True

    def write_many(self, topics: Sequence[str], type_name: str, data: Sequence[bytes], log_time_ns: int,
                   qos: Any = None, *, publish_time_ns: int | None = None) -> bool:
        """Queue messages of one type and one time, ``data[i]`` on ``topics[i]``, as one item; never blocks.

        The bag holds what ``write`` of each message in order would give it (the same records, sequence numbers,
        counts); the writer thread adds them with :meth:`BulkMcapWriter.add_messages`. A full queue (or a closed
        or failed writer) drops the whole batch (False; each message counted in :attr:`dropped`).
        """
        if len(topics) != len(data):
            raise ValueError(f"{len(topics)} topics for {len(data)} messages")
        admitted = self._admit_batch(topics, type_name, qos, log_time_ns, publish_time_ns)
        if isinstance(admitted, bool):
            return admitted
        names, type_name, log_time, publish_time = admitted
        data = [d if isinstance(d, bytes) else bytes(d) for d in data]
        self._put(_Batch(names, type_name, data, log_time, publish_time))
        return True

    def _admit_batch(self, topics: Sequence[str], type_name: str, qos: Any, log_time_ns: int,
                     publish_time_ns: int | None) -> tuple[tuple[str, ...], str, int, int] | bool:
        """A batch's topics (declared), type name and times if it is to be queued; else the call's answer: True for
        no messages, False for a closed, failed or full writer (each message counted in :attr:`dropped`)."""
        if self._closing or not len(topics):
            return not len(topics)
        if self._failed or self._queue.qsize() >= self.queue_size:
            for topic in topics:
                self._count_drop(topic)
            return False
        type_name = normalize_type_name(type_name)
        names = self._declare_all(topics, type_name, qos)
        log_time = int(log_time_ns)
        return names, type_name, log_time, log_time if publish_time_ns is None else int(publish_time_ns)

    def _declare_all(self, topics: Sequence[str], type_name: str, qos: Any) -> tuple[str, ...]:
        """Declare the topics of a batch not declared yet (a list seen before is skipped whole); the topics as a
        tuple (the queue item's own copy, and the writer thread's cache key)."""
        names = tuple(topics)
        if names not in self._declared_lists:
            known = self._known_topics
            for topic in names:
                if topic not in known:
                    self.add_topic(topic, type_name, qos)
            if len(self._declared_lists) >= 256:
                self._declared_lists.clear()
            self._declared_lists.add(names)
        return names

    def write_packed(self, topics: Sequence[str], type_name: str, blob: bytes, lengths: np.ndarray,
                     log_time_ns: int, qos: Any = None, *, publish_time_ns: int | None = None) -> bool:
        """:meth:`write_many` of messages laid end to end in ``blob``: message i is the ``lengths[i]`` bytes after
        the first ``lengths[:i].sum()`` (``sum(lengths) == len(blob)``). The same bag as ``write_many`` of the
        split messages (:meth:`_write_packed_oracle`), queued as one item that the writer thread adds with
        :meth:`BulkMcapWriter.add_packed`; the bulk encoders (:mod:`fishuav_msgs_py.cdr`) make one blob a step."""
        lengths = np.array(lengths, dtype=np.int64).reshape(-1)  # a copy: the caller may reuse its array
        if len(lengths) != len(topics):
            raise ValueError(f"{len(topics)} topics for {len(lengths)} message lengths")
        if int(lengths.sum()) != len(blob) or (lengths < 0).any():
            raise ValueError(f"message lengths add up to {int(lengths.sum())} bytes, the blob has {len(blob)}")
        admitted = self._admit_batch(topics, type_name, qos, log_time_ns, publish_time_ns)
        if isinstance(admitted, bool):
            return admitted
        names, type_name, log_time, publish_time = admitted
        data = blob if isinstance(blob, bytes) else bytes(blob)
        self._put(_PackedBatch(names, type_name, data, lengths, log_time, publish_time))
        return True

    def _write_packed_oracle(self, topics: Sequence[str], type_name: str, blob: bytes, lengths: np.ndarray,
                             log_time_ns: int, qos: Any = None, *, publish_time_ns: int | None = None) -> bool:
        """:meth:`write_packed` as :meth:`write_many` of the messages split out of ``blob`` (the tests' oracle)."""
        lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
        if len(lengths) != len(topics):
            raise ValueError(f"{len(topics)} topics for {len(lengths)} message lengths")
        if int(lengths.sum()) != len(blob) or (lengths < 0).any():
            raise ValueError(f"message lengths add up to {int(lengths.sum())} bytes, the blob has {len(blob)}")
        ends = np.cumsum(lengths).tolist()
        starts = [0, *ends[:-1]][:len(ends)]  # (no messages: no starts either)
        data = bytes(blob)
        return self.write_many(topics, type_name, [data[a:b] for a, b in zip(starts, ends, strict=True)],
                               log_time_ns, qos, publish_time_ns=publish_time_ns)

    def _put(self, item: Any) -> None:
        if self.hold_items == 1:
            self._queue.put(item)
            return
        self._held.append(item)
        if len(self._held) >= self.hold_items:
            self.hand_over()

    def hand_over(self) -> None:
        """Give the writer thread the items held by ``hold_items`` (nothing to do without)."""
        held, self._held = self._held, []
        if held:
            self._queue.put(_Group(held))

    def _count_drop(self, topic: str) -> None:
        with self._drop_lock:
            self._dropped[topic] = self._dropped.get(topic, 0) + 1

    @property
    def closed(self) -> bool:
        """True once the bag is finalised (MCAP footer and metadata.yaml written)."""
        return self._finalized.is_set()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written to the bag per topic (final after :meth:`close`)."""
        out: dict[str, int] = {}
        infos = list(self._topics.values())
        counts = self._message_counts  # read after the topics: it has grown to hold every slot of theirs
        for info in infos:
            out[info.name] = out.get(info.name, 0) + int(counts[info.slot])
        return out

    @property
    def message_count(self) -> int:
        """Messages written to the bag so far (the sum of :attr:`counts`)."""
        return self._written

    @property
    def dropped(self) -> dict[str, int]:
        """Messages not written per topic: the queue was full, or the writer failed."""
        return dict(self._dropped)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def close(self, timeout: float | None = 30.0) -> None:
        """Flush the queue, finalise the MCAP file and write metadata.yaml. Idempotent.

        Safe from a signal handler: it enqueues a stop marker (reentrant ``SimpleQueue.put``) and joins
        the writer thread, which does the finalising; if called again while a close on the same thread is
        in progress (a signal arriving during close) it returns at once and the outer call completes.
        """
        if self._finalized.is_set():
            return
        me = threading.get_ident()
        if self._closer == me:
            return
        previous, self._closer = self._closer, me
        try:
            self._closing = True
            self.hand_over()
            if self._thread.is_alive() and self._thread.ident != me:
                self._queue.put(_STOP)
                self._thread.join(timeout)
                if self._thread.is_alive():
                    LOG.error("bag writer %s did not finish within %s s", self.path, timeout)
                    return
            if not self._finalized.is_set():  # the thread died or never ran: finalise here
                self._drain()
                self._finalize()
            with contextlib.suppress(Exception):
                atexit.unregister(self._atexit_close)
        finally:
            self._closer = previous

    def _atexit_close(self) -> None:
        try:
            self.close()
        except Exception:  # never raise at interpreter exit
            LOG.exception("closing bag %s at exit failed", self.path)

    def close_on_signals(self, signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        """Install handlers (main thread only) that close this bag, then run the previous handler.

        The previous Python-level handler is chained (SIGINT's default raises KeyboardInterrupt; a
        default SIGTERM re-kills the process after the bag is closed). Note ``signal.signal`` replaces
        a C-level handler, e.g. rclpy's: call this before ``rclpy.init`` so rclpy chains to it.
        """
        for signum in signals:
            previous = signal.getsignal(signum)

            def handler(num: int, frame: Any, _previous: Any = previous) -> None:
                self.close()
                if callable(_previous):
                    _previous(num, frame)
                elif _previous == signal.SIG_DFL:
                    signal.signal(num, signal.SIG_DFL)
                    os.kill(os.getpid(), num)

            signal.signal(signum, handler)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writer thread -------------------------------------------------------------------------

    def _run(self) -> None:
        last_flush = time.monotonic()
        dirty = False
        try:
            while True:
                try:
                    item = self._queue.get(timeout=self.flush_interval_s)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    dirty |= self._handle(item)
                if dirty and self.flush_interval_s is not None and not self._failed:
                    now = time.monotonic()
                    if now - last_flush >= self.flush_interval_s:
                        self._mcap.flush()
                        last_flush, dirty = now, False
            self._drain()
        except BaseException as exc:  # keep the bag finalisable whatever happened
            self._fail(exc)
            self._drain()
        finally:
            self._finalize()

    def _drain(self) -> None:
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not _STOP:
                self._handle(item)

    def _fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
            LOG.error("bag writer %s failed: %r; further messages are dropped", self.path, exc)
        self._failed = True

    def _handle(self, item: Any) -> bool:
        """Write one queued item; True if a message went into the current chunk."""
        if isinstance(item, _Batch | _PackedBatch):
            return self._handle_batch(item)
        if isinstance(item, _Group):
            dirty = False
            for inner in item.items:
                dirty |= self._handle(inner)
            return dirty
        if isinstance(item, _Register):
            if not self._failed:
                try:
                    self._register(item.topic, item.type_name, item.qos, item.type_hash)
                except Exception as exc:
                    self._fail(exc)
            return False
        topic, type_name, data, log_time, publish_time = item
        if self._failed:
            self._count_drop(topic)
            return False
        try:
            info = self._register(topic, type_name, None, None)
            sequence = int(self._message_counts[info.slot]) + 1
            self._message_counts[info.slot] = sequence
            self._mcap.add_message(info.channel_id, log_time, data, publish_time, sequence=sequence)
        except Exception as exc:
            self._fail(exc)
            self._count_drop(topic)
            return False
        self._written += 1
        self._min_time = log_time if self._min_time is None else min(self._min_time, log_time)
        self._max_time = log_time if self._max_time is None else max(self._max_time, log_time)
        return True

    def _handle_batch(self, batch: _Batch | _PackedBatch) -> bool:
        """Write one :class:`_Batch` or :class:`_PackedBatch`; True if it went into the current chunk."""
        if self._failed:
            for topic in batch.topics:
                self._count_drop(topic)
            return False
        try:
            infos, channel_ids, slots, distinct = self._batch_channels(batch.topics, batch.type_name)
            counts = self._message_counts
            if distinct:
                sequences = counts[slots] + 1
                counts[slots] = sequences
            else:  # a topic twice in the batch: its sequence numbers go up message by message
                sequences = np.empty(len(slots), dtype=np.int64)
                for i, slot in enumerate(slots.tolist()):
                    counts[slot] += 1
                    sequences[i] = counts[slot]
            if isinstance(batch, _PackedBatch):
                self._mcap.add_packed(channel_ids, batch.log_time, batch.blob, batch.lengths, sequences,
                                      batch.publish_time)
            else:
                self._mcap.add_messages(channel_ids, batch.log_time, batch.data, sequences, batch.publish_time)
        except Exception as exc:
            self._fail(exc)
            for topic in batch.topics:
                self._count_drop(topic)
            return False
        self._written += len(infos)
        log_time = batch.log_time
        self._min_time = log_time if self._min_time is None else min(self._min_time, log_time)
        self._max_time = log_time if self._max_time is None else max(self._max_time, log_time)
        return True

    def _batch_channels(self, topics: tuple[str, ...], type_name: str) -> tuple[list[_Topic], np.ndarray,
                                                                                np.ndarray, bool]:
        """The topics of a batch (registered in order if new), their channel ids and count slots as arrays, and
        whether no topic is there twice: kept per topic list, so a fleet's step after step costs one lookup."""
        key = (type_name, topics)
        entry = self._batch_topics.get(key)
        if entry is None:
            infos = [self._register(topic, type_name, None, None) for topic in topics]
            slots = np.array([info.slot for info in infos], dtype=np.int64)
            channel_ids = np.array([info.channel_id for info in infos], dtype=np.int64)
            entry = (infos, channel_ids, slots, len(set(slots.tolist())) == len(slots))
            if len(self._batch_topics) >= 256:
                self._batch_topics.clear()
            self._batch_topics[key] = entry
        return entry

    def _register(self, topic: str, type_name: str, qos: Any, type_hash: str | None) -> _Topic:
        key = (topic, type_name)
        info = self._topics.get(key)
        if info is not None:
            return info
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            try:
                definition = message_definition(type_name)
            except (DefinitionNotFoundError, ValueError, OSError, RecursionError) as exc:
                LOG.warning("no message definition for %s (%s): schema left empty", type_name, exc)
                definition = ""
            schema_id = self._mcap.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=definition.encode("utf-8")
            )
            self._schemas[type_name] = schema_id
        info = _Topic(
            name=topic,
            type_name=type_name,
            qos=_qos_list(qos),
            type_hash=type_description_hash(type_name) if type_hash is None else type_hash,
            slot=len(self._topics),
        )
        if info.slot >= len(self._message_counts):
            self._message_counts = np.concatenate([self._message_counts, np.zeros_like(self._message_counts)])
        info.channel_id = self._mcap.register_channel(
            topic=topic,
            message_encoding=SERIALIZATION_FORMAT,
            schema_id=schema_id,
            metadata={
                "offered_qos_profiles": qos_profiles_yaml(info.qos),
                "topic_type_hash": info.type_hash,
            },
        )
        self._topics[key] = info
        return info

    def _bag_information(self) -> dict[str, Any]:
        start = self._min_time or 0
        duration = 0 if self._min_time is None else self._max_time - self._min_time
        counts = self._message_counts
        count = sum(int(counts[t.slot]) for t in self._topics.values())
        custom = dict(self.custom_data)
        dropped = self.dropped
        custom["dropped_messages"] = str(sum(dropped.values()))
        if dropped:
            custom["dropped_messages_per_topic"] = json.dumps(dropped, sort_keys=True)
        return {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type_name,
                        "serialization_format": SERIALIZATION_FORMAT,
                        "offered_qos_profiles": t.qos,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": int(counts[t.slot]),
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.mcap_path.name],
            "files": [
                {
                    "path": self.mcap_path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": custom or None,
            "ros_distro": ROS_DISTRO,
        }

    def _finalize(self) -> None:
        with self._finalize_lock:
            if self._finalized.is_set():
                return
            try:
                info = self._bag_information()
                if not self._stream.closed:
                    try:
                        self._mcap.add_metadata("rosbag2", {"serialized_metadata": dump_bag_information(info)})
                        self._mcap.finish()
                        self._stream.flush()
                        os.fsync(self._stream.fileno())
                    finally:
                        self._stream.close()
                tmp = self.metadata_path.with_suffix(".yaml.tmp")
                tmp.write_text(dump_bag_information(info, "rosbag2_bagfile_information"), encoding="utf-8")
                tmp.replace(self.metadata_path)
                if self.dropped_total:
                    LOG.warning("bag %s: %d messages dropped %s", self.path, self.dropped_total, self.dropped)
            except Exception as exc:
                self._fail(exc)
                LOG.exception("finalising bag %s failed", self.path)
            finally:
                self._finalized.set()


# ----------------------------------------------------------------------------------------------
# the recorder

StampSource = str | Callable[[str, type, bytes], int | None]
_TIME_FIELD_TYPES = ("std_msgs/Header", "builtin_interfaces/Time")


def _cdr_time_at_start(data: bytes) -> int | None:
    """Time (ns) of a message whose first field is a Header or a Time: ``sec``/``nanosec`` at offset 4."""
    if len(data) < 12 or data[0] != 0:
        return None
    if data[1] == 1:
        sec, nanosec = struct.unpack_from("<iI", data, 4)
    elif data[1] == 0:
        sec, nanosec = struct.unpack_from(">iI", data, 4)
    else:  # other encapsulations (XCDR2, parameter lists): let the caller deserialise
        return None
    return sec * 1_000_000_000 + nanosec


def _stamp_reader(msg_class: type) -> Callable[[bytes], int | None] | None:
    """Reader of the message's own time (header stamp, or ``Clock.clock``); None if it has none."""
    from rclpy.serialization import deserialize_message

    fields = list(msg_class.get_fields_and_field_types().items())
    if not fields:
        return None
    first_name, first_type = fields[0]
    if first_type in _TIME_FIELD_TYPES:

        def fast(data: bytes) -> int | None:
            ns = _cdr_time_at_start(data)
            if ns is not None:
                return ns
            value = getattr(deserialize_message(data, msg_class), first_name)
            stamp = value.stamp if first_type == "std_msgs/Header" else value
            return stamp.sec * 1_000_000_000 + stamp.nanosec

        return fast
    header = next((name for name, typ in fields if typ == "std_msgs/Header"), None)
    if header is None:
        return None

    def slow(data: bytes) -> int | None:
        stamp = getattr(deserialize_message(data, msg_class), header).stamp
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    return slow


def adapt_request_to_offers(endpoints: Sequence[Any], depth: int = 10) -> Any:
    """Subscription QoS compatible with every publisher (rosbag2's rule): reliable / transient local
    only if all publishers offer it."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profiles = [e.qos_profile for e in endpoints]
    reliable = bool(profiles) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = bool(profiles) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable or not profiles else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class Recorder:
    """Record topics of ``node`` into ``writer`` through ``raw=True`` subscriptions (bytes kept as received).

    ``topics``: ``(name, msg_class)`` or ``(name, msg_class, qos)`` entries. With a QoS the subscription
    uses its reliability and durability (give the publishers' profile, e.g. ``qos.STATUS_QOS`` for a
    transient-local topic) and the bag records it as the offered profile. Without one the request is
    adapted to the publishers discovered so far (reliable volatile if none), and their offered profiles
    are recorded. ``topics=None`` records every topic the graph shows (except ``exclude``): call
    :meth:`discover` again, or pass ``discovery_period_s``, to pick up topics that appear later.

    ``stamp_source`` sets each message's log time: ``"auto"`` (default) = the message's own stamp
    (``header.stamp``, or the ``Time`` first field of e.g. ``rosgraph_msgs/Clock``), else the node's
    clock (simulated with ``use_sim_time``); ``"clock"`` = always the node's clock; ``"receive"`` = wall
    time at the callback; or a callable ``(topic, msg_class, data) -> ns | None`` (None: the node clock).
    The subscription depth is ``max(depth, qos.depth)`` so a slow executor loses nothing.
    """

    def __init__(
        self,
        node: Any,
        writer: BagWriter,
        topics: Sequence[tuple[Any, ...]] | None = None,
        stamp_source: StampSource = "auto",
        *,
        depth: int = 100,
        exclude: Iterable[str] = ("/rosout", "/parameter_events"),
        discovery_period_s: float | None = None,
        callback_group: Any = None,
    ) -> None:
        if not callable(stamp_source) and stamp_source not in ("auto", "clock", "receive"):
            raise ValueError(f"stamp_source must be 'auto', 'clock', 'receive' or a callable, got {stamp_source!r}")
        self.node = node
        self.writer = writer
        self.stamp_source = stamp_source
        self.depth = int(depth)
        self.exclude = set(exclude)
        self.callback_group = callback_group
        self.received: dict[str, int] = {}
        self._subscriptions: dict[str, Any] = {}
        self._timer = None
        if topics is None:
            self.discover()
            if discovery_period_s:
                from rclpy.clock import Clock, ClockType

                self._timer = node.create_timer(
                    discovery_period_s, self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME)
                )
        else:
            for entry in topics:
                name, msg_class, *rest = entry
                self.add(name, msg_class, rest[0] if rest else None)

    @property
    def topics(self) -> list[str]:
        """Resolved names of the recorded topics."""
        return list(self._subscriptions)

    def add(self, topic: str, msg_class: type, qos: Any = None) -> str:
        """Subscribe to one more topic (see the class doc for ``qos``); returns its resolved name."""
        from rclpy.qos import QoSProfile

        name = self.node.resolve_topic_name(topic)
        if name in self._subscriptions:
            return name
        type_name = type_name_of(msg_class)
        if qos is None:
            endpoints = [e for e in self.node.get_publishers_info_by_topic(name)]
            request = adapt_request_to_offers(endpoints, self.depth)
            offered = [e.qos_profile for e in endpoints] or [request]
            hashes = {str(e.topic_type_hash) for e in endpoints} - {"INVALID"}
            type_hash = hashes.pop() if len(hashes) == 1 else None
        else:
            request = QoSProfile(
                history=qos.history,
                depth=max(self.depth, int(qos.depth)),
                reliability=qos.reliability,
                durability=qos.durability,
                deadline=qos.deadline,
                lifespan=qos.lifespan,
                liveliness=qos.liveliness,
                liveliness_lease_duration=qos.liveliness_lease_duration,
                avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
            )
            offered, type_hash = [qos], None
        self.writer.add_topic(name, type_name, offered, type_hash=type_hash)
        self.received[name] = 0
        callback = self._make_callback(name, type_name, msg_class)
        self._subscriptions[name] = self.node.create_subscription(
            msg_class, topic, callback, request, raw=True, callback_group=self.callback_group
        )
        return name

    def discover(self) -> list[str]:
        """Subscribe to graph topics not yet recorded (``topics=None`` mode); returns the new names."""
        added = []
        for name, types in self.node.get_topic_names_and_types():
            if name in self._subscriptions or name in self.exclude or not types:
                continue
            if not self.node.get_publishers_info_by_topic(name):
                continue
            try:
                msg_class = import_message_class(types[0])
            except (ImportError, AttributeError, ValueError):
                LOG.warning("cannot record %s: type %s not importable", name, types[0])
                self.exclude.add(name)
                continue
            added.append(self.add(name, msg_class))
        return added

    def _make_callback(self, name: str, type_name: str, msg_class: type) -> Callable[[bytes], None]:
        writer, clock = self.writer, self.node.get_clock()
        source = self.stamp_source
        received = self.received
        if callable(source):

            def stamp(data: bytes) -> int:
                ns = source(name, msg_class, data)
                return clock.now().nanoseconds if ns is None else int(ns)

        elif source == "receive":

            def stamp(data: bytes) -> int:
                return time.time_ns()

        else:
            reader = _stamp_reader(msg_class) if source == "auto" else None

            def stamp(data: bytes) -> int:
                if reader is not None:
                    try:
                        ns = reader(data)
                    except Exception:  # a malformed message still gets recorded
                        ns = None
                    if ns is not None:
                        return ns
                return clock.now().nanoseconds

        def callback(data: bytes) -> None:
            received[name] += 1
            writer.write(name, type_name, data, stamp(data))

        return callback

    def destroy(self) -> None:
        """Destroy the subscriptions (and discovery timer); the node and the writer stay open."""
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        for sub in self._subscriptions.values():
            self.node.destroy_subscription(sub)
        self._subscriptions.clear()
