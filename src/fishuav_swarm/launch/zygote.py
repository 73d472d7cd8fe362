"""A pre-forking worker starter: import and JIT-load everything once, then fork every worker from it.

A worker process is mostly imports: NumPy, SciPy, rclpy, numba with LLVM and the loaded vehicle and swarm
kernels (about 85 MiB private memory and 3 s per process when each starts from scratch). The launcher starts
one zygote instead, ``python -m fishuav_swarm.launch.zygote REQUEST_FD REPLY_FD``; it imports the worker, flies a
two-agent reference engine one step (so every kernel a worker calls is compiled or loaded from the numba
cache), says ``ready`` and then forks one child per request line (a JSON list: the worker's argv). The
children share the imported pages copy-on-write and run :func:`fishuav_swarm.launch.worker.main`; their command line
is the zygote's, their name (``ps -o comm``, ``pgrep``) ``fw <first node>`` (``fw uav:3``; ``+`` when it holds
more than one agent's pair of nodes); rclpy is imported
but never initialised in the zygote, so each child starts its own DDS participant after the fork.

Protocol (text lines): zygote -> launcher ``ready``, ``pid <pid>`` per request (in order), ``exit <pid> <code>``
when a child ends (code as ``Popen.returncode``: negative = killed by that signal). The zygote dies with the
launcher (parent-death signal; its children die with it in turn) and exits once the request pipe is closed
and every child has been reaped.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import sys


def warm_up(every_path: bool = False) -> None:
    """Compile or load every kernel a worker calls (vehicle cascade, swarm cores) before forking.

    ``every_path`` (``dev.py test``, before the tests): also the kernels only larger fleets, several attackers
    or no attacker reach (the sparse Laplacian from N = 151, pair buffers that grow, the decide pass for
    K = 3 and K = 0, the compiled CSV text, the bag's compiled Odometry pass), so that no test pays a first
    compile.
    """
    from fishuav_swarm.config import load_config  # noqa: PLC0415
    from fishuav_swarm.engine.reference import ReferenceEngine  # noqa: PLC0415

    for vehicle in ("dynamic", "kinematic"):
        ReferenceEngine(load_config("evade", overrides={"swarm": {"n": 2}}), vehicle).step()
    _warm_up_graph_nodes()
    if every_path:
        for scenario, n, vehicle in (("forage", 200, "kinematic"), ("pack", 6, "dynamic"), ("pack", 6, "kinematic"),
                                     ("forage", 4, "dynamic")):
            engine = ReferenceEngine(load_config(scenario, overrides={"swarm": {"n": n}}), vehicle)
            for _ in range(2):
                engine.step()
        _warm_up_csv_text()
        _warm_up_bag_odometry()


def warm_up_type_support() -> None:
    """Load the C type support of every message and service type a worker's nodes create, before forking.

    rclpy loads a type's support on its first publisher, subscription or service in a process, and the first load
    also imports ``rosidl_generator_py`` (its parser, lark): ~85 ms of CPU in every forked worker (66 ms for the
    first type), ~4.7 CPU-s for the node layout's 55 workers at N = 27, during a start-up that is CPU-bound on
    two cores. Loaded here once, the workers share it. test/test_warm_up_covers_the_graph.py checks that building
    every worker node kind loads nothing more.
    """
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415
    from geometry_msgs.msg import TwistStamped  # noqa: PLC0415
    from nav_msgs.msg import Odometry  # noqa: PLC0415
    from rcl_interfaces.msg import Log, ParameterEvent  # noqa: PLC0415
    from rcl_interfaces.srv import (  # noqa: PLC0415
        DescribeParameters,
        GetParameters,
        GetParameterTypes,
        ListParameters,
        SetParameters,
        SetParametersAtomically,
    )
    from rclpy.type_support import check_for_type_support  # noqa: PLC0415
    from rosgraph_msgs.msg import Clock  # noqa: PLC0415
    from std_msgs.msg import Float64MultiArray, UInt64  # noqa: PLC0415
    from type_description_interfaces.srv import GetTypeDescription  # noqa: PLC0415
    from visualization_msgs.msg import MarkerArray  # noqa: PLC0415

    for kind in (Odometry, TwistStamped, Float64MultiArray, UInt64, DiagnosticArray, MarkerArray, Clock,
                 ParameterEvent, Log, DescribeParameters, GetParameters, GetParameterTypes, ListParameters,
                 SetParameters, SetParametersAtomically, GetTypeDescription):
        check_for_type_support(kind)


def _warm_up_graph_nodes() -> None:
    """What only the graph's nodes call: the UAV node's odometry with body rates (``fleet_frames.world_state``) and
    the world node's metrics row without the reference engine's cached pairs (``world.step_metrics``: separation,
    link lengths, close pairs). test/test_warm_up_covers_the_graph.py checks that a graph run compiles nothing
    else."""
    import numpy as np  # noqa: PLC0415

    from fishuav_dynamics.core import fleet_frames  # noqa: PLC0415
    from fishuav_swarm.core import world  # noqa: PLC0415

    fleet_frames.world_state(np.zeros((2, 13)), "reduced")
    positions = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    adjacency = np.array([[False, True], [True, False]])
    estimates = np.zeros((2, 3))
    world.step_metrics(positions, estimates, adjacency, np.zeros(2, dtype=np.int64), estimates, estimates,
                       np.zeros((2, 1, 3)), np.zeros((2, 1, 3)), np.ones(3), np.full(3, 5.0),
                       commands_flown=np.full((2, 3), np.nan))


def _warm_up_csv_text() -> None:
    """The compiled trajectories.csv text (``fishuav_swarm.float_text``): the run command's own process and the
    CSV child call it at the first block, not the workers, so only ``every_path`` compiles it here."""
    import numpy as np  # noqa: PLC0415

    from fishuav_swarm.float_text import float_text, trajectory_lines  # noqa: PLC0415

    floats = np.array([[0.5, -1.25, 3e-30, np.nan, 2.0, 1e20, 0.1], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]])
    trajectory_lines(["0.2"], np.zeros(2, dtype=np.int64), np.array([0, 1]), np.array([True, False]),
                     np.array([1, 0]), floats, np.isnan(floats))
    float_text(floats)


def _warm_up_bag_odometry() -> None:
    """The bag's compiled Odometry pass (``fishuav_msgs_py.cdr_kernels``, fleets of 64 UAVs or more): only the
    reference run's bag child calls it, so only ``every_path`` compiles it here."""
    import numpy as np  # noqa: PLC0415

    from fishuav_msgs_py import cdr  # noqa: PLC0415

    rows = np.ones((cdr.COMPILED_ODOMETRY_MIN_ROWS, 3))
    cdr.odometry_fields(rows, rows, rows, rows)


def process_name(argv: list[str]) -> str:
    """The forked worker's name in ps/top/pgrep (15 bytes): ``fw`` and its first node, ``+`` if more."""
    nodes = argv[argv.index("--nodes") + 1].split(",") if "--nodes" in argv else ["?"]
    return (f"fw {nodes[0]}" + ("+" if len(nodes) > 2 else ""))[:15]


def _set_process_name(name: str) -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except OSError:
        pass


def _child(argv: list[str], request_fd: int, reply_fd: int) -> None:
    os.close(request_fd)
    os.close(reply_fd)
    _set_process_name(process_name(argv))
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    from fishuav_swarm.launch import worker  # noqa: PLC0415 (already imported before the fork)

    code = 1
    try:
        code = worker.main(argv)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def serve(request_fd: int, reply_fd: int) -> int:
    from fishuav_swarm.launch import worker  # noqa: PLC0415

    worker.die_with_parent()
    warm_up()
    warm_up_type_support()
    replies = os.fdopen(reply_fd, "w", buffering=1, closefd=False)
    requests = os.fdopen(request_fd, "r", closefd=False)
    replies.write("ready\n")
    children: set[int] = set()

    def reap(*_: object) -> None:
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            children.discard(pid)
            replies.write(f"exit {pid} {os.waitstatus_to_exitcode(status)}\n")

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the launcher signals the workers themselves
    for line in requests:
        argv = json.loads(line)
        pid = os.fork()
        if pid == 0:
            _child(argv, request_fd, reply_fd)
        children.add(pid)
        replies.write(f"pid {pid}\n")
        reap()
    while children:  # the launcher closed the request pipe: reap the rest
        try:
            pid, status = os.waitpid(-1, 0)
        except ChildProcessError:
            break
        children.discard(pid)
        replies.write(f"exit {pid} {os.waitstatus_to_exitcode(status)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(serve(int(sys.argv[1]), int(sys.argv[2])))
