"""Three "hosts" on one machine: a multi-host run over real UDP between network namespaces.

    sudo .venv/bin/python scripts/multihost_netns.py [--hosts 3] [--n 27] [--duration 20] [--multicast]
        [--cut 3 --cut-at 8 [--heal-at 20]] [--rtf R] [--keep] [--out DIR]

Sets up (and always tears down) namespaces ``<tag>-h1..hN`` with one veth each into a bridge that lives in
its own namespace ``<tag>-br`` (10.78.<x>.11, .12, ...), so nothing touches the machine's own interfaces.
Every host runs ``python -m fishuav_swarm.run --part I/N`` with Fast DDS on ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``
(shared memory would short-cut the network: ``/dev/shm`` is common to all namespaces) and, unless
``--multicast``, ``--peers`` with the other hosts' addresses (``ROS_STATIC_PEERS``). Then it runs the same
configuration on one host (localhost, ``--layout packed``) and compares ``trajectories.csv`` byte for byte.

``--cut I --cut-at S`` takes host I's link down S wall seconds after the world's first tick (a partition) and
``--heal-at S`` brings it back (``--rtf R`` paces the hosts' run to R times real time, so that the cut and the
heal fall at the same simulated times on a fast machine and a slow one; the single-host comparison is not paced).
The script then reports what the world saw (lost agents and when), how each
host's processes ended and, after a heal, whether the run still equals the single-host one.

Exit codes: 0 success (equal, or the partition run completed), 1 mismatch or failure, 77 skipped
(not root / network namespaces not permitted; the reason is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SKIPPED = 77
REPO = Path(__file__).resolve().parents[1]


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True)


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be used here (None when they can)."""
    if os.geteuid() != 0:
        return "needs root for ip netns"
    probe = f"fhprobe{secrets.token_hex(3)}"
    try:
        result = _ip("netns", "add", probe, check=False)
    except FileNotFoundError:
        return "the ip command (iproute2) is not installed"
    if result.returncode != 0:
        return f"ip netns add failed: {result.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


class Network:
    """``hosts`` namespaces joined by a bridge in its own namespace; a context manager that tears down."""

    def __init__(self, hosts: int, tag: str | None = None) -> None:
        self.tag = tag or f"fh{secrets.token_hex(2)}"
        self.hosts = hosts
        self.subnet = 10 + int(self.tag[-2:], 16) % 200  # 10.78.<subnet>.0/24, per run
        self.addresses = [f"10.78.{self.subnet}.{11 + i}" for i in range(hosts)]

    def host(self, index: int) -> str:
        """Namespace name of host ``index`` (1-based)."""
        return f"{self.tag}-h{index}"

    @property
    def bridge(self) -> str:
        return f"{self.tag}-br"

    def __enter__(self) -> Network:
        try:
            _ip("netns", "add", self.bridge)
            self.exec(self.bridge, "ip", "link", "set", "lo", "up")
            self.exec(self.bridge, "ip", "link", "add", "br0", "type", "bridge")
            self.exec(self.bridge, "ip", "link", "set", "br0", "up")
            for i in range(1, self.hosts + 1):
                ns = self.host(i)
                _ip("netns", "add", ns)
                _ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", f"p{i}", "netns",
                    self.bridge)
                self.exec(self.bridge, "ip", "link", "set", f"p{i}", "master", "br0", "up")
                self.exec(ns, "ip", "link", "set", "lo", "up")
                self.exec(ns, "ip", "addr", "add", f"{self.addresses[i - 1]}/24", "dev", "eth0")
                self.exec(ns, "ip", "link", "set", "eth0", "up")
                self.exec(ns, "ip", "route", "add", "224.0.0.0/4", "dev", "eth0")  # multicast discovery
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        for ns in [self.host(i) for i in range(1, self.hosts + 1)] + [self.bridge]:
            _ip("netns", "del", ns, check=False)  # deleting a namespace deletes its veth ends

    def exec(self, ns: str, *cmd: str) -> subprocess.CompletedProcess:
        return subprocess.run(["ip", "netns", "exec", ns, *cmd], check=True, capture_output=True, text=True)

    def set_link(self, index: int, up: bool) -> None:
        """Cut (``up=False``) or heal host ``index``'s link at the bridge."""
        self.exec(self.bridge, "ip", "link", "set", f"p{index}", "up" if up else "down")


def run_command(args: argparse.Namespace, out: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "fishuav_swarm.run", "--scenario", args.scenario, "--n", str(args.n), "--seed",
            str(args.seed), "--vehicle", args.vehicle, "--duration", str(args.duration), "--domain-id",
            str(args.domain_id), "--barrier-timeout", str(args.barrier_timeout), "--out", str(out), "--no-plot",
            "--quiet", *extra]


def run_hosts(net: Network, args: argparse.Namespace, out: Path) -> dict:
    """Every part in its namespace; optional cut / heal of one host's link; returns what happened."""
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4", PYTHONUNBUFFERED="1")
    procs = []
    for i in range(1, net.hosts + 1):
        extra = ["--part", f"{i}/{net.hosts}", "--layout", args.layout, "--rtf", str(args.rtf)]
        if not args.multicast:
            extra += ["--peers", ",".join(a for j, a in enumerate(net.addresses, 1) if j != i)]
        log = open(out / f"host{i}.log", "w")  # noqa: SIM115 (closed below)
        procs.append((subprocess.Popen(["ip", "netns", "exec", net.host(i),
                                        *run_command(args, out / f"host{i}", extra)],
                                       env=env, stdout=log, stderr=subprocess.STDOUT), log))
    started = time.monotonic()
    events = []
    pending = []
    if args.cut:
        pending.append((args.cut_at, False))
        if args.heal_at is not None:
            pending.append((args.heal_at, True))
    ended: dict[int, float] = {}
    deadline = started + args.timeout
    first_tick: list[float] = []
    try:
        _supervise(net, args, procs, pending, events, ended, started, deadline, out / "host1" / "metrics.csv",
                   first_tick)
    finally:  # also on Ctrl-C / SIGTERM: no part outlives the script
        result = _reap(procs, events, ended, started)
    result["world_started_s"] = first_tick[0] if first_tick else None
    return result


def _world_ticking(metrics: Path) -> bool:
    """Whether the world has recorded its first step (a data row in host 1's metrics.csv)."""
    try:
        with metrics.open() as f:
            return len(f.readlines()) >= 2
    except OSError:
        return False


def _supervise(net: Network, args: argparse.Namespace, procs: list, pending: list, events: list,
               ended: dict[int, float], started: float, deadline: float, metrics: Path,
               first_tick: list[float]) -> None:
    """Cut / heal at their times after the world's first tick (start-up, i.e. discovery across the hosts, takes
    5-13 s depending on the machine: a cut before the graph is complete would only test discovery)."""
    while len(ended) < len(procs) and time.monotonic() < deadline:
        now = time.monotonic() - started
        if not first_tick and pending and _world_ticking(metrics):
            first_tick.append(round(now, 2))
        while pending and first_tick and now - first_tick[0] >= pending[0][0]:
            _, up = pending.pop(0)
            net.set_link(args.cut, up)
            events.append({"t_wall_s": round(now, 2), "host": args.cut, "link": "up" if up else "down"})
        for i, (proc, _) in enumerate(procs, 1):
            if i not in ended and proc.poll() is not None:
                ended[i] = round(time.monotonic() - started, 2)
        time.sleep(0.1)


def _reap(procs: list, events: list, ended: dict[int, float], started: float) -> dict:
    for proc, log in procs:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()  # reaped: the report shows -9, not None
        log.close()
    return {"events": events, "exit_codes": [proc.returncode for proc, _ in procs],
            "ended_after_s": [ended.get(i) for i in range(1, len(procs) + 1)],
            "wall_s": round(time.monotonic() - started, 2)}


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/multihost_netns.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--hosts", type=int, default=3)
    parser.add_argument("--n", type=int, default=27)
    parser.add_argument("--scenario", default="evade")
    parser.add_argument("--vehicle", default="dynamic")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--layout", default="packed")
    parser.add_argument("--domain-id", type=int, default=os.getpid() % 90 + 5)
    parser.add_argument("--barrier-timeout", type=float, default=10.0)
    parser.add_argument("--multicast", action="store_true", help="discover by multicast instead of --peers")
    parser.add_argument("--cut", type=int, default=0, metavar="I", help="take host I's link down mid-run")
    parser.add_argument("--cut-at", type=float, default=8.0, help="wall seconds after the world's first tick")
    parser.add_argument("--heal-at", type=float, default=None, help="wall seconds after the world's first tick")
    parser.add_argument("--rtf", type=float, default=0.0,
                        help="pace the hosts' run to this many times real time (0: as fast as it goes)")
    parser.add_argument("--timeout", type=float, default=600.0, help="wall seconds before giving up")
    parser.add_argument("--out", type=Path, default=None, help="keep the run directories here")
    parser.add_argument("--figure", type=Path, default=None,
                        help="also plot alive agents / centroid distance over time of this run (and the "
                             "single-host one) to this PNG")
    args = parser.parse_args(argv)
    reason = netns_unavailable()
    if reason:
        print(f"skipped: {reason}")
        return SKIPPED
    signal.signal(signal.SIGTERM, _terminate)  # a killed script still tears its namespaces down
    out = args.out or Path(tempfile.mkdtemp(prefix="fishuav-multihost-"))
    out.mkdir(parents=True, exist_ok=True)
    with Network(args.hosts) as net:
        report = {"namespaces": [net.host(i) for i in range(1, net.hosts + 1)] + [net.bridge],
                  "addresses": net.addresses, "discovery": "multicast" if args.multicast else "static peers",
                  **run_hosts(net, args, out)}
    summary_file = out / "host1" / "summary.json"
    world = json.loads(summary_file.read_text()) if summary_file.exists() else None
    if world:
        report["world"] = {k: world.get(k) for k in ("steps", "sim_time_s", "wall_time_s", "real_time_factor",
                                                      "lost_agents", "rejoined_agents", "survivors", "reached",
                                                      "startup_s")}
    ok = world is not None and report["exit_codes"][0] == 0
    if ok and (not args.cut or args.heal_at is not None):
        single = subprocess.run(run_command(args, out / "single", ["--layout", args.layout]),
                                env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
                                capture_output=True, text=True)
        same = (single.returncode == 0 and (out / "single" / "trajectories.csv").read_bytes()
                == (out / "host1" / "trajectories.csv").read_bytes())
        report["equals_single_host"] = same
        ok = (same or bool(args.cut)) and all(code == 0 for code in report["exit_codes"])
    report["out"] = str(out)
    if args.figure and world is not None:
        runs = {"3 hosts" + (f", host {args.cut} cut" if args.cut else ""): out / "host1" / "metrics.csv"}
        if (out / "single" / "metrics.csv").exists():
            runs["1 host"] = out / "single" / "metrics.csv"
        from fishuav_swarm.viz.plot import plot_fault_runs  # noqa: PLC0415 (matplotlib only when asked)

        plot_fault_runs({label: path.parent for label, path in runs.items()}, args.figure)
    print(json.dumps(report, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
