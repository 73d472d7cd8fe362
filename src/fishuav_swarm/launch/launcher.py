"""The ROS engine's runner: start every process of a layout, run the lockstep to the end, shut down cleanly.

Layouts (``--layout``):

- ``single``: every node in the runner's process (what the in-process tests use);
- ``agent``: one worker process per agent (its UAV and diffusion nodes) and one for the attacker;
- ``packed``: the agents packed into as many worker processes as there are cores;
- ``node``: one process per node.

The world node always runs in the runner. Children get the run's ``ROS_DOMAIN_ID``, localhost-only discovery
and, where needed, a Fast DDS profile: above 32 UAVs a shared-memory segment and port queue sized to the fleet
(the defaults drop samples of a tick's burst from N ~ 81 on, each then waiting for a reliability repair), past 32
processes a localhost port range probed for peers (``maxInitialPeersRange``) wide enough for them. They die
with the runner (``PR_SET_PDEATHSIG``); on the way out the runner signals them, waits, then kills what is left
and removes the Fast DDS shared-memory files of its own processes. ``FISHUAV_GRAPH_SERVICES=0`` starts the nodes
without parameter and type-description services (:func:`services_default`): fewer endpoints for every
participant's discovery to match (666 instead of 1218 at N = 27).

Across hosts (``--part I/N``): N machines in one ROS domain each run ``python -m fishuav_swarm.run --part
I/N`` with the same configuration; part I starts the workers of the I-th contiguous block of agent ids and
part 1 also the world (clock, barrier, outputs, bag) and the attacker. Discovery then leaves localhost:
multicast on the subnet, or, with ``--peers``, localhost plus the listed static peers only
(``ROS_STATIC_PEERS``, for networks without multicast). The lockstep makes the result independent of where
a node runs: a run split over hosts writes the same trajectories as on one host.
"""

from __future__ import annotations

import contextlib
import dataclasses
import faulthandler
import glob
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from fishuav_msgs_py import discovery, names, qos
from fishuav_msgs_py.interrupt import DeferredSignals, call_within
from fishuav_swarm.config import RunConfig
from fishuav_swarm.launch.graph import NodeSpec, agent_specs, apply_log_level, make_world, run_single, spin_count
from fishuav_swarm.launch.worker import TEARDOWN_GRACE, WORLD_TIMEOUT, WorldWatchdog, status_done
from fishuav_swarm.outputs import write_summary

LAYOUTS = ("packed", "agent", "node", "single")
DISCOVERY_MODES = ("auto", "simple", "server")  # the first is the default
DISCOVERY_SERVER_READY_TIMEOUT = 30.0  # s (wall): the server's import and participant, on a loaded machine
PROFILE_THRESHOLD = 32  # processes beyond which localhost discovery needs a wider peer range
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fishuav_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{peers}</maxInitialPeersRange>{udp_extra}
      </transport_descriptor>{shm_descriptor}
    </transport_descriptors>
    <participant profile_name="fishuav_participant" is_default_profile="true">
      <rtps>
        <userTransports>{shm_id}
          <transport_id>fishuav_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
SHM_DESCRIPTOR = """
      <transport_descriptor>
        <transport_id>fishuav_shm</transport_id>
        <type>SHM</type>{sizing}
      </transport_descriptor>"""
SHM_SIZING = """
        <segment_size>{segment}</segment_size>
        <port_queue_capacity>{port_queue}</port_queue_capacity>"""
# Fast DDS's shared-memory segment (one per participant, 512 KiB by default) holds the samples a process has
# written until every reader took them. One tick's burst of sensing records (each lists the UAVs within R_s)
# outgrows 512 KiB near N = 81; a sample that finds no room is dropped and waits for reliability's repair
# (heartbeat), so the lockstep stalls: bench/graph_floor.py (packed, N = 243, no work) ran 4664 ms per tick with
# the default and 354 ms with 16 MiB. Each receiving participant's port also queues descriptors of samples not
# yet taken (512 by default); at N = 243 a tick overflows it too (2088 ms per tick with the large segment alone,
# 343 ms with a 2048 queue). Fleets above SHM_DEFAULTS_MAX_FLEET get both sized to the fleet (64 KiB and 8
# descriptors per agent, within the ranges; only pages written are backed by memory). Smaller fleets keep Fast
# DDS's defaults: with a 1 MiB segment for N = 9, two full-suite CI runs of four lost a live agent beside the
# three SIGKILLed ones in the kill test (the cause was not isolated), which never happened with the defaults.
SHM_DEFAULTS_MAX_FLEET = 32
SHM_SEGMENT_PER_AGENT = 64 * 1024  # bytes
SHM_SEGMENT_RANGE = (1024 * 1024, 32 * 1024 * 1024)  # bytes
SHM_PORT_QUEUE_PER_AGENT = 8  # descriptors
SHM_PORT_QUEUE_RANGE = (512, 4096)  # descriptors
# Across hosts a peer whose link is gone (ARP unresolved) makes the kernel hold every datagram for it, up to
# unres_qlen_bytes (208 KiB by default), against the sending socket's buffer. Fast DDS sends to every peer
# through one socket, so with the default 208 KiB buffer one dead host fills it and stalls (or, non-blocking,
# silences) the participant towards everyone. A 4 MiB send buffer (capped by net.core.wmem_max) leaves room
# for the healthy peers; sends never block, a datagram that does not fit is dropped and reliability resends it.
MULTI_HOST_SEND_BUFFER = 4 * 1024 * 1024  # bytes
MULTI_HOST_UDP = ("\n        <non_blocking_send>true</non_blocking_send>"
                  f"\n        <sendBufferSize>{MULTI_HOST_SEND_BUFFER}</sendBufferSize>")


def shm_sizing(fleet: int) -> tuple[int, int] | None:
    """(segment bytes, port queue descriptors) of the shared-memory transport for a fleet of ``fleet`` UAVs,
    or None: Fast DDS's defaults (fleets up to SHM_DEFAULTS_MAX_FLEET)."""
    if fleet <= SHM_DEFAULTS_MAX_FLEET:
        return None
    (seg_low, seg_high), (queue_low, queue_high) = SHM_SEGMENT_RANGE, SHM_PORT_QUEUE_RANGE
    return (int(min(max(fleet * SHM_SEGMENT_PER_AGENT, seg_low), seg_high)),
            int(min(max(fleet * SHM_PORT_QUEUE_PER_AGENT, queue_low), queue_high)))


def needs_profile(processes: int, fleet: int, part: Part | None) -> bool:
    """Whether a run needs the XML profile: > 32 processes, a multi-host part, or a fleet whose bursts outgrow
    the shared-memory defaults. Otherwise Fast DDS's builtin transports, as they are."""
    return processes > PROFILE_THRESHOLD or part is not None or shm_sizing(fleet) is not None


LOOPBACK_UDP = ("\n        <interfaceWhiteList>\n          <address>127.0.0.1</address>\n"
                "        </interfaceWhiteList>")


def fastdds_profile(processes: int, *, multi_host: bool, shared_memory: bool, fleet: int = 0,
                    loopback_only: bool = False) -> str:
    """The Fast DDS XML profile of a run (UDPv4 and, unless disabled, shared memory sized to the fleet)."""
    shm_id = "\n          <transport_id>fishuav_shm</transport_id>"
    sizing = shm_sizing(fleet)
    shm = SHM_DESCRIPTOR.format(sizing="" if sizing is None else SHM_SIZING.format(segment=sizing[0],
                                                                                     port_queue=sizing[1]))
    return FASTDDS_PROFILE.format(peers=max(100, 2 * processes + 10),
                                  udp_extra=(MULTI_HOST_UDP if multi_host else "") + (LOOPBACK_UDP if loopback_only
                                                                                       else ""),
                                  shm_descriptor=shm if shared_memory else "",
                                  shm_id=shm_id if shared_memory else "")


class LaunchError(RuntimeError):
    """The graph could not be started (a worker died, discovery timed out)."""


@dataclasses.dataclass(frozen=True)
class Part:
    """This host's share of a multi-host run: part ``index`` of ``count`` (1-based; part 1 hosts the world)."""

    index: int
    count: int
    peers: tuple[str, ...] = ()  # static discovery peers (addresses of the other hosts); empty = multicast

    @classmethod
    def parse(cls, text: str, peers: str | None = None) -> Part:
        """``"2/3"`` (and ``"10.0.0.1,10.0.0.2"``) -> Part; raises ValueError with the reason."""
        index, sep, count = text.partition("/")
        if not sep or not index.strip().isdigit() or not count.strip().isdigit():
            raise ValueError(f"must look like I/N (e.g. 2/3), got {text!r}")
        part = cls(int(index), int(count), tuple(p.strip() for p in (peers or "").replace(";", ",").split(",")
                                                 if p.strip()))
        if not 1 <= part.index <= part.count:
            raise ValueError(f"needs 1 <= I <= N, got {text!r}")
        return part

    @property
    def hosts_world(self) -> bool:
        return self.index == 1

    def label(self) -> str:
        return f"{self.index}/{self.count}"

    def agents(self, n: int) -> list[int]:
        """The contiguous block of agent ids this part flies (the blocks of all parts cover 0..n-1 once)."""
        return [int(k) for k in np.array_split(np.arange(n), self.count)[self.index - 1]]


def partition(config: RunConfig, layout: str, workers: int | None = None,
              part: Part | None = None) -> list[list[NodeSpec]]:
    """The worker processes of a layout, each a list of nodes (the world is not included); with ``part``,
    only that host's share (its block of agents; the attacker goes with the world on part 1)."""
    mine = set(part.agents(config.swarm.n)) if part is not None else set(range(config.swarm.n))
    with_attacker = part is None or part.hosts_world
    specs = [s for s in agent_specs(config)
             if (s.kind == "attacker" and with_attacker) or (s.kind != "attacker" and s.agent in mine)]
    if layout == "node":
        return [[spec] for spec in specs]
    agents = [[s for s in specs if s.agent == k] for k in sorted(mine)]
    attacker = [s for s in specs if s.kind == "attacker"]
    if layout == "agent":
        return agents + ([attacker] if attacker else [])
    if layout == "packed":
        count = max(1, min(workers or os.cpu_count() or 1, len(agents) or 1))
        groups: list[list[NodeSpec]] = [[] for _ in range(count)]
        for k, nodes in enumerate(agents):
            groups[k % count].extend(nodes)
        groups[-1].extend(attacker)
        return groups
    raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")


SHARED_MEMORY_ENV = "FISHUAV_SHARED_MEMORY"  # 1 / 0: force Fast DDS's shared-memory transport on / off
# Layouts whose runs through a discovery server leave shared memory out (all traffic on loopback UDP). In 2 of 54
# node-layout runs through the server with shared memory (N = 27) ~20 participants logged "Failed init_port
# fastrtps_port<P>: open_and_lock_file failed" during the start-up (55 processes starting at once on 2 cores;
# Fast DDS's port lock gives up under load, eProsima/Fast-DDS#6117) and the agent whose port it was never got its
# messages (lost at t = 0.2 s, or the first step never completed); none of the 52 others logged one. One agent-layout
# run of 2 lost agent 23 the same way. Over loopback UDP alone: 0 of 12 node-layout runs failed, start-up 8.0-11.3 s
# (against 11.6-17.5 s), 1.31-1.88x real time; the agent layout 2 of 2, 4.5-4.9 s, 2.87-3.41x (against 5.8-6.6 s,
# 0.43-2.77x). Packed keeps shared memory: 3 processes start without that load, and its sensing bursts at large N
# needed its sized segments. rmw_fastrtps's LOCALHOST range always adds its own shared-memory transport, so UDP alone
# takes the SYSTEM_DEFAULT range and a profile whose one transport is UDP on 127.0.0.1 (ros_environment).
# docs/performance.md, "Shared memory and the discovery server".
SERVER_UDP_LAYOUTS = ("agent", "node")


def shared_memory_wanted(mode: str, layout: str) -> bool:
    """Whether a run's participants use Fast DDS's shared-memory transport (beside UDP): not through a discovery
    server in the agent and node layouts (:data:`SERVER_UDP_LAYOUTS`), else yes; ``$FISHUAV_SHARED_MEMORY`` (1 or
    0) decides instead when set; ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` always means UDP only."""
    if os.environ.get("FASTDDS_BUILTIN_TRANSPORTS", "").upper() == "UDPV4":
        return False
    forced = os.environ.get(SHARED_MEMORY_ENV, "").strip()
    if forced:
        if forced not in ("0", "1"):
            raise LaunchError(f"{SHARED_MEMORY_ENV} must be 0 or 1, got {forced!r}")
        return forced == "1"
    return not (mode == "server" and layout in SERVER_UDP_LAYOUTS)


def ros_environment(domain_id: int, processes: int, scratch: Path, part: Part | None = None,
                    fleet: int = 0, shared_memory: bool = True, server: bool = False) -> dict[str, str]:
    """The environment every process of the run shares (domain, discovery range, Fast DDS profile).

    A profile (see :func:`needs_profile`) sizes the shared-memory transport to a ``fleet`` above 32 and, past 32
    processes, widens the localhost peer range. One host: localhost-only discovery. A multi-host part: the
    subnet (multicast), or with static peers localhost plus exactly those peers (``ROS_STATIC_PEERS``), nothing
    else; its profile makes UDP sends non-blocking. ``shared_memory=False`` (:func:`shared_memory_wanted`, which
    reads ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` and ``FISHUAV_SHARED_MEMORY``) keeps shared memory out of the
    profile and always writes one. With the LOCALHOST range rmw_fastrtps adds its own shared-memory transport to
    any profile, so only a run through a discovery server (``server``: its clients need no multicast) really goes
    without it: the range is left to the profile (SYSTEM_DEFAULT), whose one transport is UDP on 127.0.0.1.
    """
    discovery = "LOCALHOST" if part is None or part.peers else "SUBNET"
    env = {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery,
           "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    if part is not None and part.peers:
        env["ROS_STATIC_PEERS"] = ";".join(part.peers)
    loopback_udp = not shared_memory and server and part is None
    if needs_profile(processes, fleet, part) or not shared_memory:
        profile = scratch / "fastdds_profile.xml"
        profile.write_text(fastdds_profile(processes, multi_host=part is not None, shared_memory=shared_memory,
                                           fleet=fleet, loopback_only=loopback_udp))
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    if loopback_udp:
        # rmw_fastrtps's LOCALHOST range adds its own shared memory + UDP to the profile's transports: the range
        # is left to the profile, whose only transport is UDP on 127.0.0.1 (nothing leaves loopback)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    return env


def discovery_mode(requested: str, layout: str, part: Part | None = None) -> str:
    """``"simple"`` or ``"server"``: how the participants of a run discover each other.

    ``simple`` is Fast DDS's own: every participant announces every endpoint to every other one, which at the
    node layout's 56 participants (N = 27) took 40-60 s here. ``server`` gives a one-host run a discovery server
    (:class:`DiscoveryServer`): each worker learns only the endpoints of its own topics; the node layout starts in
    ~10 s at N = 27 (over loopback UDP, :func:`shared_memory_wanted`). ``auto`` (the default) is ``server`` for
    the node layout on one host and ``simple`` otherwise (the agent layout starts in 5-10 s either way; packed
    has 3 participants). The single layout (one participant) always runs simple; a multi-host part cannot have
    a server (the other hosts find each other by multicast or static peers). Raises ValueError for a mode that
    cannot apply. Measurements: docs/performance.md, "Shared memory and the discovery server".
    """
    if requested not in DISCOVERY_MODES:
        raise ValueError(f"discovery must be one of {DISCOVERY_MODES}, got {requested!r}")
    if requested == "server" and part is not None:
        raise ValueError("a multi-host part uses simple discovery (--discovery simple)")
    if layout == "single":
        return "simple"
    if requested == "auto":
        return "server" if layout == "node" and part is None else "simple"
    return requested


class DiscoveryServer:
    """The run's Fast DDS discovery server (``fishuav_swarm.launch.discovery``), a child of the runner.

    It listens on :func:`fishuav_msgs_py.discovery.server_port` of the run's domain; a port already held (another
    run in this ``ROS_DOMAIN_ID``) is a :class:`LaunchError` naming it.
    """

    def __init__(self, domain_id: int, env: dict[str, str]) -> None:
        self.domain_id, self.port = domain_id, discovery.server_port(domain_id)
        if discovery.port_in_use(self.port):
            raise LaunchError(f"the discovery server port {self.port} of ROS_DOMAIN_ID {domain_id} is in use (another "
                              "run in this domain?): choose another --domain-id, or --discovery simple")
        # the server drops ROS_DISCOVERY_SERVER / ROS_SUPER_CLIENT from its own environment itself
        self.proc = subprocess.Popen([sys.executable, "-m", "fishuav_swarm.launch.discovery", "--port", str(self.port)],
                                     env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self._ready = threading.Event()
        self._said: list[str] = []  # what else the server printed on stdout (Fast DDS logs its errors there)
        self._reader = threading.Thread(target=self._read, name="discovery-server", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.strip() == "ready":
                self._ready.set()
            elif line.strip() and len(self._said) < 20:
                self._said.append(line.rstrip())

    def wait_ready(self, timeout: float = DISCOVERY_SERVER_READY_TIMEOUT) -> None:
        """Block until the server's participant exists; LaunchError if it ended or took too long."""
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None:
                self._reader.join(timeout=1.0)  # its last words, if any
                said = "".join(f"\n  {line}" for line in self._said)
                raise LaunchError(f"the discovery server (127.0.0.1:{self.port}) ended with code "
                                  f"{self.proc.returncode} before it was ready{said}")
            if time.monotonic() > deadline:
                raise LaunchError(f"the discovery server (127.0.0.1:{self.port}) was not ready within {timeout} s")

    def close(self, timeout: float = 5.0) -> None:
        """End the server: close its stdin, then signal and kill if it lingers."""
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


SHM_PATTERNS = ("/dev/shm/fastrtps_*", "/dev/shm/sem.fastrtps_*")


def shm_files() -> set[str]:
    """Fast DDS shared-memory segments and semaphores present now."""
    return {path for pattern in SHM_PATTERNS for path in glob.glob(pattern)}


def _mapped_shm_files() -> set[str]:
    """Fast DDS segments another live process still maps (those must stay; this process's own may go:
    the run is over, its peers are gone, and unlinking a mapped file leaves the mapping valid)."""
    mapped = set()
    own = f"/proc/{os.getpid()}/maps"
    for maps in glob.glob("/proc/[0-9]*/maps"):
        if maps == own:
            continue
        try:
            with open(maps) as f:
                mapped.update(line.split(None, 5)[-1].strip() for line in f if "/dev/shm/" in line)
        except OSError:
            continue
    return mapped


def remove_orphaned_shm(before: set[str]) -> int:
    """Remove the segments created during this run that no live process maps (a killed worker's)."""
    stale = (shm_files() - before) - _mapped_shm_files()
    removed = 0
    for path in stale:
        try:
            os.unlink(path)
            removed += 1
        except OSError:
            pass
    return removed


def _wait_all(procs: list, seconds: float, floor: float) -> None:
    """Wait up to ``seconds`` in all for the processes to end (at least ``floor`` s for each)."""
    deadline = time.monotonic() + seconds
    for proc in procs:
        try:
            proc.wait(timeout=max(floor, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass


def raise_if_a_worker_died(procs: list) -> None:
    """Start-up: a worker that already exited means the run cannot start (LaunchError)."""
    dead = next((p for p in procs if p.poll() is not None), None)
    if dead is not None:
        raise LaunchError(f"worker {dead.args[-1]} exited with {dead.returncode} before the run started")


def stop_workers(procs: list, grace: float = 10.0, own_exit: float = 10.0) -> list[int]:
    """Give workers ``own_exit`` s to leave on the world's done status, then SIGINT, wait ``grace`` s,
    SIGKILL the rest; returns the pids that had to be killed."""
    _wait_all(procs, own_exit, floor=0.01)
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    _wait_all(procs, grace, floor=0.1)
    killed = []
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
            killed.append(proc.pid)
    return killed


SERVICES_ENV = "FISHUAV_GRAPH_SERVICES"  # "0": no parameter and type-description services (default: with)


def services_default(processes: int) -> bool:
    """Whether the nodes of a run start their parameter and ``~/get_type_description`` services (default: yes).

    Each service is two DDS endpoints, and every participant's discovery matches every endpoint of every
    other participant: without them an N = 27 graph has 666 endpoints instead of 1218. In the node layout
    (57 participants) one start-up without them took 47 s against 104-172 s with them, but two more ended
    with discovery stuck (as one run with them did too) on the loaded 2-core machine, so the benefit is not
    established and the default keeps them (docs/performance.md, "Start-up of the agent and node layouts").
    ``$FISHUAV_GRAPH_SERVICES=0`` leaves them out in every layout (``1``: in). ``processes`` is the run's
    process count, for a layout-dependent default. Topics, messages and the parameter values the nodes fly
    are the same either way.
    """
    del processes  # the same default for every layout until a measurement says otherwise
    return os.environ.get(SERVICES_ENV, "").strip() != "0"


def worker_argv(group: list[NodeSpec], config_file: Path, vehicle: str, barrier_timeout: float,
                services: bool = True) -> list[str]:
    """The ``fishuav_swarm.launch.worker`` arguments of one group of nodes."""
    return (["--config", str(config_file), "--vehicle", vehicle, "--barrier-timeout", str(barrier_timeout)]
            + ([] if services else ["--no-services"]) + ["--nodes", ",".join(spec.label() for spec in group)])


class ForkedWorker:
    """A worker forked by the zygote, with the part of ``subprocess.Popen``'s interface the launcher uses."""

    def __init__(self, pid: int, args: list[str], zygote: Zygote) -> None:
        self.pid, self.args, self._zygote = pid, args, zygote

    @property
    def returncode(self) -> int | None:
        return self._zygote.exit_codes.get(self.pid)

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._zygote.changed:
            while self.returncode is None:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise subprocess.TimeoutExpired(self.args, timeout)
                if not self._zygote.changed.wait(timeout=left if left is not None else 1.0) and \
                        not self._zygote.alive():
                    self._zygote.exit_codes.setdefault(self.pid, -signal.SIGKILL)  # the zygote vanished
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Zygote:
    """The pre-forking starter (``fishuav_swarm.launch.zygote``): one import and JIT warm-up, a fork per worker."""

    def __init__(self, env: dict[str, str], ready_timeout: float = 600.0) -> None:
        request_read, request_write = os.pipe()
        self._requests: IO[str] | None = os.fdopen(request_write, "w")  # closed by start() or close(), once
        self._reply, reply_write = os.pipe()
        self.proc = subprocess.Popen([sys.executable, "-m", "fishuav_swarm.launch.zygote", str(request_read),
                                      str(reply_write)], env=env, stdin=subprocess.DEVNULL,
                                     pass_fds=(request_read, reply_write))
        os.close(request_read)
        os.close(reply_write)
        self.exit_codes: dict[int, int] = {}
        self.changed = threading.Condition()
        self._pids: list[int] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read, name="zygote-replies", daemon=True)
        self._reader.start()
        # with numba's cache the warm-up takes seconds; the first run after an install or a kernel change compiles
        # (1-2 min on a loaded 2-core machine), so say so instead of looking hung
        if not self._ready.wait(min(10.0, ready_timeout)):
            print("compiling the numba kernels (first run after an install or a change; cached afterwards) ...",
                  file=sys.stderr, flush=True)
        if not self._ready.wait(max(0.0, ready_timeout - 10.0)):
            self.close()
            raise LaunchError(f"the worker zygote was not ready within {ready_timeout} s "
                              f"(exit code {self.proc.poll()})")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def _read(self) -> None:
        with os.fdopen(self._reply, "r") as replies:
            for line in replies:
                kind, *fields = line.split()
                with self.changed:
                    if kind == "ready":
                        self._ready.set()
                    elif kind == "pid":
                        self._pids.append(int(fields[0]))
                    elif kind == "exit":
                        self.exit_codes[int(fields[0])] = int(fields[1])
                    self.changed.notify_all()
        with self.changed:  # the zygote is gone: whatever it did not report is lost
            self.changed.notify_all()

    def start(self, argvs: list[list[str]], timeout: float = 60.0) -> list[ForkedWorker]:
        """Fork one worker per argv (then the request pipe is closed: the zygote only reaps from there on)."""
        requests, self._requests = self._requests, None
        with requests:
            for argv in argvs:
                requests.write(json.dumps(argv) + "\n")
        deadline = time.monotonic() + timeout
        with self.changed:
            while len(self._pids) < len(argvs):
                if time.monotonic() > deadline or not self.alive():
                    raise LaunchError(f"the zygote forked {len(self._pids)} of {len(argvs)} workers")
                self.changed.wait(timeout=0.5)
        return [ForkedWorker(pid, ["fishuav_swarm.launch.worker", *argv], self) for pid, argv in zip(self._pids, argvs,
                                                                                             strict=True)]

    def close(self, timeout: float = 10.0) -> None:
        if self._requests is not None:  # never started: the zygote leaves when its request pipe closes
            requests, self._requests = self._requests, None
            with contextlib.suppress(OSError):
                requests.close()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def start_workers(groups: list[list[NodeSpec]], config_file: Path, vehicle: str, barrier_timeout: float,
                  env: dict[str, str], spawn: str = "fork", services: bool = True,
                  before_workers: Callable[[], None] | None = None) -> tuple[list, Zygote | None]:
    """One ``fishuav_swarm.launch.worker`` process per group of nodes: forked from a zygote, or ``exec``-ed afresh.

    ``before_workers`` (e.g. waiting for the discovery server) runs once the zygote has been started (it warms
    up meanwhile) and before the first worker exists.
    """
    argvs = [worker_argv(group, config_file, vehicle, barrier_timeout, services) for group in groups]
    if spawn == "fork" and argvs:
        zygote = Zygote(env)
        try:
            if before_workers is not None:
                before_workers()
            return zygote.start(argvs), zygote
        except BaseException:
            zygote.close(timeout=2.0)
            raise
    if before_workers is not None:
        before_workers()
    return [subprocess.Popen([sys.executable, "-m", "fishuav_swarm.launch.worker", *argv], env=env,
                             stdin=subprocess.DEVNULL) for argv in argvs], None


def startup_failure(world, timeout: float, part: Part | None = None, shown: int = 8) -> str:
    """Why the run did not start within ``timeout``: the endpoints discovery has not shown (the first ``shown``),
    or, with the graph complete, the agents whose first state never reached the world."""
    gaps = world.graph_gaps(limit=shown + 1)
    if gaps:
        more = ", ..." if len(gaps) > shown else ""
        return (f"graph not discovered within {timeout} s (still missing: {'; '.join(gaps[:shown])}{more})"
                + (" (are the other parts running?)" if part else ""))
    missing, attacker_missing = world.barrier_missing()
    return (f"graph discovered, but the first step's states did not all arrive within {timeout} s (agents "
            f"{list(missing)}, attackers {list(attacker_missing)})")


def run_ros(config: RunConfig, *, vehicle: str = "dynamic", layout: str = "packed", duration: float | None = None,
            out_dir: str | Path | None = None, show_progress: bool = False, rtf: float = 0.0,
            domain_id: int | None = None, barrier_timeout: float = 10.0, startup_timeout: float = 120.0,
            workers: int | None = None, foxglove_port: int | None = None, record: bool = True,
            part: Part | None = None, spawn: str = "fork", discovery_request: str = "auto") -> dict:
    """Run the mission as a ROS 2 graph in ``layout``; returns the summary (also written to ``out_dir``).

    ``discovery_request`` (:data:`DISCOVERY_MODES`): see :func:`discovery_mode`; the single layout (one
    participant) always uses simple discovery.

    With ``part`` (not part 1), this host only flies its share of the agents until the world ends the run
    (see :func:`run_remote_part`).
    """
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
    if part is not None and layout == "single":
        raise ValueError("a multi-host part needs worker processes: layout packed, agent or node")
    if part is not None and not part.hosts_world:
        return run_remote_part(config, part, vehicle=vehicle, layout=layout, domain=domain,
                               barrier_timeout=barrier_timeout, startup_timeout=startup_timeout, workers=workers,
                               spawn=spawn)
    groups = [] if layout == "single" else partition(config, layout, workers, part)
    mode = discovery_mode(discovery_request, layout, part)
    shared_memory = shared_memory_wanted(mode, layout)
    with tempfile.TemporaryDirectory(prefix="fishuav-") as scratch_dir:
        scratch = Path(scratch_dir)
        env = ros_environment(domain, len(groups) + 1, scratch, part, fleet=config.swarm.n,
                              shared_memory=shared_memory, server=mode == "server")
        os.environ.update(env)  # this process (the world) joins the same domain
        # rmw_fastrtps's LOCALHOST range adds shared memory to any profile (ros_environment)
        udp_alone = not shared_memory and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] != "LOCALHOST"
        transport = "udp" if udp_alone else "shm+udp"
        if layout == "single":
            summary, _, _ = run_single(config, vehicle=vehicle, duration=duration, out_dir=out_dir,
                                       show_progress=show_progress, rtf=rtf, barrier_timeout=barrier_timeout,
                                       foxglove_port=foxglove_port, record=record)
            summary["layout"] = "single"
            return summary
        config_file = scratch / "config.yaml"
        config_file.write_text(config.to_ros_params_yaml())
        server = DiscoveryServer(domain, dict(os.environ)) if mode == "server" else None
        child_env = dict(os.environ, **env, **(discovery.client_environment(domain) if server else {}))
        procs: list = []
        zygote: Zygote | None = None
        shm_before = shm_files()
        context = Context()
        rclpy.init(context=context)
        apply_log_level()
        world = None
        recording = None
        started = time.monotonic()
        try:
            services = services_default(len(groups) + 1)
            # the runner's participant (created with its first node) is a super client: the world checks that
            # the whole graph is there, the recorder records every topic
            with discovery.environment(discovery.observer_environment(domain) if server else {}):
                world, recording = make_world(config, vehicle, context, duration=duration, out_dir=out_dir,
                                              barrier_timeout=barrier_timeout, rtf=rtf, show_progress=show_progress,
                                              foxglove_port=foxglove_port, record=record, services=services)
            if server is not None and show_progress:
                print(f"discovery server {discovery.server_address(domain)} (ROS_DOMAIN_ID {domain}); "
                      "python -m fishuav_msgs_py.topic joins it by itself", file=sys.stderr, flush=True)
            # no client before its server: a worker's participant exists only once the server's does
            procs, zygote = start_workers(groups, config_file, vehicle, barrier_timeout, child_env, spawn, services,
                                          before_workers=server.wait_ready if server is not None else None)
            executor = EventsExecutor(context=context)
            executor.add_node(world)
            if recording is not None:
                executor.add_node(recording.node)
            try:
                with DeferredSignals() as signals:
                    while not world.done:
                        signals.spin_until_complete(executor, world.finished, timeout_sec=0.05)
                        if world.step == 0:
                            raise_if_a_worker_died(procs)
                            if time.monotonic() - started > startup_timeout:
                                raise LaunchError(startup_failure(world, startup_timeout, part))
            except KeyboardInterrupt:
                world.finish(interrupted=True)
            summary = dict(world.summary, layout=layout, processes=len(procs) + 1, startup_s=world.startup_s,
                           discovery=mode, transport=transport)
            if part is not None:
                summary.update(part=part.label(), hosts=part.count)
            if out_dir is not None:
                write_summary(Path(out_dir), summary)
            if not world.dds_stuck:
                spin_count(executor, 20, timeout_sec=0.01)  # let the done status reach everyone
                executor.shutdown()
            return summary
        finally:
            killed = stop_workers(procs)
            if killed:
                print(f"fishuav: killed {len(killed)} worker(s) that did not stop", file=sys.stderr)
            if zygote is not None:
                zygote.close()
            _teardown(world, recording, context)
            if server is not None:
                server.close()
            remove_orphaned_shm(shm_before)


TEARDOWN_TIMEOUT_S = 10.0  # s (wall): the runner's DDS teardown (destroying its nodes, shutting rclpy down)


def _teardown(world, recording, context: Context) -> bool:
    """End the runner's side of a run, bounded: finish the world if it is not (interrupted), close the bag's file,
    then destroy the nodes and shut the context down within :data:`TEARDOWN_TIMEOUT_S`; whether that finished.

    With peers killed while they made their shared-memory ports, Fast DDS can block for good in any call (a
    publish, a subscription's destruction: seen in the node layout under load). The outputs never wait for it:
    the done status is bounded by the world (``WorldNode.dds_stuck``: then nothing more is asked of DDS), the bag
    is finalised first, and a teardown still running after the timeout is left to a daemon thread
    (``run.exit_now`` ends the process without waiting for it)."""
    if world is not None and not world.done:
        world.finish(interrupted=True)
    if recording is not None:
        recording.close(destroy_node=False)  # the bag's file: no DDS call
    if world is not None and world.dds_stuck:
        print("fishuav: DDS did not take the done status; leaving without DDS teardown", file=sys.stderr)
        return False
    def destroy() -> None:
        if recording is not None:
            recording.destroy_node()
        if world is not None:
            world.destroy_node()
        rclpy.try_shutdown(context=context)

    if call_within(destroy, TEARDOWN_TIMEOUT_S, "dds-teardown"):
        return True
    print(f"fishuav: DDS teardown still running after {TEARDOWN_TIMEOUT_S} s (a DDS call stuck on dead peers); "
          "leaving without it", file=sys.stderr)
    return False


PART_SLACK = 5.0  # s (wall): beyond the workers' own watchdog and teardown grace before the runner stops them
SILENCE_MIN_S, SILENCE_BARRIERS = 30.0, 3  # s, x barrier timeout: a world that said nothing this long is over
STALL_DUMP_S = 60.0  # s (wall): a part runner's own loop that has not come round for this long dumps its stacks


class PartWatcher:
    """A remote part's view of the world (seen, done, gone), kept up by a thread that spins the watcher node.

    The runner's own thread then only ever waits in Python: it notices its workers leaving and stop signals even
    if a DDS call (a spin, a graph query) never returns.
    """

    def __init__(self, node: Node, executor: EventsExecutor, gone_after: float) -> None:
        self.node, self.executor = node, executor
        self.started = time.monotonic()
        self.seen_s: float | None = None
        self.last_status: float | None = None  # time.monotonic() of the latest status of the world
        self.done = threading.Event()
        self.gone = threading.Event()
        self._stop = threading.Event()
        self._watchdog = WorldWatchdog(node, gone_after)
        node.create_subscription(Float64MultiArray, names.STATUS, self._on_status, qos.STATUS_READER_QOS)
        self._thread = threading.Thread(target=self._spin, name="part-watcher", daemon=True)

    def start(self) -> None:
        self.started = time.monotonic()
        self._thread.start()

    def ending(self, silence_limit: float) -> str | None:
        """How the world ended, as far as this part can tell: "done status", "world gone", "world silent for N s"
        (no status for more than ``silence_limit`` s since the latest one), or None while it goes on."""
        if self.done.is_set():
            return "done status"
        if self.gone.is_set():
            return "world gone"
        silent = 0.0 if self.last_status is None else time.monotonic() - self.last_status  # start-up has its own bound
        return f"world silent for {silent:.0f} s" if silent > silence_limit else None

    def _on_status(self, msg: Float64MultiArray) -> None:
        done = status_done(msg)
        if done is None:
            return  # a malformed status tells nothing about the world
        self.last_status = time.monotonic()
        if done:
            self.done.set()

    def stop(self, timeout: float = 2.0) -> bool:
        """Stop spinning; False if the spinning thread did not come back within ``timeout`` s."""
        self._stop.set()
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set():
                self.executor.spin_once(timeout_sec=0.2)
                if self.seen_s is None and self.node.count_publishers(names.STATUS) > 0:
                    self.seen_s = time.monotonic() - self.started
                if self._watchdog.world_gone():
                    self.gone.set()
        except ExternalShutdownException:  # a stop signal shut the context down: the runner is leaving
            pass
        except Exception as exc:  # noqa: BLE001 (the runner goes on without the watch: its workers still end it)
            print(f"fishuav: the part's world watch ended: {exc!r}", file=sys.stderr)


def run_remote_part(config: RunConfig, part: Part, *, vehicle: str, layout: str, domain: int,
                    barrier_timeout: float, startup_timeout: float, workers: int | None = None,
                    spawn: str = "fork") -> dict:
    """Fly part ``I/N`` (I > 1) of a multi-host run: start this host's workers and wait until they leave.

    Workers leave on the world's done status, or when the world's status publisher has been gone for the
    worker's watchdog timeout (world crashed, link cut: the DDS lease expires first). The runner watches the
    world too (:class:`PartWatcher`), so a worker that never leaves (a teardown stuck on dead peers) cannot hold
    it: on the done status, once the world has been gone for the workers' watchdog and teardown grace and more,
    or once the world has sent no status for three barrier timeouts (30 s at least: a missed done status), it
    stops them (``stop_workers``). If no world shows up within ``startup_timeout`` the part gives up
    (LaunchError). Returns a short part summary (``part_summary_line``).
    """
    groups = partition(config, layout, workers, part)
    with tempfile.TemporaryDirectory(prefix="fishuav-") as scratch_dir:
        scratch = Path(scratch_dir)
        env = ros_environment(domain, len(groups) + 1, scratch, part, fleet=config.swarm.n,
                              shared_memory=shared_memory_wanted("simple", layout))
        os.environ.update(env)
        config_file = scratch / "config.yaml"
        config_file.write_text(config.to_ros_params_yaml())
        shm_before = shm_files()
        context = Context()
        rclpy.init(context=context)
        apply_log_level()
        node = Node(f"part_{part.index}_of_{part.count}", context=context, enable_rosout=False,
                    start_parameter_services=False)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        watcher = PartWatcher(node, executor, WORLD_TIMEOUT + TEARDOWN_GRACE + PART_SLACK)
        silence_limit = max(SILENCE_MIN_S, SILENCE_BARRIERS * barrier_timeout)
        procs, zygote = start_workers(groups, config_file, vehicle, barrier_timeout, dict(os.environ, **env), spawn,
                                      services_default(len(groups) + 1))
        watcher.start()
        started = watcher.started
        interrupted = False
        ended_by = "workers left"
        try:
            while any(p.poll() is None for p in procs):
                faulthandler.dump_traceback_later(STALL_DUMP_S)  # re-armed each round: only a stall prints
                time.sleep(0.2)
                ending = watcher.ending(silence_limit)
                if ending is not None:
                    ended_by = ending
                    break
                if watcher.seen_s is None:
                    raise_if_a_worker_died(procs)
                    if time.monotonic() - started > startup_timeout:
                        raise LaunchError(f"part {part.label()}: no world (part 1) discovered within "
                                          f"{startup_timeout} s")
        except KeyboardInterrupt:
            interrupted = True
        finally:
            faulthandler.cancel_dump_traceback_later()
            killed = stop_workers(procs, own_exit=0.0 if interrupted else 10.0)
            if zygote is not None:
                zygote.close()
            summary = {"part": part.label(), "hosts": part.count, "agents": part.agents(config.swarm.n),
                       "processes": len(procs), "worker_exit_codes": [p.returncode for p in procs],
                       "killed_workers": len(killed), "world_seen_s": watcher.seen_s,
                       "world_done": watcher.done.is_set(), "ended_by": ended_by,
                       "wall_time_s": time.monotonic() - started,
                       "interrupted": interrupted}
            guard = threading.Timer(TEARDOWN_GRACE, _abandon_part_teardown, args=(summary, shm_before))
            guard.daemon = True
            guard.start()
            if watcher.stop():
                executor.shutdown()
                node.destroy_node()
                rclpy.try_shutdown(context=context)
                guard.cancel()
                remove_orphaned_shm(shm_before)
            else:  # its spin never returned: tearing DDS down under it could hang or crash
                guard.cancel()
                print(f"fishuav: part {part.label()}: the watcher's spin did not return", file=sys.stderr)
                _abandon_part_teardown(summary, shm_before)
        return summary


def part_summary_line(summary: dict) -> str:
    """One line on what a remote part did (its host has no outputs: part 1's host has them)."""
    agents, seen = summary["agents"], summary["world_seen_s"]
    killed = f", {summary['killed_workers']} killed" if summary.get("killed_workers") else ""
    return (f"part {summary['part']}: agents {agents[0]}-{agents[-1]} in {summary['processes']} worker(s), "
            f"world found after {'-' if seen is None else f'{seen:.1f}'} s, left after "
            f"{summary['wall_time_s']:.1f} s on {summary.get('ended_by', '-')} (worker exit codes "
            f"{summary['worker_exit_codes']}{killed}); outputs are on part 1's host")


def _abandon_part_teardown(summary: dict, shm_before: set[str]) -> None:
    """The runner's own DDS teardown hung (dead peers): report the part and leave without it."""
    print(f"{part_summary_line(summary)}; DDS teardown abandoned after {TEARDOWN_GRACE} s", flush=True)
    remove_orphaned_shm(shm_before)
    os._exit(130 if summary["interrupted"] else 0)
