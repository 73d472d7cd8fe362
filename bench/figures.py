"""What ``plot_run`` costs (issue 16, "figures ≤ 2 s for a 300 s N = 27 run"), old source against new.

Times :func:`fishuav_swarm.viz.plot.plot_run` (the PNG figures and report.md, no GIF: that one renders in the
background) on one run directory, each measurement in a fresh process (as ``python -m fishuav_swarm.run`` and
``python -m fishuav_swarm.plot`` meet it: fonts, mathtext and numpy caches cold):

* ``import``: importing ``fishuav_swarm.viz.plot`` (matplotlib, ...);
* ``plot_run``: the call, wall and CPU (this process and any it waits for, ``RUSAGE_CHILDREN``: the forked
  process that draws ``timeseries.png``), as it runs by default (``new``: two processes on two CPUs) and in one
  process (``new1``, ``FISHUAV_PLOT_PROCESSES=1``); its "critical path" is what it would take on two idle CPUs,
  from the CPU times: the load, then the longer of the two processes' shares (on a loaded machine the wall
  time says little);
* then, in the same process (warm), each part alone: ``load_run``, ``snapshots.png``, ``trajectories_3d.png``,
  ``timeseries.png``, ``report.md`` (CPU).

With ``--old SRC`` (a ``src`` directory of another checkout, e.g. ``git archive <commit> src | tar -x -C DIR``)
the old and the new source take turns, round by round, and the ratios old / new are printed: compare ratios
within one run on a shared machine, not absolute times across runs. Without ``--run-dir`` a run directory is
made once (cached under the temporary directory): evade, N = 27 (``--n``), seed 2, ``--duration`` 300 s, with
the target moved to (150, 150, 150) m so that the fleet flies the whole duration (a 300 s run).

    .venv/bin/python bench/figures.py [--run-dir DIR] [--old SRC] [--rounds 3] [--n 27] [--duration 300]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
NEW_SRC = REPO / "src"
FAR_TARGET = "/**:\n  ros__parameters:\n    mission:\n      target: [150.0, 150.0, 150.0]\n"
PARTS = ("load_run", "snapshots.png", "trajectories_3d.png", "timeseries.png", "report.md")


def cpu_now() -> float:
    """CPU seconds of this process and of the children it has waited for."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def measure(src: Path, run_dir: Path, out: Path) -> dict[str, Any]:
    """One measurement (the ``--child`` process): import, plot_run cold, then each part warm."""
    sys.path.insert(0, str(src))
    wall, cpu = time.perf_counter(), cpu_now()
    from fishuav_swarm.viz import plot  # noqa: PLC0415 (the source under test, from ``src``)

    result: dict[str, Any] = {"src": str(src), "import_s": time.perf_counter() - wall, "import_cpu_s": cpu_now() - cpu}
    wall, cpu, own = time.perf_counter(), cpu_now(), time.process_time()
    plot.plot_run(run_dir, out, animation="off", log=lambda message: None)
    result["plot_run_s"], result["plot_run_cpu_s"] = time.perf_counter() - wall, cpu_now() - cpu
    result["plot_run_own_cpu_s"] = time.process_time() - own  # the forked process's is the difference
    parts: dict[str, float] = {}
    cpu = cpu_now()
    data = plot.load_run(run_dir)
    parts["load_run"] = cpu_now() - cpu
    for name, draw in (("snapshots.png", plot.plot_snapshots), ("trajectories_3d.png", plot.plot_trajectories),
                       ("timeseries.png", plot.plot_timeseries)):
        cpu = cpu_now()
        draw(data, out / f"part-{name}")
        parts[name] = cpu_now() - cpu
    cpu = cpu_now()
    plot.write_report(data, out / "part-report.md", [out / name for name in plot.FIGURE_NAMES])
    parts["report.md"] = cpu_now() - cpu
    result["parts_cpu_s"] = parts
    # what the call would take on two idle CPUs: the load, then the longer of the two processes' shares
    child = result["plot_run_cpu_s"] - result["plot_run_own_cpu_s"]
    result["critical_cpu_s"] = max(result["plot_run_own_cpu_s"], parts["load_run"] + child)
    result["files"] = {path.name: path.stat().st_size for path in sorted(out.glob("*.png"))
                       if not path.name.startswith("part-")}
    return result


def run_child(src: Path, run_dir: Path, processes: str = "") -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="fishuav-figures-") as out:
        env = {**os.environ, "PYTHONPATH": str(src), "FISHUAV_PLOT_PROCESSES": processes}
        done = subprocess.run([sys.executable, __file__, "--child", str(src), str(run_dir), out], env=env,
                              capture_output=True, text=True, check=False)
        if done.returncode:
            raise RuntimeError(f"measurement with {src} failed:\n{done.stderr[-3000:]}")
        return json.loads(done.stdout.strip().splitlines()[-1])


def make_run_dir(n: int, duration: float) -> Path:
    """The cached evade run directory (made on first use: a few minutes on a slow machine)."""
    run_dir = Path(tempfile.gettempdir()) / f"fishuav-bench-figures-n{n}-{duration:g}s"
    if (run_dir / "summary.json").is_file():
        return run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    override = run_dir.parent / f"{run_dir.name}.yaml"
    override.write_text(FAR_TARGET)
    command = [sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--scenario", "evade", "--n",
               str(n), "--seed", "2", "--duration", str(duration), "--config", str(override), "--no-plot",
               "--no-record", "--quiet", "--out", str(run_dir)]
    print("making the run directory:", " ".join(command[1:]), file=sys.stderr)
    subprocess.run(command, cwd=REPO, env={**os.environ, "PYTHONPATH": str(NEW_SRC)}, check=True,
                   stdout=subprocess.DEVNULL)
    return run_dir


def summarise(label: str, results: list[dict[str, Any]]) -> dict[str, float]:
    """Medians (and the best, ``min_``: least disturbed by other work on a shared machine) of one source."""
    keys = ("import_s", "import_cpu_s", "plot_run_s", "plot_run_cpu_s", "critical_cpu_s")
    median = {key: statistics.median(r[key] for r in results) for key in keys}
    median.update({f"min_{key}": min(r[key] for r in results) for key in keys})
    median.update({part: statistics.median(r["parts_cpu_s"][part] for r in results) for part in PARTS})
    parts = ", ".join(f"{part} {median[part]:.2f}" for part in PARTS)
    print(f"{label:4s} plot_run {median['plot_run_s']:.2f} s wall (best {median['min_plot_run_s']:.2f}), "
          f"{median['plot_run_cpu_s']:.2f} s CPU (best {median['min_plot_run_cpu_s']:.2f}), critical path "
          f"{median['critical_cpu_s']:.2f} s CPU; "
          f"import {median['import_cpu_s']:.2f} s CPU; parts (CPU, warm): {parts}")
    return median


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run-dir", type=Path, help="run directory to plot (default: a cached 300 s evade run)")
    parser.add_argument("--old", type=Path, help="src directory of the old source, to time against")
    parser.add_argument("--rounds", type=int, default=3, help="measurements per source (default 3)")
    parser.add_argument("--n", type=int, default=27, help="UAVs of the generated run (default 27)")
    parser.add_argument("--duration", type=float, default=300.0, help="s, of the generated run (default 300)")
    parser.add_argument("--json", type=Path, help="write every measurement to this file")
    parser.add_argument("--child", nargs=3, metavar=("SRC", "RUN_DIR", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        src, run_dir, out = map(Path, args.child)
        print(json.dumps(measure(src, run_dir, out)))
        return 0
    run_dir = args.run_dir or make_run_dir(args.n, args.duration)
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").is_file() else {}
    rows = sum(1 for _ in open(run_dir / "trajectories.csv")) - 1
    print(f"run directory {run_dir}: {summary.get('scenario', '?')}, N = {summary.get('n', '?')}, "
          f"{summary.get('sim_time_s', '?')} s simulated, {rows} trajectory rows; load {os.getloadavg()[0]:.1f}")
    sources = {"new": (NEW_SRC, ""), "new1": (NEW_SRC, "1"),
               **({"old": (args.old.resolve(), "")} if args.old else {})}
    results: dict[str, list[dict[str, Any]]] = {label: [] for label in sources}
    for round_ in range(args.rounds):
        order = list(sources) if round_ % 2 == 0 else list(sources)[::-1]  # alternate who goes first
        for label in order:
            src, processes = sources[label]
            results[label].append(run_child(src, run_dir, processes))
    medians = {label: summarise(label, results[label]) for label in sources}
    if "old" in medians:
        old = medians["old"]
        for label in ("new", "new1"):
            new = medians[label]
            print(f"old / {label}: plot_run {old['plot_run_s'] / new['plot_run_s']:.2f}x wall "
                  f"(best {old['min_plot_run_s'] / new['min_plot_run_s']:.2f}x), "
                  f"{old['plot_run_cpu_s'] / new['plot_run_cpu_s']:.2f}x CPU "
                  f"(best {old['min_plot_run_cpu_s'] / new['min_plot_run_cpu_s']:.2f}x), critical path "
                  f"{old['critical_cpu_s'] / new['critical_cpu_s']:.2f}x; "
                  + ", ".join(f"{part} {old[part] / new[part]:.2f}x" for part in PARTS if new[part] > 0))
    print(f"load {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps({"run_dir": str(run_dir), "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
