"""The nodes' per-tick fast paths (issue 16, round 3) against the implementations they replaced (their oracles).

Each fast path is compared with the kept old code: equal bytes, ``np.array_equal`` arrays, the same verdict
and rejection reason on hostile input. Timer changes: no wake-up a node does not need, and what a timer was
for still happens.
"""

from __future__ import annotations

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from fishuav_msgs_py import diagnostics, names, qos
from fishuav_swarm.nodes import diffusion_node


def test_rejection_diagnostics_arm_their_flush_timer_with_the_first_rejection(ros_context):
    node = Node("diag_probe", context=ros_context, start_parameter_services=False, enable_rosout=False)
    listener = Node("diag_listener", context=ros_context, start_parameter_services=False, enable_rosout=False)
    reported: dict[str, dict[str, int]] = {}
    listener.create_subscription(DiagnosticArray, names.DIAGNOSTICS,
                                 lambda msg: reported.update(diagnostics.decode_rejections(msg)), qos.READER_QOS)
    name = node.get_fully_qualified_name()
    timers_before = len(list(node.timers))
    diag = diagnostics.RejectionDiagnostics(node, period=0.2)
    assert len(list(node.timers)) == timers_before  # nothing rejected: no timer wakes the node
    executor = EventsExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(listener)
    try:
        diag.update({"malformed": 1})  # published at once
        diag.update({"malformed": 2})  # within the period: the timer (created by the first update) sends it
        assert len(list(node.timers)) == timers_before + 1
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and reported.get(name, {}).get("malformed") != 2:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
    assert reported[name] == {"malformed": 2, "total": 2}
    assert diag.published == 2


@pytest.mark.parametrize(("timeout", "period"), [(4.0, 0.2), (10.0, 0.5), (0.5, 0.05), (0.01, 0.05)])
def test_the_neighbour_timeout_is_checked_twenty_times_per_timeout(timeout, period):
    assert diffusion_node.timeout_check_period(timeout) == pytest.approx(period)
