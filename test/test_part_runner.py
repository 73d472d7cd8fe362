"""A remote part's runner (``--part I/N``, I > 1) and its workers always leave, even when a worker never does.

CI saw a part whose runner was still there 300 s after the world had finished: it waited for its workers with no
bound, and a worker ignores stop signals during its DDS teardown. These tests put the runner next to a stand-in
world (a status publisher in this process) and give it workers that ignore SIGINT and never leave; the runner must
end them on each way the world can end (done status, publisher gone, silence).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from std_msgs.msg import Float64MultiArray

from fishuav_msgs_py import names, qos, records

STUBBORN_WORKER = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(600)"

PART_RUNNER = textwrap.dedent("""
    import json, subprocess, sys
    from fishuav_swarm.launch import launcher, worker
    from fishuav_swarm.config import load_config

    launcher.WORLD_TIMEOUT = launcher.TEARDOWN_GRACE = launcher.PART_SLACK = 0.5  # world gone after ~1.5 s
    launcher.SILENCE_MIN_S = {silence}  # s without a status (the barrier timeout below is shorter)
    real_stop = launcher.stop_workers
    launcher.stop_workers = lambda procs, own_exit=10.0: real_stop(procs, grace=1.0, own_exit=min(own_exit, 1.0))
    launcher.start_workers = lambda groups, *args, **kwargs: (
        [subprocess.Popen([sys.executable, "-c", {stubborn!r}], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
         for _ in groups], None)
    summary = launcher.run_remote_part(load_config("forage"), launcher.Part(2, 2, ("127.0.0.1",)),
                                       vehicle="kinematic", layout="packed", domain={domain},
                                       barrier_timeout=0.1, startup_timeout=60.0, workers=2)
    print(json.dumps(summary))
""")


def _status(step: int, done: int) -> Float64MultiArray:
    return records.encode(records.STATUS, {"step": step, "alive": list(range(27)), "done": done})


@pytest.mark.parametrize("ending", ["done status", "world gone", "world silent"])
def test_a_remote_part_stops_workers_that_never_leave(ros_context, ending):
    """Each way the world can end reaches the runner on its own: the done status, its status publisher leaving
    the graph, and no status at all for long (a done status lost on the way) while the publisher stays."""
    from rclpy.node import Node

    script = PART_RUNNER.format(stubborn=STUBBORN_WORKER, domain=os.environ["ROS_DOMAIN_ID"],
                                silence=1.0 if ending == "world silent" else 60.0)
    runner = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    # publishing needs no spinning (and a node in an executor keeps a destroyed publisher in the graph)
    world = Node("world", context=ros_context, enable_rosout=False, start_parameter_services=False)
    status = world.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS)
    try:
        deadline = time.monotonic() + 60
        while world.count_subscribers(names.STATUS) == 0 and runner.poll() is None:
            assert time.monotonic() < deadline, "the part runner never subscribed to the world's status"
            time.sleep(0.1)
        for step in range(20):  # the runner sees the world, the stubborn workers go on "flying"
            status.publish(_status(step, 0))
            time.sleep(0.1)
        ended_at = time.monotonic()
        if ending == "done status":
            status.publish(_status(20, 1))
        elif ending == "world gone":
            world.destroy_publisher(status)
        out, err = runner.communicate(timeout=60)
        left_after = time.monotonic() - ended_at
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
        world.destroy_node()
    assert runner.returncode == 0, err[-3000:]
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["world_seen_s"] is not None and summary["world_done"] is (ending == "done status")
    assert summary["ended_by"].startswith(ending)
    assert summary["killed_workers"] == 2 and summary["worker_exit_codes"] == [-9, -9]
    assert left_after < 15, f"the part left {left_after:.1f} s after the world ended"  # ~2-5 s measured


def test_a_worker_teardown_that_hangs_is_cut_short_with_the_runs_exit_code():
    """Stop signals are ignored during a worker's teardown; a daemon timer bounds it and says so."""
    hang = ("import time; from fishuav_swarm.launch import worker; worker.TEARDOWN_GRACE = 0.3; "
            "worker._hard_exit_later(0); time.sleep(60)")
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", hang], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and time.monotonic() - started < 30
    assert "teardown still running after 0.3 s" in result.stderr


def test_a_worker_teardown_that_hangs_holding_the_gil_is_ended_by_the_kernel():
    """rclpy's teardown can block in C++ holding the GIL (workers were left for minutes with their timer still
    waiting): libc's sleep called through ctypes.PyDLL (which keeps the GIL) stands in for it; the alarm ends it."""
    hang = ("import ctypes; from fishuav_swarm.launch import worker; worker.TEARDOWN_GRACE = 0.3; "
            "worker.TEARDOWN_ALARM_AFTER = 1.5; worker._hard_exit_later(0); ctypes.PyDLL(None).sleep(60)")
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", hang], capture_output=True, text=True, timeout=60)
    took = time.monotonic() - started
    assert result.returncode == -signal.SIGALRM, result.stderr
    assert 1.5 <= took < 20  # alarm(ceil(1.5)) = 2 s after arming, plus the interpreter's start
    assert "teardown still running" not in result.stderr  # the timer never got the GIL back
