"""A moving target, `position` vs `constant_velocity` (SPEC §8.1): steady-state target MSD (diffusion and
non-cooperative), tracking lag and the fleet's mean distance to the target, for a circling and a linear target
at several speeds, over seeds. The end test is not applied (fixed-length flights: the steady state is what is
measured).

    .venv/bin/python scripts/moving_target_study.py [--seeds 0 1 2] [--speeds 0.8 1.2 1.5] [--duration 150]
        [--settle 60] [--vehicle kinematic] [--workers 2] [--out docs/figures/moving_target]

Writes ``moving_target.md`` (table, mean ± std over seeds) and ``moving_target.png``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import statistics
from pathlib import Path

import numpy as np

from fishuav_swarm.config import load_config
from fishuav_swarm.engine.reference import ReferenceEngine

ESTIMATORS = ("position", "constant_velocity")
MOTIONS = ("circle", "linear")


def motion(kind: str, speed: float) -> dict:
    if kind == "circle":
        return {"kind": "circle", "radius": 20.0, "speed": speed}
    return {"kind": "linear", "velocity": [speed / np.sqrt(2.0), speed / np.sqrt(2.0), 0.0]}


def fly(kind: str, speed: float, estimator: str, seed: int, duration: float, settle: float, vehicle: str) -> dict:
    config = load_config("moving_target", overrides={
        "mission": {"seed": seed, "target_motion": motion(kind, speed)}, "swarm": {"target_estimator": estimator}})
    engine = ReferenceEngine(config, vehicle)
    rows = [engine.step().metrics for _ in range(int(round(duration / config.swarm.dt)))]
    steady = [m for i, m in enumerate(rows) if i * config.swarm.dt >= settle]

    def mean(key: str) -> float:
        return float(np.mean([m[key] for m in steady]))

    return {"kind": kind, "speed": speed, "estimator": estimator, "seed": seed,
            "msd": mean("msd_target_diffusion"), "msd_nc": mean("msd_target_noncooperative"),
            "lag": mean("tracking_lag"), "distance": mean("centroid_to_target")}


def summary(values: list[float], fmt: str = ".3f") -> str:
    return f"{statistics.mean(values):{fmt}} ± {statistics.stdev(values):{fmt}}" if len(values) > 1 else \
        f"{values[0]:{fmt}}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--speeds", type=float, nargs="+", default=[0.8, 1.2, 1.5])
    parser.add_argument("--duration", type=float, default=150.0)
    parser.add_argument("--settle", type=float, default=60.0)
    parser.add_argument("--vehicle", choices=("kinematic", "dynamic"), default="kinematic")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/moving_target"))
    args = parser.parse_args()
    jobs = [(k, v, e, s, args.duration, args.settle, args.vehicle) for k in MOTIONS for v in args.speeds
            for e in ESTIMATORS for s in args.seeds]
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(fly, *zip(*jobs, strict=True)))
    lines = [f"Reference engine, {args.vehicle} vehicles, N = 27, seeds {args.seeds}; steady state "
             f"t ≥ {args.settle:g} s of {args.duration:g} s (no end test); mean ± std over seeds. MSD in m², "
             "distances in m.", "",
             "| target | speed [m/s] | estimator | MSD diffusion | MSD non-coop | tracking lag "
             "| fleet–target distance |", "|---|---|---|---|---|---|---|"]
    for kind in MOTIONS:
        for speed in args.speeds:
            for estimator in ESTIMATORS:
                runs = [r for r in rows if (r["kind"], r["speed"], r["estimator"]) == (kind, speed, estimator)]
                lines.append(f"| {kind} | {speed:g} | {estimator} | {summary([r['msd'] for r in runs])} "
                             f"| {summary([r['msd_nc'] for r in runs])} | {summary([r['lag'] for r in runs], '.2f')} "
                             f"| {summary([r['distance'] for r in runs], '.1f')} |")
    text = "\n".join(lines)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "moving_target.md").write_text(text + "\n")

    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for kind, style in zip(MOTIONS, ("-", "--"), strict=True):
        for estimator, color in zip(ESTIMATORS, ("#ff7f0e", "#1f77b4"), strict=True):
            for ax, key in zip(axes, ("msd", "lag", "distance"), strict=True):
                means = [statistics.mean(r[key] for r in rows if (r["kind"], r["speed"], r["estimator"])
                                         == (kind, v, estimator)) for v in args.speeds]
                ax.plot(args.speeds, means, style, color=color, marker="o", label=f"{kind}, {estimator}")
    for ax, label in zip(axes, ("steady target MSD, diffusion (m²)", "tracking lag (m)",
                                "fleet centroid → target (m)"), strict=True):
        ax.set_xlabel("target speed (m/s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Moving target (SPEC §8.1): position vs constant-velocity estimator")
    fig.tight_layout()
    fig.savefig(args.out / "moving_target.png", dpi=100)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
