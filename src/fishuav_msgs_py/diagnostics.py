"""Every node's rejection counts on the standard ``/diagnostics`` topic (``diagnostic_msgs/DiagnosticArray``).

One ``DiagnosticStatus`` per node: ``name`` = the node's fully qualified name, ``hardware_id`` = ``fishuav``,
``level`` OK while nothing was rejected and WARN after, ``message`` = the total, and one ``KeyValue`` per
rejection reason (``rejected/<reason>`` = count) plus ``rejected/total``. A node publishes at most once per
``period`` when its counts changed, and a steady timer (created with the first rejection: a node that rejects
nothing has no timer to wake it) flushes the last change, so the final counts of a burst always go out.
Read it with ``python -m fishuav_msgs_py.topic echo /diagnostics`` or rqt/Foxglove.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from fishuav_msgs_py import names, qos

HARDWARE_ID = "fishuav"
PREFIX = "rejected/"


def rejection_status(node_name: str, by_reason: Mapping[str, int]) -> DiagnosticArray:
    """The DiagnosticArray of one node's rejection counts."""
    total = int(sum(by_reason.values()))
    values = [KeyValue(key=f"{PREFIX}{reason}", value=str(int(count))) for reason, count in sorted(by_reason.items())]
    values.append(KeyValue(key=f"{PREFIX}total", value=str(total)))
    status = DiagnosticStatus(level=DiagnosticStatus.OK if total == 0 else DiagnosticStatus.WARN, name=node_name,
                              message=f"{total} message(s) rejected", hardware_id=HARDWARE_ID, values=values)
    return DiagnosticArray(status=[status])


def decode_rejections(msg: DiagnosticArray) -> dict[str, dict[str, int]]:
    """node name -> {reason: count, 'total': count} of the fishuav statuses in ``msg`` (others ignored)."""
    out: dict[str, dict[str, int]] = {}
    for status in msg.status:
        if status.hardware_id != HARDWARE_ID:
            continue
        counts = {}
        for kv in status.values:
            if kv.key.startswith(PREFIX):
                try:
                    counts[kv.key[len(PREFIX):]] = int(kv.value)
                except ValueError:
                    continue
        out[status.name] = counts
    return out


class RejectionDiagnostics:
    """Publishes a node's rejection counts on /diagnostics: throttled to one per ``period`` s, last change flushed."""

    def __init__(self, node: Node, period: float = 1.0) -> None:
        self.node, self.period = node, period
        self._pub = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        self._counts: Mapping[str, int] = {}
        self._dirty = False
        self._last = -float("inf")
        self.published = 0
        self._timer = None  # created by the first update: a node that rejects nothing never wakes up for it

    def _arm(self) -> None:
        """The steady flush timer, once something was rejected (before that there is nothing to flush)."""
        if self._timer is None:
            self._timer = self.node.create_timer(self.period, self.flush, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def update(self, by_reason: Mapping[str, int]) -> None:
        """The counts changed: publish now unless one went out within the last period (then the timer does)."""
        self._counts, self._dirty = by_reason, True
        self._arm()
        if time.monotonic() - self._last >= self.period:
            self.flush()

    def flush(self) -> None:
        if not self._dirty:
            return
        self._pub.publish(rejection_status(self.node.get_fully_qualified_name(), self._counts))
        self._dirty, self._last = False, time.monotonic()
        self.published += 1
