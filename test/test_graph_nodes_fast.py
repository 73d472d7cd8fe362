"""The nodes' per-tick fast paths (issue 16, round 3) against the implementations they replaced (their oracles).

Each fast path is compared with the kept old code: equal bytes, ``np.array_equal`` arrays, the same verdict
and rejection reason on hostile input. Timer changes: no wake-up a node does not need, and what a timer was
for still happens.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message

from fishuav_dynamics.nodes import uav_node
from fishuav_msgs_py import codecs, diagnostics, names, qos, records
from fishuav_swarm.launch import worker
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


def _random_value(rng: np.random.Generator, size: int, trial: int) -> object:
    """A field value in one of the forms the nodes pass: numbers, NumPy scalars, arrays of any shape, lists."""
    values = rng.normal(size=size) * 10.0 ** rng.integers(-3, 4)
    if size and trial % 11 == 0:
        values[rng.integers(size)] = rng.choice([np.nan, np.inf, -np.inf, -0.0, 1e300, 5e-324])
    form = trial % 7
    if size == 1 and form < 4:
        if not abs(values[0]) < 1e18:  # NaN, Inf, beyond int64
            return (float(values[0]), np.float64(values[0]))[form % 2]
        return (float(values[0]), int(round(values[0])), np.float64(values[0]), np.int64(round(values[0])))[form]
    if form == 4:
        return values.tolist()
    if form == 5 and size % 3 == 0 and size:
        return np.asfortranarray(values.reshape(-1, 3).T).T if trial % 2 else values.reshape(-1, 3)[:, ::1]
    if form == 6:
        if trial % 2:
            return np.round(np.clip(np.nan_to_num(values), -1e18, 1e18)).astype(np.int64)
        return values.astype(np.float32)
    return np.concatenate([values, values])[::2] if trial % 3 == 0 else values


@pytest.mark.parametrize("schema", [records.EXCHANGE, records.SENSING, records.ESTIMATE, records.STATUS])
def test_record_bytes_are_the_bytes_of_the_numpy_encoder(schema):
    rng = np.random.default_rng(3)
    for trial in range(400):
        values = {}
        for label, rule in schema.fields:
            if rule in records.OPTIONAL_RULES and trial % 4 == 1:
                continue
            size = rule if isinstance(rule, int) else int(rng.integers(0, 5)) * 3
            values[label] = _random_value(rng, size, trial + len(values))
        if trial % 9 == 0:
            values["step"] = True  # a bool goes through NumPy as 1.0
        assert records.encode_cdr(schema, values) == records.encode_cdr_numpy(schema, values), (trial, values)


def _check_verdict(check, data: np.ndarray) -> str | None:
    try:
        check(records.EXCHANGE, data)
    except records.RecordError as exc:
        return exc.reason
    return None


def test_record_data_checks_give_the_numpy_oracles_verdicts():
    rng = np.random.default_rng(4)
    specials = [np.nan, -np.nan, np.inf, -np.inf, 1e9, -1e9, np.nextafter(1e9, 2e9), -np.nextafter(1e9, 2e9), 1e308,
                -0.0, 5e-324]
    verdicts = set()
    for trial in range(3000):
        data = rng.normal(size=int(rng.integers(0, 2 * records.SMALL_DATA))) * 10.0 ** rng.integers(0, 10)
        for _ in range(int(rng.integers(0, 3))):
            if data.size:
                data[rng.integers(data.size)] = specials[rng.integers(len(specials))]
        verdict = _check_verdict(records._check_data, data)
        assert verdict == _check_verdict(records._check_data_numpy, data), (trial, data)
        verdicts.add(verdict)
    assert verdicts == {None, "non_finite", "out_of_range"}


def test_sensing_neighbour_checks_give_the_numpy_oracles_verdicts():
    rng = np.random.default_rng(6)
    verdicts = set()
    for _ in range(3000):
        neighbors = np.sort(rng.choice(12, size=int(rng.integers(0, 7)), replace=bool(rng.integers(2))))
        if rng.integers(4) == 0 and neighbors.size > 1:
            neighbors = neighbors[::-1]
        agent_id = int(rng.integers(12))
        verdict = diffusion_node.neighbors_valid(neighbors.astype(np.int64).tolist(), agent_id)
        assert verdict == diffusion_node.neighbors_valid_numpy(neighbors.astype(np.int64), agent_id), neighbors
        verdicts.add(verdict)
    assert verdicts == {True, False}


def test_uav_odometry_stamp_without_a_message_object_gives_the_same_bytes():
    rng = np.random.default_rng(8)
    for t_ns in [0, 1, 200_000_000, 999_999_999, 1_000_000_000, 123_456_789_012, 2**31 * 1_000_000_000 - 1]:
        p, v, e, w = (rng.normal(size=3) for _ in range(4))
        fast = codecs.odometry_cdr(p, v, e, w, uav_node._ns_to_stamp(t_ns), "uav_3/base_link")
        assert fast == codecs.odometry_cdr(p, v, e, w, uav_node._ns_to_msg(t_ns), "uav_3/base_link")
        assert fast == serialize_message(codecs.odometry_from_state(p, v, e, w, uav_node._ns_to_msg(t_ns),
                                                                    "uav_3/base_link"))


def test_the_workers_end_of_run_test_reads_the_status_bytes_as_the_message():
    for done in (0, 1):
        msg = records.encode(records.STATUS, {"step": 7, "alive": [0, 2, 5], "done": done})
        assert worker.status_done(serialize_message(msg)) is worker.status_done(msg) is bool(done)
    assert worker.status_done(b"\x00\x01\x00\x00garbage") is None
    assert worker.run_is_over(b"") is False


def test_a_step_without_any_estimate_gives_zero_row_columns_the_metrics_take():
    """Every agent timed out (or was lost) for a step: the world records the step with no rows, no crash
    (the columns' width used to be inferred from the rows: reshape(0, -1) raised)."""
    import warnings

    from fishuav_swarm.core import world
    from fishuav_swarm.nodes.world_node import stack_estimates

    assert stack_estimates([], "w_attacker", 9).shape == (0, 9)
    rows = [{"w_food": np.array([1.0, 2.0, 3.0])}, {"w_food": np.array([4.0, 5.0, 6.0])}]
    assert np.array_equal(stack_estimates(rows, "w_food", 3), [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    with pytest.raises(ValueError):
        stack_estimates(rows, "w_food", 6)  # a record of the wrong length is not silently reshaped
    none = np.zeros((0, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # means of nothing
        row = world.step_metrics(none, none, np.zeros((0, 0), dtype=bool), stack_estimates([], "zone", 1)[:, 0]
                                 .astype(np.int64), stack_estimates([], "w_food", 3),
                                 stack_estimates([], "w_food_noncoop", 3),
                                 stack_estimates([], "w_attacker", 3).reshape(0, 1, 3),
                                 stack_estimates([], "w_attacker_noncoop", 3).reshape(0, 1, 3),
                                 np.array([50.0, 50.0, 50.0]), np.array([1.0, 1.0, 1.0]), commands_flown=none)
    assert row["alive"] == 0.0 and row["zone_1"] == 0
