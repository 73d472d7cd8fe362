"""What the reference engine's hand-off to its bag process costs per step, on each side of the pipe (issue 16).

Steps of a real run are recorded, then replayed, interleaved, best of ``--rounds``, CPU time of the calling
thread (``time.thread_time``: the MCAP writer thread's work, the same in both, is left out):

- engine side: building and pickling what travels, ``before`` = ``vehicles.take(ids).world()`` + the two pickled
  calls (state columns; decisions with the bit-packed adjacency), ``now`` = ``vehicles.world_rows(ids)`` + one
  pickled message (decisions with the int32 edge list, the raw vehicle rows);
- child side: unpickling and writing into an :class:`EngineBag`, ``before`` = unpack the adjacency, ``_edges``
  of it, ``write_state``; ``now`` = ``write_decisions(..., edges=...)``, ``write_vehicles`` (``world()`` here).

With ``--runs K`` also whole ``run_reference`` calls (CSV + bag, as the command writes them; no figures), K
rounds in this one process alternating ``before`` (this tree patched back: ``reference._bag_state_oracle``, no
edge list, a pipe message per call, the default 64 KiB pipe, niceness 0) and ``now``: the loop's wall time per
step (``summary.wall_time_s``) and the engine process's CPU per step (``time.process_time`` over the call).

Cases: (a) evade N=27 dynamic seed 2; (b) forage N=1000 kinematic seed 2. CPU time is the steadier figure on a
shared machine; both variants run in this one process, alternating.

    .venv/bin/python bench/bag_handoff.py [--steps S] [--rounds R] [--cases a,b] [--runs K] [--duration-b S]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fishuav_swarm.config import load_config
from fishuav_swarm.engine import bag_process, reference
from fishuav_swarm.engine.bag import EngineBag
from fishuav_swarm.engine.reference import ReferenceEngine, StepRecord, run_reference

CASES = {"a": ("evade N=27 dynamic", "evade", {"swarm": {"n": 27}, "mission": {"seed": 2}}, "dynamic"),
         "b": ("forage N=1000 kinematic", "forage", {"swarm": {"n": 1000}, "mission": {"seed": 2}}, "kinematic")}


def record_steps(key: str, steps: int) -> tuple[ReferenceEngine, list[dict]]:
    """``steps`` steps of case ``key``: each step's record and the whole fleet after it (a copy)."""
    _, scenario, overrides, vehicle = CASES[key]
    engine = ReferenceEngine(load_config(scenario, overrides=overrides), vehicle)
    out = []
    for _ in range(steps):
        record = engine.step()
        ids = engine.alive_ids
        attacker = (engine.attacker_positions, engine.attacker_velocities) if engine.has_attacker else None
        out.append({"record": record, "wind": engine.fleet_wind(record.step), "t": engine.t, "ids": ids,
                    "attacker": attacker, "fleet": engine.vehicles.take(np.arange(len(engine.vehicles))),
                    "w_attacker": record.w_attacker if engine.has_attacker else None})
    return engine, out


def _decisions(step: dict) -> tuple:
    r = step["record"]
    return (r.t, r.ids, r.commands, r.positions, r.zone)


def engine_before(step: dict) -> list[bytes]:
    r = step["record"]
    adjacency = np.asarray(r.adjacency, dtype=bool)
    decisions = ("decisions", (*_decisions(step), np.packbits(adjacency), adjacency.shape, r.w_food,
                               step["w_attacker"], r.attacker_position, step["wind"], r.target))
    world = step["fleet"].take(step["ids"]).world()
    columns = {k: np.asarray(world[k])[:len(step["ids"])] for k in bag_process.STATE_COLUMNS}
    state = ("state", (step["t"], step["ids"], columns, step["attacker"]))
    return [pickle.dumps(decisions, protocol=pickle.HIGHEST_PROTOCOL),
            pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)]


def engine_now(step: dict) -> list[bytes]:
    r = step["record"]
    decisions = ("decisions", (*_decisions(step), ("edges", r.edges().astype(np.int32)), r.w_food,
                               step["w_attacker"], r.attacker_position, step["wind"], r.target))
    rows = step["fleet"].world_rows(step["ids"])
    vehicles = ("vehicles", (step["t"], step["ids"], rows, step["attacker"]))
    return [pickle.dumps([decisions, vehicles], protocol=pickle.HIGHEST_PROTOCOL)]


def child_before(bag: EngineBag, messages: list[bytes]) -> None:
    for message in messages:
        name, args = pickle.loads(message)
        if name == "state":
            bag.write_state(*args)
        else:
            t, ids, commands, positions, zone, packed, shape, *rest = args
            adjacency = np.unpackbits(packed, count=int(np.prod(shape))).reshape(shape).astype(bool)
            bag.write_decisions(t, ids, commands, positions, zone, adjacency, *rest)


def child_now(bag: EngineBag, messages: list[bytes]) -> None:
    for message in messages:
        for name, args in pickle.loads(message):
            bag_process._carry_out(bag, name, args)


@contextlib.contextmanager
def handoff_before():
    """This tree's hand-off patched back to what it was: world() here, the adjacency, two messages a step, the
    default pipe, no niceness (restored on exit)."""
    saved = (reference._bag_state, StepRecord.edges, bag_process._widen, bag_process.CHILD_NICENESS,
             bag_process.EngineBagProcess.write_decisions)
    real_decisions = bag_process.EngineBagProcess.write_decisions

    def decisions_now(self, *args, **kwargs):
        real_decisions(self, *args, **kwargs)
        self._send(None)  # sent at once, its own message

    reference._bag_state = reference._bag_state_oracle
    StepRecord.edges = lambda self: None
    bag_process._widen = lambda connection: None
    bag_process.CHILD_NICENESS = 0
    bag_process.EngineBagProcess.write_decisions = decisions_now
    try:
        yield
    finally:
        (reference._bag_state, StepRecord.edges, bag_process._widen, bag_process.CHILD_NICENESS,
         bag_process.EngineBagProcess.write_decisions) = saved


def whole_runs(key: str, runs: int, duration: float | None) -> None:
    """``runs`` rounds of before / now whole runs of case ``key``; prints every run and the medians."""
    _, scenario, overrides, vehicle = CASES[key]
    config = load_config(scenario, overrides=overrides)
    os.environ[bag_process.BAG_PROCESS_ENV] = "1"
    results: dict[str, list[tuple[float, float]]] = {"before": [], "now": []}
    for _ in range(runs):
        for variant in ("before", "now"):
            with tempfile.TemporaryDirectory() as d, (handoff_before() if variant == "before"
                                                      else contextlib.nullcontext()):
                c0 = time.process_time()
                summary = run_reference(config, vehicle=vehicle, duration=duration, out_dir=d, show_progress=False)
                cpu = time.process_time() - c0
            steps = max(1, summary["steps"])
            results[variant].append((summary["wall_time_s"] / steps * 1e3, cpu / steps * 1e3))
            print(f"  {CASES[key][0]:26s} {variant:6s} loop {results[variant][-1][0]:7.2f} ms/step  "
                  f"cpu {results[variant][-1][1]:7.2f} ms/step  load {os.getloadavg()[0]:.2f}", flush=True)
    for variant, rows in results.items():
        loops, cpus = sorted(r[0] for r in rows), sorted(r[1] for r in rows)
        print(f"{CASES[key][0]:26s} {variant:6s} loop median {loops[len(loops) // 2]:7.2f} min {loops[0]:7.2f} "
              f"ms/step | cpu median {cpus[len(cpus) // 2]:7.2f} min {cpus[0]:7.2f} ms/step", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cases", default="a,b")
    parser.add_argument("--runs", type=int, default=0, help="rounds of whole runs, before / now (0: none)")
    parser.add_argument("--duration-b", type=float, default=20.0, help="whole runs of case b: simulated s")
    args = parser.parse_args()
    print(f"{'case':26s} {'side':7s} {'before µs':>10} {'now µs':>9} {'ratio':>6} {'bytes before':>13} "
          f"{'bytes now':>10}")
    for key in args.cases.split(","):
        engine, steps = record_steps(key, args.steps)
        best = {name: np.inf for name in ("engine_before", "engine_now", "child_before", "child_now")}
        sizes = {}
        for _ in range(args.rounds):
            for variant, make, replay in (("before", engine_before, child_before), ("now", engine_now, child_now)):
                t0 = time.thread_time()
                messages = [make(step) for step in steps]
                best[f"engine_{variant}"] = min(best[f"engine_{variant}"], (time.thread_time() - t0) / len(steps))
                sizes[variant] = sum(len(m) for ms in messages for m in ms) / len(steps)
                with tempfile.TemporaryDirectory() as d:
                    bag = EngineBag(Path(d) / "bag", engine.config.swarm.attacker_radius, engine.config.mission.target,
                                    obstacles=engine.obstacles)
                    t0 = time.thread_time()
                    for ms in messages:
                        replay(bag, ms)
                    elapsed = time.thread_time() - t0
                    bag.close()
                best[f"child_{variant}"] = min(best[f"child_{variant}"], elapsed / len(steps))
        for side in ("engine", "child"):
            before, now = best[f"{side}_before"] * 1e6, best[f"{side}_now"] * 1e6
            print(f"{CASES[key][0]:26s} {side:7s} {before:10.1f} {now:9.1f} {before / now:6.2f} "
                  f"{sizes['before']:13.0f} {sizes['now']:10.0f}", flush=True)
    for key in args.cases.split(",") if args.runs else ():
        whole_runs(key, args.runs, None if key == "a" else args.duration_b)
    return 0


if __name__ == "__main__":
    sys.exit(main())
