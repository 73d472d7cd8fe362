"""Sweep machinery throughput: runs per minute with 2 Dask workers vs 1, and the per-run overhead vs a bare loop.

The same runs (scenario evade, N = 27, dynamic vehicles by default, a short duration, seeds 0..S−1) are flown
three ways:

  bare       ``run_reference`` in a loop in this process (one numba thread, as a sweep worker has), after a
             warm-up run: the engine alone
  1 worker   ``fishuav_swarm.sweep.run_plan`` on an embedded LocalCluster with one worker process
  2 workers  the same with two worker processes (one per core of this machine)

Each cluster is started and warmed up (every worker flies a throw-away run: imports, numba cache) before the
timed part, which runs from the first submission to the last result recorded in the run log. Goals: 2 workers
≥ 1.7× the runs per minute of 1 worker; per-run time of the 1-worker sweep ≤ 1.1× the bare loop's (overhead
≤ 10 %). "machinery" is the part of the timed wall time that is not the engine's own (summary ``wall_time_s``):
task wrapper, scheduling, transfers, the run log. Start-up (cluster + warm-up) is reported apart; a sweep pays
it once. The cases are interleaved over ``--rounds`` and the best round of each is kept (the machine is shared).

    .venv/bin/python bench/sweep.py [--seeds 8] [--duration 30] [--n 27] [--vehicle dynamic] [--rounds 2]
                                    [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from fishuav_swarm import sweep
from fishuav_swarm.engine.reference import run_reference


def warm_up(vehicle: str) -> None:
    """A throw-away 2-step run in this process (imports, numba kernels from the cache)."""
    import numba

    from fishuav_swarm.config import load_config
    from fishuav_swarm.engine.reference import run_reference as fly

    numba.set_num_threads(1)
    fly(load_config("evade", None, {"swarm": {"n": 27}}), vehicle=vehicle, duration=0.4, show_progress=False)


def bare_loop(specs: list[sweep.RunSpec], vehicle: str, duration: float) -> list[float]:
    import numba

    warm_up(vehicle)
    numba.set_num_threads(1)
    walls = []
    for spec in specs:
        start = time.perf_counter()
        run_reference(spec.config, vehicle=vehicle, duration=duration, show_progress=False)
        walls.append(time.perf_counter() - start)
    return walls


def swept(plan: sweep.Plan, specs: list[sweep.RunSpec], workers: int, vehicle: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="fishuav-bench-sweep-") as tmp:
        start = time.perf_counter()
        with sweep.dask_client(workers, None) as client:
            client.gather([client.submit(warm_up, vehicle, workers=[address], pure=False)  # on every worker
                           for address in client.scheduler_info()["workers"]])
            startup = time.perf_counter() - start
            result = sweep.run_plan(plan, specs, Path(tmp), client=client, show_progress=False)
        records = list(sweep.read_log(Path(tmp) / sweep.LOG_NAME).values())
    assert result.ran == len(specs) and not result.failed, result
    engine = [r["summary"]["wall_time_s"] for r in records]
    return {"workers": workers, "startup_s": startup, "run_s": result.run_s,
            "runs_per_min": 60 * len(specs) / result.run_s, "per_run_s": result.run_s / len(specs) * workers,
            "engine_s": statistics.mean(engine),
            # everything of the timed part that is not the engine: task wrapper, scheduling, transfer, the log
            "machinery": result.run_s * workers / sum(engine) - 1}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8, help="runs per measurement")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--n", type=int, default=27)
    parser.add_argument("--vehicle", default="dynamic", choices=("dynamic", "kinematic"))
    parser.add_argument("--rounds", type=int, default=2, help="rounds of (bare, 1 worker, 2 workers); best kept")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    plan = sweep.Plan(scenario="evade", vehicle=args.vehicle, duration=args.duration, seeds=list(range(args.seeds)),
                      sets={"swarm.n": [args.n]}, out=tempfile.gettempdir())
    specs = sweep.expand(plan)
    load = os.getloadavg()[0]
    bares, ones, twos = [], [], []
    for _ in range(args.rounds):  # interleaved: a load change on the shared machine hits every case alike
        walls = bare_loop(specs, args.vehicle, args.duration)
        bares.append({"run_s": sum(walls), "runs_per_min": 60 * len(walls) / sum(walls),
                      "per_run_s": statistics.mean(walls)})
        ones.append(swept(plan, specs, 1, args.vehicle))
        twos.append(swept(plan, specs, 2, args.vehicle))
    bare, one, two = (min(cases, key=lambda c: c["per_run_s"] / c.get("workers", 1)) for cases in (bares, ones, twos))
    speedup = two["runs_per_min"] / one["runs_per_min"]
    overhead = one["per_run_s"] / bare["per_run_s"] - 1
    print(f"evade N={args.n} {args.vehicle}, {args.duration:g} s simulated per run, {len(specs)} runs per case, "
          f"best of {args.rounds} rounds, {len(os.sched_getaffinity(0))} cores, load average {load:.1f} before / "
          f"{os.getloadavg()[0]:.1f} after")
    print(f"  {'case':<10} {'runs/min':>9} {'s per run':>10} {'engine s':>9} {'machinery':>10} {'start-up s':>11}")
    print(f"  {'bare':<10} {bare['runs_per_min']:9.1f} {bare['per_run_s']:10.3f} {bare['per_run_s']:9.3f}")
    for case in (one, two):
        print(f"  {str(case['workers']) + ' worker' + 's' * (case['workers'] > 1):<10} {case['runs_per_min']:9.1f} "
              f"{case['per_run_s']:10.3f} {case['engine_s']:9.3f} {100 * case['machinery']:+9.1f}% "
              f"{case['startup_s']:11.2f}")
    print(f"  2 workers / 1 worker: {speedup:.2f}x runs per minute "
          f"(goal >= 1.7x {'ok' if speedup >= 1.7 else 'MISSED'})")
    print(f"  per-run time of the 1-worker sweep vs the bare loop: {100 * overhead:+.1f} % "
          f"(goal <= 10 % {'ok' if overhead <= 0.10 else 'MISSED'}); of which sweep machinery "
          f"{100 * one['machinery']:+.1f} %, the rest the engine itself running slower or faster in the worker")
    print("  rounds (runs/min bare, 1 worker, 2 workers): " + "; ".join(
        f"{b['runs_per_min']:.1f}, {o['runs_per_min']:.1f}, {t['runs_per_min']:.1f}"
        for b, o, t in zip(bares, ones, twos, strict=True)))
    if args.json:
        args.json.write_text(json.dumps({"bare": bares, "one": ones, "two": twos, "speedup": speedup,
                                         "overhead": overhead, "load": load}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
