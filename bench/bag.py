"""The reference engine's bag: what recording costs, per message and per run (issue 16).

Part 1, per-message encode time, old vs new, on realistic arrays (a start lattice of N UAVs):
  old = the codecs' rclpy message objects + ``rclpy.serialization.serialize_message`` (one call per message);
  new = :mod:`fishuav_msgs_py.cdr` in bulk (one call per step; the time is divided by the messages it makes).
  Odometry, TwistStamped and Clock, and the scene (``/swarm/markers``: ``SceneMarkers.update`` +
  ``serialize_message`` vs ``markers.scene`` + :func:`fishuav_swarm.engine.bag.scene_marker_array`).
Part 2, ``BagWriter``: the caller's cost of ``write`` and the writer thread's (MCAP) cost per message.
Part 3, whole runs of ``run_reference(config, out_dir=..., record=...)``: ``record=False`` (CSV outputs only),
  ``record=True`` with ``EngineBag(encoder="rclpy")`` (the message objects, as before issue 16) and with the
  default (bulk CDR), and with ``--marker-every K`` the bulk CDR bag writing every K-th scene. Wall time of
  the call (the bag's close included), CPU time of the process (all threads) and the bag's message / dropped
  counts.

Part 4, what the default outputs cost next to the engine: the reference loop (``run_reference``) per step, wall
  (the loop's own clock, ``summary.wall_time_s``) and CPU (the process, all threads, the bag's close included),
  with no outputs (``out_dir=None``), CSV only (``record=False``), CSV + bag (the defaults), and the same with
  the bag written in the engine's process (``FISHUAV_BAG_PROCESS=0``; the default is a forked bag process,
  ``fishuav_swarm.engine.bag_process``, whose CPU is "child ms"),
  the per-row CSV writer (``outputs.RowWriter``, the oracle) and one ``BagWriter.write`` per message
  (``EngineBag(batch=False)``), as before, and CSV formatted in a child process (``RunWriter(process=True)``;
  its CPU is shown apart, "child ms"); each with its speed as a fraction of the bare engine's (loop wall, and
  the process's CPU).
  Short runs: ``--duration-a`` / ``--duration-b`` seconds of simulated time (default 30 / 10).

Part 5, the CSV writers alone on the steps of a real run (the ``write_step`` calls of ``--duration-a`` /
  ``--duration-b`` seconds recorded, then replayed into each writer, interleaved, best of 3): ``RowWriter`` (per
  row, the oracle, as before) and ``RunWriter`` (blocks), CPU per step; the files are compared byte for byte.

Part 6 (``--old SRC``: a ``src`` directory of another checkout), the encoders of one step, old source against
  new, interleaved in this one process on the scenes of a run: ``scene_marker_array`` (the scene's bytes
  from the validated scene), ``_edges`` (the adjacency's pairs), ``odometry`` + ``twist_stamped`` (the lists,
  then this checkout's ``*_packed`` blobs against the old source's packed ones or, without, its lists); per
  step, best of the rounds, and the bytes compared. ``--cases`` picks the runs (default a). The old ``cdr.py``
  and ``engine/bag.py`` are loaded under other module names (the rest, e.g. ``markers.py``, is this checkout's).

Cases: (a) evade N=27 dynamic seed 2 (T_max, ends at the target after ~96 s); (b) forage N=1000 kinematic, 60 s.
The machine may be shared: compare ratios within one run; CPU time is the steadier figure.

    .venv/bin/python bench/bag.py [--quick] [--parts 1,2,3,4,5] [--cases a,b] [--skip-old] [--rounds R]
                                  [--marker-every K] [--duration-a S] [--duration-b S] [--old SRC] [--json FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import importlib.util
import json
import math
import os
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fishuav_msgs_py import cdr, codecs, markers
from fishuav_msgs_py.recording import BagWriter
from fishuav_swarm import outputs
from fishuav_swarm.config import load_config
from fishuav_swarm.engine import bag as engine_bag
from fishuav_swarm.engine import reference
from fishuav_swarm.engine.reference import run_reference

CASES = {
    "a": ("evade N=27 dynamic seed 2", "evade", {"swarm": {"n": 27}, "mission": {"seed": 2}}, "dynamic", None),
    "b": ("forage N=1000 kinematic 60 s", "forage", {"swarm": {"n": 1000}}, "kinematic", 60.0),
}


def best_time(fn: Callable[[], Any], repeat: int, min_s: float = 0.2) -> float:
    """Best per-call wall time of ``fn`` over ``repeat`` batches (each at least ``min_s``)."""
    fn()
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_s / 4:
        fn()
        calls += 1
    calls = max(1, calls * 4)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def lattice_scene(n: int, rng: np.random.Generator) -> tuple:
    """A scene like the engine's: a jittered cubic lattice, 6 m spacing, radio range 10 m, one attacker."""
    side = int(np.ceil(n ** (1 / 3)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)[:n] * 6.0
    positions = grid + rng.normal(0.0, 0.3, (n, 3))
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    adjacency = (distance < 10.0) & ~np.eye(n, dtype=bool)
    zones = rng.integers(1, 5, n)
    food = positions + rng.normal(0.0, 2.0, (n, 3))
    attacker = np.array([[-15.0, 6.0, 6.0]])
    estimates = attacker + rng.normal(0.0, 2.0, (n, 1, 3))
    return positions, adjacency, zones, food, attacker, estimates


def encode_part(ns: list[int], repeat: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(0)
    return [row for n in ns for row in encode_rows(n, rng, repeat)]


def encode_rows(n: int, rng: np.random.Generator, repeat: int) -> list[dict[str, Any]]:
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    t = 42.2
    ids = np.arange(n)
    frames = [f"uav_{k}/base_link" for k in ids]
    position, adjacency, zones, food, attacker, estimates = lattice_scene(n, rng)
    velocity, euler, rates = rng.normal(0, 3, (n, 3)), rng.normal(0, 0.2, (n, 3)), rng.normal(0, 0.5, (n, 3))
    commands = rng.normal(0, 3, (n, 3))

    def odom_old() -> None:
        for i in range(n):
            serialize_message(codecs.odometry_from_state(position[i], velocity[i], euler[i], rates[i], t,
                                                         frames[i]))

    def twist_old() -> None:
        for i in range(n):
            serialize_message(codecs.twist_stamped(commands[i], t))

    edges = engine_bag._edges(adjacency, n)
    args = (t, ids, position, zones, np.array([50.0, 50.0, 50.0]), attacker, 10.0, edges, food, estimates, None)
    old_scene, new_scene = markers.SceneMarkers(track_target=True), markers.SceneMarkers(track_target=True)

    def scene_old() -> None:
        serialize_message(old_scene.update(*args))

    def scene_new() -> None:  # what EngineBag.write_decisions does
        s = markers.scene(t, ids.tolist(), *args[2:7], None, *args[8:])
        s = dataclasses.replace(s, edges=engine_bag._edges(adjacency, n))
        new_scene.path.add(s.target)
        _, new_scene.shown, _ = engine_bag.scene_marker_array(s, new_scene.target_path, new_scene.shown)

    level = np.zeros_like(euler)  # a kinematic fleet's attitude
    cases = [
        ("nav_msgs/Odometry", n, odom_old, lambda: cdr.odometry(position, velocity, euler, rates, t, frames)),
        ("nav_msgs/Odometry packed", n, odom_old,
         lambda: cdr.odometry_packed(position, velocity, euler, rates, t, frames)),
        ("nav_msgs/Odometry packed, level", n, odom_old,
         lambda: cdr.odometry_packed(position, velocity, level, rates, t, frames)),
        ("geometry_msgs/TwistStamped", n, twist_old, lambda: cdr.twist_stamped(commands, t)),
        ("geometry_msgs/TwistStamped packed", n, twist_old, lambda: cdr.twist_stamped_packed(commands, t)),
        ("rosgraph_msgs/Clock", 1, lambda: serialize_message(Clock(clock=codecs.stamp_from_seconds(t))),
         lambda: cdr.clock(t)),
        (f"MarkerArray ({len(edges)} edges)", 1, scene_old, scene_new),
    ]
    rows = []
    for name, count, old, new in cases:
        t_old, t_new = best_time(old, repeat) / count, best_time(new, repeat) / count
        rows.append({"n": n, "message": name, "old_us": t_old * 1e6, "new_us": t_new * 1e6, "speedup": t_old / t_new})
    return rows


def writer_part(messages: int) -> dict[str, Any]:
    data = bytes(724)
    topics = [f"/uav_{k}/odom" for k in range(1000)]
    with tempfile.TemporaryDirectory() as d:
        writer = BagWriter(Path(d) / "bag", queue_size=messages + 10)
        t0, c0 = time.perf_counter(), time.thread_time()
        for i in range(messages):
            writer.write(topics[i % 1000], "nav_msgs/msg/Odometry", data, i * 1000)
        t1, c1 = time.perf_counter(), time.thread_time()
        writer.close()
        t2 = time.perf_counter()
    return {"messages": messages, "write_us": (t1 - t0) / messages * 1e6, "write_cpu_us": (c1 - c0) / messages * 1e6,
            "total_us": (t2 - t0) / messages * 1e6}


@contextlib.contextmanager
def bag_options(**options: Any) -> Iterator[None]:
    original = engine_bag.EngineBag.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **{**kwargs, **options})

    engine_bag.EngineBag.__init__ = init
    try:
        yield
    finally:
        engine_bag.EngineBag.__init__ = original


def timed_run(key: str, record: bool, **options: Any) -> dict[str, Any]:
    _, scenario, overrides, vehicle, duration = CASES[key]
    config = load_config(scenario, overrides=overrides)
    with tempfile.TemporaryDirectory() as d, bag_options(**options):
        t0, c0 = time.perf_counter(), time.process_time()
        summary = run_reference(config, vehicle=vehicle, duration=duration, out_dir=d, show_progress=False,
                                record=record)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out = {"wall_s": wall, "cpu_s": cpu, "loop_s": summary["wall_time_s"], "sim_s": summary["sim_time_s"]}
        meta = Path(d) / "bag" / "metadata.yaml"
        if meta.exists():
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            out["messages"] = info["message_count"]
            out["dropped"] = int(info["custom_data"]["dropped_messages"])
            out["bag_mb"] = sum(f.stat().st_size for f in (Path(d) / "bag").iterdir()) / 1e6
    return out


def warm_up(key: str) -> None:
    """A 1 s run of case ``key``, so the timed runs find the numba kernels, imports and type support loaded."""
    _, scenario, overrides, vehicle, _ = CASES[key]
    config = load_config(scenario, overrides=overrides)
    with tempfile.TemporaryDirectory() as d:
        run_reference(config, vehicle=vehicle, duration=1.0, out_dir=d, show_progress=False)


def run_part(keys: list[str], rounds: int, skip_old: bool, marker_every: int | None = None) -> list[dict[str, Any]]:
    rows = []
    for key in keys:
        title = CASES[key][0]
        warm_up(key)
        variants = [("no bag", False, {}), ("bag, message objects (old)", True, {"encoder": "rclpy"}),
                    ("bag, bulk CDR (new)", True, {})]
        if skip_old:
            variants.pop(1)
        if marker_every:
            variants.append((f"bulk CDR, markers 1/{marker_every}", True, {"marker_every": marker_every}))
        results: dict[str, list[dict[str, Any]]] = {name: [] for name, _, _ in variants}
        for _ in range(rounds):  # interleaved, so a load change on the machine hits every variant
            for name, record, options in variants:
                r = timed_run(key, record, **options)
                results[name].append(r)
                print(f"  {key} {name:28s} wall {r['wall_s']:7.2f} s  cpu {r['cpu_s']:7.2f} s  "
                      f"dropped {r.get('dropped', '-')}", file=sys.stderr, flush=True)
        base = min(r["cpu_s"] for r in results["no bag"])
        base_wall = min(r["wall_s"] for r in results["no bag"])
        for name, runs in results.items():
            best = min(runs, key=lambda r: r["cpu_s"])
            rows.append({"case": key, "title": title, "variant": name, **best,
                         "wall_median_s": statistics.median(r["wall_s"] for r in runs),
                         "cpu_vs_no_bag": base / best["cpu_s"], "wall_vs_no_bag": base_wall / min(
                             r["wall_s"] for r in runs), "rtf_wall": best["sim_s"] / min(r["wall_s"] for r in runs)})
    return rows


@contextlib.contextmanager
def csv_writer(writer_class: type) -> Iterator[None]:
    original = reference.RunWriter
    reference.RunWriter = writer_class
    try:
        yield
    finally:
        reference.RunWriter = original


def _row_writer(out_dir, attackers: int = 1, process: bool = False) -> outputs.RowWriter:
    """``outputs.RowWriter`` (the per-row oracle) where ``run_reference`` builds a ``RunWriter`` (it has no
    ``process`` choice: it always writes in the engine's process)."""
    return outputs.RowWriter(out_dir, attackers)


OUTPUT_VARIANTS = [  # name, out_dir?, record, CSV writer class, EngineBag options
    ("no outputs", False, False, outputs.RunWriter, {}),
    ("CSV", True, False, outputs.RunWriter, {}),
    ("CSV + bag (bag process)", True, True, outputs.RunWriter, {}),
    ("CSV + bag in this process", True, True, outputs.RunWriter, {"bag_process": False}),
    ("CSV in a process + bag", True, True, functools.partial(outputs.RunWriter, process=True), {}),
    ("CSV per row (before)", True, False, _row_writer, {}),
    ("CSV per row + bag per message (before)", True, True, _row_writer, {"batch": False}),
]


def outputs_run(key: str, duration: float, out: bool, record: bool, writer_class: type,
                options: dict[str, Any]) -> dict[str, Any]:
    _, scenario, overrides, vehicle, _ = CASES[key]
    config = load_config(scenario, overrides=overrides)
    options = dict(options)
    in_process = not options.pop("bag_process", True)
    with (tempfile.TemporaryDirectory() as d, bag_options(**options), csv_writer(writer_class),
          _environment(FISHUAV_BAG_PROCESS="0" if in_process else "1")):
        c0, k0 = time.process_time(), _children_cpu()
        summary = run_reference(config, vehicle=vehicle, duration=duration, out_dir=d if out else None,
                                show_progress=False, record=record)
        cpu, children = time.process_time() - c0, _children_cpu() - k0
    steps = max(1, summary["steps"])
    return {"loop_ms": summary["wall_time_s"] / steps * 1e3, "cpu_ms": cpu / steps * 1e3,
            "child_cpu_ms": children / steps * 1e3, "steps": steps, "rtf": summary["real_time_factor"]}


@contextlib.contextmanager
def _environment(**variables: str) -> Iterator[None]:
    """Environment variables set for the block (the bag process is chosen by ``FISHUAV_BAG_PROCESS``)."""
    previous = {name: os.environ.get(name) for name in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for name, value in previous.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _children_cpu() -> float:
    """CPU seconds of the finished child processes (the CSV writer process, once joined)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def outputs_part(keys: list[str], rounds: int, durations: dict[str, float]) -> list[dict[str, Any]]:
    rows = []
    for key in keys:
        title = CASES[key][0]
        warm_up(key)
        results: dict[str, list[dict[str, Any]]] = {name: [] for name, *_ in OUTPUT_VARIANTS}
        for _ in range(rounds):  # interleaved, so a load change on the machine hits every variant
            for name, out, record, writer_class, options in OUTPUT_VARIANTS:
                r = outputs_run(key, durations[key], out, record, writer_class, options)
                results[name].append(r)
                print(f"  {key} {name:40s} loop {r['loop_ms']:8.2f} ms/step  cpu {r['cpu_ms']:8.2f} ms/step  "
                      f"child cpu {r['child_cpu_ms']:6.2f} ms/step", file=sys.stderr, flush=True)
        bare = results["no outputs"]
        bare_loop, bare_cpu = min(r["loop_ms"] for r in bare), min(r["cpu_ms"] for r in bare)
        for name, runs in results.items():
            loop, cpu = min(r["loop_ms"] for r in runs), min(r["cpu_ms"] for r in runs)
            rows.append({"case": key, "title": title, "variant": name, "loop_ms": loop, "cpu_ms": cpu,
                         "child_cpu_ms": min(r["child_cpu_ms"] for r in runs),
                         "loop_median_ms": statistics.median(r["loop_ms"] for r in runs),
                         "speed_vs_bare_loop": bare_loop / loop, "speed_vs_bare_cpu": bare_cpu / cpu,
                         "rtf": max(r["rtf"] or 0.0 for r in runs), "steps": runs[0]["steps"]})
    return rows


class _Recorder(outputs.RowWriter):
    """Keeps every ``write_step`` call (copied) instead of writing it."""

    calls: list[tuple] = []

    def __init__(self, out_dir: Path, attackers: int = 1, **_options: Any) -> None:
        super().__init__(out_dir, attackers)
        _Recorder.attackers_seen = attackers

    def write_step(self, *args: Any) -> None:
        _Recorder.calls.append(tuple(np.array(a) if isinstance(a, np.ndarray) else a for a in args))


def csv_part(keys: list[str], durations: dict[str, float]) -> list[dict[str, Any]]:
    rows = []
    for key in keys:
        title, scenario, overrides, vehicle, _ = CASES[key]
        _Recorder.calls = []
        with tempfile.TemporaryDirectory() as d, csv_writer(_Recorder):
            run_reference(load_config(scenario, overrides=overrides), vehicle=vehicle, duration=durations[key],
                          out_dir=d, show_progress=False, record=False)
        calls, attackers = _Recorder.calls, _Recorder.attackers_seen
        best: dict[str, float] = {}
        for _ in range(3):
            files = {}
            for name, make in (("RowWriter (per row, before)", outputs.RowWriter),
                               ("RunWriter (blocks)", functools.partial(outputs.RunWriter, block_seconds=None))):
                with tempfile.TemporaryDirectory() as d:
                    writer = make(Path(d), attackers)
                    c0 = time.process_time()
                    for call in calls:
                        writer.write_step(*call)
                    writer.close()
                    best[name] = min(best.get(name, float("inf")), (time.process_time() - c0) / len(calls))
                    files[name] = [(Path(d) / f).read_bytes() for f in ("trajectories.csv", "metrics.csv")]
            same = len({tuple(v) for v in files.values()}) == 1
        old = best["RowWriter (per row, before)"]
        for name, cpu in best.items():
            rows.append({"case": key, "title": title, "writer": name, "cpu_ms": cpu * 1e3, "speedup": old / cpu,
                         "identical": same, "steps": len(calls)})
    return rows


def _module_from(name: str, path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def old_part(old_src: Path, key: str, steps: int, rounds: int) -> list[dict[str, Any]]:
    """Part 6: the step encoders of ``old_src`` against this checkout's, on ``steps`` scenes of case ``key``."""
    old_cdr = _module_from("bench_old_cdr", old_src / "fishuav_msgs_py" / "cdr.py")
    old_bag = _module_from("bench_old_bag", old_src / "fishuav_swarm" / "engine" / "bag.py")
    old_bag.cdr = old_cdr
    _, scenario, overrides, vehicle, _ = CASES[key]
    engine = reference.ReferenceEngine(load_config(scenario, overrides=overrides), vehicle)
    recorded = []
    for _ in range(steps):
        r = engine.step()
        s = markers.scene(r.t, np.asarray(r.ids), r.positions, r.zone, r.target, r.attacker_position,
                          engine.config.swarm.attacker_radius, None, r.w_food, r.w_attacker, None,
                          obstacles=engine.obstacles)
        s = dataclasses.replace(s, edges=engine_bag._edges_oracle(r.adjacency, len(r.ids)))
        state = engine.vehicles.take(engine.alive_ids).world()
        frames = [f"uav_{k}/base_link" for k in engine.alive_ids]
        recorded.append((s, r.adjacency, len(r.ids), r.commands, r.t, state, frames))
    for s, *_ in recorded:
        assert old_bag.scene_marker_array(s, None, frozenset()) == engine_bag.scene_marker_array(s, None, frozenset())

    def scenes(bag: Any) -> Callable[[], None]:
        return lambda: [bag.scene_marker_array(s, None, frozenset()) for s, *_ in recorded]

    def edges(bag: Any) -> Callable[[], None]:
        return lambda: [bag._edges(adjacency, n) for _, adjacency, n, *_ in recorded]

    def odometry(codec: Any, packed: bool = False) -> Callable[[], None]:
        """The step's odometry and commands as EngineBag encodes them (``packed``: the blobs of write_packed,
        where ``codec`` has them)."""
        packed = packed and hasattr(codec, "odometry_packed")
        odom = codec.odometry_packed if packed else codec.odometry
        twist = codec.twist_stamped_packed if packed else codec.twist_stamped

        def run() -> None:
            for _, _, _, commands, t, state, frames in recorded:
                odom(state["position"], state["velocity"], state["euler"], state["body_rates"], t, frames)
                twist(commands, t)
        return run

    for _, _, _, commands, t, state, frames in recorded[:5]:
        columns = (state["position"], state["velocity"], state["euler"], state["body_rates"], t, frames)
        assert old_cdr.odometry(*columns) == cdr.odometry(*columns)
        for blob, lengths, messages in (cdr.odometry_packed(*columns) + (old_cdr.odometry(*columns),),
                                        cdr.twist_stamped_packed(commands, t) + (old_cdr.twist_stamped(commands, t),)):
            ends = np.cumsum(lengths).tolist()
            assert [blob[a:b] for a, b in zip([0, *ends][:len(ends)], ends, strict=True)] == messages
    pairs = {"scene_marker_array": (scenes(old_bag), scenes(engine_bag)), "_edges": (edges(old_bag), edges(engine_bag)),
             "odometry + twist_stamped": (odometry(old_cdr), odometry(cdr)),
             "the same, packed (new)": (odometry(old_cdr, packed=True), odometry(cdr, packed=True))}
    best: dict[tuple[str, str], float] = {}
    for _ in range(rounds):
        for name, (old, new) in pairs.items():
            for which, fn in (("old", old), ("new", new)):
                us = best_time(fn, repeat=3, min_s=0.1) / len(recorded) * 1e6
                best[name, which] = min(best.get((name, which), math.inf), us)
    return [{"title": CASES[key][0], "encoder": name, "old_us": best[name, "old"], "new_us": best[name, "new"],
             "speedup": best[name, "old"] / best[name, "new"], "steps": len(recorded), "identical": True}
            for name in pairs]


def old_line(row: dict[str, Any]) -> str:
    """A row of part 6."""
    return (f"{row['title']:28s} {row['encoder']:26s} {row['old_us']:9.1f} {row['new_us']:9.1f} "
            f"{row['speedup']:7.2f}x  identical {row['identical']}  ({row['steps']} steps)")


def print_table(heading: str, header: str | None, rows: list[dict[str, Any]],
                line: Callable[[dict[str, Any]], str]) -> None:
    """``heading``, the column ``header`` (if any), then ``line(row)`` for every row."""
    print(heading)
    if header is not None:
        print(header)
    for row in rows:
        print(line(row))


def encode_line(row: dict[str, Any]) -> str:
    """A row of part 1."""
    return f"{row['n']:5d}  {row['message']:34s} {row['old_us']:9.2f} {row['new_us']:9.2f} {row['speedup']:7.1f}x"


def run_line(row: dict[str, Any]) -> str:
    """A row of part 3."""
    return (f"{row['title']:32s} {row['variant']:28s} {row['wall_s']:7.2f} {row['cpu_s']:7.2f} "
            f"{row['cpu_vs_no_bag']:9.2f} {row['wall_vs_no_bag']:10.2f} {row['rtf_wall']:6.1f} "
            f"{row.get('messages', '-')!s:>8} {row.get('dropped', '-')!s:>7} {row.get('bag_mb', 0):6.1f}")


def outputs_line(row: dict[str, Any]) -> str:
    """A row of part 4."""
    return (f"{row['title']:30s} {row['variant']:40s} {row['loop_ms']:8.2f} {row['cpu_ms']:8.2f} "
            f"{row['child_cpu_ms']:8.2f} {row['speed_vs_bare_loop']:12.2f} {row['speed_vs_bare_cpu']:11.2f} "
            f"{row['rtf']:6.1f}")


def csv_line(row: dict[str, Any]) -> str:
    """A row of part 5."""
    return (f"{row['title']:30s} {row['writer']:28s} {row['cpu_ms']:8.3f} ms/step  {row['speedup']:5.2f}x  "
            f"identical {row['identical']}  ({row['steps']} steps)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, case (a) only in part 3")
    parser.add_argument("--parts", default="1,2,3")
    parser.add_argument("--cases", default=None,
                        help="part 3 cases, e.g. a,b (default a,b; --quick: a); part 6: default a")
    parser.add_argument("--skip-old", action="store_true", help="part 3 without the message-object bag (slow)")
    parser.add_argument("--rounds", type=int, default=None, help="part 3 rounds (default 2; --quick 1)")
    parser.add_argument("--marker-every", type=int, default=None, metavar="K",
                        help="part 3 also with EngineBag(marker_every=K)")
    parser.add_argument("--duration-a", type=float, default=30.0, help="part 4: simulated s of case a")
    parser.add_argument("--duration-b", type=float, default=10.0, help="part 4: simulated s of case b")
    parser.add_argument("--old", type=Path, default=None, metavar="SRC", help="part 6: the src of another checkout")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    parts = {int(p) for p in args.parts.split(",")}
    rounds = args.rounds or (1 if args.quick else 2)
    durations = {"a": args.duration_a, "b": args.duration_b}
    out: dict[str, Any] = {}
    if 1 in parts:
        out["encode"] = encode_part([27, 1000], repeat=2 if args.quick else 5)
        print_table("\nper-message encode time (best of repeats), old = message objects + serialize_message, new = cdr",
                    f"{'N':>5}  {'message':34s} {'old µs':>9} {'new µs':>9} {'speedup':>8}", out["encode"], encode_line)
    if 2 in parts:
        out["writer"] = writer_part(20_000 if args.quick else 100_000)
        w = out["writer"]
        print(f"\nBagWriter, {w['messages']} Odometry-sized messages on 1000 topics: write() {w['write_us']:.2f} µs "
              f"(main-thread CPU {w['write_cpu_us']:.2f} µs), until closed {w['total_us']:.2f} µs per message")
    if 3 in parts:
        keys = (args.cases or ("a" if args.quick else "a,b")).split(",")
        out["runs"] = run_part(keys, rounds, args.skip_old, args.marker_every)
        print_table("\nrun_reference (best round by CPU; the wall ratio uses the best wall of each variant)",
                    f"{'case':32s} {'variant':28s} {'wall s':>7} {'cpu s':>7} {'cpu ratio':>9} {'wall ratio':>10} "
                    f"{'RTF':>6} {'msgs':>8} {'dropped':>7} {'MB':>6}", out["runs"], run_line)
    if 4 in parts:
        out["outputs"] = outputs_part((args.cases or "a,b").split(","), rounds, durations)
        print_table("\nrun_reference per step with the default outputs (best round; speed = bare engine / variant)",
                    f"{'case':30s} {'variant':40s} {'loop ms':>8} {'cpu ms':>8} {'child ms':>8} {'speed (loop)':>12} "
                    f"{'speed (cpu)':>11} {'RTF':>6}", out["outputs"], outputs_line)
    if 5 in parts:
        out["csv"] = csv_part((args.cases or "a,b").split(","), durations)
        print_table("\nCSV writers on the recorded steps of a run (CPU per step, best of 3; files compared)", None,
                    out["csv"], csv_line)
    if 6 in parts:
        if args.old is None:
            parser.error("part 6 needs --old SRC")
        out["old"] = [row for key in (args.cases or "a").split(",")
                      for row in old_part(args.old, key, 60 if args.quick else 200, rounds)]
        print_table("\nstep encoders, old source / new (µs per step, best of rounds, interleaved; bytes compared)",
                    f"{'case':28s} {'encoder':26s} {'old µs':>9} {'new µs':>9} {'speedup':>8}", out["old"], old_line)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
