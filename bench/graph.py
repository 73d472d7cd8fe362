"""ROS graph throughput, start-up and memory per layout: ``python -m fishuav_swarm.run --engine ros``.

For each layout (packed, agent, node, single) the CLI flies ``--scenario evade --n 27 --vehicle dynamic`` for
``--duration`` simulated seconds (30; ``--quick`` 10) as a subprocess, one layout at a time, each in its own
ROS domain (20..99) with localhost-only discovery, and a temporary run directory that is removed afterwards.

Measured per layout:

- real-time factor, simulated and lockstep wall time: ``summary.json`` (``real_time_factor``, ``wall_time_s``);
- start-up (world node created -> first tick): ``startup_s`` from ``summary.json`` when it is there; otherwise
  derived from the run directory: the world writes ``config.yaml`` when it is created and ``summary.json``
  right after measuring ``wall_time_s`` from the first tick, so start-up = mtime(summary.json) - wall_time_s -
  mtime(config.yaml). For ``single`` the table shows the upper bound the command's wall time minus
  ``wall_time_s`` (imports and shut-down included); that bound is also in the table for every layout;
- total wall time of the command (spawn to exit);
- PSS (proportional set size: a page shared by k processes counts 1/k in each, /proc/<pid>/smaps_rollup): the
  largest sum over the tree at one sample is the run's memory, and what the memory goal is checked against —
  RSS sums count shared pages (libraries, and the zygote's pages its forked workers share) once per process;
- RSS: every 0.2 s the runner and all its descendants (found through the parent pid in /proc/<pid>/stat) are
  sampled for VmRSS in /proc/<pid>/status; each pid's peak is kept. Reported: the largest per-process peak and
  the sum of the peaks (an upper bound of the tree's peak: shared pages, e.g. libraries, count once per
  process; the sum of RssAnon peaks is in the JSON as a lower-side figure). The kernel's VmHWM is kept too;
- processes: distinct pids seen in the tree and the most alive at one sample;
- the mission outcome (reached, captured, lost agents) so a broken run shows, the exit code, and the number of
  "Fatal Python error" aborts in the run's stderr;
- leftovers: ``pgrep -f fishuav_swarm.launch.worker`` after each run (pids that were already there before the run
  are not counted); a leftover of this run is killed by pid and reported. New /dev/shm/fastrtps_* entries
  (Fast DDS shared memory left by processes that did not shut down cleanly) are counted;
- UDP datagrams sent, dropped at full receive buffers and sent to closed ports during the command
  (``/proc/net/snmp``, machine-wide): a discovery storm shows as millions of drops.

The machine may be shared: the CPU time other processes used during each run (from /proc/stat, minus this
tree and this script) is reported as "foreign CPU", with the load average before the run.

Before each run the script waits (``--wait-idle``, up to 180 s) until no other fishuav worker runs and the rest
of the machine uses < 0.3 cores.

The fleet is ``--n`` (27); other N fill the near-cubic lattice of
``fishuav_swarm.core.lattice`` (81 in 5x5x4, 243 in 7x6x6, x fastest).

Goals: packed >= 15x real time, agent >= 8x, node >= 3x; start-up <= 10 s; total RSS <= 2 GiB for agent.

    .venv/bin/python bench/graph.py [--quick] [--duration S] [--layouts packed,agent,node,single] [--n 27,81,243]
        [--json FILE]

With several ``--n`` a scale table follows: RTF, wall s per tick, CPU s per simulated s, messages published
per tick (the bag's MCAP message count / steps: every publish on a swarm topic), processes, memory.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
LAYOUTS = ("packed", "packed-norecord", "agent", "agent-exec", "agent-server", "node", "node-exec", "node-server",
           "node-simple", "single")
# "-norecord": the same without the bag; "-exec": workers started as fresh interpreters instead of forked from the
# warmed-up zygote (--spawn exec); "-server" / "-simple": a Fast DDS discovery server / simple discovery instead of
# the layout's default (--discovery auto: a server for node, simple for the others)
RTF_GOALS = {"packed": 15.0, "agent": 8.0, "node": 3.0}
STARTUP_GOAL_S = 10.0
RSS_GOALS_BYTES = {"agent": 2 * 1024**3}
SAMPLE_PERIOD_S = 0.2
DOMAIN_RANGE = range(20, 100)
WORKER_PATTERN = "fishuav_swarm.launch.worker|fishuav_swarm.launch.discovery"  # and the discovery server
CLK_TCK = os.sysconf("SC_CLK_TCK")
MIB = 1024**2


# ---------------------------------------------------------------------------------------------- /proc


def ppid_map() -> dict[int, int]:
    """pid -> parent pid of every process (from /proc/<pid>/stat; the comm field may contain spaces)."""
    out: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        if len(fields) > 1:
            out[int(entry)] = int(fields[1])
    return out


def descendants(root: int) -> list[int]:
    """root and every process below it (breadth first)."""
    children: dict[int, list[int]] = {}
    for pid, ppid in ppid_map().items():
        children.setdefault(ppid, []).append(pid)
    tree, queue = [], [root]
    while queue:
        pid = queue.pop()
        tree.append(pid)
        queue.extend(children.get(pid, []))
    return tree


def status_kib(pid: int, keys: tuple[str, ...] = ("VmRSS", "VmHWM", "RssAnon")) -> dict[str, int] | None:
    """Selected kB fields of /proc/<pid>/status (None if the process is gone or a zombie without memory)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            text = f.read()
    except OSError:
        return None
    out = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in keys:
            out[key] = int(value.split()[0])
    return out if "VmRSS" in out else None


def pss_kib(pid: int) -> int | None:
    """Proportional set size (shared pages divided among their users) from /proc/<pid>/smaps_rollup."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
    except OSError:
        return []


def role(args: list[str]) -> str:
    """A short name for a process of the run: runner, or the worker's --nodes list."""
    if "fishuav_swarm.run" in args:
        return "runner"
    if "fishuav_swarm.launch.zygote" in args:
        return "zygote or a worker forked from it"
    if "--nodes" in args and args.index("--nodes") + 1 < len(args):
        nodes = args[args.index("--nodes") + 1]
        return f"worker {nodes if len(nodes) <= 40 else nodes[:37] + '...'}"
    return " ".join(args)[:60] or "?"


def busy_cpu_s() -> float:
    """CPU seconds all cores spent busy since boot (/proc/stat: everything but idle and iowait)."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    busy = sum(fields[:8]) - idle  # user nice system idle iowait irq softirq steal (guest is inside user)
    return busy / CLK_TCK


def pgrep(pattern: str) -> set[int]:
    result = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True, check=False)
    return {int(x) for x in result.stdout.split()}


def udp_counters() -> dict[str, int]:
    """The kernel's machine-wide UDP counters (/proc/net/snmp ``Udp:``): datagrams sent, receive-buffer drops,
    datagrams to closed ports. Deltas over a run show a discovery storm (the drops are each repaired by a resend)."""
    with contextlib.suppress(OSError, ValueError, IndexError, KeyError):  # no /proc, or another layout
        rows = [line.split()[1:] for line in Path("/proc/net/snmp").read_text().splitlines() if line.startswith("Udp:")]
        values = dict(zip(rows[0], map(int, rows[1]), strict=False))
        return {"sent": values["OutDatagrams"], "receive_buffer_drops": values["RcvbufErrors"],
                "to_closed_ports": values["NoPorts"]}
    return {}


def shm_entries() -> set[str]:
    with contextlib.suppress(OSError):
        return {name for name in os.listdir("/dev/shm") if "fastrtps" in name}
    return set()


def wait_idle(max_wait: float, window: float = 2.0, threshold: float = 0.3) -> dict[str, Any]:
    """Wait (up to max_wait s) until the rest of the machine is quiet: no fishuav worker running and other
    processes using < threshold cores over a window. Returns what was seen last."""
    t0 = time.monotonic()
    while True:
        busy0, self0 = busy_cpu_s(), time.process_time()
        time.sleep(window)
        cores = (busy_cpu_s() - busy0 - (time.process_time() - self0)) / window
        workers = sorted(pgrep(WORKER_PATTERN))
        waited = time.monotonic() - t0
        if (cores < threshold and not workers) or waited >= max_wait:
            return {"idle": cores < threshold and not workers, "waited_s": waited, "foreign_cores": cores,
                    "foreign_workers": workers}


# ---------------------------------------------------------------------------------------------- one run


class Sampler:
    """Peak RSS per pid of a process tree, sampled on demand."""

    def __init__(self, root: int) -> None:
        self.root = root
        self.peaks: dict[int, dict[str, Any]] = {}
        self.max_alive = 0
        self.samples = 0
        self.pss_total_peak_kib = 0  # the largest sum of PSS over the tree at one sample: the tree's memory

    def sample(self) -> None:
        alive = 0
        pss_total = 0
        for pid in descendants(self.root):
            entry = self.peaks.get(pid)
            if entry is None:
                name = role(cmdline(pid))
                if pid != self.root and name == "runner":
                    continue  # forked by the runner, not yet exec'd: its RSS is the runner's, shared
                entry = {"pid": pid, "role": name, "rss_kib": 0, "hwm_kib": 0, "anon_kib": 0}
            kib = status_kib(pid)
            if kib is None:
                continue
            self.peaks[pid] = entry
            alive += 1
            entry["rss_kib"] = max(entry["rss_kib"], kib["VmRSS"])
            entry["hwm_kib"] = max(entry["hwm_kib"], kib.get("VmHWM", 0))
            entry["anon_kib"] = max(entry["anon_kib"], kib.get("RssAnon", 0))
            pss = pss_kib(pid) or 0
            entry["pss_kib"] = max(entry.get("pss_kib", 0), pss)
            pss_total += pss
        self.max_alive = max(self.max_alive, alive)
        self.pss_total_peak_kib = max(self.pss_total_peak_kib, pss_total)
        self.samples += 1


def tail(path: Path, lines: int) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])


def derived_startup(out_dir: Path, wall_time_s: float | None) -> float | None:
    """World creation (config.yaml written) -> first tick (summary.json mtime - wall_time_s)."""
    try:
        created = (out_dir / "config.yaml").stat().st_mtime_ns / 1e9
        finished = (out_dir / "summary.json").stat().st_mtime_ns / 1e9
    except OSError:
        return None
    return None if wall_time_s is None else finished - wall_time_s - created


def stop_tree(proc: subprocess.Popen, seen: list[int]) -> None:
    """SIGINT the runner (it flushes and stops its workers), then SIGKILL whatever of the tree is left."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
    for pid in [proc.pid, *seen]:
        if pid == proc.pid and proc.poll() is not None:
            continue
        if any("fishuav_swarm" in a for a in cmdline(pid)):  # still ours (not a recycled pid)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=10)


def problem_lines(text: str, lines: int) -> str:
    """The stderr tail without the nodes' [INFO] chatter, long lines cut."""
    kept = [line if len(line) <= 300 else line[:300] + " ..." for line in text.splitlines()
            if not line.startswith("[INFO]")]
    return "\n".join(kept[-lines:])


def bag_message_count(bag_dir: Path) -> int | None:
    """Messages in the run's rosbag2 MCAP bag (every publish on a swarm topic), from the MCAP summary."""
    from mcap.reader import make_reader  # noqa: PLC0415

    files = sorted(bag_dir.glob("*.mcap")) if bag_dir.is_dir() else []
    total = 0
    for path in files:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
            if summary is None or summary.statistics is None:
                return None
            total += summary.statistics.message_count
    return total if files else None


def run_layout(layout: str, duration: float, domain: int, timeout: float, stderr_lines: int,
               n: int = 27) -> dict[str, Any]:
    out_root = Path(tempfile.mkdtemp(prefix=f"fishuav-graph-{layout}-"))
    out_dir = out_root / "run"
    base_layout, _, variant = layout.partition("-")
    cmd = [sys.executable, "-m", "fishuav_swarm.run", "--engine", "ros", "--layout", base_layout, "--scenario",
           "evade", "--n", str(n), "--vehicle", "dynamic", "--duration", f"{duration:g}", "--out", str(out_dir),
           "--quiet", "--no-plot", "--domain-id", str(domain)] + (["--no-record"] if variant == "norecord" else []) + (
               ["--spawn", "exec"] if variant == "exec" else []) + (
               ["--discovery", variant] if variant in ("server", "simple") else [])
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "src"), env.get("PYTHONPATH")) if p)
    workers_before, shm_before, udp_before = pgrep(WORKER_PATTERN), shm_entries(), udp_counters()
    load_before = os.getloadavg()[0]
    result: dict[str, Any] = {"layout": layout, "n": n, "domain_id": domain, "duration_s": duration, "command": cmd,
                              "load_average_before": load_before}
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    self0, busy0 = time.process_time(), busy_cpu_s()
    try:
        with open(out_root / "stdout.txt", "w") as out, open(out_root / "stderr.txt", "w") as err:
            t0 = time.monotonic()
            proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                    start_new_session=True)  # Ctrl-C of this script is forwarded by stop_tree
            sampler = Sampler(proc.pid)
            timed_out = False
            try:
                while proc.poll() is None:
                    sampler.sample()
                    if time.monotonic() - t0 > timeout:
                        timed_out = True
                        break
                    time.sleep(SAMPLE_PERIOD_S)
            finally:
                if proc.poll() is None:
                    stop_tree(proc, list(sampler.peaks))
            proc.wait()
            command_wall = time.monotonic() - t0
        children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        tree_cpu = (children1.ru_utime - children0.ru_utime) + (children1.ru_stime - children0.ru_stime)
        foreign_cpu = busy_cpu_s() - busy0 - tree_cpu - (time.process_time() - self0)

        time.sleep(0.5)  # let the kernel reap
        new_workers = sorted(pgrep(WORKER_PATTERN) - workers_before)
        ours = [pid for pid in new_workers if pid in sampler.peaks]
        for pid in ours:  # a worker of this run outlived it: end it, by pid
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        new_shm = sorted(shm_entries() - shm_before)
        udp_after = udp_counters()
        result["udp"] = {k: udp_after[k] - udp_before[k] for k in udp_after if k in udp_before}

        summary: dict[str, Any] = {}
        with contextlib.suppress(OSError, ValueError):
            summary = json.loads((out_dir / "summary.json").read_text())
        stderr_text = (out_root / "stderr.txt").read_text(errors="replace")
        wall_time_s = summary.get("wall_time_s")
        peaks = sorted(sampler.peaks.values(), key=lambda e: e["rss_kib"], reverse=True)
        startup = summary.get("startup_s")
        startup_source = "summary.json"
        if startup is None and layout != "single":
            startup, startup_source = derived_startup(out_dir, wall_time_s), "file mtimes"
        upper = command_wall - wall_time_s if wall_time_s is not None else None
        if layout == "single":
            startup, startup_source = upper, "command wall - wall_time_s (upper bound)"
        messages = bag_message_count(out_dir / "bag")
        steps = round(summary["sim_time_s"] / 0.2) if summary.get("sim_time_s") else None
        result.update({
            "bag_messages": messages, "messages_per_tick": messages / steps if messages and steps else None,
            "cpu_s_per_sim_s": tree_cpu / summary["sim_time_s"] if summary.get("sim_time_s") else None,
            "returncode": proc.returncode, "timed_out": timed_out, "command_wall_s": command_wall,
            "summary_found": bool(summary),
            "sim_time_s": summary.get("sim_time_s"), "wall_time_s": wall_time_s,
            "real_time_factor": summary.get("real_time_factor"),
            "startup_s": startup, "startup_source": startup_source,
            "startup_derived_s": derived_startup(out_dir, wall_time_s),
            "startup_upper_bound_s": upper,
            "processes_summary": summary.get("processes"),
            "processes_seen": len(sampler.peaks), "processes_max_alive": sampler.max_alive,
            "rss_samples": sampler.samples,
            "rss_max_process_bytes": peaks[0]["rss_kib"] * 1024 if peaks else None,
            "rss_max_process_role": peaks[0]["role"] if peaks else None,
            "rss_total_bytes": sum(e["rss_kib"] for e in peaks) * 1024,
            "rss_anon_total_bytes": sum(e["anon_kib"] for e in peaks) * 1024,
            "pss_total_peak_bytes": sampler.pss_total_peak_kib * 1024,
            "pss_max_process_bytes": max((e.get("pss_kib", 0) for e in peaks), default=0) * 1024,
            "hwm_total_bytes": sum(e["hwm_kib"] for e in peaks) * 1024,
            "per_process": peaks,
            "tree_cpu_s": tree_cpu, "foreign_cpu_s": foreign_cpu,
            "reached": summary.get("reached"), "reach_time_s": summary.get("reach_time_s"),
            "captured": summary.get("captured"), "lost_agents": summary.get("lost_agents"),
            "interrupted": summary.get("interrupted"), "survivors": summary.get("survivors"),
            "fatal_errors_in_stderr": stderr_text.count("Fatal Python error"),
            "killed_message": "killed" in stderr_text and "did not stop" in stderr_text,
            "leftover_workers": new_workers, "leftover_workers_killed": ours, "new_shm_entries": len(new_shm),
            "stderr_tail": tail(out_root / "stderr.txt", stderr_lines),
            "stderr_problems": problem_lines(stderr_text, stderr_lines),
            "stdout_tail": tail(out_root / "stdout.txt", stderr_lines),
        })
        result["ok"] = (proc.returncode == 0 and not timed_out and bool(summary) and not summary.get("interrupted")
                        and not summary.get("lost_agents"))
        return result
    finally:
        shutil.rmtree(out_root, ignore_errors=True)


# ---------------------------------------------------------------------------------------------- report


def fmt(value: float | None, spec: str = ".2f", suffix: str = "") -> str:
    return "-" if value is None else f"{value:{spec}}{suffix}"


def goal_cells(r: dict[str, Any]) -> tuple[str, str, str]:
    rtf_goal = RTF_GOALS.get(r["layout"].partition("-")[0])
    rtf = r.get("real_time_factor")
    rtf_cell = "-" if rtf_goal is None else f">= {rtf_goal:g}x " + (
        "?" if rtf is None else ("yes" if rtf >= rtf_goal else "**no**"))
    up = r.get("startup_s")
    up_cell = f"<= {STARTUP_GOAL_S:g} s " + ("?" if up is None else ("yes" if up <= STARTUP_GOAL_S else "**no**"))
    rss_goal = RSS_GOALS_BYTES.get(r["layout"].partition("-")[0])
    rss_cell = "-" if rss_goal is None else f"PSS <= {rss_goal / 1024**3:g} GiB " + (
        "yes" if r["pss_total_peak_bytes"] <= rss_goal else "**no**")
    return rtf_cell, up_cell, rss_cell


def print_table(results: list[dict[str, Any]]) -> None:
    print()
    print("| layout | processes (seen / max alive) | sim s | RTF | RTF goal | start-up s | start-up goal "
          "| cmd wall − run wall s | command wall s | run wall s | peak RSS max/process MiB | peak RSS total MiB "
          "| peak PSS total MiB | memory goal | reached | captured | lost agents | exit | aborts in stderr "
          "| leftover workers |")
    print("|---|---:|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---|:-:|---:|---:|---:|---:|---:|")
    for r in results:
        rtf_cell, up_cell, rss_cell = goal_cells(r)
        marker = {"summary.json": "", "file mtimes": " ~", }.get(r["startup_source"], " ≤")
        captured = r.get("captured")
        lost = r.get("lost_agents")
        exit_cell = f"{r['returncode']}" + (" (timeout)" if r["timed_out"] else "")
        print(f"| {r['layout']} | {r['processes_seen']} / {r['processes_max_alive']} | {fmt(r['sim_time_s'], '.1f')} "
              f"| {fmt(r['real_time_factor'], '.2f', 'x')} | {rtf_cell} | {fmt(r['startup_s'], '.2f')}{marker} "
              f"| {up_cell} | {fmt(r['startup_upper_bound_s'], '.2f')} | {r['command_wall_s']:.2f} "
              f"| {fmt(r['wall_time_s'], '.2f')} | {fmt((r['rss_max_process_bytes'] or 0) / MIB, '.0f')} "
              f"| {r['rss_total_bytes'] / MIB:.0f} | {r['pss_total_peak_bytes'] / MIB:.0f} | {rss_cell} "
              f"| {fmt(r['reached'], '')} "
              f"| {'-' if captured is None else len(captured)} | {'-' if lost is None else len(lost)} | {exit_cell} "
              f"| {r['fatal_errors_in_stderr']} | {len(r['leftover_workers'])} |")
    print("\nstart-up: plain = summary.json startup_s; ~ = derived from the run directory's file times "
          "(summary.json has no startup_s); ≤ = command wall minus wall_time_s (upper bound, single)")
    print()
    for r in results:
        idle = r.get("idle_check")
        quiet = "" if idle is None else (f"machine quiet before the run (waited {idle['waited_s']:.0f} s), "
                                         if idle["idle"] else f"**machine busy** before the run "
                                         f"({idle['foreign_cores']:.2f} cores elsewhere), ")
        print(f"- {r['layout']}: {quiet}domain {r['domain_id']}, load average before {r['load_average_before']:.2f}, "
              f"CPU of the tree {r['tree_cpu_s']:.1f} s, foreign CPU during the run {r['foreign_cpu_s']:.1f} s, "
              f"largest process: {r['rss_max_process_role']}, sum of RssAnon peaks "
              f"{r['rss_anon_total_bytes'] / MIB:.0f} MiB, sum of VmHWM {r['hwm_total_bytes'] / MIB:.0f} MiB, "
              f"{r['rss_samples']} RSS samples, new /dev/shm fastrtps entries {r['new_shm_entries']}"
              + (f", UDP datagrams sent {r['udp']['sent']}, dropped at full receive buffers "
                 f"{r['udp']['receive_buffer_drops']}, to closed ports {r['udp']['to_closed_ports']} (machine-wide)"
                 if r.get("udp") else "")
              + (f", start-up from file times {r['startup_derived_s']:.2f} s" if r['layout'] == 'single'
                 and r['startup_derived_s'] is not None else ""))


def print_scale_table(results: list[dict[str, Any]]) -> None:
    """How cost grows with N: RTF, CPU per simulated second, messages published per tick, memory."""
    print("\n| layout | N | RTF | wall s per tick | CPU s per sim s | messages per tick | processes "
          "| peak RSS total MiB | peak PSS total MiB | start-up s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        rtf = r.get("real_time_factor")
        print(f"| {r['layout']} | {r['n']} | {fmt(rtf, '.2f', 'x')} | {fmt(0.2 / rtf if rtf else None, '.3f')} "
              f"| {fmt(r.get('cpu_s_per_sim_s'), '.2f')} | {fmt(r.get('messages_per_tick'), '.0f')} "
              f"| {r['processes_seen']} | {r['rss_total_bytes'] / MIB:.0f} | {r['pss_total_peak_bytes'] / MIB:.0f} "
              f"| {fmt(r['startup_s'], '.1f')} |")


def print_failures(results: list[dict[str, Any]]) -> None:
    for r in results:
        problems = []
        if r["returncode"] != 0:
            problems.append(f"exit code {r['returncode']}")
        if r["timed_out"]:
            problems.append("timed out")
        if not r["summary_found"]:
            problems.append("no summary.json")
        if r.get("interrupted"):
            problems.append("summary says interrupted")
        if r.get("lost_agents"):
            problems.append(f"lost agents {r['lost_agents']}")
        if r["fatal_errors_in_stderr"]:
            problems.append(f"{r['fatal_errors_in_stderr']} 'Fatal Python error' abort(s) in stderr")
        if r["killed_message"]:
            problems.append("runner had to kill workers that did not stop")
        if r["leftover_workers"]:
            problems.append(f"leftover workers {r['leftover_workers']} (killed: {r['leftover_workers_killed']})")
        if problems:
            print(f"\n**{r['layout']}**: " + "; ".join(problems))
            print("stderr (without [INFO] lines), tail:\n```\n" + (r["stderr_problems"] or "(nothing)") + "\n```")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layouts", default=",".join(LAYOUTS), help="comma-separated subset of " + ",".join(LAYOUTS))
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds per run [30; --quick 10]")
    parser.add_argument("--quick", action="store_true", help="10 s simulated per run")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds before a run is stopped [900]")
    parser.add_argument("--domain-base", type=int, default=None,
                        help="first ROS domain id (the layouts take consecutive ids); default: random in 20..60")
    parser.add_argument("--wait-idle", type=float, default=180.0,
                        help="before each run wait up to this many s for the machine to be quiet (no other "
                             "fishuav workers, < 0.3 cores busy elsewhere); 0 = do not wait [180]")
    parser.add_argument("--stderr-lines", type=int, default=25, help="stderr lines kept per run [25]")
    parser.add_argument("--n", default="27",
                        help="comma-separated fleet sizes; every layout runs at every size (e.g. 27,81,243) [27]")
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    args = parser.parse_args()
    sizes = [int(x) for x in args.n.split(",") if x.strip()]
    layouts = [x.strip() for x in args.layouts.split(",") if x.strip()]
    bad = [x for x in layouts if x not in LAYOUTS]
    if bad or not layouts:
        parser.error(f"--layouts: unknown {bad or 'empty'}; choose from {','.join(LAYOUTS)}")
    duration = args.duration if args.duration is not None else (10.0 if args.quick else 30.0)
    cases = [(layout, n) for n in sizes for layout in layouts]
    if args.domain_base is None:
        domains = random.sample(list(DOMAIN_RANGE), len(cases))
    else:
        domains = [args.domain_base + i for i in range(len(cases))]
        if any(d not in DOMAIN_RANGE for d in domains):
            parser.error(f"--domain-base: domains {domains} leave 20..99")

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}; {duration:g} s simulated per layout", flush=True)
    pre_existing = pgrep(WORKER_PATTERN)
    if pre_existing:
        print(f"note: fishuav worker processes already running before the bench: {sorted(pre_existing)}")
    results = []
    t_start = time.monotonic()
    for (layout, n), domain in zip(cases, domains, strict=True):
        idle = wait_idle(args.wait_idle) if args.wait_idle > 0 else None
        if idle and not idle["idle"]:
            print(f"{layout}: machine still busy after {idle['waited_s']:.0f} s ({idle['foreign_cores']:.2f} cores "
                  f"used elsewhere, other fishuav workers {idle['foreign_workers']}); running anyway", flush=True)
        print(f"{layout} N={n}: running (domain {domain}) ...", flush=True)
        r = run_layout(layout, duration, domain, args.timeout, args.stderr_lines, n)
        r["idle_check"] = idle
        print(f"{layout}: exit {r['returncode']}, RTF {fmt(r['real_time_factor'], '.2f', 'x')}, command "
              f"{r['command_wall_s']:.1f} s, peak RSS total {r['rss_total_bytes'] / MIB:.0f} MiB, "
              f"{r['processes_seen']} processes, leftover workers {len(r['leftover_workers'])}", flush=True)
        results.append(r)
    total = time.monotonic() - t_start

    print_table(results)
    if len(sizes) > 1:
        print_scale_table(results)
    print_failures(results)
    print(f"\nbenchmark wall time {total:.1f} s; load average now {os.getloadavg()[0]:.2f}")
    if args.json:
        doc = {"machine": {"machine": platform.machine(), "cores": os.cpu_count(),
                           "python": platform.python_version()},
               "duration_s": duration, "total_wall_s": total,
               "goals": {"rtf": RTF_GOALS, "startup_s": STARTUP_GOAL_S, "rss_total_bytes": RSS_GOALS_BYTES},
               "results": results}
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0 if all(r["ok"] and not r["leftover_workers"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
