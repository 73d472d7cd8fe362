"""A worker process of the ROS engine: ``python -m fishuav_swarm.launch.worker --config FILE --vehicle V --nodes ...``.

It creates the listed nodes (``uav:3,diffusion:3,attacker``) in one rclpy context, spins them on one
EventsExecutor until SIGINT/SIGTERM or the world's ``done`` status, and exits. It dies with its parent
(``PR_SET_PDEATHSIG``), so an interrupted runner leaves no orphans.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import signal
import sys
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray

from fishuav_dynamics import ConfigError
from fishuav_msgs_py import names, qos, records
from fishuav_msgs_py.interrupt import DeferredSignals
from fishuav_swarm.config import load_config
from fishuav_swarm.launch.graph import NodeSpec, apply_log_level, make_node


def die_with_parent() -> None:
    """Ask Linux to send SIGTERM to this process when its parent exits (no orphans)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except OSError:
        pass


# s (wall): one spin's length. With a spin_once per callback (~500 a tick in a packed worker) the loop's checks and the
# signal hold ran around every one (Context.ok alone 3.4 % of the worker); the watchdog and signals act between spins
SPIN_S = 0.1
WORLD_TIMEOUT = 5.0  # s (wall): a worker whose world vanished (crashed, other host) gives up after this


class WorldWatchdog:
    """Notices that the world (clock, barrier) is gone, also when it is no parent of ours (another host)."""

    CHECK_PERIOD = 0.5  # s (wall)

    def __init__(self, node, timeout: float) -> None:
        self.node, self.timeout = node, timeout
        self.seen = False
        self.missing_since: float | None = None
        self._checked = -float("inf")

    def world_gone(self) -> bool:
        """Checked at most every ``CHECK_PERIOD`` s (a graph query per spin cost a fifth of a worker's time)."""
        now = time.monotonic()
        if now - self._checked < self.CHECK_PERIOD:
            return False
        self._checked = now
        if self.node.count_publishers(names.STATUS) > 0:
            self.seen, self.missing_since = True, None
            return False
        if not self.seen:
            return False  # still starting: the runner bounds start-up
        self.missing_since = self.missing_since or time.monotonic()
        return time.monotonic() - self.missing_since > self.timeout


TEARDOWN_GRACE = 5.0  # s: a teardown that hangs (dead DDS peers) is cut short
TEARDOWN_ALARM_AFTER = TEARDOWN_GRACE + 3.0  # s: the kernel ends it if the cut itself cannot run (GIL held)


def _abandon_teardown(code: int) -> None:
    print(f"worker {os.getpid()}: teardown still running after {TEARDOWN_GRACE} s (unreachable DDS peers); "
          f"leaving without it (exit {code})", file=sys.stderr, flush=True)
    os._exit(code)


def _hard_exit_later(code: int = 1) -> None:
    """Arm a daemon timer that ends the process with ``code`` if it is still here ``TEARDOWN_GRACE`` s later, and
    the kernel's alarm (SIGALRM's default action ends the process) ``TEARDOWN_ALARM_AFTER`` s later.

    The alarm is for a teardown that blocks inside rclpy while holding the GIL, where the timer's thread never
    runs again: seen in the node layout, workers left for 5-12 minutes in ``EventHandler.__exit__`` and
    ``Context._logging_fini`` with their timer still waiting, and in DDS as zombie participants of the domain.
    """
    timer = threading.Timer(TEARDOWN_GRACE, _abandon_teardown, args=(code,))
    timer.daemon = True
    timer.start()
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(math.ceil(TEARDOWN_ALARM_AFTER))


def status_done(msg: Float64MultiArray | bytes) -> bool | None:
    """Whether a world status is the final one; None for a malformed status (it tells nothing)."""
    try:
        return bool(records.decode(records.STATUS, msg)["done"][0] > 0)
    except records.RecordError:
        return None


def run_is_over(msg: Float64MultiArray | bytes) -> bool:
    """The world's final status (a malformed status never ends a worker)."""
    return status_done(msg) is True


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # main's teardown is bounded by _hard_exit_later


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fishuav_swarm.launch.worker")
    parser.add_argument("--config", required=True, help="resolved ROS parameter file of the run")
    parser.add_argument("--vehicle", choices=("dynamic", "kinematic"), default="dynamic")
    parser.add_argument("--nodes", required=True, help="comma-separated kind[:agent] list")
    parser.add_argument("--barrier-timeout", type=float, default=10.0,
                        help="the world's lost-agent timeout (diffusion nodes give up on neighbours earlier)")
    parser.add_argument("--world-timeout", type=float, default=WORLD_TIMEOUT,
                        help="exit when the world's status publisher has been gone this many seconds")
    parser.add_argument("--no-services", action="store_true",
                        help="no parameter or type-description services on the nodes (the node layout's start-up)")
    args = parser.parse_args(argv)
    die_with_parent()
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        config = load_config(config_file=args.config)
    except ConfigError as exc:
        print(f"worker: {exc}", file=sys.stderr)
        return 2
    context = Context()
    rclpy.init(context=context)
    apply_log_level()
    nodes = []
    over = Future()  # completed by the world's final status: the spin below returns at once
    try:
        nodes = [make_node(NodeSpec.parse(text), config, args.vehicle, context, barrier_timeout=args.barrier_timeout,
                           services=not args.no_services)
                 for text in args.nodes.split(",")]
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)

        def on_status(msg: bytes) -> None:
            if run_is_over(msg):
                over.set_result(True)

        nodes[0].create_subscription(Float64MultiArray, names.STATUS, on_status,
                                     qos.STATUS_READER_QOS, raw=True)  # the bytes: no message object per tick
        watchdog = WorldWatchdog(nodes[0], args.world_timeout)
        with DeferredSignals() as signals:  # SIGINT / SIGTERM between callbacks, never inside one
            while not over.done() and context.ok() and not watchdog.world_gone():
                # every ready callback for up to SPIN_S in one call into the executor, not one per call
                signals.spin_until_complete(executor, over, timeout_sec=SPIN_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # a signal landing inside rclpy's C++ teardown aborts the process: tear down undisturbed, and
        # bounded: with the stop signals ignored, a teardown stuck on dead peers would hold the runner forever
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        _hard_exit_later(0 if over.done() else 1)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
