"""Reference-engine throughput: real-time factor (simulated s per wall s) of ``ReferenceEngine.step``.

Cases (sim time = steps x Δt = 0.2 s):

  (a) scenario evade, N = 27, vehicle "dynamic" (the quadrotor cascade, RK4 h = 1 ms): goal >= 300x
  (b) scenario evade, N = 1000, vehicle "kinematic" (thesis 4.8):                   goal >= 10x
  (c) as (b) with 50 spherical obstacles (r = 1 m) at lattice-cell centres among the fleet, so every agent
      senses some and the SPEC §8.2 avoidance runs for real: goal step time <= 1.3x that of (b)
  (d) scenario pack, N = 27, dynamic, K = 1 attacker (attackers.count = 1)
  (e) as (d) with K = 4 attackers (one ATC estimate per attacker, SPEC §8.3): goal step time <= 1.3x that of (d)

Before any timing a warm-up compiles (or loads from the numba cache) both vehicle kernels and flies a
throw-away engine a few steps (and, for N above the dense-eigensolver limit, runs the sparse λ₂ path once:
its scipy import and kernels), so JIT and import time are excluded. Each timed run is a fresh engine (same seed, so
rounds fly the same trajectory); the best round by wall time is reported, with CPU time
(``time.process_time``, all threads of the process) next to wall time because the machine may be shared.

The per-phase breakdown wraps, for the timed run only, the functions ``ReferenceEngine.step`` calls
(``world.perceive``, ``agent.decide_phase``, ..., ``VehicleBatch.hold`` / ``KinematicBatch.hold`` inside
``ReferenceEngine._move``) with ``time.perf_counter``; "rest" is the step's own glue (record copies,
index bookkeeping). ``--no-phases`` measures without the wrappers; ``--profile`` adds a cProfile of
each case (top functions by cumulative time; cProfile's overhead inflates Python-heavy code).

To stay within about two minutes on a slow or shared machine, a round also stops at a wall-time budget
(at least 3 steps); the table then says how many of the planned steps were measured.

``--against TREE`` compares with another checkout of this repository (e.g. ``git worktree add ../old <commit>``):
the chosen cases run ``--pairs`` times in each tree, alternating, each run its own process with that tree's
``src`` and ``config`` (so both see the same machine load); it prints the best of each and the speed-up, then the
per-phase CPU ms per step of both. On a shared machine only such same-session ratios mean anything.

    .venv/bin/python bench/reference.py [--quick] [--profile] [--json FILE] [--blas-threads N]
    .venv/bin/python bench/reference.py --quick --only a,d --against ../old [--pairs 3]
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import dataclasses
import io
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from fishuav_attacker.core import chase
from fishuav_dynamics import KinematicBatch, VehicleBatch
from fishuav_swarm.config import load_config
from fishuav_swarm.core import agent, graph, lattice, world
from fishuav_swarm.engine.reference import ReferenceEngine

REPO = Path(__file__).resolve().parents[1]
SEED = 7
WARMUP_STEPS = 3


@dataclasses.dataclass(frozen=True)
class Case:
    key: str
    title: str
    scenario: str
    n: int
    vehicle: str
    goal: float  # real-time factor
    steps: int  # timed steps per round (sim time = steps x Δt) ...
    budget_s: float  # ... unless a round's wall time reaches this first (then fewer steps are reported)
    rounds: int
    profile_steps: int
    profile_budget_s: float
    obstacles: int = 0  # spheres among the start lattice (case c)
    attackers: int = 0  # attackers.count of the scenario's pool (cases d, e); 0: the scenario's own


MIN_STEPS = 3  # a round always measures at least this many steps


def cases(quick: bool) -> list[Case]:
    return [
        Case("a", "evade N=27 dynamic", "evade", 27, "dynamic", 300.0, steps=100 if quick else 300,
             budget_s=10.0 if quick else 20.0, rounds=2 if quick else 3, profile_steps=100 if quick else 300,
             profile_budget_s=10.0),
        Case("b", "evade N=1000 kinematic", "evade", 1000, "kinematic", 10.0, steps=10 if quick else 100,
             budget_s=10.0 if quick else 45.0, rounds=1, profile_steps=5 if quick else 25,
             profile_budget_s=8.0 if quick else 20.0),
        Case("c", "evade N=1000 kinematic, 50 obstacles", "evade", 1000, "kinematic", 10.0,
             steps=10 if quick else 100, budget_s=10.0 if quick else 45.0, rounds=1,
             profile_steps=5 if quick else 25, profile_budget_s=8.0 if quick else 20.0, obstacles=50),
        *(Case(key, f"pack N=27 dynamic, K={k}", "pack", 27, "dynamic", 0.0, steps=100 if quick else 300,
               budget_s=10.0 if quick else 20.0, rounds=2 if quick else 3, profile_steps=100 if quick else 300,
               profile_budget_s=10.0, attackers=k) for key, k in (("d", 1), ("e", 4))),
    ]


OBSTACLE_RADIUS = 1.0  # m, spheres at cell centres: ≥ 4.2 m from every start position (spacing 6 m, jitter 0.3)


def lattice_obstacles(count: int, spacing: float, n: int) -> dict[str, Any]:
    """``world.obstacles`` with ``count`` spheres at the centres of the start lattice's cells (deterministic)."""
    side = max(2, round(n ** (1.0 / 3.0)))
    target = np.array([50.0, 50.0, 50.0])  # mission.target must stay clear of every obstacle too
    cells = [(i, j, k) for k in range(side - 1) for j in range(side - 1) for i in range(side - 1)
             if np.linalg.norm(spacing * (np.array([i, j, k]) + 0.5) - target) > 4.0]
    chosen = [cells[int(c)] for c in np.linspace(0, len(cells) - 1, count).round()]
    tree: dict[str, Any] = {"names": [f"ball_{m:02d}" for m in range(count)]}
    for m, (i, j, k) in enumerate(chosen):
        tree[f"ball_{m:02d}"] = {"shape": "sphere", "radius": OBSTACLE_RADIUS,
                                 "center": [spacing * (i + 0.5), spacing * (j + 0.5), spacing * (k + 0.5)]}
    return tree


def make_engine(case: Case, n: int | None = None) -> ReferenceEngine:
    n = case.n if n is None else n
    overrides: dict[str, Any] = {"swarm": {"n": n}, "mission": {"seed": SEED}}
    if case.obstacles and n == case.n:
        overrides["world"] = {"obstacles": lattice_obstacles(case.obstacles, 6.0, n)}
    if case.attackers:
        overrides["attackers"] = {"count": case.attackers}
    config = load_config(case.scenario, overrides=overrides)
    return ReferenceEngine(config, case.vehicle)


def warm_up(case: Case) -> float:
    """Compile both vehicle kernels (serial below PARALLEL_MIN_VEHICLES, parallel above) and fly a few steps
    of a throw-away engine (at most 64 agents: the kernels and code paths are the same, the steps cheap)."""
    t0 = time.perf_counter()
    engine = make_engine(case, min(case.n, 64))
    for n in (1, 8):  # the fleet may shrink below the parallel threshold after captures
        batch = VehicleBatch.hover(engine.config.vehicle, np.zeros((n, 3)))
        batch.hold(np.zeros((n, 3)), engine.config.swarm.dt)
    for _ in range(WARMUP_STEPS):
        engine.step()
    if case.obstacles:  # the obstacle kernels (signed distance, avoidance) compile or load here, not in the timing
        make_engine(case).step()
    if case.n > graph.DENSE_EIGEN_LIMIT:  # the large-fleet λ₂ path (scipy.sparse.linalg import, its kernels)
        size = graph.DENSE_EIGEN_LIMIT + 1
        positions = lattice.initial_positions(size, engine.config.swarm.ideal_distance, 0.3, SEED)
        graph.algebraic_connectivity(graph.diffusion_graph(positions, engine.config.swarm.comm_range,
                                                           engine.config.swarm.max_neighbors))
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------------------------- phases

# (phase name, owner object, attribute): top-level phases called from ReferenceEngine.step, in step order
STEP_PHASES: list[tuple[str, Any, str]] = [
    ("perceive (graph, sensing)", world, "perceive"),
    ("sensor noise", world, "draw_fleet_noise"),
    ("make_observation", agent, "make_observation"),
    ("adapt_phase (ATC adapt)", agent, "adapt_phase"),
    ("gather payloads/sensed", agent, "gather_payloads"),
    ("gather payloads/sensed", agent, "gather_sensed"),
    ("decide_phase (combine, v)", agent, "decide_phase"),
    ("step_metrics", world, "step_metrics"),
    ("attackers (pack_step)", chase, "pack_step"),
    ("captures", chase, "capturing_attacker"),
]
# (parent phase, sub-phase name, owner, attribute): callees inside a phase worth their own row
SUB_PHASES: list[tuple[str, str, Any, str]] = [
    ("step_metrics", "  of which algebraic_connectivity", graph, "algebraic_connectivity"),
]
MOVE = "_move (vehicles)"
HOLD = "  of which vehicle hold"
TAKE_PUT = "  of which take/put/world/odometry"


class PhaseTimer:
    """Accumulates wall and CPU time per phase name while installed."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        wall, cpu = self.wall, self.cpu
        wall.setdefault(name, 0.0)
        cpu.setdefault(name, 0.0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                wall[name] += time.perf_counter() - w0
                cpu[name] += time.process_time() - c0

        return timed

    @contextlib.contextmanager
    def installed(self, engine: ReferenceEngine) -> Iterator[None]:
        """Patch the step's callees (module attributes, the vehicle class's hold, the engine's _move)."""
        patched: list[tuple[Any, str, Any]] = []
        try:
            for name, owner, attr in [*STEP_PHASES, *((n, o, a) for _, n, o, a in SUB_PHASES)]:
                original = getattr(owner, attr, None)
                if callable(original):  # tolerate a refactored engine: a missing callee is just not timed
                    patched.append((owner, attr, original))
                    setattr(owner, attr, self.wrap(name, original))
            vehicle_class = type(engine.vehicles)
            if vehicle_class in (VehicleBatch, KinematicBatch):
                original = vehicle_class.__dict__["hold"]
                patched.append((vehicle_class, "hold", original))
                vehicle_class.hold = self.wrap(HOLD, original)
            engine._move = self.wrap(MOVE, engine._move)  # instance attribute, removed below
            yield
        finally:
            for owner, attr, original in reversed(patched):
                setattr(owner, attr, original)
            engine.__dict__.pop("_move", None)


# ---------------------------------------------------------------------------------------------- timing


def timed_run(case: Case, with_phases: bool) -> dict[str, Any]:
    engine = make_engine(case)
    timer = PhaseTimer()
    per_step: list[float] = []
    context = timer.installed(engine) if with_phases else contextlib.nullcontext()
    with context:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for i in range(case.steps):
            if i >= MIN_STEPS and time.perf_counter() - wall0 >= case.budget_s:
                break
            s0 = time.perf_counter()
            engine.step()
            per_step.append(time.perf_counter() - s0)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    steps = len(per_step)
    sim = steps * engine.config.swarm.dt
    result: dict[str, Any] = {
        "steps": steps, "steps_planned": case.steps, "budget_hit": steps < case.steps,
        "sim_s": sim, "wall_s": wall, "cpu_s": cpu,
        "rtf_wall": sim / wall, "rtf_cpu": sim / cpu if cpu > 0 else None,
        "step_ms_median": 1e3 * statistics.median(per_step), "step_ms_max": 1e3 * max(per_step),
        "survivors": int(engine.alive.sum()), "captures": len(engine.captures),
    }
    if with_phases:
        result["phases"] = phase_table(timer, wall, cpu, steps)
    return result


def phase_table(timer: PhaseTimer, wall: float, cpu: float, steps: int) -> list[dict[str, Any]]:
    rows: list[tuple[str, float, float]] = []
    top_wall = top_cpu = 0.0
    for name in dict.fromkeys(n for n, _, _ in STEP_PHASES):  # ordered, deduplicated
        if name in timer.wall:
            rows.append((name, timer.wall[name], timer.cpu[name]))
            top_wall += timer.wall[name]
            top_cpu += timer.cpu[name]
            rows += [(sub, timer.wall[sub], timer.cpu[sub]) for parent, sub, _, _ in SUB_PHASES
                     if parent == name and sub in timer.wall]
    if MOVE in timer.wall:
        move_w, move_c = timer.wall[MOVE], timer.cpu[MOVE]
        hold_w, hold_c = timer.wall.get(HOLD, 0.0), timer.cpu.get(HOLD, 0.0)
        rows += [(MOVE, move_w, move_c), (HOLD, hold_w, hold_c), (TAKE_PUT, move_w - hold_w, move_c - hold_c)]
        top_wall += move_w
        top_cpu += move_c
    rows.append(("rest of step (glue, record copies)", wall - top_wall, cpu - top_cpu))
    rows.append(("total", wall, cpu))
    return [{"phase": name, "wall_s": w, "cpu_s": c, "wall_ms_per_step": 1e3 * w / steps,
             "cpu_ms_per_step": 1e3 * c / steps, "wall_pct": 100.0 * w / wall if wall > 0 else 0.0}
            for name, w, c in rows]


def profile_run(case: Case, top: int) -> dict[str, Any]:
    engine = make_engine(case)
    profiler = cProfile.Profile()
    wall0 = time.perf_counter()
    steps = 0
    profiler.enable()
    while steps < case.profile_steps and (steps < MIN_STEPS or time.perf_counter() - wall0 < case.profile_budget_s):
        engine.step()
        steps += 1
    profiler.disable()
    wall = time.perf_counter() - wall0
    stats = pstats.Stats(profiler, stream=io.StringIO())
    entries = []
    for (filename, line, func), (_cc, ncalls, tottime, cumtime, _callers) in stats.stats.items():
        entries.append({"function": f"{short_path(filename)}:{line}({func})", "ncalls": ncalls,
                        "tottime_s": tottime, "cumtime_s": cumtime})
    entries.sort(key=lambda e: e["cumtime_s"], reverse=True)
    return {"steps": steps, "wall_s": wall, "top": entries[:top]}


def short_path(filename: str) -> str:
    if filename.startswith("~") or filename.startswith("<"):
        return filename
    path = Path(filename)
    for root, label in ((REPO / "src", ""), (REPO, ""), (Path(sys.prefix), "venv/")):
        with contextlib.suppress(ValueError):
            return label + str(path.relative_to(root))
    return "/".join(path.parts[-3:])


# ---------------------------------------------------------------------------------------------- two trees


def run_tree(tree: Path, args: list[str]) -> dict[str, Any]:
    """This benchmark as ``tree`` has it, in its own process with that tree's sources and configuration."""
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "result.json"
        env = dict(os.environ, PYTHONPATH=str(tree / "src"), FISHUAV_CONFIG_DIR=str(tree / "config"))
        subprocess.run([sys.executable, str(tree / "bench" / "reference.py"), *args, "--json", str(out)],
                       env=env, cwd=tree, check=True, stdout=subprocess.DEVNULL)
        return json.loads(out.read_text())


def compare_trees(other: Path, pairs: int, args: list[str]) -> int:
    """Alternate runs of ``other`` and this tree; print the best real-time factors, speed-ups and phases."""
    trees = {"before": other.resolve(), "after": REPO}
    best: dict[str, dict[str, dict[str, Any]]] = {"before": {}, "after": {}}
    for pair in range(pairs):
        for label, tree in trees.items():
            print(f"pair {pair + 1}/{pairs}: {label} ({tree}) ...", flush=True)
            for key, case in run_tree(tree, args)["cases"].items():
                if key not in best[label] or case["best"]["rtf_wall"] > best[label][key]["best"]["rtf_wall"]:
                    best[label][key] = case
    print(f"\nbefore = {trees['before']}, after = {trees['after']}; best of {pairs} alternating runs each\n")
    print("| case | before RTF wall / CPU | after RTF wall / CPU | speed-up wall / CPU "
          "| step ms median before / after |")
    print("|---|---:|---:|---:|---:|")
    for key, after in best["after"].items():
        before = best["before"].get(key)
        if before is None:
            continue
        b, a = before["best"], after["best"]
        print(f"| ({key}) {after['title']} | {b['rtf_wall']:.1f}x / {b['rtf_cpu']:.1f}x | {a['rtf_wall']:.1f}x / "
              f"{a['rtf_cpu']:.1f}x | {a['rtf_wall'] / b['rtf_wall']:.2f} / {a['rtf_cpu'] / b['rtf_cpu']:.2f} | "
              f"{b['step_ms_median']:.2f} / {a['step_ms_median']:.2f} |")
    for key, after in best["after"].items():
        before = best["before"].get(key)
        if before is None or "phases" not in after["best"] or "phases" not in before["best"]:
            continue
        old = {p["phase"]: p["cpu_ms_per_step"] for p in before["best"]["phases"]}
        print(f"\n**({key}) {after['title']}: CPU ms per step by phase**\n")
        print("| phase | before | after |")
        print("|---|---:|---:|")
        for p in after["best"]["phases"]:
            name = p["phase"].replace("  ", "&nbsp;&nbsp;&nbsp;", 1) if p["phase"].startswith("  ") else p["phase"]
            was = f"{old[p['phase']]:.3f}" if p["phase"] in old else "-"
            print(f"| {name} | {was} | {p['cpu_ms_per_step']:.3f} |")
    return 0


# ---------------------------------------------------------------------------------------------- report


def machine() -> dict[str, Any]:
    info: dict[str, Any] = {"machine": platform.machine(), "cores": os.cpu_count(),
                            "python": platform.python_version(), "load_average_1min": os.getloadavg()[0],
                            "thread_env": {k: v for k, v in os.environ.items() if k.endswith("_NUM_THREADS")}}
    with contextlib.suppress(Exception):
        import numba

        info["numba"] = numba.__version__
        info["numba_threads"] = numba.config.NUMBA_NUM_THREADS
    return info


def print_summary(results: list[tuple[Case, dict[str, Any]]]) -> None:
    print()
    print("| case | steps | sim s | wall s | CPU s | RTF (wall) | RTF (CPU) | goal | met | step ms median / max "
          "| survivors |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|:-:|---:|---:|")
    for case, r in results:
        best = r["best"]
        met = "yes" if best["rtf_wall"] >= case.goal else "no"
        rtf_cpu = f"{best['rtf_cpu']:.1f}x" if best["rtf_cpu"] else "-"
        steps = f"{best['steps']}" + (f" (of {best['steps_planned']}, wall budget)" if best["budget_hit"] else "")
        print(f"| ({case.key}) {case.title} | {steps} | {best['sim_s']:.1f} | {best['wall_s']:.3f} | "
              f"{best['cpu_s']:.3f} | {best['rtf_wall']:.1f}x | {rtf_cpu} | >= {case.goal:g}x | {met} | "
              f"{best['step_ms_median']:.2f} / {best['step_ms_max']:.2f} | {best['survivors']}/{case.n} |")
    for case, r in results:
        if len(r["rounds"]) > 1:
            rtfs = ", ".join(f"{x['rtf_wall']:.1f}x" for x in r["rounds"])
            print(f"\n({case.key}) rounds, RTF per wall s: {rtfs} (best reported)")


def print_phases(case: Case, r: dict[str, Any]) -> None:
    phases = r["best"].get("phases")
    if not phases:
        return
    print(f"\n**({case.key}) {case.title}: phases over {r['best']['steps']} steps**\n")
    print("| phase | wall ms/step | CPU ms/step | % of wall |")
    print("|---|---:|---:|---:|")
    for p in phases:
        name = p["phase"].replace("  ", "&nbsp;&nbsp;&nbsp;", 1) if p["phase"].startswith("  ") else p["phase"]
        print(f"| {name} | {p['wall_ms_per_step']:.3f} | {p['cpu_ms_per_step']:.3f} | {p['wall_pct']:.1f} |")


def print_profile(case: Case, prof: dict[str, Any]) -> None:
    print(f"\n**({case.key}) {case.title}: cProfile, {prof['steps']} steps, {prof['wall_s']:.2f} s wall "
          f"under the profiler; top {len(prof['top'])} by cumulative time**\n")
    print("| # | cumtime s | tottime s | ncalls | function |")
    print("|---:|---:|---:|---:|---|")
    for i, e in enumerate(prof["top"], 1):
        print(f"| {i} | {e['cumtime_s']:.3f} | {e['tottime_s']:.3f} | {e['ncalls']} | `{e['function']}` |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (a smoke test, numbers are noisier)")
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--no-phases", action="store_true", help="time without the per-phase wrappers")
    parser.add_argument("--profile", action="store_true", help="also cProfile each case (top functions)")
    parser.add_argument("--top", type=int, default=15, help="functions listed per cProfile [15]")
    parser.add_argument("--only", default=None, help="run these cases only, e.g. b,c")
    parser.add_argument("--blas-threads", type=int, metavar="N",
                        help="re-run with OPENBLAS_NUM_THREADS=N (numpy's LAPACK, e.g. eigvalsh; default: unset)")
    parser.add_argument("--against", metavar="TREE", type=Path,
                        help="compare with this other checkout of the repository (alternating runs, see above)")
    parser.add_argument("--pairs", type=int, default=3, help="runs per tree with --against [3]")
    args = parser.parse_args()
    if args.against is not None:
        forwarded = [*(["--quick"] if args.quick else []), *(["--no-phases"] if args.no_phases else []),
                     *(["--only", args.only] if args.only else [])]
        return compare_trees(args.against, args.pairs, forwarded)
    if args.blas_threads is not None and os.environ.get("OPENBLAS_NUM_THREADS") != str(args.blas_threads):
        # OpenBLAS reads its thread count when numpy is first imported, which has happened: start again
        os.environ["OPENBLAS_NUM_THREADS"] = str(args.blas_threads)
        os.execv(sys.executable, [sys.executable, *sys.argv])

    info = machine()
    print(f"machine: {info['machine']}, {info['cores']} cores, Python {info['python']}, numba "
          f"{info.get('numba', '?')} ({info.get('numba_threads', '?')} threads), "
          f"load average {info['load_average_1min']:.2f}, thread variables {info['thread_env'] or 'unset'}")
    only = None if args.only is None else set(args.only.split(","))
    chosen = [c for c in cases(args.quick) if only is None or c.key in only]
    results: list[tuple[Case, dict[str, Any]]] = []
    profiles: list[tuple[Case, dict[str, Any]]] = []
    t_start = time.perf_counter()
    for case in chosen:
        warm = warm_up(case)
        print(f"({case.key}) {case.title}: warm-up (JIT/cache load + {WARMUP_STEPS} steps) {warm:.2f} s; "
              f"timing {case.rounds} x {case.steps} steps (wall budget {case.budget_s:g} s per round) ...",
              flush=True)
        rounds = [timed_run(case, with_phases=not args.no_phases) for _ in range(case.rounds)]
        best = max(rounds, key=lambda r: r["rtf_wall"])
        results.append((case, {"warmup_s": warm, "rounds": rounds, "best": best}))
        if args.profile:
            print(f"({case.key}) profiling up to {case.profile_steps} steps ({case.profile_budget_s:g} s budget) ...",
                  flush=True)
            profiles.append((case, profile_run(case, args.top)))
    total = time.perf_counter() - t_start

    print_summary(results)
    keyed = {c.key: r for c, r in results}
    if "b" in keyed and "c" in keyed:
        ratio = keyed["c"]["best"]["step_ms_median"] / keyed["b"]["best"]["step_ms_median"]
        print(f"\n(c)/(b) median step time with 50 obstacles: {ratio:.2f}x (goal <= 1.3x: "
              f"{'met' if ratio <= 1.3 else 'not met'})")
    if "d" in keyed and "e" in keyed:
        ratio = keyed["e"]["best"]["step_ms_median"] / keyed["d"]["best"]["step_ms_median"]
        cpu = keyed["e"]["best"]["cpu_s"] / keyed["d"]["best"]["cpu_s"]  # the same steps: the CPU ratio of a round
        print(f"\n(e)/(d) median step time with K = 4 attackers vs K = 1: {ratio:.2f}x wall, {cpu:.2f}x CPU "
              f"(goal <= 1.3x: {'met' if ratio <= 1.3 else 'not met'})")
    for case, r in results:
        print_phases(case, r)
    for case, prof in profiles:
        print_profile(case, prof)
    print(f"\nbenchmark wall time {total:.1f} s; load average now {os.getloadavg()[0]:.2f}")

    if args.json:
        doc = {"machine": info, "seed": SEED, "quick": args.quick, "total_wall_s": total,
               "cases": {c.key: {**dataclasses.asdict(c), **r, "goal_met": r["best"]["rtf_wall"] >= c.goal}
                         for c, r in results},
               "profiles": {c.key: p for c, p in profiles}}
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
