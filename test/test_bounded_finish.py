"""A run's end never waits on a stuck DDS call (the world's done status; the runner's exit).

Seen on the node layout under load: workers killed while they created their shared-memory ports left the
world's Fast DDS writer blocked inside ``publish`` for good (the event thread spinning in boost's open_or_create
on a half-made segment while holding the writer's locks), so the runner hung in ``WorldNode.finish`` with the
outputs unwritten. These tests put a publish that never returns in its place.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time

import pytest

from fishuav_swarm.config import load_config
from fishuav_swarm.launch import launcher
from fishuav_swarm.launch.graph import NodeSpec, make_node
from fishuav_swarm.nodes import world_node


class StuckPublisher:
    """A publisher whose ``publish`` blocks until released (a Fast DDS writer waiting on a lock for good)."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.calls = 0

    def publish(self, data) -> None:
        self.calls += 1
        self.release.wait()


class FailingPublisher:
    def publish(self, data) -> None:
        raise RuntimeError("publisher's context is not valid")


def _world(ros_context, tmp_path):
    config = load_config("evade", overrides={"swarm": {"n": 3}, "mission": {"seed": 4}})
    return make_node(NodeSpec("world"), config, "kinematic", ros_context,
                     {"duration": 6.0, "barrier_timeout": 20.0, "out_dir": tmp_path})


def test_finish_writes_the_outputs_when_the_done_status_never_gets_through(ros_context, tmp_path, monkeypatch):
    monkeypatch.setattr(world_node, "DONE_STATUS_TIMEOUT_S", 0.3)
    world = _world(ros_context, tmp_path)
    stuck = StuckPublisher()
    real = world._status_pub
    world._status_pub = stuck
    try:
        start = time.monotonic()
        result: list[dict] = []
        caller = threading.Thread(target=lambda: result.append(world.finish(interrupted=True)), daemon=True)
        caller.start()
        caller.join(20.0)
        took = time.monotonic() - start
        assert not caller.is_alive(), "finish waited on the stuck publish"
        summary = result[0]
        assert stuck.calls == 1 and world.dds_stuck and world.done
        assert 0.3 <= took < 3.0
        assert summary["interrupted"] is True and (tmp_path / "summary.json").is_file()
        assert world.finish() is summary  # idempotent: no second publish
        assert stuck.calls == 1
        # the teardown's choice: a stuck world is neither destroyed nor waited for, the context stays up
        assert launcher._teardown(world, None, ros_context) is False
        assert ros_context.ok()
    finally:
        stuck.release.set()
        world._status_pub = real
        world.destroy_node()


def test_finish_publishes_as_before_when_dds_takes_the_status(ros_context, tmp_path):
    world = _world(ros_context, tmp_path)
    world.finish()
    assert not world.dds_stuck and (tmp_path / "summary.json").is_file()
    assert launcher._teardown(world, None, ros_context) is True  # destroyed, the context shut down
    assert not ros_context.ok()


def test_teardown_finishes_an_unfinished_world_and_leaves_a_stuck_destroy_behind(ros_context, tmp_path,
                                                                                 monkeypatch):
    """An interrupted run is finished (its outputs written), then a node destruction that never returns (a
    subscription's, seen in the node layout) is left to its thread after TEARDOWN_TIMEOUT_S."""
    monkeypatch.setattr(launcher, "TEARDOWN_TIMEOUT_S", 0.3)
    world = _world(ros_context, tmp_path)
    release = threading.Event()
    real_destroy = world.destroy_node
    monkeypatch.setattr(world, "destroy_node", lambda: release.wait() or real_destroy())
    try:
        start = time.monotonic()
        assert launcher._teardown(world, None, ros_context) is False
        assert time.monotonic() - start < 5.0
        assert world.done and world.summary["interrupted"] is True and (tmp_path / "summary.json").is_file()
    finally:
        release.set()


def test_an_error_of_the_done_status_publish_reaches_the_caller(ros_context, tmp_path):
    world = _world(ros_context, tmp_path)
    real, world._status_pub = world._status_pub, FailingPublisher()
    try:
        with pytest.raises(RuntimeError, match="context is not valid"):
            world.finish()
        assert not world.dds_stuck
    finally:
        world._status_pub = real
        world.destroy_node()


@pytest.mark.parametrize("daemon", [True, False])
def test_exit_now_leaves_a_stuck_daemon_thread_behind_but_waits_for_others(daemon):
    """A daemon thread stuck for good: the process ends at once, without the interpreter's teardown (where a
    destructor joining that thread, like Fast DDS's, would wait for ever); a non-daemon thread is waited for."""
    script = textwrap.dedent(f"""
        import threading
        from fishuav_swarm.run import exit_now
        release = threading.Event()

        class JoinsTheStuckThread:  # a library's destructor run by the interpreter's teardown
            def __del__(self):
                release.wait()

        keep = JoinsTheStuckThread()
        threading.Thread(target=release.wait, daemon={daemon}).start()
        if not {daemon}:
            threading.Timer(1.0, release.set).start()  # non-daemon threads that end by themselves
        exit_now(3)
    """)
    start = time.monotonic()
    code = subprocess.run([sys.executable, "-c", script], timeout=30).returncode
    took = time.monotonic() - start
    assert code == 3
    if not daemon:
        assert took >= 1.0  # sys.exit waited for the non-daemon threads
