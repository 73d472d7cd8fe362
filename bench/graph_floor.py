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

    .venv/bin/python bench/graph_floor.py [--n 27] [--layouts packed,single] [--ticks 150] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

DT = 0.2  # s, simulated time per tick (Table 5.2)
WARMUP_TICKS = 10


def topology(n: int) -> tuple[list[list[int]], dict[str, list]]:
    """Neighbour lists of the first step (evade, lattice start) and one realistic payload of each record."""
    from fishuav_msgs_py import records
    from fishuav_swarm.config import load_config
    from fishuav_swarm.core import world
    from fishuav_swarm.engine.reference import ReferenceEngine

    config = load_config("evade", overrides={"swarm": {"n_agents": n}})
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

    def bump(self, table: dict, key: object) -> int:
        self.received += 1
        table[key] = table.get(key, 0) + 1
        return table[key]


def build_agents(node_factory, agents: list[int], neighbours: list[list[int]], payload: dict, counter: Counter,
                 with_attacker: bool, n: int) -> list:
    """The UAV, diffusion (and attacker) nodes of one process: the real topics and QoS, count-only callbacks."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    from fishuav_msgs_py import names, qos

    nodes = []
    odometry = Odometry()
    odometry.header.frame_id = names.WORLD_FRAME
    command = TwistStamped()
    for k in agents:
        uav = node_factory("uav", names.uav_namespace(k))
        dif = node_factory("diffusion", names.uav_namespace(k))
        nodes += [uav, dif]
        odom_pub = uav.create_publisher(Odometry, names.odom_topic(k), qos.ODOM_QOS)
        cmd_pub = dif.create_publisher(TwistStamped, names.cmd_vel_topic(k), qos.COMMAND_QOS)
        exchange_pub = dif.create_publisher(Float64MultiArray, names.diffusion_topic(k), qos.EXCHANGE_QOS)
        estimate_pub = dif.create_publisher(Float64MultiArray, names.estimate_topic(k), qos.READER_QOS)
        state = {"status": 0, "sensing": 0, "exchanges": {}, "sent": 0, "needed": len(neighbours[k])}

        def maybe_exchange(state=state, exchange_pub=exchange_pub, k=k, cmd_pub=cmd_pub,
                           estimate_pub=estimate_pub) -> None:
            step = state["sent"]
            if state["status"] > step and state["sensing"] > step:
                state["sent"] += 1
                exchange_pub.publish(payload["exchange"][k])
                maybe_decide()

        def maybe_decide(state=state, cmd_pub=cmd_pub, estimate_pub=estimate_pub, k=k) -> None:
            step = state.get("decided", 0)
            if state["sent"] > step and all(state["exchanges"].get(j, 0) > step for j in neighbours[k]):
                state["decided"] = step + 1
                cmd_pub.publish(command)
                estimate_pub.publish(payload["estimate"][k])

        def on_status(_msg, state=state) -> None:
            counter.received += 1
            state["status"] += 1
            maybe_exchange(state)

        def on_sensing(_msg, state=state) -> None:
            counter.received += 1
            state["sensing"] += 1
            maybe_exchange(state)

        def on_exchange(_msg, j, state=state) -> None:
            counter.bump(state["exchanges"], j)
            maybe_decide(state)

        def on_cmd(_msg, odom_pub=odom_pub) -> None:
            counter.received += 1
            odom_pub.publish(odometry)

        dif.create_subscription(Float64MultiArray, names.STATUS, on_status, qos.STATUS_READER_QOS)
        dif.create_subscription(Float64MultiArray, names.sensing_topic(k), on_sensing, qos.READER_QOS)
        dif.create_subscription(Odometry, names.odom_topic(k), lambda _m: setattr(counter, "received",
                                counter.received + 1), qos.ODOM_READER_QOS)
        for j in neighbours[k]:
            dif.create_subscription(Float64MultiArray, names.diffusion_topic(j),
                                    lambda m, j=j, on=on_exchange: on(m, j), qos.EXCHANGE_READER_QOS)
        uav.create_subscription(TwistStamped, names.cmd_vel_topic(k), on_cmd, qos.READER_QOS)
        uav.create_subscription(Float64MultiArray, names.STATUS, lambda _m: setattr(counter, "received",
                                counter.received + 1), qos.STATUS_READER_QOS)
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
                                         qos.ODOM_READER_QOS)
        attacker.create_subscription(Float64MultiArray, names.STATUS, lambda _m: setattr(
            counter, "received", counter.received + 1), qos.STATUS_READER_QOS)
    return nodes


def make_factory(rclpy_module):
    return lambda name, namespace: rclpy_module.create_node(name, namespace=namespace)


def worker_main(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor

    from fishuav_msgs_py import names
    neighbours, payload = topology(args.n)
    agents = [int(a) for a in args.agents.split(",") if a]
    rclpy.init()
    counter = Counter()
    nodes = build_agents(make_factory(rclpy), agents, neighbours, payload, counter, args.with_attacker, args.n)
    executor = EventsExecutor()
    for node in nodes:
        executor.add_node(node)
    world_seen = False
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        alive = nodes[0].count_publishers(names.STATUS) > 0
        if alive:
            world_seen = True
        elif world_seen:
            break  # the world left: done
    executor.shutdown()
    rclpy.shutdown()
    return 0


def run_layout(layout: str, n: int, ticks: int, workers: int, timeout: float) -> dict:
    """Run the floor graph once: the world here, the agents in ``workers`` processes (0: in this process)."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from fishuav_msgs_py import names, qos

    neighbours, payload = topology(n)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "61"))
    os.environ.update(env)
    groups = [[k for k in range(n) if k % workers == w] for w in range(workers)] if workers else []
    procs = [subprocess.Popen([sys.executable, __file__, "--worker", "--n", str(n), "--agents",
                               ",".join(map(str, group)), "--timeout", str(timeout)]
                              + (["--with-attacker"] if w == len(groups) - 1 else []), env=env)
             for w, group in enumerate(groups)]
    rclpy.init()
    counter = Counter()
    world = rclpy.create_node("world")
    nodes = [world]
    if not workers:
        nodes += build_agents(make_factory(rclpy), list(range(n)), neighbours, payload, counter, True, n)
    clock_pub = world.create_publisher(Clock, names.CLOCK, qos.CLOCK_QOS)
    status_pub = world.create_publisher(Float64MultiArray, names.STATUS, qos.STATUS_QOS)
    sensing_pubs = [world.create_publisher(Float64MultiArray, names.sensing_topic(k), qos.READER_QOS)
                    for k in range(n)]
    odom: dict[int, int] = {}
    estimates: dict[int, int] = {}
    attacker = {"count": 0}
    world.create_subscription(Odometry, names.ATTACKER_ODOM, lambda _m: counter.bump(attacker, "count"),
                              qos.ODOM_READER_QOS)
    for k in range(n):
        world.create_subscription(Odometry, names.odom_topic(k), lambda _m, k=k: counter.bump(odom, k),
                                  qos.ODOM_READER_QOS)
        world.create_subscription(Float64MultiArray, names.estimate_topic(k),
                                  lambda _m, k=k: counter.bump(estimates, k), qos.READER_QOS)
    executor = EventsExecutor()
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
    published = {"count": 0}
    clock = Clock()

    def tick() -> None:
        clock_pub.publish(clock)
        status_pub.publish(payload["status"])
        for pub, msg in zip(sensing_pubs, payload["sensing"], strict=True):
            pub.publish(msg)
        published["count"] += 2 + n

    def tick_complete(step: int) -> bool:
        return (attacker["count"] > step and len(odom) == n and min(odom.values()) > step
                and len(estimates) == n and min(estimates.values()) > step)

    cpu0 = _tree_cpu(os.getpid())
    tick()
    start = None
    step = 0
    while step < ticks:
        executor.spin_once(timeout_sec=1.0)
        if time.monotonic() > deadline + ticks:
            raise SystemExit(f"{layout}: stalled at tick {step}")
        while tick_complete(step):
            step += 1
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
    for proc in procs:
        proc.wait(timeout=30)
    measured = ticks - WARMUP_TICKS
    per_tick_published = 3 * n + 2 + n + 1  # world: clock, status, sensing; agents: exchange, cmd, estimate, odom
    return {"layout": layout, "n": n, "processes": 1 + len(procs), "ticks": measured,
            "wall_per_tick_ms": 1e3 * wall / measured, "rtf": measured * DT / wall,
            "cpu_per_tick_ms": 1e3 * cpu / measured, "published_per_tick": per_tick_published,
            "received_per_tick_here": received / measured, "startup_cpu_s": cpu_start - cpu0}


def _tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) of ``pid`` and its live children, from /proc (Linux)."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(entry) == pid or int(fields[1]) == pid:
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=27)
    parser.add_argument("--layouts", default="packed,single", help="comma list of packed, single, agent")
    parser.add_argument("--ticks", type=int, default=150, help=f"ticks per run (the first {WARMUP_TICKS} unmeasured)")
    parser.add_argument("--timeout", type=float, default=120.0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--agents", default="", help=argparse.SUPPRESS)
    parser.add_argument("--with-attacker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker_main(args)
    cores = os.cpu_count() or 1
    workers = {"packed": min(cores, args.n), "single": 0, "agent": args.n}
    rows = []
    print(f"machine: {platform.machine()}, {cores} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}; evade N={args.n}, {args.ticks} ticks ({WARMUP_TICKS} warm-up)")
    for layout in args.layouts.split(","):
        if layout not in workers:
            parser.error(f"--layouts: unknown layout {layout!r}")
        rows.append(run_layout(layout, args.n, args.ticks, workers[layout], args.timeout))
    print("\n| layout | N | processes | floor RTF | wall ms/tick | CPU ms/tick (all processes) | published/tick |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['layout']} | {r['n']} | {r['processes']} | {r['rtf']:.1f}x | {r['wall_per_tick_ms']:.1f} | "
              f"{r['cpu_per_tick_ms']:.1f} | {r['published_per_tick']} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
