"""Whole-command timings (issue 16, "fast where people feel it"): users time commands, not engines.

Each command below runs as its own process exactly as a user types it (``python -m fishuav_swarm.run ...``,
progress output on, default outputs unless the command turns them off), with ``--out`` added so that its run
directory can be read afterwards. The wall time is taken around the process (``time.perf_counter`` before
``Popen`` and after ``wait``), the CPU time from ``RUSAGE_CHILDREN`` (the command and the workers it waits
for, not a detached GIF render). The run's ``summary.json`` gives the simulated time, the steps and the RTF
of the run's own loop (which includes writing the CSVs and the bag).

Next to each command, the bare engine for the same configuration:

* reference engine: ``ReferenceEngine(config, vehicle).step()`` for the run's number of steps, in this process,
  the configuration resolved from the same flags by ``fishuav_swarm.run.resolve``, after the numba warm-up of
  ``bench/reference.py`` (JIT / cache load excluded, as there);
* ROS graph (``--ros``; a minute or more per row): ``bench/graph_floor.py``'s ceiling for the same N and layout
  (the tick's message pattern with no work, an upper bound on the graph's RTF).

The breakdown comes from the modification times of the run directory's files, so the command is not
instrumented: start (interpreter, imports, configuration, engine set-up: process start to ``config.yaml``),
loop (the run's own measurement, ``summary.json`` ``wall_time_s``), rest of the run (first-step JIT load,
closing the CSVs and the bag, a ROS graph's shutdown), figures (the time the command prints on its "figures and
report" line: importing matplotlib, reading the CSVs, the PNGs, the report; older trees: from ``summary.json``
or the bag's ``metadata.yaml`` to ``report.md``), GIF (``--animation wait``: rendered before ``report.md``) and
exit. A GIF rendered in the background
(the default) is waited for before the next command starts (so that it does not slow that one) and reported as
"GIF +N s": how long after the command returned ``flight.gif`` appeared.

    .venv/bin/python bench/cli.py [--quick] [--only NAMES] [--json FILE] [--ros]

``--quick`` flies shorter (20 s evade, 6 s forage N = 1000, 10 s ROS graph); ``--only`` takes a comma list of the
command names (``--list`` shows them). The machine may be shared: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
BENCH = Path(__file__).resolve().parent
GIF_TIMEOUT_S = 600.0
BACKGROUND_PID = re.compile(r"flight\.gif is being rendered in the background \(pid (\d+)\)")
FIGURES_TIME = re.compile(r"figures and report +\S+ \(([\d.]+) s\)")  # run.py's own measurement


@dataclasses.dataclass(frozen=True)
class Command:
    name: str
    args: tuple[str, ...]  # after ``python -m fishuav_swarm.run``
    quick: tuple[str, ...]  # appended with --quick (a shorter flight)
    note: str
    ros: bool = False  # a ROS-graph command: only with --ros


EVADE = ("--engine", "reference", "--scenario", "evade", "--n", "27", "--seed", "2")
COMMANDS = [
    Command("evade27", EVADE, ("--duration", "20"), "default outputs: bag, CSVs, PNG figures, flight.gif (background)"),
    Command("evade27-wait", (*EVADE, "--animation", "wait"), ("--duration", "20"),
            "default outputs, the command waits for flight.gif"),
    Command("evade27-no-animation", (*EVADE, "--no-animation"), ("--duration", "20"), "bag, CSVs, PNG figures"),
    Command("evade27-bare", (*EVADE, "--no-record", "--no-plot"), ("--duration", "20"), "CSVs only"),
    Command("forage1000", ("--engine", "reference", "--scenario", "forage", "--n", "1000", "--vehicle", "kinematic",
                           "--duration", "60"), ("--duration", "6"), "default outputs"),
    Command("ros-packed27", ("--layout", "packed", "--scenario", "evade", "--n", "27", "--duration", "60",
                             "--no-record"), ("--duration", "10"), "ROS graph (engine ros), no bag", ros=True),
]


def command_args(command: Command, quick: bool) -> list[str]:
    """The flags of ``command`` as run: with --quick its shorter --duration replaces (or adds) the given one."""
    args = list(command.args)
    if quick:
        for flag, value in zip(command.quick[::2], command.quick[1::2], strict=True):
            if flag in args:
                args[args.index(flag) + 1] = value
            else:
                args += [flag, value]
    return args


def shown(args: list[str]) -> str:
    return "python -m fishuav_swarm.run " + " ".join(args)


# ---------------------------------------------------------------------------------------------- whole command


def _alive(pid: int) -> bool:
    """A process that still runs (a zombie, exited but not yet reaped by its new parent, counts as gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z"


def wait_gone(pid: int, timeout: float) -> float:
    """Wait until process ``pid`` (not our child) has ended; the seconds waited (raises on timeout)."""
    start = time.perf_counter()
    while _alive(pid):
        if time.perf_counter() - start > timeout:
            raise TimeoutError(f"process {pid} still running after {timeout:g} s")
        time.sleep(0.05)
    return time.perf_counter() - start


def _mtime(path: Path) -> float | None:
    try:
        return path.stat().st_mtime
    except OSError:
        return None


def run_command(args: list[str], out: Path, env: dict[str, str], timeout: float) -> dict[str, Any]:
    """Run one command as a process; wall and CPU time, its summary and the mtimes of its outputs."""
    cmd = [sys.executable, "-m", "fishuav_swarm.run", *args, "--out", str(out)]
    usage0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0_epoch, t0 = time.time(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    end_epoch = t0_epoch + wall
    usage1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"{shown(args)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    result: dict[str, Any] = {"wall_s": wall, "cpu_s": cpu, "returncode": proc.returncode}
    found = BACKGROUND_PID.search(proc.stdout)
    if found:  # the GIF renders after the command returned: wait for it before anything else runs
        result["gif_pid"] = int(found.group(1))
        wait_gone(result["gif_pid"], GIF_TIMEOUT_S)
    summary = json.loads((out / "summary.json").read_text())
    result.update(sim_s=float(summary["sim_time_s"]), steps=int(summary["steps"]),
                  loop_wall_s=float(summary["wall_time_s"]), loop_rtf=float(summary["real_time_factor"]))
    figures = out / "figures"
    marks = {"config": _mtime(out / "config.yaml"), "summary": _mtime(out / "summary.json"),
             "bag": _mtime(out / "bag" / "metadata.yaml"), "timeseries": _mtime(figures / "timeseries.png"),
             "gif": _mtime(figures / "flight.gif"), "report": _mtime(figures / "report.md")}
    result["marks"] = {k: (None if v is None else v - t0_epoch) for k, v in marks.items()}
    result["end_s"] = end_epoch - t0_epoch
    timed = FIGURES_TIME.search(proc.stdout)
    result["figures_s"] = float(timed.group(1)) if timed else None
    result["breakdown"] = breakdown(result["marks"], result["end_s"], result["loop_wall_s"],
                                    background="gif_pid" in result, figures=result["figures_s"])
    return result


def breakdown(marks: dict[str, float | None], end: float, loop: float, background: bool,
              figures: float | None = None) -> dict[str, float]:
    """Phases (s) from output times (s after the process started): see the module docstring.

    ``marks``: config, summary, bag (metadata.yaml), timeseries, gif, report (None: not written);
    ``figures``: the figures' time the command printed (import, reading, PNGs, report; else from the marks).
    """
    phases: dict[str, float] = {}
    if marks.get("config") is None or marks.get("summary") is None:
        return phases
    phases["start"] = marks["config"]
    phases["loop"] = loop
    run_end = max(m for m in (marks["summary"], marks.get("bag")) if m is not None)
    report, gif = marks.get("report"), marks.get("gif")
    if report is not None and figures is not None:
        run_end = report - figures  # where the figures began (after the engine's shutdown)
    phases["rest of run"] = max(run_end - marks["config"] - loop, 0.0)
    last = run_end
    if report is not None:
        spent = report - run_end
        if gif is not None and not background and gif <= report:  # --animation wait: GIF before the report
            phases["GIF"] = gif - (marks.get("timeseries") or run_end)
            spent -= phases["GIF"]
        phases["figures"] = spent
        last = report
    phases["exit"] = max(end - last, 0.0)
    if background and gif is not None:
        phases["GIF after return"] = gif - end
    return phases


# ---------------------------------------------------------------------------------------------- bare engine


def reference_engine_alone(args: list[str], steps: int) -> dict[str, Any]:
    """``ReferenceEngine(config, vehicle).step()`` x ``steps`` for the configuration of ``args`` (warmed up)."""
    sys.path.insert(0, str(BENCH))
    sys.path.insert(0, str(REPO / "src"))  # this checkout's engine (see main's env)
    import reference as bench_reference  # noqa: PLC0415 (bench/reference.py: its numba warm-up)

    from fishuav_swarm import run  # noqa: PLC0415
    from fishuav_swarm.engine.reference import ReferenceEngine  # noqa: PLC0415

    parsed = run.build_parser().parse_args(args)
    config = run.resolve(parsed)
    case = bench_reference.Case("cli", "cli", config.mission.scenario, config.swarm.n, parsed.vehicle, 0.0, steps=steps,
                                budget_s=0.0, rounds=1, profile_steps=0, profile_budget_s=0.0)
    warm = bench_reference.warm_up(case)
    engine = ReferenceEngine(config, parsed.vehicle)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        engine.step()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    sim = steps * config.swarm.dt
    return {"kind": "ReferenceEngine.step loop", "steps": steps, "sim_s": sim, "wall_s": wall, "cpu_s": cpu,
            "rtf": sim / wall, "warmup_s": warm}


def ros_floor(args: list[str], quick: bool, env: dict[str, str]) -> dict[str, Any]:
    """bench/graph_floor.py's ceiling for the N and layout of ``args`` (a subprocess: its own rclpy)."""
    n = int(args[args.index("--n") + 1]) if "--n" in args else 27
    layout = args[args.index("--layout") + 1] if "--layout" in args else "packed"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "floor.json"
        subprocess.run([sys.executable, str(BENCH / "graph_floor.py"), "--n", str(n), "--layouts", layout, "--ticks",
                        "60" if quick else "150", "--json", str(out)], cwd=REPO, env=env, check=True,
                       stdout=subprocess.DEVNULL, timeout=900)
        row = json.loads(out.read_text())[0]
    return {"kind": f"graph_floor {layout} ceiling", "rtf": row["rtf"], "ticks": row["ticks"],
            "wall_per_tick_ms": row["wall_per_tick_ms"]}


# ---------------------------------------------------------------------------------------------- report


def _fmt_breakdown(phases: dict[str, float]) -> str:
    if not phases:
        return "–"
    return " · ".join(f"{name} {'+' if name == 'GIF after return' else ''}{value:.1f}"
                      for name, value in phases.items())


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The results as a Markdown table (one row per command)."""
    lines = ["| command | simulated s | whole wall s | whole CPU s | RTF whole | run loop RTF | engine-alone RTF "
             "| whole / engine | breakdown (s) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        engine = r.get("engine") or {}
        rtf_whole = r["sim_s"] / r["wall_s"] if r["wall_s"] > 0 else float("nan")
        alone = engine.get("rtf")
        ratio = f"{alone / rtf_whole:.1f}x" if alone else "–"
        alone_text = f"{alone:.1f}x" + (" (ceiling)" if "ceiling" in engine.get("kind", "") else "") if alone else "–"
        lines.append(f"| `{r['command']}` | {r['sim_s']:.1f} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | "
                     f"{rtf_whole:.1f}x | {r['loop_rtf']:.1f}x | {alone_text} | {ratio} | "
                     f"{_fmt_breakdown(r.get('breakdown') or {})} |")
    return "\n".join(lines)


def machine() -> dict[str, Any]:
    return {"machine": platform.machine(), "cores": os.cpu_count(), "python": platform.python_version(),
            "load_average_1min": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter flights (a smoke test, numbers are noisier)")
    parser.add_argument("--only", default=None, metavar="NAMES", help="comma list of command names (see --list)")
    parser.add_argument("--ros", action="store_true", help="also the ROS-graph commands (slow: graph start-up, floor)")
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--list", action="store_true", help="list the commands and exit")
    parser.add_argument("--no-engine", action="store_true", help="skip the bare-engine comparison")
    parser.add_argument("--timeout", type=float, default=1800.0, help="per command, s")
    args = parser.parse_args(argv)
    if args.list:
        for c in COMMANDS:
            print(f"{c.name:22s} {shown(list(c.args))}   ({c.note}{'; --ros' if c.ros else ''})")
        return 0
    names = None if args.only is None else args.only.split(",")
    unknown = sorted(set(names or []) - {c.name for c in COMMANDS})
    if unknown:
        parser.error(f"--only: unknown command {', '.join(unknown)} (see --list)")
    chosen = [c for c in COMMANDS if (c.name in names if names is not None else not c.ros or args.ros)]
    # this checkout's code and configs, also when the venv's editable install points at another checkout
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", FISHUAV_CONFIG_DIR=str(REPO / "config"),
               PYTHONPATH=os.pathsep.join([str(REPO / "src"), *filter(None, [os.environ.get("PYTHONPATH")])]))
    env.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 90 + 5))
    info = machine()
    print(f"machine: {info['machine']}, {info['cores']} cores, Python {info['python']}, load average "
          f"{info['load_average_1min']:.2f}{'; --quick' if args.quick else ''}", flush=True)
    rows = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fishuav-bench-cli-") as tmp:
        for command in chosen:
            cmd_args = command_args(command, args.quick)
            print(f"{command.name}: {shown(cmd_args)} ...", flush=True)
            try:
                result = run_command(cmd_args, Path(tmp) / command.name, env, args.timeout)
            except (RuntimeError, subprocess.TimeoutExpired, OSError) as exc:  # e.g. a flag an older tree lacks
                print(f"  failed: {exc}", flush=True)
                continue
            row = {"name": command.name, "command": shown(cmd_args), "note": command.note, **result}
            if not args.no_engine:
                try:
                    row["engine"] = (ros_floor(cmd_args, args.quick, env) if command.ros
                                     else reference_engine_alone(cmd_args, result["steps"]))
                except (subprocess.SubprocessError, OSError, KeyError, ValueError) as exc:
                    print(f"  bare engine failed: {exc}", flush=True)
            print(f"  whole {row['wall_s']:.1f} s for {row['sim_s']:.1f} s simulated; "
                  f"{_fmt_breakdown(row['breakdown'])}", flush=True)
            rows.append(row)
    print()
    print(markdown_table(rows))
    print(f"\nbenchmark wall time {time.perf_counter() - t_start:.1f} s; load average now {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": info, "quick": args.quick, "rows": rows}, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
