"""Does a better vehicle loop change the swarm's outcome? The three thesis scenarios flown with every
(mode, controller) pair of SPEC §8.5, several seeds each, on the reference engine with dynamic vehicles.

    .venv/bin/python scripts/controller_study.py --seeds 0 1 2 [--wind 5,0,0 --gust 1 --drag 0.1]
        [--workers 2] [--out docs/figures/controllers/swarm_outcome.md]

Prints (and with ``--out`` writes) a markdown table per scenario: reached (of the seeds), reach time,
captures, minimum separation, rotor saturation and the fleet's velocity tracking RMS, mean ± std over seeds.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import math
import statistics
from pathlib import Path

from fishuav_swarm.config import THESIS_SCENARIOS, load_config
from fishuav_swarm.engine.reference import run_reference

PAIRS = (("reduced", "thesis"), ("reduced", "thesis_pi"), ("full", "thesis"), ("full", "thesis_pi"),
         ("full", "geometric"))
SCENARIOS = THESIS_SCENARIOS


def fly(scenario: str, mode: str, controller: str, seed: int, wind: list[float] | None, gust: float,
        drag: float) -> dict:
    overrides = {"mission": {"seed": seed}, "vehicle": {"mode": mode, "controller": controller}}
    if wind is not None:
        overrides["vehicle"]["linear_drag"] = drag
        overrides["world"] = {"wind": {"mean": wind, "gust_std": gust}}
    summary = run_reference(load_config(scenario, overrides=overrides), vehicle="dynamic", show_progress=False)
    return {"scenario": scenario, "mode": mode, "controller": controller, "seed": seed,
            "reached": summary["reached"], "reach_time": summary["reach_time_s"],
            "captured": len(summary["captured"]), "min_separation": summary["min_separation_m"],
            "saturation": summary["saturation_fraction"], "tracking": summary["velocity_tracking_rms_m_s"]}


def mean_std(values: list[float | None], fmt: str) -> str:
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:{fmt}}"
    return f"{statistics.mean(values):{fmt}} ± {statistics.stdev(values):{fmt}}"


def table(rows: list[dict], scenario: str) -> list[str]:
    lines = [f"### {scenario}", "", "| mode | controller | reached | reach time [s] | captured | min separation [m] "
             "| rotor saturation [%] | tracking RMS [m/s] |", "|---|---|---|---|---|---|---|---|"]
    for mode, controller in PAIRS:
        runs = [r for r in rows if (r["scenario"], r["mode"], r["controller"]) == (scenario, mode, controller)]
        lines.append(f"| {mode} | {controller} | {sum(r['reached'] for r in runs)}/{len(runs)} "
                     f"| {mean_std([r['reach_time'] for r in runs], '.1f')} "
                     f"| {mean_std([float(r['captured']) for r in runs], '.1f')} "
                     f"| {mean_std([r['min_separation'] for r in runs], '.2f')} "
                     f"| {mean_std([100 * r['saturation'] for r in runs], '.2f')} "
                     f"| {mean_std([r['tracking'] for r in runs], '.3f')} |")
    return lines + [""]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    parser.add_argument("--wind", default=None, help="mean wind WX,WY,WZ (ENU m/s); default still air")
    parser.add_argument("--gust", type=float, default=1.0, help="gust sigma with --wind [m/s]")
    parser.add_argument("--drag", type=float, default=0.1, help="vehicle.linear_drag with --wind [N s/m]")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    wind = [float(v) for v in args.wind.split(",")] if args.wind else None
    jobs = [(s, m, c, seed, wind, args.gust, args.drag) for s in args.scenarios for m, c in PAIRS
            for seed in args.seeds]
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(fly, *zip(*jobs, strict=True)))
    air = "still air" if wind is None else f"wind {wind} m/s, gusts {args.gust} m/s, k_D = {args.drag} N s/m"
    lines = [f"Reference engine, dynamic vehicles, N = 27, seeds {args.seeds}, {air}; mean ± std over seeds.", ""]
    for scenario in args.scenarios:
        lines += table(rows, scenario)
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
