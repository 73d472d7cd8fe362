"""The bag writer thread's cost per step of a large fleet, this checkout's ``recording.py`` against another's.

A step as the reference engine writes it at forage N (default 1000): N odometry messages (``write_many``,
``write_packed`` or one ``write`` each, lengths 724 / 732 bytes as the bulk encoder makes them), N
``TwistStamped`` (76 bytes), one MarkerArray (``--markers`` bytes, default 428 kB) and one ``/clock``, all through
``BagWriter`` with the engine's ``hold_items``. ``--old SRC`` loads ``SRC/fishuav_msgs_py/recording.py`` under
another module name and the two are run in turns in this one process (``--rounds``), each writing ``--steps``
steps into a fresh bag; shown: the writer thread's CPU per step (``time.thread_time`` of its loop, the close
included), the caller's CPU per step, wall per step, best and median of the rounds, and the writer thread's
marginal CPU per step, what ``--steps`` steps cost beyond a bag of ``--short`` steps (the one-off topic
registrations, summary and fsync taken out), divided by the difference in steps. Without flushes on a timer
(``flush_interval_s=None``) the chunks fall at the same messages each time, so every bag of a mode is compared
byte for byte with the first one.

    PYTHONPATH=src .venv/bin/python bench/bag_writer.py [--old SRC] [--n 1000] [--steps 200] [--rounds 3]
                                                        [--short 20] [--modes many,packed] [--dir DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from fishuav_msgs_py import qos
from fishuav_msgs_py import recording as new_recording
from fishuav_swarm.engine.bag import HOLD_ITEMS

T0_NS = 1_700_000_000_000_000_000
DT_NS = 200_000_000


def load_recording(src: Path) -> ModuleType:
    """``src/fishuav_msgs_py/recording.py`` as a module of its own (``bench_old_recording``)."""
    spec = importlib.util.spec_from_file_location("bench_old_recording", src / "fishuav_msgs_py" / "recording.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def fleet_step(n: int, marker_bytes: int, rng: np.random.Generator) -> dict[str, Any]:
    """One step's messages: random bytes of the engine's sizes (the writer never looks inside)."""
    odometry_lengths = np.where(np.arange(n) < min(n, 9), 724, 732).astype(np.int64)
    return {
        "odometry_topics": [f"/uav_{k + 1}/odom" for k in range(n)],
        "twist_topics": [f"/uav_{k + 1}/cmd_vel" for k in range(n)],
        "odometry": rng.integers(0, 256, int(odometry_lengths.sum()), dtype=np.uint8).tobytes(),
        "odometry_lengths": odometry_lengths,
        "twists": rng.integers(0, 256, 76 * n, dtype=np.uint8).tobytes(),
        "twist_lengths": np.full(n, 76, dtype=np.int64),
        "markers": rng.integers(0, 256, marker_bytes, dtype=np.uint8).tobytes(),
        "clock": bytes(range(16)),
    }


def split(blob: bytes, lengths: np.ndarray) -> list[bytes]:
    ends = np.cumsum(lengths).tolist()
    return [blob[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def write_bag(module: ModuleType, path: Path, step: dict[str, Any], steps: int, mode: str) -> dict[str, float]:
    """``steps`` steps into a new bag at ``path`` with ``module.BagWriter``; CPU and wall per step."""
    cpu: dict[str, float] = {}
    writer_class = module.BagWriter
    original_run = writer_class._run

    def timed_run(self: Any) -> None:
        start = time.thread_time()
        try:
            original_run(self)
        finally:
            cpu["thread"] = time.thread_time() - start

    writer_class._run = timed_run
    try:
        odometry = split(step["odometry"], step["odometry_lengths"])
        twists = split(step["twists"], step["twist_lengths"])
        c0, w0 = time.thread_time(), time.perf_counter()
        writer = writer_class(path, queue_size=1_000_000, hold_items=HOLD_ITEMS, flush_interval_s=None)
        for k in range(steps):
            t_ns = T0_NS + k * DT_NS
            writer.write("/clock", "rosgraph_msgs/msg/Clock", step["clock"], t_ns, qos.CLOCK_QOS)
            if mode == "packed":
                writer.write_packed(step["odometry_topics"], "nav_msgs/msg/Odometry", step["odometry"],
                                    step["odometry_lengths"], t_ns, qos.ODOM_QOS)
                writer.write_packed(step["twist_topics"], "geometry_msgs/msg/TwistStamped", step["twists"],
                                    step["twist_lengths"], t_ns, qos.COMMAND_QOS)
            elif mode == "one":  # one write a message (the per-message path)
                for topic, data in zip(step["odometry_topics"], odometry, strict=True):
                    writer.write(topic, "nav_msgs/msg/Odometry", data, t_ns, qos.ODOM_QOS)
                for topic, data in zip(step["twist_topics"], twists, strict=True):
                    writer.write(topic, "geometry_msgs/msg/TwistStamped", data, t_ns, qos.COMMAND_QOS)
            else:
                writer.write_many(step["odometry_topics"], "nav_msgs/msg/Odometry", odometry, t_ns, qos.ODOM_QOS)
                writer.write_many(step["twist_topics"], "geometry_msgs/msg/TwistStamped", twists, t_ns,
                                  qos.COMMAND_QOS)
            writer.write("/swarm/markers", "visualization_msgs/msg/MarkerArray", step["markers"], t_ns,
                         qos.STATE_QOS)
        caller = time.thread_time() - c0
        writer.close()
        wall = time.perf_counter() - w0
    finally:
        writer_class._run = original_run
    if writer.dropped_total or writer.error is not None:
        raise RuntimeError(f"bag {path}: {writer.dropped_total} dropped, error {writer.error!r}")
    return {"thread_ms": cpu["thread"] / steps * 1e3, "caller_ms": caller / steps * 1e3, "wall_ms": wall / steps * 1e3}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", type=Path, default=None, metavar="SRC", help="the src of another checkout")
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--short", type=int, default=20, help="steps of the bag the marginal cost is taken from")
    parser.add_argument("--markers", type=int, default=428_000, help="bytes of the step's MarkerArray")
    parser.add_argument("--modes", default="many,packed", help="of many, packed, one")
    parser.add_argument("--dir", type=Path, default=None, help="where the bags go (default: a temporary directory)")
    args = parser.parse_args()
    trees = {"new": new_recording}
    if args.old is not None:
        trees = {"old": load_recording(args.old), **trees}
    step = fleet_step(args.n, args.markers, np.random.default_rng(0))
    results: dict[tuple[str, str], list[dict[str, float]]] = {}
    reference_bytes: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        for r in range(args.rounds):
            for mode in args.modes.split(","):
                for name, module in trees.items():
                    path = Path(tmp) / f"{name}_{mode}_{r}" / "bag"  # one name: metadata.yaml names the file
                    short = write_bag(module, Path(tmp) / f"short_{name}_{mode}_{r}" / "bag", step, args.short, mode)
                    row = write_bag(module, path, step, args.steps, mode)
                    row["marginal_ms"] = ((row["thread_ms"] * args.steps - short["thread_ms"] * args.short)
                                          / (args.steps - args.short))
                    results.setdefault((name, mode), []).append(row)
                    data = next(path.glob("*.mcap")).read_bytes()
                    same = reference_bytes.setdefault(mode, data) == data
                    print(f"round {r} {mode:6} {name}: " + ", ".join(
                        f"{k} {v:.2f}" for k, v in results[(name, mode)][-1].items())
                        + ("" if same else "  BAG DIFFERS"), flush=True)
                    if not same:
                        return 1
                    for file in path.iterdir():
                        file.unlink()
                    path.rmdir()
    print(f"\nN={args.n}, {args.steps} steps, {args.rounds} rounds; ms per step (best / median)")
    for (name, mode), rows in results.items():
        cells = [f"{key} {min(r[key] for r in rows):.2f} / {statistics.median(r[key] for r in rows):.2f}"
                 for key in rows[0]]
        print(f"{mode:6} {name:3}  " + "   ".join(cells))
    if args.old is not None:
        for mode in args.modes.split(","):
            ratios = []
            for key in ("thread_ms", "marginal_ms"):
                old, new = (statistics.median(r[key] for r in results[(name, mode)]) for name in ("old", "new"))
                ratios.append(f"{key} {old / new:.2f}x")
            print(f"{mode}: writer thread old/new (medians) " + ", ".join(ratios))
    return 0


if __name__ == "__main__":
    sys.exit(main())
