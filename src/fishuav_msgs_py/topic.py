"""``python -m fishuav_msgs_py.topic``: a small ``ros2 topic`` for venvs without ros2cli.

Verbs (output shaped like ``ros2 topic``)::

    list [-t] [--include-hidden-topics] [--spin-time S]
    info TOPIC [-v] [--spin-time S]
    echo TOPIC [--once] [--no-arr] [--full-length] [--timeout S]
    hz TOPIC [--window N] [--duration S] [--timeout S]
    graph [--out graph.svg] [--group] [--spin-time S]    # the live node graph drawn, rqt_graph style

Run it with the ``ROS_DOMAIN_ID`` (and ``ROS_AUTOMATIC_DISCOVERY_RANGE``) of the graph to inspect, e.g. a
``python -m fishuav_swarm.run`` in another shell. When that run uses a discovery server (``--discovery
server``, see :mod:`fishuav_msgs_py.discovery`) the tool finds it on the domain's port and joins it as a super
client, saying so on stderr; an explicit ``ROS_DISCOVERY_SERVER`` is used as it is. It uses its own rclpy
context and a hidden node ``_fishuav_topic_<pid>`` without parameter services or rosout. ``list`` and ``info``
answer after ``--spin-time`` seconds of discovery (default 3.5: Fast DDS can take up to its 3 s announcement
period to discover a peer; pass ``--spin-time 1`` for a quick, possibly partial look).

``echo`` and ``hz`` wait up to ``--timeout`` seconds for a publisher, take the topic's type from it, import the
message class and subscribe with a QoS matched to the publishers (reliable only if all publishers are reliable,
transient local only if all are; depth 10; ``hz`` always volatile so a latched history does not count as
traffic). ``echo`` prints every message as YAML followed by ``---``; arrays, byte strings and strings longer than
128 elements are cut with ``'...'`` unless ``--full-length``; ``--no-arr`` replaces arrays by their type and
length. ``hz`` prints the receive rate once a second like ``ros2 topic hz``.

Exit codes: 0 ok, 1 unknown topic (not in the graph / no publisher within the timeout, or its type cannot be
loaded; with ``echo --once`` also no message within the timeout; with ``hz --duration`` fewer than two messages),
2 bad arguments, 130 interrupted (Ctrl-C / SIGTERM).
"""

from __future__ import annotations

import argparse
import array
import importlib
import math
import os
import re
import signal
import sys
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Sequence, Sized
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import yaml

from fishuav_msgs_py import discovery
from fishuav_msgs_py.interrupt import DeferredSignals

DEFAULT_TRUNCATE_LENGTH = 128  # ros2 topic echo --truncate-length default
DEFAULT_WINDOW = 10000  # ros2 topic hz --window default
DEFAULT_SPIN_TIME = 3.5  # s of discovery before list / info answer: a Fast DDS participant announces itself
# every 3 s and a new one sometimes only learns of a peer from that periodic announcement (measured on localhost:
# half the peers in ~0.1 s, the rest up to 3.2 s), so a shorter wait can list a partial graph
DEFAULT_TIMEOUT = 5.0  # s echo / hz wait for a publisher
DEFAULT_DEPTH = 10
NODE_PREFIX = "_fishuav_topic_"
NODE_NAME_WAIT = 2.0  # s info -v waits for endpoints' node names (they arrive after the endpoints)
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's node name of an endpoint whose participant info is not in yet

try:  # the real thing when a ROS install provides it (not in the PyPI wheels)
    from rosidl_runtime_py import message_to_yaml as _ros_message_to_yaml
except ImportError:  # pragma: no cover - depends on the environment
    _ros_message_to_yaml = None
try:
    from rosidl_runtime_py.utilities import get_message as _ros_get_message
except ImportError:  # pragma: no cover - depends on the environment
    _ros_get_message = None


class TopicError(RuntimeError):
    """The topic cannot be inspected (unknown, no publisher, no message, type not loadable): exit 1."""


# ---------------------------------------------------------------------------------------------------------------
# message -> YAML (the rosidl_runtime_py.convert equivalent)

_ARRAY_TYPE = re.compile(r"^(?P<elem>.+)\[(?P<size>\d+)\]$")
_SEQUENCE_TYPE = re.compile(r"^sequence<(?P<elem>.+?)(?:, ?(?P<max>\d+))?>$")


def _element_type_name(elem: str) -> str:
    """``'std_msgs/MultiArrayDimension'`` -> ``'std_msgs/msg/MultiArrayDimension'``; ``'string<=8'`` -> ``'string'``."""
    elem = re.sub(r"<=\d+$", "", elem)
    if elem.count("/") == 1:
        package, name = elem.split("/")
        return f"{package}/msg/{name}"
    return elem


def _abbreviate_array(value: Sized, field_type: str) -> str:
    """What ``--no-arr`` prints instead of an array field, worded like rosidl_runtime_py."""
    m = _SEQUENCE_TYPE.match(field_type)
    if m:
        elem = _element_type_name(m["elem"])
        if m["max"] is not None:
            return f"<sequence type: {elem}[{m['max']}], length: {len(value)}>"
        return f"<sequence type: {elem}, length: {len(value)}>"
    m = _ARRAY_TYPE.match(field_type)
    if m:
        return f"<array type: {_element_type_name(m['elem'])}[{m['size']}]>"
    return "unknown"


def _convert_value(value: Any, *, field_type: str | None = None, truncate_length: int | None = None,
                   no_arr: bool = False) -> Any:
    if isinstance(value, bytes):
        cut = truncate_length is not None and len(value) > truncate_length
        text = "".join(chr(c) for c in (value[:truncate_length] if cut else value))
        return text + "..." if cut else text
    if isinstance(value, str):
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        if no_arr and field_type is not None:
            return _abbreviate_array(value, field_type)
        cut = truncate_length is not None and len(value) > truncate_length
        items = value[:truncate_length] if cut else value
        out = [_convert_value(v, truncate_length=truncate_length, no_arr=no_arr) for v in items]
        if cut:
            out.append("...")
        return out
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (bool, int, float)) or value is None:
        return value
    if hasattr(value, "get_fields_and_field_types"):
        return message_to_ordereddict(value, truncate_length=truncate_length, no_arr=no_arr)
    return str(value)


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False) -> OrderedDict:
    """A ROS message as an OrderedDict of plain values, fields in ``.msg`` order (as rosidl_runtime_py does)."""
    d: OrderedDict[str, Any] = OrderedDict()
    for name, field_type in msg.get_fields_and_field_types().items():
        d[name] = _convert_value(getattr(msg, name), field_type=field_type, truncate_length=truncate_length,
                                 no_arr=no_arr)
    return d


class _YamlDumper(yaml.SafeDumper):
    """SafeDumper that keeps OrderedDict order and tags it as a plain map (no global yaml state touched)."""


def _represent_ordereddict(dumper: yaml.SafeDumper, data: OrderedDict) -> yaml.nodes.MappingNode:
    items = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
    return yaml.nodes.MappingNode("tag:yaml.org,2002:map", items)


_YamlDumper.add_representer(OrderedDict, _represent_ordereddict)


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False) -> str:
    """A ROS message as block YAML, like ``rosidl_runtime_py.message_to_yaml`` (used when it is importable)."""
    if _ros_message_to_yaml is not None:  # pragma: no cover - depends on the environment
        return _ros_message_to_yaml(msg, truncate_length=truncate_length, no_arr=no_arr)
    return yaml.dump(message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr),
                     Dumper=_YamlDumper, allow_unicode=True, width=sys.maxsize, default_flow_style=False)


# ---------------------------------------------------------------------------------------------------------------
# names, types, QoS


def resolve_topic_name(topic: str) -> str:
    """Expand a topic name relative to ``/`` (``uav_0/odom`` -> ``/uav_0/odom``); ValueError if invalid."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    if not topic or topic.startswith("~"):
        raise ValueError(f"invalid topic name {topic!r}")
    try:
        full = expand_topic_name(topic, "fishuav_topic", "/")
        validate_full_topic_name(full)
    except (ValueError, InvalidTopicNameException) as e:
        raise ValueError(re.sub(r",? at /\S+:\d+$", "", str(e).strip())) from None
    return full


def get_message_class(type_name: str) -> type:
    """``'nav_msgs/msg/Odometry'`` (or ``'nav_msgs/Odometry'``) -> the Python message class; TopicError if not."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise TopicError(f"'{type_name}' is not a message type (pkg/msg/Type)")
    package, _, name = parts
    cls = None
    if _ros_get_message is not None:  # pragma: no cover - depends on the environment
        try:
            cls = _ros_get_message(f"{package}/msg/{name}")
        except (AttributeError, ModuleNotFoundError, ValueError):
            cls = None
    if cls is None:
        try:
            cls = getattr(importlib.import_module(f"{package}.msg"), name)
        except (ImportError, AttributeError) as e:
            raise TopicError(f"cannot load message type '{type_name}' in this Python environment ({e})") from None
    if not hasattr(cls, "get_fields_and_field_types"):
        raise TopicError(f"'{type_name}' did not import as a ROS message class")
    return cls


def qos_for_publishers(publishers: Sequence[Any], *, depth: int = DEFAULT_DEPTH, allow_transient_local: bool = True):
    """A subscription QoS every publisher in ``publishers`` (TopicEndpointInfo) serves, like ros2cli's choose_qos.

    Reliable only if all publishers are reliable, transient local only if all are (and ``allow_transient_local``);
    keep last ``depth``.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profiles = [p.qos_profile for p in publishers]
    reliable = bool(profiles) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in profiles)
    latched = allow_transient_local and bool(profiles) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


# ---------------------------------------------------------------------------------------------------------------
# node plumbing


def make_node(context: Any, name: str | None = None):
    """The inspector's node in ``context``: hidden name, no parameter services, no rosout."""
    from rclpy.node import Node

    return Node(name or f"{NODE_PREFIX}{os.getpid()}", context=context,
                start_parameter_services=False, enable_rosout=False)


def _executor_for(node: Any):
    """The node's executor, or a new SingleThreadedExecutor in its context with the node added."""
    from rclpy.executors import SingleThreadedExecutor

    executor = node.executor
    if executor is None:
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
    return executor


def spin_for(node: Any, seconds: float, until: Callable[[], bool] | None = None) -> None:
    """Spin the node's executor for ``seconds`` (or until ``until()`` is true), in short spin_once steps."""
    executor = _executor_for(node)
    deadline = time.monotonic() + seconds
    with DeferredSignals() as signals:
        while until is None or not until():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            signals.spin_once(executor, timeout_sec=min(0.05, remaining))


def wait_for_publishers(node: Any, topic: str, timeout: float) -> list:
    """Publishers (TopicEndpointInfo) of ``topic`` once at least one is discovered; TopicError after ``timeout``."""
    found: list = []

    def discovered() -> bool:
        found[:] = node.get_publishers_info_by_topic(topic)
        return bool(found)

    spin_for(node, timeout, until=discovered)
    if not found and not discovered():
        raise TopicError(f"no publisher on topic '{topic}' within {timeout:g} s (unknown topic, or another "
                         "ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE?)")
    return found


def _single_type(topic: str, publishers: Sequence[Any]) -> str:
    types = sorted({p.topic_type for p in publishers})
    if len(types) != 1:
        raise TopicError(f"topic '{topic}' has publishers of more than one type: [{', '.join(types)}]")
    return types[0]


# ---------------------------------------------------------------------------------------------------------------
# list / info


def list_topics(node: Any, *, spin_time: float = 0.0, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
    """Sorted ``(name, [types])`` of every topic in the graph after ``spin_time`` seconds of discovery.

    Hidden topics (a name token starting with ``_``) are left out unless ``include_hidden``, like ``ros2 topic
    list``.
    """
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

    spin_for(node, spin_time)
    return sorted((name, list(types)) for name, types in node.get_topic_names_and_types()
                  if include_hidden or not topic_or_service_is_hidden(name))


def format_topic_list(topics: Sequence[tuple[str, Sequence[str]]], *, show_types: bool = False) -> str:
    """``ros2 topic list [-t]`` text: one name a line, ``-t`` appends `` [pkg/msg/Type]``."""
    if show_types:
        return "\n".join(f"{name} [{', '.join(types)}]" for name, types in topics)
    return "\n".join(name for name, _ in topics)


def topic_info(node: Any, topic: str, *, verbose: bool = False, spin_time: float = 0.0) -> str:
    """``ros2 topic info [-v]`` text for ``topic``; TopicError if the graph does not know it."""
    spin_for(node, spin_time)
    types = dict(node.get_topic_names_and_types()).get(topic)
    if not types:
        raise TopicError(f"Unknown topic '{topic}'")
    publishers = node.get_publishers_info_by_topic(topic)
    subscriptions = node.get_subscriptions_info_by_topic(topic)
    if verbose:  # node names travel apart from the endpoints (ros_discovery_info): give them a moment
        def named() -> bool:
            nonlocal publishers, subscriptions
            publishers = node.get_publishers_info_by_topic(topic)
            subscriptions = node.get_subscriptions_info_by_topic(topic)
            return not any(info.node_name == _UNKNOWN_NODE for info in (*publishers, *subscriptions))

        spin_for(node, NODE_NAME_WAIT, until=named)
    lines = [f"Type: {', '.join(types)}", f"Publisher count: {len(publishers)}"]
    if verbose:
        lines += [str(info) for info in publishers]
    lines.append(f"Subscription count: {len(subscriptions)}")
    if verbose:
        lines += [str(info) for info in subscriptions]
    return ("\n\n" if verbose else "\n").join(lines)


# ---------------------------------------------------------------------------------------------------------------
# echo


def echo(node: Any, topic: str, *, once: bool = False, no_arr: bool = False, full_length: bool = False,
         truncate_length: int = DEFAULT_TRUNCATE_LENGTH, timeout: float = DEFAULT_TIMEOUT,
         duration: float | None = None, out: TextIO | None = None) -> int:
    """Print ``topic``'s messages as YAML + ``---`` until interrupted, ``duration`` s, or the first (``once``).

    Waits up to ``timeout`` s for a publisher (and, with ``once``, as long again for its first message).
    Returns the number of messages printed; TopicError if there is no publisher / message.
    """
    publishers = wait_for_publishers(node, topic, timeout)
    msg_class = get_message_class(_single_type(topic, publishers))
    qos = qos_for_publishers(publishers)
    length = None if full_length else truncate_length
    printed = 0

    def callback(msg: Any) -> None:
        nonlocal printed
        if once and printed:
            return
        stream = out if out is not None else sys.stdout
        stream.write(message_to_yaml(msg, truncate_length=length, no_arr=no_arr) + "---\n")
        stream.flush()
        printed += 1

    subscription = node.create_subscription(msg_class, topic, callback, qos)
    executor = _executor_for(node)
    start = time.monotonic()
    try:
        with DeferredSignals() as signals:
            while not (once and printed):
                elapsed = time.monotonic() - start
                if duration is not None and elapsed >= duration:
                    break
                if once and elapsed >= timeout:
                    raise TopicError(f"no message on topic '{topic}' within {timeout:g} s")
                signals.spin_once(executor, timeout_sec=0.05)
    finally:
        node.destroy_subscription(subscription)
    return printed


# ---------------------------------------------------------------------------------------------------------------
# hz


@dataclass(frozen=True)
class RateStats:
    """One ``ros2 topic hz`` report: mean rate (Hz) and min / max / std of the inter-arrival times (s)."""

    rate: float
    min_s: float
    max_s: float
    std_s: float
    window: int

    def format(self) -> str:
        return (f"average rate: {self.rate:.3f}\n\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s "
                f"std dev: {self.std_s:.5f}s window: {self.window}")


class RateMeter:
    """Inter-arrival statistics over the last ``window`` intervals (the ros2cli ROSTopicHz logic, one topic)."""

    def __init__(self, window: int = DEFAULT_WINDOW):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self._lock = threading.Lock()
        self._intervals: deque[int] = deque(maxlen=window)
        self._last_ns: int | None = None
        self._last_reported_ns: int | None = None

    def tick(self, now_ns: int | None = None) -> None:
        """A message was received at ``now_ns`` (monotonic ns; now if None)."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._lock:
            if self._last_ns is not None and now >= self._last_ns:
                self._intervals.append(now - self._last_ns)
            elif self._last_ns is not None:  # time went backwards: start over
                self._intervals.clear()
            self._last_ns = now

    def stats(self) -> RateStats | None:
        """Statistics of the current window; None before two messages."""
        with self._lock:
            times = list(self._intervals)
        if not times:
            return None
        n = len(times)
        mean = sum(times) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in times) / n)
        return RateStats(rate=1e9 / mean if mean > 0 else 0.0, min_s=min(times) * 1e-9, max_s=max(times) * 1e-9,
                         std_s=std * 1e-9, window=n)

    def report(self, period_s: float = 1.0) -> RateStats | None:
        """Statistics if a message arrived at least ``period_s`` after the last report's (as ros2cli prints)."""
        with self._lock:
            if not self._intervals:
                return None
            last = self._last_ns
            if self._last_reported_ns is None:
                self._last_reported_ns = last
                return None
            if last < self._last_reported_ns + period_s * 1e9:
                return None
            self._last_reported_ns = last
        return self.stats()


def hz(node: Any, topic: str, *, window: int = DEFAULT_WINDOW, duration: float | None = None,
       timeout: float = DEFAULT_TIMEOUT, out: TextIO | None = None) -> list[RateStats]:
    """Print ``topic``'s receive rate once a second until interrupted or ``duration`` s; return the reports.

    Waits up to ``timeout`` s for a publisher. With ``duration``, a final report is printed if none was yet, and
    fewer than two messages in that time raise TopicError.
    """
    publishers = wait_for_publishers(node, topic, timeout)
    msg_class = get_message_class(_single_type(topic, publishers))
    meter = RateMeter(window)
    reports: list[RateStats] = []

    def emit(stats: RateStats) -> None:
        reports.append(stats)
        stream = out if out is not None else sys.stdout
        stream.write(stats.format() + "\n")
        stream.flush()

    qos = qos_for_publishers(publishers, allow_transient_local=False)
    subscription = node.create_subscription(msg_class, topic, lambda _raw: meter.tick(), qos, raw=True)
    executor = _executor_for(node)
    start = time.monotonic()
    try:
        with DeferredSignals() as signals:
            while duration is None or time.monotonic() - start < duration:
                signals.spin_once(executor, timeout_sec=0.02)
                stats = meter.report()
                if stats is not None:
                    emit(stats)
    finally:
        node.destroy_subscription(subscription)
    if not reports:
        stats = meter.stats()
        if stats is None:
            raise TopicError(f"fewer than two messages on topic '{topic}' in {duration:g} s: no rate")
        emit(stats)
    return reports


# ---------------------------------------------------------------------------------------------------------------
# CLI


def _seconds(text: str, *, allow_zero: bool) -> float:
    """A finite number of seconds, > 0 (or >= 0 with ``allow_zero``), for argparse."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value >= 0 if allow_zero else value > 0) or math.isinf(value):
        kind = "non-negative" if allow_zero else "positive"
        raise argparse.ArgumentTypeError(f"must be a {kind} number of seconds, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    return _seconds(text, allow_zero=False)


def _non_negative_float(text: str) -> float:
    return _seconds(text, allow_zero=True)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


# ---------------------------------------------------------------------------------------------------------------
# graph (rqt_graph style)

GRAPH_HIDDEN_TOPICS = ("/parameter_events", "/rosout")  # every node has them: noise in a picture
_AGENT_TOKEN = re.compile(r"(?<=/uav_)\d+|(?<=/attacker_)\d+")


@dataclass(frozen=True)
class GraphPicture:
    """The live graph: node names, topic names and directed edges (node → topic publishes, topic → node reads)."""

    nodes: tuple[str, ...]
    topics: tuple[str, ...]
    edges: tuple[tuple[str, str], ...]


def read_graph(node: Any, *, spin_time: float = 0.0, group: bool = False,
               include_hidden: bool = False) -> GraphPicture:
    """Nodes, topics and pub/sub edges of the live graph from the ROS graph API (``get_*_by_node``), without this
    inspector. ``group`` folds the per-agent names (``/uav_3/odom`` → ``/uav_*/odom``, attacker indices too)."""
    spin_for(node, spin_time)
    me = node.get_fully_qualified_name()

    def fold(name: str) -> str:
        return _AGENT_TOKEN.sub("*", name) if group else name

    nodes, topics, edges = set(), set(), set()
    for name, namespace in node.get_node_names_and_namespaces():
        full = f"{namespace.rstrip('/')}/{name}"
        if full == me:
            continue
        nodes.add(fold(full))
        for getter, outgoing in ((node.get_publisher_names_and_types_by_node, True),
                                 (node.get_subscriber_names_and_types_by_node, False)):
            try:
                endpoints = getter(name, namespace)
            except Exception:  # the node left between the two queries
                continue
            for topic, _types in endpoints:
                if not include_hidden and topic in GRAPH_HIDDEN_TOPICS:
                    continue
                topics.add(fold(topic))
                edges.add((fold(full), fold(topic)) if outgoing else (fold(topic), fold(full)))
    return GraphPicture(tuple(sorted(nodes)), tuple(sorted(topics)), tuple(sorted(edges)))


def draw_graph(picture: GraphPicture, path: str | Path) -> Path:
    """Draw ``picture`` like rqt_graph (nodes as ellipses on the left, topics as boxes on the right; blue arrows
    node → topic for publishing, grey arrows topic → node for reading) with matplotlib, in the format of
    ``path``'s suffix (svg, png, pdf)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # noqa: PLC0415
    from matplotlib.patches import FancyArrowPatch  # noqa: PLC0415

    rows = max(len(picture.nodes), len(picture.topics), 1)
    fig = Figure(figsize=(10.0, max(2.5, 0.38 * rows + 0.6)))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-0.45, 1.45)
    ax.set_ylim(-1.0, rows)
    ax.axis("off")

    def spread(names: tuple[str, ...]) -> dict[str, float]:
        offset = (rows - len(names)) / 2
        return {name: rows - 1 - (offset + r) for r, name in enumerate(names)}

    node_y, topic_y = spread(picture.nodes), spread(picture.topics)
    for names_y, x, style, face in ((node_y, 0.0, "round,pad=0.35", "#fff4d6"),
                                    (topic_y, 1.0, "square,pad=0.3", "#e8f0fe")):
        for name, y in names_y.items():
            ax.text(x, y, name, ha="center", va="center", fontsize=8, family="monospace",
                    bbox={"boxstyle": style, "fc": face, "ec": "#555555", "lw": 0.6})
    for src, dst in picture.edges:
        if src in node_y:  # publishes
            start, end, colour = (0.22, node_y[src]), (0.76, topic_y[dst]), "#3060a0"
        else:  # reads
            start, end, colour = (0.76, topic_y[src]), (0.22, node_y[dst]), "#999999"
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=8, lw=0.6, color=colour,
                                     connectionstyle="arc3,rad=-0.12"))
    ax.text(-0.42, -0.7, "blue: publishes   grey: subscribes", fontsize=7, color="#555555")
    out = Path(path)
    fig.savefig(out, format=out.suffix.lstrip(".") or "svg")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m fishuav_msgs_py.topic",
        description="Inspect ROS 2 topics like `ros2 topic` (list, info, echo, hz) without ros2cli. Uses "
                    "$ROS_DOMAIN_ID and $ROS_AUTOMATIC_DISCOVERY_RANGE like any ROS 2 process.")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="{list,info,echo,hz,graph}")

    p = verbs.add_parser("list", help="print every topic in the graph, sorted")
    p.add_argument("-t", "--show-types", action="store_true", help="append the topic's type(s) [pkg/msg/Type]")
    p.add_argument("--include-hidden-topics", action="store_true", help="also topics with a '_'-prefixed token")
    p.add_argument("--spin-time", type=_non_negative_float, default=DEFAULT_SPIN_TIME,
                   help="seconds of discovery before answering (default %(default)s)")

    p = verbs.add_parser("info", help="print a topic's type and publisher / subscription counts")
    p.add_argument("topic", help="topic name, e.g. /uav_0/odom")
    p.add_argument("-v", "--verbose", action="store_true", help="every endpoint: node, namespace, QoS")
    p.add_argument("--spin-time", type=_non_negative_float, default=DEFAULT_SPIN_TIME,
                   help="seconds of discovery before answering (default %(default)s)")

    p = verbs.add_parser("echo", help="print a topic's messages as YAML")
    p.add_argument("topic", help="topic name, e.g. /uav_0/odom")
    p.add_argument("--once", action="store_true", help="exit after the first message")
    p.add_argument("--no-arr", action="store_true", help="print array fields as their type and length")
    p.add_argument("--full-length", "-f", action="store_true",
                   help=f"do not truncate arrays, bytes and strings after {DEFAULT_TRUNCATE_LENGTH} elements")
    p.add_argument("--timeout", type=_positive_float, default=DEFAULT_TIMEOUT,
                   help="seconds to wait for a publisher (and, with --once, for its first message); "
                        "default %(default)s")

    p = verbs.add_parser("hz", help="print a topic's receive rate once a second")
    p.add_argument("topic", help="topic name, e.g. /clock")
    p.add_argument("--window", "-w", type=_positive_int, default=DEFAULT_WINDOW,
                   help="number of intervals the statistics are taken over (default %(default)s)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--timeout", type=_positive_float, default=DEFAULT_TIMEOUT,
                   help="seconds to wait for a publisher (default %(default)s)")

    p = verbs.add_parser("graph", help="draw the live node graph, rqt_graph style (svg, png or pdf)")
    p.add_argument("--out", type=Path, default=Path("graph.svg"), help="the picture (default %(default)s)")
    p.add_argument("--group", action="store_true", help="fold per-agent names: /uav_*/odom, /uav_*/uav, ...")
    p.add_argument("--include-hidden-topics", action="store_true", help="also /rosout and /parameter_events")
    p.add_argument("--spin-time", type=_non_negative_float, default=2.0,
                   help="seconds of discovery before drawing (default %(default)s)")
    return parser


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: 2 on bad arguments, 0 for --help
        return int(e.code or 0)
    topic = None
    if getattr(args, "topic", None) is not None:
        try:
            topic = resolve_topic_name(args.topic)
        except ValueError as e:
            print(f"{parser.prog} {args.verb}: error: {e}", file=sys.stderr)
            return 2

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)  # a kill ends it like Ctrl-C
    joining = discovery.inspection_environment()  # a run of this domain with a discovery server: see all of it
    if joining:
        print(f"(discovery server {joining.get(discovery.SERVER_ENV, os.environ.get(discovery.SERVER_ENV))}: "
              "joining it as a super client)", file=sys.stderr, flush=True)
    context = Context()
    node = None
    try:
        rclpy.init(args=[], context=context)
        with discovery.environment(joining):  # the participant comes with the node
            node = make_node(context)
        if args.verb == "list":
            text = format_topic_list(list_topics(node, spin_time=args.spin_time,
                                                 include_hidden=args.include_hidden_topics),
                                     show_types=args.show_types)
            if text:
                print(text, flush=True)
        elif args.verb == "info":
            print(topic_info(node, topic, verbose=args.verbose, spin_time=args.spin_time), flush=True)
        elif args.verb == "echo":
            echo(node, topic, once=args.once, no_arr=args.no_arr, full_length=args.full_length,
                 timeout=args.timeout)
        elif args.verb == "graph":
            picture = read_graph(node, spin_time=args.spin_time, group=args.group,
                                 include_hidden=args.include_hidden_topics)
            if not picture.nodes:
                raise TopicError("no other node in the graph (another ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE?)")
            print(f"{draw_graph(picture, args.out)}: {len(picture.nodes)} nodes, {len(picture.topics)} topics, "
                  f"{len(picture.edges)} edges", flush=True)
        else:
            hz(node, topic, window=args.window, duration=args.duration, timeout=args.timeout)
        return 0
    except TopicError as e:
        print(f"{parser.prog} {args.verb}: {e}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    except BrokenPipeError:  # e.g. `echo ... | head`: stop quietly
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # the context may already be gone after a signal
                pass
        rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    sys.exit(main())
