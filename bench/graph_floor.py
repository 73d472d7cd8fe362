"""The lockstep's message floor: the graph's exact message pattern with no work, as an upper bound on RTF.

Every tick of the ROS engine publishes and delivers the same messages whatever the agents compute: the
world's /clock, /swarm/status and N sensing records; each diffusion node's exchange (to its graph
neighbours), command and estimate; each UAV's odometry (to the world, its diffusion node and the attacker);
the attacker's odometry. This benchmark builds that graph with the real topic names, message types, QoS
profiles and realistic payloads (records encoded once by the real codecs from a reference-engine state), in
the same process layout as ``--layout packed|single|agent`` (world in the runner; agents spread over worker
processes, k mod W; the attacker in the last worker), and runs the same trigger chain:

    world: clock + status + sensing_k  ->  diffusion k: exchange  ->  (all neighbours' exchanges in)
    diffusion k: cmd_vel + estimate  ->  uav k: odometry  ->  (all odometry in) attacker: odometry
    ->  (all odometry, estimates and the attacker in) world: next tick

Callbacks only count what they receive: no decoding, no cores, no vehicles, no markers, no recording, no
neighbour changes (the neighbour sets of the first step are kept, so no re-subscription churn). What is left
is rclpy + Fast DDS moving the tick's messages (publish, serialise, deliver, take, build Python messages,
dispatch callbacks) in Python on this machine: the RTF it reaches (simulated 0.2 s per tick) bounds from
above what the real graph can reach with the same layout, whatever the cores cost.

With ``--take raw`` every subscription takes CDR bytes (``raw=True``) and every message is published as bytes
serialised once, as the real graph's nodes do since issue 16: no Python message objects on either side.

    .venv/bin/python bench/graph_floor.py [--n 27] [--layouts packed,single] [--ticks 150] [--take typed|raw]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import graph as bench_graph  # bench/graph.py: the /proc process-tree helpers
import numpy as np

from fishuav_swarm.launch import launcher

DT = 0.2  # s, simulated time per tick (Table 5.2)
WARMUP_TICKS = 10


def topology(n: int) -> tuple[list[list[int]], dict[str, list]]:
    """Neighbour lists of the first step (evade, lattice start) and one realistic payload of each record."""
    from fishuav_msgs_py import records
    from fishuav_swarm.config import load_config
    from fishuav_swarm.core import world
    from fishuav_swarm.engine.reference import ReferenceEngine

    config = load_config("evade", overrides={"swarm": {"n": n}})
    engine = ReferenceEngine(config, vehicle="kinematic")
    ids = engine.alive_ids
    view = world.perceive(ids, engine.positions[ids], config.swarm)
    neighbours = [[int(ids[r]) for r, ok in zip(rows, mask, strict=True) if ok]
                  for rows, mask in zip(view.neighbor_rows, view.neighbor_mask, strict=True)]
    sensed = [[int(ids[r]) for r, ok in zip(rows, mask, strict=True) if ok]
              for rows, mask in zip(view.sensed_rows, view.sensed_mask, strict=True)]
    payload = {
        "sensing": [records.encode(records.SENSING, {
            "step": [0], "agent": [k], "food_direction": [1.0, 0.0, 0.0], "food_distance": [100.0],
            "attacker_direction": [0.0, 1.0, 0.0], "attacker_distance": [10.0], "degree": [len(neighbours[k])],
            "neighbors": neighbours[k], "sensed_ids": sensed[k],
            "sensed_positions": engine.positions[sensed[k]].reshape(-1),
            "sensed_velocities": np.zeros(3 * len(sensed[k]))}) for k in range(n)],
        "exchange": [records.encode(records.EXCHANGE, {
            "step": [0], "sender": [k], "degree": [len(neighbours[k])], "position": engine.positions[k],
            "velocity": [0.0] * 3, "psi_food": [1.0] * 3, "psi_attacker": [1.0] * 3, "psi_velocity": [1.0] * 3})
            for k in range(n)],
        "estimate": [records.encode(records.ESTIMATE, {
            "step": [0], "agent": [k], "zone": [1], "w_food": [1.0] * 3, "w_attacker": [1.0] * 3,
            "w_food_noncoop": [1.0] * 3, "w_attacker_noncoop": [1.0] * 3, "command": [0.5] * 3})
            for k in range(n)],
        "status": records.encode(records.STATUS, {"step": [0], "alive": list(range(n)), "done": [0]}),
    }
    return neighbours, payload


class Counter:
    """Per-step message counts: a trigger fires once when a set of counts reaches the step."""

    def __init__(self) -> None:
        self.received = 0

    def tally(self, _msg: object = None) -> None:
        """A callback that only counts."""
        self.received += 1

    def bump(self, table: dict, key: object) -> int:
        self.received += 1
        table[key] = table.get(key, 0) + 1
        return table[key]


class FloorAgent:
    """One agent's trigger chain with count-only callbacks (see the module docstring)."""

    def __init__(self, k: int, neighbours: list[int], payload: dict, counter: Counter, odometry, command,
                 odom_pub, cmd_pub, exchange_pub, estimate_pub) -> None:
        self.k, self.neighbours, self.payload, self.counter = k, neighbours, payload, counter
        self.odometry, self.command = odometry, command
        self.odom_pub, self.cmd_pub = odom_pub, cmd_pub
        self.exchange_pub, self.estimate_pub = exchange_pub, estimate_pub
        self.status = self.sensing = self.sent = self.decided = 0
        self.exchanges: dict[int, int] = {}

    def on_status(self, _msg) -> None:
        self.counter.tally()
        self.status += 1
        self._maybe_exchange()

    def on_sensing(self, _msg) -> None:
        self.counter.tally()
        self.sensing += 1
        self._maybe_exchange()

    def on_exchange(self, _msg, sender: int) -> None:
        self.counter.bump(self.exchanges, sender)
        self._maybe_decide()

    def on_cmd(self, _msg) -> None:
        self.counter.tally()
        self.odom_pub.publish(self.odometry)

    def _maybe_exchange(self) -> None:
        if self.status > self.sent and self.sensing > self.sent:
            self.sent += 1
            self.exchange_pub.publish(self.payload["exchange"][self.k])
            self._maybe_decide()

    def _maybe_decide(self) -> None:
        step = self.decided
        if self.sent > step and all(self.exchanges.get(j, 0) > step for j in self.neighbours):
            self.decided += 1
            self.cmd_pub.publish(self.command)
            self.estimate_pub.publish(self.payload["estimate"][self.k])


def as_bytes(payload: dict) -> dict:
    """The payload's messages serialised once (``--take raw``: published as bytes)."""
    from rclpy.serialization import serialize_message

    return {key: [serialize_message(m) for m in value] if isinstance(value, list) else serialize_message(value)
            for key, value in payload.items()}


def build_agents(node_factory, agents: list[int], neighbours: list[list[int]], payload: dict, counter: Counter,
                 with_attacker: bool, n: int, roles: tuple[str, ...] = ("uav", "diffusion"),
                 raw: bool = False) -> list:
    """The UAV and/or diffusion nodes (``roles``) of ``agents`` and maybe the attacker, for one process: the
    real topics and QoS, count-only callbacks (``raw``: bytes taken and published, ``payload`` from
    :func:`as_bytes`)."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from fishuav_msgs_py import names, qos

    nodes = []
    odometry = Odometry()
    odometry.header.frame_id = names.WORLD_FRAME
    command = TwistStamped()
    if raw:
        odometry, command = serialize_message(odometry), serialize_message(command)
    for k in agents:
        uav = node_factory("uav", names.uav_namespace(k)) if "uav" in roles else None
        dif = node_factory("diffusion", names.uav_namespace(k)) if "diffusion" in roles else None
        nodes += [node for node in (uav, dif) if node is not None]
        odom_pub = uav.create_publisher(Odometry, names.odom_topic(k), qos.ODOM_QOS) if uav else None
        cmd_pub = exchange_pub = estimate_pub = None
        if dif:
            cmd_pub = dif.create_publisher(TwistStamped, names.cmd_vel_topic(k), qos.COMMAND_QOS)
            exchange_pub = dif.create_publisher(Float64MultiArray, names.diffusion_topic(k), qos.EXCHANGE_QOS)
            estimate_pub = dif.create_publisher(Float64MultiArray, names.estimate_topic(k), qos.READER_QOS)
        agent = FloorAgent(k, neighbours[k], payload, counter, odometry, command, odom_pub, cmd_pub,
                           exchange_pub, estimate_pub)
        if uav:
            uav.create_subscription(TwistStamped, names.cmd_vel_topic(k), agent.on_cmd, qos.READER_QOS, raw=raw)
            uav.create_subscription(Float64MultiArray, names.STATUS, counter.tally,
                                    qos.STATUS_READER_QOS, raw=raw)
        if not dif:
            continue
        on_status, on_sensing, on_exchange = agent.on_status, agent.on_sensing, agent.on_exchange
        dif.create_subscription(Float64MultiArray, names.STATUS, on_status, qos.STATUS_READER_QOS, raw=raw)
        dif.create_subscription(Float64MultiArray, names.sensing_topic(k), on_sensing, qos.READER_QOS, raw=raw)
        dif.create_subscription(Odometry, names.odom_topic(k), counter.tally, qos.ODOM_READER_QOS, raw=raw)
        for j in neighbours[k]:
            dif.create_subscription(Float64MultiArray, names.diffusion_topic(j),
                                    lambda m, j=j, on=on_exchange: on(m, j), qos.EXCHANGE_READER_QOS, raw=raw)
    if with_attacker:
        attacker = node_factory("attacker", names.ATTACKER_NAMESPACE)
        nodes.append(attacker)
        pub = attacker.create_publisher(Odometry, names.ATTACKER_ODOM, qos.ODOM_QOS)
        seen: dict[int, int] = {}
        progress = {"sent": 0}

        def on_odom(_msg, k) -> None:
            counter.bump(seen, k)
            if len(seen) == n and min(seen.values()) > progress["sent"]:
                progress["sent"] += 1
                pub.publish(odometry)

        for k in range(n):
            attacker.create_subscription(Odometry, names.odom_topic(k), lambda m, k=k: on_odom(m, k),
                                         qos.ODOM_READER_QOS, raw=raw)
        attacker.create_subscription(Float64MultiArray, names.STATUS, counter.tally,
                                     qos.STATUS_READER_QOS, raw=raw)
    return nodes


def make_executor(kind: str):
    """The executor every process of the floor graph spins."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    return EventsExecutor() if kind == "events" else SingleThreadedExecutor()


def make_factory(rclpy_module):
    return lambda name, namespace: rclpy_module.create_node(name, namespace=namespace)


def worker_main(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from fishuav_msgs_py import names
    neighbours, payload = topology(args.n)
    raw = args.take == "raw"
    if raw:
        payload = as_bytes(payload)
    agents = [int(a) for a in args.agents.split(",") if a]
    rclpy.init()
    counter = Counter()
    nodes = build_agents(make_factory(rclpy), agents, neighbours, payload, counter, args.with_attacker, args.n,
                         tuple(r for r in args.roles.split(",") if r), raw=raw)
    executor = make_executor(args.executor)
    for node in nodes:
        executor.add_node(node)
    world_seen = False
    started = time.monotonic()
    last_check = 0.0
    try:
        while world_seen or time.monotonic() - started < args.timeout:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - last_check < 0.5:
                continue
            last_check = time.monotonic()
            if nodes[0].count_publishers(names.STATUS) > 0:
                world_seen = True
            elif world_seen:
                break  # the world left: done
    except (ExternalShutdownException, KeyboardInterrupt):
        return 0  # the runner's SIGTERM once it has measured: rclpy shut the context down
    executor.shutdown()
    rclpy.shutdown()
    return 0


def worker_groups(layout: str, n: int, workers: int) -> list[tuple[list[int], tuple[str, ...], bool]]:
    """(agents, node roles, has the attacker) per worker process, as the runner lays them out."""
    both = ("uav", "diffusion")
    if layout == "single":
        return []
    if layout == "node":
        return ([([k], ("uav",), False) for k in range(n)] + [([k], ("diffusion",), False) for k in range(n)]
                + [([], (), True)])
    if layout == "agent":
        return [([k], both, False) for k in range(n)] + [([], (), True)]
    groups = [[k for k in range(n) if k % workers == w] for w in range(workers)]
    return [(group, both, w == len(groups) - 1) for w, group in enumerate(groups)]


def run_layout(layout: str, n: int, ticks: int, workers: int, timeout: float, executor_kind: str,
               default_profile: bool = False, raw: bool = False) -> dict:
    """Run the floor graph once: the world here, the agents in ``workers`` processes (0: in this process)."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from fishuav_msgs_py import names, qos

    neighbours, payload = topology(n)
    if raw:
        payload = as_bytes(payload)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "61"))
    processes = 1 + len(worker_groups(layout, n, workers))
    if not default_profile and launcher.needs_profile(processes, n, None):  # the runner's own Fast DDS profile
        profile = Path(tempfile.mkdtemp(prefix="graph_floor_")) / "fastdds_profile.xml"
        profile.write_text(launcher.fastdds_profile(processes, multi_host=False, shared_memory=True, fleet=n))
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    os.environ.update(env)
    shm_before = launcher.shm_files()
    procs = [subprocess.Popen([sys.executable, __file__, "--worker", "--n", str(n), "--agents",
                               ",".join(map(str, agents)), "--roles", ",".join(roles), "--timeout", str(timeout),
                               "--executor", executor_kind, "--take", "raw" if raw else "typed"]
                              + (["--with-attacker"] if attacker else []), env=env)
             for agents, roles, attacker in worker_groups(layout, n, workers)]
    rclpy.init()
    counter = Counter()
    world = rclpy.create_node("world")
    nodes = [world]
    if not workers:
        nodes += build_agents(make_factory(rclpy), list(range(n)), neighbours, payload, counter, True, n, raw=raw)
    clock_pub = world.create_publisher(Clock, names.CLOCK, qos.CLOCK_QOS)
    status_pub = world.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS)
    sensing_pubs = [world.create_publisher(Float64MultiArray, names.sensing_topic(k), qos.READER_QOS)
                    for k in range(n)]
    odom: dict[int, int] = {}
    estimates: dict[int, int] = {}
    attacker = {"count": 0}
    world.create_subscription(Odometry, names.ATTACKER_ODOM, lambda _m: counter.bump(attacker, "count"),
                              qos.ODOM_READER_QOS, raw=raw)
    for k in range(n):
        world.create_subscription(Odometry, names.odom_topic(k), lambda _m, k=k: counter.bump(odom, k),
                                  qos.ODOM_READER_QOS, raw=raw)
        world.create_subscription(Float64MultiArray, names.estimate_topic(k),
                                  lambda _m, k=k: counter.bump(estimates, k), qos.READER_QOS, raw=raw)
    executor = make_executor(executor_kind)
    for node in nodes:
        executor.add_node(node)
    # start when every writer sees its readers (the real runner's rule): exchanges their neighbours, the rest
    deadline = time.monotonic() + timeout
    expected_status = 2 * n + 1
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        ready = (status_pub.get_subscription_count() >= expected_status
                 and all(p.get_subscription_count() >= 1 for p in sensing_pubs)
                 and world.count_publishers(names.ATTACKER_ODOM) >= 1
                 and all(world.count_subscribers(names.diffusion_topic(k)) >= len(neighbours[k]) for k in range(n))
                 and all(world.count_publishers(names.estimate_topic(k)) >= 1 for k in range(n)))
        if ready:
            break
    else:
        raise SystemExit(f"{layout}: discovery did not complete within {timeout} s")
    time.sleep(1.0)
    clock = Clock()
    if raw:
        from rclpy.serialization import serialize_message

        clock = serialize_message(clock)

    def tick() -> None:
        clock_pub.publish(clock)
        status_pub.publish(payload["status"])
        for pub, msg in zip(sensing_pubs, payload["sensing"], strict=True):
            pub.publish(msg)

    def tick_complete(step: int) -> bool:
        return (attacker["count"] > step and len(odom) == n and min(odom.values()) > step
                and len(estimates) == n and min(estimates.values()) > step)

    cpu0 = _tree_cpu(os.getpid())
    tick()
    start = None
    step = 0
    last_progress = time.monotonic()
    while step < ticks:
        executor.spin_once(timeout_sec=1.0)
        if time.monotonic() - last_progress > timeout:
            late_odom = sorted(k for k in range(n) if odom.get(k, 0) <= step)
            late_estimates = sorted(k for k in range(n) if estimates.get(k, 0) <= step)
            raise SystemExit(f"{layout}: stalled at tick {step} (nothing for {timeout} s): odometry missing from "
                             f"{late_odom}, estimates from {late_estimates}, attacker {attacker['count']}")
        while tick_complete(step):
            step += 1
            last_progress = time.monotonic()
            if step == WARMUP_TICKS:
                start, cpu_start, received_start = time.perf_counter(), _tree_cpu(os.getpid()), counter.received
            if step < ticks:
                tick()
    wall = time.perf_counter() - start
    cpu = _tree_cpu(os.getpid()) - cpu_start
    received = counter.received - received_start
    executor.shutdown()
    world.destroy_node()
    rclpy.shutdown()
    for proc in procs:  # measured: the workers may go (they would also leave once the world's node is gone)
        proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    launcher.remove_orphaned_shm(shm_before)  # Fast DDS segments of this run's processes that nobody maps
    measured = ticks - WARMUP_TICKS
    per_tick_published = 2 + n + 4 * n + 1  # world: clock, status, n sensing; agents: exchange, cmd, estimate, odom
    return {"layout": layout, "n": n, "take": "raw" if raw else "typed", "processes": 1 + len(procs), "ticks": measured,
            "wall_per_tick_ms": 1e3 * wall / measured, "rtf": measured * DT / wall,
            "cpu_per_tick_ms": 1e3 * cpu / measured, "published_per_tick": per_tick_published,
            "received_per_tick_here": received / measured, "startup_cpu_s": cpu_start - cpu0}


def _tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) of ``pid`` and every live process below it, from /proc (Linux)."""
    total = 0
    for member in bench_graph.descendants(pid):
        try:
            fields = Path(f"/proc/{member}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total / bench_graph.CLK_TCK


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=27)
    parser.add_argument("--layouts", default="packed,single", help="comma list of packed, single, agent, node")
    parser.add_argument("--ticks", type=int, default=150, help=f"ticks per run (the first {WARMUP_TICKS} unmeasured)")
    parser.add_argument("--timeout", type=float, default=120.0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--agents", default="", help=argparse.SUPPRESS)
    parser.add_argument("--with-attacker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--roles", default="uav,diffusion", help=argparse.SUPPRESS)
    parser.add_argument("--fastdds-defaults", action="store_true",
                        help="no Fast DDS profile (default 512 KiB shared-memory segment) instead of the runner's")
    parser.add_argument("--executor", choices=("events", "single-threaded"), default="events",
                        help="rclpy.experimental.EventsExecutor (what the graph uses) or SingleThreadedExecutor")
    parser.add_argument("--take", choices=("typed", "raw"), default="typed",
                        help="typed: Python messages published and taken; raw: CDR bytes both ways (the real nodes')")
    args = parser.parse_args()
    if args.worker:
        return worker_main(args)
    cores = os.cpu_count() or 1
    workers = {"packed": min(cores, args.n), "single": 0, "agent": args.n, "node": 2 * args.n}
    rows = []
    print(f"machine: {platform.machine()}, {cores} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}; evade N={args.n}, {args.ticks} ticks ({WARMUP_TICKS} warm-up)")
    for layout in args.layouts.split(","):
        if layout not in workers:
            parser.error(f"--layouts: unknown layout {layout!r}")
        rows.append(run_layout(layout, args.n, args.ticks, workers[layout], args.timeout, args.executor,
                               args.fastdds_defaults, args.take == "raw"))
    print("\n| layout | N | take | processes | floor RTF | wall ms/tick | CPU ms/tick (all processes) "
          "| published/tick |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['layout']} | {r['n']} | {r['take']} | {r['processes']} | {r['rtf']:.1f}x "
              f"| {r['wall_per_tick_ms']:.1f} | {r['cpu_per_tick_ms']:.1f} | {r['published_per_tick']} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
