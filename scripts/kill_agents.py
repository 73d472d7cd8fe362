"""Kill K of N agent processes at random times mid-run; the survivors must still forage.

    .venv/bin/python scripts/kill_agents.py [--n 27] [--kill 3] [--seed 3] [--barrier-timeout 2]
        [--out DIR] [--figure docs/figures/kill_agents.png]

Runs ``python -m fishuav_swarm.run --scenario forage --layout agent`` (a process per agent), SIGKILLs the
workers of K randomly chosen agents when the run's ``metrics.csv`` reaches randomly chosen steps (seeded), and
checks what the fault story promises: the run completes without hanging (the barrier timeout bounds the wait
for a silent agent), ``summary.json`` lists exactly the killed agents with the simulated time they were
lost, and the survivors reach the target. A clean run of the same configuration is flown too, for the figure
(alive agents and distance to the target over time, kills marked). Exit 0 when every check holds.
The fast CI version is ``test_graph.py::test_killing_three_agent_processes_mid_run_the_survivors_still_forage``
(3 of 9).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "test"))
from conftest import tagged_env, worker_pids  # noqa: E402 (finds this run's workers by an inherited tag)


def run(args: argparse.Namespace, out: Path, kill: bool) -> tuple[dict, list[dict]]:
    tag = f"kill-{os.urandom(4).hex()}"
    cmd = [sys.executable, "-m", "fishuav_swarm.run", "--scenario", "forage", "--layout", "agent", "--n",
           str(args.n), "--vehicle", args.vehicle, "--seed", str(args.run_seed), "--barrier-timeout",
           str(args.barrier_timeout), "--out", str(out), "--quiet", "--no-plot", "--no-record"]
    env = dict(tagged_env(tag), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 90 + 5))
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    rng = np.random.default_rng(args.seed)
    victims = sorted(rng.choice(args.n, size=args.kill, replace=False).tolist()) if kill else []
    at_rows = sorted(rng.integers(20, 120, size=len(victims)).tolist())
    killed: list[dict] = []
    started = time.monotonic()
    while len(killed) < len(victims) and proc.poll() is None and time.monotonic() - started < args.timeout:
        metrics = out / "metrics.csv"
        rows = len(metrics.read_text().splitlines()) - 1 if metrics.exists() else 0
        if rows >= at_rows[len(killed)]:
            victim = victims[len(killed)]
            pids = worker_pids(tag, rf"^fw uav:{victim}$|--nodes uav:{victim},diffusion:{victim}\s*$")
            if len(pids) != 1:
                raise RuntimeError(f"expected one worker process for agent {victim}, found {pids}")
            pid = pids[0]
            os.kill(pid, signal.SIGKILL)
            killed.append({"agent": victim, "pid": pid, "at_step": rows, "wall_s": round(time.monotonic() - started,
                                                                                          2)})
        time.sleep(0.05)
    try:
        _, stderr = proc.communicate(timeout=max(1.0, args.timeout - (time.monotonic() - started)))
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
        raise RuntimeError("the run did not finish within --timeout") from None
    if proc.returncode != 0:
        raise RuntimeError(f"run exited with {proc.returncode}: {stderr[-2000:]}")
    from fishuav_swarm.launch.launcher import remove_orphaned_shm  # noqa: PLC0415

    remove_orphaned_shm(set())  # SIGKILLed workers leave their Fast DDS segments: clean our own
    return json.loads((out / "summary.json").read_text()), killed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/kill_agents.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=27)
    parser.add_argument("--kill", type=int, default=3)
    parser.add_argument("--seed", type=int, default=3, help="which agents and when")
    parser.add_argument("--run-seed", type=int, default=7, help="the mission's seed")
    parser.add_argument("--vehicle", default="kinematic")
    parser.add_argument("--barrier-timeout", type=float, default=2.0)
    parser.add_argument("--timeout", type=float, default=1200.0, help="wall seconds per run")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="fishuav-kill-"))
    summary, killed = run(args, out / "killed", kill=True)
    lost = sorted(summary["lost_agents"], key=lambda a: a["agent"])
    report = {"killed": killed, "lost_agents": lost, "survivors": summary["survivors"], "reached": summary["reached"],
              "reach_time_s": summary["reach_time_s"], "sim_time_s": summary["sim_time_s"],
              "wall_time_s": summary["wall_time_s"]}
    checks = {
        "lost == killed": [a["agent"] for a in lost] == sorted(k["agent"] for k in killed),
        "every loss has a time": all(a["t"] > 0 for a in lost),
        "survivors reach the target": bool(summary["reached"]) and summary["survivors"] == args.n - args.kill,
    }
    if args.figure:
        clean, _ = run(args, out / "clean", kill=False)
        report["clean_reach_time_s"] = clean["reach_time_s"]
        from fishuav_swarm.viz.plot import plot_fault_runs  # noqa: PLC0415

        label = f"{args.kill} of {args.n} killed"
        plot_fault_runs({label: out / "killed", "no fault": out / "clean"}, args.figure,
                        events={label: [a["t"] for a in lost]},
                        title=f"forage, agent layout: {args.kill} agent processes SIGKILLed mid-run")
    report["checks"] = checks
    report["out"] = str(out)
    print(json.dumps(report, indent=2))
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
