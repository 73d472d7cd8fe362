"""The ROS engine's runner: start every process of a layout, run the lockstep to the end, shut down cleanly.

Layouts (``--layout``):

- ``single``: every node in the runner's process (what the in-process tests use);
- ``agent``: one worker process per agent (its UAV and diffusion nodes) and one for the attacker;
- ``packed``: the agents packed into as many worker processes as there are cores;
- ``node``: one process per node.

The world node always runs in the runner. Children get the run's ``ROS_DOMAIN_ID``, localhost-only discovery
and, past 32 processes, a Fast DDS profile that widens the localhost port range probed for peers
(``maxInitialPeersRange``). They die with the runner (``PR_SET_PDEATHSIG``); on the way out the runner
signals them, waits, then kills what is left and removes the Fast DDS shared-memory files of its own
processes.
"""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor

from fishuav_swarm.config import RunConfig
from fishuav_swarm.graph import NodeSpec, agent_specs, make_world, run_single
from fishuav_swarm.outputs import write_summary

LAYOUTS = ("packed", "agent", "node", "single")
PROFILE_THRESHOLD = 32  # processes beyond which localhost discovery needs a wider peer range
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fishuav_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{peers}</maxInitialPeersRange>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>fishuav_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="fishuav_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>fishuav_shm</transport_id>
          <transport_id>fishuav_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


class LaunchError(RuntimeError):
    """The graph could not be started (a worker died, discovery timed out)."""


def partition(config: RunConfig, layout: str, workers: int | None = None) -> list[list[NodeSpec]]:
    """The worker processes of a layout, each a list of nodes (the world is not included)."""
    specs = agent_specs(config)
    if layout == "node":
        return [[spec] for spec in specs]
    agents = [[s for s in specs if s.agent == k] for k in range(config.swarm.n)]
    attacker = [s for s in specs if s.kind == "attacker"]
    if layout == "agent":
        return agents + ([attacker] if attacker else [])
    if layout == "packed":
        count = max(1, min(workers or os.cpu_count() or 1, len(agents)))
        groups: list[list[NodeSpec]] = [[] for _ in range(count)]
        for k, nodes in enumerate(agents):
            groups[k % count].extend(nodes)
        groups[-1].extend(attacker)
        return groups
    raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")


def ros_environment(domain_id: int, processes: int, scratch: Path) -> dict[str, str]:
    """The environment every process of the run shares (domain, localhost discovery, Fast DDS profile)."""
    env = {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    if processes > PROFILE_THRESHOLD:
        profile = scratch / "fastdds_profile.xml"
        profile.write_text(FASTDDS_PROFILE.format(peers=max(100, 2 * processes + 10)))
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    return env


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


def stop_workers(procs: list[subprocess.Popen], grace: float = 10.0, own_exit: float = 10.0) -> list[int]:
    """Give workers ``own_exit`` s to leave on the world's done status, then SIGINT, wait ``grace`` s,
    SIGKILL the rest; returns the pids that had to be killed."""
    deadline = time.monotonic() + own_exit
    for proc in procs:
        try:
            proc.wait(timeout=max(0.01, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    killed = []
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
            killed.append(proc.pid)
    return killed


def run_ros(config: RunConfig, *, vehicle: str = "dynamic", layout: str = "packed", duration: float | None = None,
            out_dir: str | Path | None = None, show_progress: bool = False, rtf: float = 0.0,
            domain_id: int | None = None, barrier_timeout: float = 10.0, startup_timeout: float = 120.0,
            workers: int | None = None, foxglove_port: int | None = None, record: bool = True) -> dict:
    """Run the mission as a ROS 2 graph in ``layout``; returns the summary (also written to ``out_dir``)."""
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
    groups = [] if layout == "single" else partition(config, layout, workers)
    with tempfile.TemporaryDirectory(prefix="fishuav-") as scratch_dir:
        scratch = Path(scratch_dir)
        env = ros_environment(domain, len(groups) + 1, scratch)
        os.environ.update(env)  # this process (the world) joins the same domain
        if layout == "single":
            summary, _, _ = run_single(config, vehicle=vehicle, duration=duration, out_dir=out_dir,
                                       show_progress=show_progress, rtf=rtf, barrier_timeout=barrier_timeout,
                                       foxglove_port=foxglove_port, record=record)
            summary["layout"] = "single"
            return summary
        config_file = scratch / "config.yaml"
        config_file.write_text(config.to_ros_params_yaml())
        child_env = dict(os.environ, **env)
        procs: list[subprocess.Popen] = []
        shm_before = shm_files()
        context = Context()
        rclpy.init(context=context)
        world = None
        recording = None
        started = time.monotonic()
        try:
            world, recording = make_world(config, vehicle, context, duration=duration, out_dir=out_dir,
                                          barrier_timeout=barrier_timeout, rtf=rtf, show_progress=show_progress,
                                          foxglove_port=foxglove_port, record=record)
            for group in groups:
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "fishuav_swarm.worker", "--config", str(config_file), "--vehicle",
                     vehicle, "--barrier-timeout", str(barrier_timeout), "--nodes",
                     ",".join(spec.label() for spec in group)],
                    env=child_env, stdin=subprocess.DEVNULL))
            executor = EventsExecutor(context=context)
            executor.add_node(world)
            if recording is not None:
                executor.add_node(recording.node)
            try:
                while not world.done:
                    executor.spin_once(timeout_sec=0.05)
                    if world.step == 0:
                        dead = [p for p in procs if p.poll() is not None]
                        if dead:
                            raise LaunchError(f"worker {dead[0].args[-1]} exited with {dead[0].returncode} "
                                              "before the run started")
                        if time.monotonic() - started > startup_timeout:
                            raise LaunchError(f"graph not discovered within {startup_timeout} s")
            except KeyboardInterrupt:
                world.finish(interrupted=True)
            summary = dict(world.summary, layout=layout, processes=len(procs) + 1, startup_s=world.startup_s)
            if out_dir is not None:
                write_summary(Path(out_dir), summary)
            for _ in range(20):  # let the done status reach everyone
                executor.spin_once(timeout_sec=0.01)
            executor.shutdown()
            return summary
        finally:
            killed = stop_workers(procs)
            if killed:
                print(f"fishuav: killed {len(killed)} worker(s) that did not stop", file=sys.stderr)
            if world is not None:
                if not world.done:
                    world.finish(interrupted=True)
                world.destroy_node()
            if recording is not None:
                recording.close()
            rclpy.try_shutdown(context=context)
            remove_orphaned_shm(shm_before)
